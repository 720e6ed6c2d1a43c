"""Connection strings (docs/transports.md, "Connection strings") and anyio byte links.

A *byte link* moves raw bytes, knowing nothing of MAVLink: ``receive()`` returns ``(data,
peer)``, ``send(data, peer)`` sends to that peer (None: every known one); a TCP client and a
serial link reopen with backoff (sends meanwhile are dropped and counted).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import re
import socket
import sys
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Literal, Self

import anyio
import anyio.abc
import anyio.lowlevel
from anyio.streams.memory import MemoryObjectReceiveStream, MemoryObjectSendStream

from nectar_async.errors import (
    DeviceNotFoundError,
    LinkOpenError,
    LinkRefusedError,
    PortInUseError,
)

__all__ = [
    "ByteLink",
    "Endpoint",
    "SerialLink",
    "TcpClientLink",
    "TcpPipe",
    "TcpServerLink",
    "UdpConnectedLink",
    "UdpListenLink",
    "link_open_error",
    "open_link",
    "parse_connection_string",
]

logger = logging.getLogger(__name__)

LinkKind = Literal["udpin", "udpout", "tcpin", "tcpout", "serial"]
Peer = Hashable
Receiver = Callable[[bytes, Peer], None]
"""Where a link hands received bytes as they arrive (:meth:`ByteLink.set_receiver`)."""

DEFAULT_SERIAL_BAUD = 57600
"""Baud rate when a serial connection string gives none (MAVSDK's default)."""

_EXAMPLES: dict[str, str] = {
    "udpin": "udpin://0.0.0.0:14540",
    "udpout": "udpout://127.0.0.1:14580",
    "tcpin": "tcpin://0.0.0.0:5760",
    "tcpout": "tcp://127.0.0.1:5760",
    "serial": "serial:///dev/ttyACM0:57600",
}
_ALL_EXAMPLES = (
    "udpin://0.0.0.0:14540, udp://:14540, udpout://127.0.0.1:14580, tcp://127.0.0.1:5760, "
    "tcpin://:5760, serial:///dev/ttyACM0:57600, udpin:0.0.0.0:14550, tcp:127.0.0.1:5760, "
    "/dev/ttyUSB0,57600"
)

_SCHEMES: dict[str, LinkKind] = {
    "udpin": "udpin",
    "udp": "udpin",
    "udpout": "udpout",
    "tcpin": "tcpin",
    "tcpout": "tcpout",
    "tcp": "tcpout",
    "serial": "serial",
}


@dataclass(frozen=True, slots=True)
class Endpoint:
    """A parsed connection string."""

    kind: LinkKind
    host: str = ""
    port: int = 0
    device: str = ""
    baudrate: int = 0
    url: str = ""

    @property
    def is_listening(self) -> bool:
        """True for links that wait for the other side (udpin, tcpin)."""
        return self.kind in ("udpin", "tcpin")

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial://{self.device}:{self.baudrate}"
        return f"{self.kind}://{self.host}:{self.port}"


def _bad(url: str, part: str, kind: str | None = None) -> ValueError:
    example = _EXAMPLES.get(kind or "", _ALL_EXAMPLES)
    return ValueError(f"invalid connection string {url!r}: {part}; for example {example!r}")


def _parse_port(url: str, text: str, kind: LinkKind) -> int:
    if not text:
        raise _bad(url, "the port is missing", kind)
    if not text.isdigit():
        raise _bad(url, f"port {text!r} is not a number", kind)
    port = int(text)
    if port > 65535 or (port == 0 and kind not in ("udpin", "tcpin")):
        raise _bad(url, f"port {port} is out of range 1-65535", kind)
    return port


def _parse_host_port(url: str, rest: str, kind: LinkKind) -> Endpoint:
    if rest.rstrip("/").isdigit():  # a bare port: "udp:14540", "tcpin://5760"
        if kind not in ("udpin", "tcpin"):
            raise _bad(url, f"{rest!r} is a port without the remote host", kind)
        rest = ":" + rest  # listening on PORT, every interface
    if rest.startswith("["):  # [ipv6]:port
        close = rest.find("]")
        if close < 0:
            raise _bad(url, "unterminated '[' in the IPv6 host", kind)
        host, tail = rest[1:close], rest[close + 1 :]
        if not tail.startswith(":"):
            raise _bad(url, "the ':port' after the host is missing", kind)
        port_text = tail[1:]
    else:
        if ":" not in rest:
            raise _bad(url, f"{rest!r} has no ':port'", kind)
        host, port_text = rest.rsplit(":", 1)
    port_text = port_text.rstrip("/")
    if not host:
        if kind in ("udpin", "tcpin"):
            host = "0.0.0.0"
        else:
            raise _bad(url, "the remote host is missing", kind)
    if not re.fullmatch(r"[A-Za-z0-9._\-:%]+", host):
        raise _bad(url, f"host {host!r} is not a valid host name or address", kind)
    port = _parse_port(url, port_text, kind)
    return Endpoint(kind=kind, host=host, port=port, url=url)


def _parse_baud(url: str, text: str) -> int:
    if not text.isdigit() or int(text) <= 0:
        raise _bad(url, f"baud rate {text!r} is not a positive integer", "serial")
    return int(text)


def _parse_serial(url: str, rest: str) -> Endpoint:
    """``DEVICE``, ``DEVICE:BAUD`` or ``DEVICE,BAUD`` (both dialects accept both separators)."""
    device, baud_text = rest, ""
    if "," in rest:
        device, baud_text = rest.rsplit(",", 1)
    elif ":" in rest:
        head, tail = rest.rsplit(":", 1)
        if tail.isdigit() or not re.fullmatch(r"[A-Za-z]", head):
            device, baud_text = head, tail  # (a lone drive letter "C:" is not a baud rate)
    if not device:
        raise _bad(url, "the serial device is missing", "serial")
    baud = _parse_baud(url, baud_text) if baud_text else DEFAULT_SERIAL_BAUD
    return Endpoint(kind="serial", device=device, baudrate=baud, url=url)


def parse_connection_string(url: str) -> Endpoint:
    """Parse a connection string; ``ValueError`` names the wrong part with an example."""
    if not isinstance(url, str):
        raise ValueError(f"connection string must be a str, got {type(url).__name__}")
    text = url.strip()
    if not text:
        raise _bad(url, "it is empty")
    # pymavlink style: "udpin:host:port", "tcp:host:port" (udp: listens), "/dev/ttyUSB0,57600"
    head, _, rest = text.partition(":")
    if "://" in text:
        scheme, rest = text.split("://", 1)
        kind = _SCHEMES.get(scheme.lower())
        if kind is None:
            raise _bad(url, f"unknown scheme {scheme!r} (use one of {', '.join(_SCHEMES)})")
    elif ":" in text and head.lower() in _SCHEMES:
        kind = _SCHEMES[head.lower()]
    elif text.startswith("/") or re.fullmatch(r"(?i)com\d+(,\d*)?", text):
        return _parse_serial(url, text)
    else:
        known = ", ".join(_SCHEMES)
        raise _bad(
            url, f"{head.lower()!r} is neither a known scheme ({known}) nor a serial device path"
        )
    return _parse_serial(url, rest) if kind == "serial" else _parse_host_port(url, rest, kind)


# --------------------------------------------------------------------------- links


class ByteLink(ABC):
    """A bidirectional byte pipe. Use as an async context manager."""

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self.send_dropped = 0
        """Writes dropped because the link had nowhere to send (no peer, reconnecting)."""
        self.reconnects = 0

    async def __aenter__(self) -> Self:
        await self.open()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.aclose()

    @abstractmethod
    async def open(self) -> None:
        """Open the link (bind, connect or open the device)."""

    @abstractmethod
    async def aclose(self) -> None:
        """Close the link. Idempotent."""

    @abstractmethod
    async def receive(self) -> tuple[bytes, Peer]:
        """Wait for the next chunk of bytes and who sent it."""

    async def receive_batch(self) -> list[tuple[bytes, Peer]]:
        """Wait for bytes, then every chunk already received, in order (one wake-up per
        burst; the default returns one chunk)."""
        return [await self.receive()]

    @abstractmethod
    async def send(self, data: bytes, peer: Peer | None = None) -> bool:
        """Send ``data`` to ``peer`` (None: every known peer). False if dropped."""

    def set_receiver(self, receiver: Receiver | None) -> bool:
        """Hand received bytes (queued ones first) to ``receiver`` (must not raise) from the
        loop's read callback; None: queue again; False: this link cannot (use receive_batch)."""
        return False

    def send_nowait(self, data: bytes, peer: Peer | None = None) -> bool | None:
        """Send without waiting: True handed over (in order), False dropped and counted,
        None cannot now (use :meth:`send`; the default)."""
        return None

    @property
    def local_address(self) -> tuple[str, int] | None:
        """Bound (host, port) of socket links, None otherwise."""
        return None

    def _dropped(self) -> Literal[False]:
        """Count a write the link could not make; False (what :meth:`send` returns)."""
        self.send_dropped += 1
        return False

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.endpoint})"


_BATCH_MAX = 256
"""Datagrams taken from a UDP socket per wake-up (then the loop gets a turn)."""
_RX_BUFFER = 1 << 17
"""Bytes of the buffer a UDP link receives a wake-up's datagrams into."""


async def _udp_socket(host: str, port: int, *, bind: bool) -> socket.socket:
    """A non-blocking UDP socket bound to (``bind``) or connected to ``host:port``."""
    infos = await anyio.getaddrinfo(host or "0.0.0.0", port, type=socket.SOCK_DGRAM)
    if not infos:  # pragma: no cover - getaddrinfo raises instead
        raise OSError(f"cannot resolve {host!r}")
    family, kind, proto, _, addr = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setblocking(False)
        if bind:
            sock.bind(addr)
        else:
            sock.connect(addr)
    except BaseException:
        sock.close()
        raise
    return sock


class _UdpLink(ByteLink):
    """Both UDP links: a non-blocking socket drained per wake-up (docs/performance.md)."""

    def __init__(self, endpoint: Endpoint) -> None:
        super().__init__(endpoint)
        self._sock: socket.socket | None = None
        self._pending: deque[tuple[bytes, Peer]] = deque()
        self._yield_first = False
        self._view = memoryview(bytearray(_RX_BUFFER))
        self._receiver: Receiver | None = None
        self._closed: anyio.Event | None = None

    async def aclose(self) -> None:
        self.set_receiver(None)
        sock, self._sock = self._sock, None
        if self._closed is not None:
            self._closed.set()
        if sock is not None:
            anyio.notify_closing(sock)
            sock.close()

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._sock is None:
            return None
        addr = self._sock.getsockname()
        return (str(addr[0]), int(addr[1]))

    def _peer_of(self, addr: tuple[str, int]) -> Peer:
        """Who sent a datagram from ``addr`` (the listening link notes new peers)."""
        return None

    def _drain(self, sock: socket.socket, batch: list[tuple[bytes, Peer]], join: int = 0) -> int:
        """Append what the socket holds to ``batch`` and say how many datagrams: one chunk
        each, or (``join``: bytes a chunk may reach before another datagram) one chunk
        per run of datagrams from one peer (received into one buffer)."""
        view = self._view
        into = sock.recvfrom_into
        start = off = 0
        last: object = None
        peer: Peer = None
        for count in range(_BATCH_MAX):  # noqa: B007
            if off > join:
                batch.append((bytes(view[start:off]), peer))
                start = off = 0
            try:
                n, addr = into(view[off:])
            except BlockingIOError:
                break
            except OSError as exc:  # ICMP errors surface here on some systems
                logger.debug("UDP receive error ignored: %s", exc)
                continue
            if addr != last:
                if off > start:
                    batch.append((bytes(view[start:off]), peer))
                    start = off
                last = addr
                peer = self._peer_of(addr)
            off += n
        else:
            count = _BATCH_MAX
        if off > start:
            batch.append((bytes(view[start:off]), peer))
        return count

    def set_receiver(self, receiver: Receiver | None) -> bool:
        """On asyncio, datagrams go to ``receiver`` from a read callback on the socket."""
        loop, sock = _asyncio_loop(), self._sock
        if loop is None or sock is None or receiver is self._receiver:
            return receiver is None or receiver is self._receiver
        if self._receiver is not None:
            loop.remove_reader(sock)
        self._receiver = receiver
        if receiver is not None:
            self._closed = anyio.Event()  # set by aclose(): receive_batch() waits for it
            while self._pending:
                receiver(*self._pending.popleft())
            loop.add_reader(sock, self._readable, receiver)
        return True

    def _readable(self, receiver: Receiver) -> None:
        batch: list[tuple[bytes, Peer]] = []
        self._drain(self._open_sock(), batch, _RX_BUFFER - 65536)  # room for the largest datagram
        for data, peer in batch:
            receiver(data, peer)

    async def receive_batch(self) -> list[tuple[bytes, Peer]]:
        if self._pending:
            queued = list(self._pending)
            self._pending.clear()
            return queued
        if self._receiver is not None and self._closed is not None:  # until closed
            await self._closed.wait()
        if self._yield_first:  # the last batch was full: let the loop run first
            self._yield_first = False
            await anyio.lowlevel.checkpoint()
        while True:
            sock = self._sock
            if sock is None:
                raise anyio.ClosedResourceError
            batch: list[tuple[bytes, Peer]] = []
            self._yield_first = self._drain(sock, batch) >= _BATCH_MAX
            if batch:
                return batch
            try:
                await anyio.wait_readable(sock)
            except (anyio.ClosedResourceError, OSError, ValueError):
                raise anyio.ClosedResourceError from None

    async def receive(self) -> tuple[bytes, Peer]:
        if not self._pending:
            self._pending.extend(await self.receive_batch())
        return self._pending.popleft()

    def _open_sock(self) -> socket.socket:
        if self._sock is None:
            raise anyio.ClosedResourceError
        return self._sock

    async def _send_to(self, data: bytes, target: tuple[str, int] | None) -> bool:
        """Send one datagram (to ``target``, None: the connected address), waiting up to a
        second, twice, for a full socket buffer; False if it could not."""
        sock = self._open_sock()
        for _attempt in range(2):
            try:
                if target is None:
                    sock.send(data)
                else:
                    sock.sendto(data, target)
                return True
            except BlockingIOError:
                with anyio.move_on_after(1.0):
                    await anyio.wait_writable(sock)
            except OSError as exc:
                logger.debug("UDP send to %s failed: %s", target or self.endpoint, exc)
                return False
        return False


class UdpListenLink(_UdpLink):
    """UDP bound to a local port; replies go to every peer heard from (or one)."""

    def __init__(self, endpoint: Endpoint) -> None:
        super().__init__(endpoint)
        self._peers: dict[tuple[str, int], None] = {}

    RECEIVE_BUFFER = 1 << 20  # bytes (the kernel may cap it): many vehicles burst at once

    async def open(self) -> None:
        sock = await _udp_socket(self.endpoint.host, self.endpoint.port, bind=True)
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.RECEIVE_BUFFER)
        self._sock = sock

    @property
    def peers(self) -> tuple[tuple[str, int], ...]:
        return tuple(self._peers)

    def _peer_of(self, addr: tuple[str, int]) -> Peer:
        peer = (addr[0], addr[1])
        if peer not in self._peers:
            logger.info("UDP %s: new peer %s:%d", self.endpoint, *peer)
            self._peers[peer] = None
        return peer

    def send_nowait(self, data: bytes, peer: Peer | None = None) -> bool | None:
        sock = self._open_sock()
        if isinstance(peer, tuple):
            target: tuple[str, int] = peer
        else:
            if len(self._peers) != 1:
                return None  # none (dropped and counted by send()) or several
            target = next(iter(self._peers))
        try:
            sock.sendto(data, target)
        except BlockingIOError:
            return None
        except OSError as exc:
            logger.debug("UDP send to %s failed: %s", target, exc)
        return True

    async def send(self, data: bytes, peer: Peer | None = None) -> bool:
        self._open_sock()
        targets = [peer] if isinstance(peer, tuple) else list(self._peers)
        if not targets:
            return self._dropped()
        for target in targets:
            await self._send_to(data, target)
        return True


class UdpConnectedLink(_UdpLink):
    """UDP sending to one fixed remote address (``udpout``)."""

    async def open(self) -> None:
        self._sock = await _udp_socket(self.endpoint.host, self.endpoint.port, bind=False)

    def send_nowait(self, data: bytes, peer: Peer | None = None) -> bool | None:
        sock = self._open_sock()
        try:
            sock.send(data)
        except BlockingIOError:
            return None  # socket buffer full: let send() wait
        except OSError as exc:
            logger.debug("UDP send failed: %s", exc)
            return self._dropped()
        return True

    async def send(self, data: bytes, peer: Peer | None = None) -> bool:
        if await self._send_to(data, None):
            return True
        return self._dropped()


class _Backoff:
    """Exponential backoff: initial, doubling, capped; reset on success."""

    def __init__(self, initial: float = 0.2, maximum: float = 5.0) -> None:
        self.initial = initial
        self.maximum = maximum
        self.delay = initial

    def next(self) -> float:
        d = self.delay
        self.delay = min(self.maximum, self.delay * 2.0)
        return d

    def reset(self) -> None:
        self.delay = self.initial


class TcpPipe(asyncio.Protocol):
    """One live TCP connection of a :class:`TcpClientLink` (asyncio protocol): :meth:`receive`
    returns everything queued, writes go straight into the transport's buffer; reading
    pauses over :attr:`MAX_READ_BUFFER` unread bytes."""

    MAX_READ_BUFFER = 1 << 20

    def __init__(self) -> None:
        self.transport: asyncio.Transport  # (connection_made() sets it)
        self.receiver: Receiver | None = None
        """Where received bytes go at once (None: queued for :meth:`receive`)."""
        self.chunks: deque[bytes] = deque()
        self.buffered = 0
        self.lost = False
        self.error: BaseException | None = None
        self._reader: asyncio.Future[None] | None = None
        self.writable = True
        self._drainers: list[asyncio.Future[None]] = []

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport

    def data_received(self, data: bytes) -> None:
        receiver = self.receiver
        if receiver is not None:
            receiver(data, None)
            return
        self.chunks.append(data)
        self.buffered += len(data)
        if self.buffered > TcpPipe.MAX_READ_BUFFER:
            self.transport.pause_reading()
        self._wake()

    def eof_received(self) -> bool:
        self.lost = True
        self._wake()
        return False

    def connection_lost(self, exc: Exception | None) -> None:
        self.lost = True
        self.error = exc
        self._wake()
        self.resume_writing()

    def pause_writing(self) -> None:
        self.writable = False

    def resume_writing(self) -> None:
        self.writable = True
        drainers, self._drainers = self._drainers, []
        for fut in drainers:
            if not fut.done():
                fut.set_result(None)

    def set_receiver(self, receiver: Receiver | None) -> None:
        """Deliver received bytes to ``receiver`` from now on, what is queued first."""
        self.receiver = receiver
        if receiver is not None and self.chunks:
            receiver(self._take(), None)

    def _wake(self) -> None:
        fut = self._reader
        if fut is not None and not fut.done():
            fut.set_result(None)

    async def receive(self) -> bytes:
        while not self.chunks:
            if self.lost:
                if self.error is not None:
                    raise anyio.BrokenResourceError from self.error
                raise anyio.EndOfStream
            fut = asyncio.get_running_loop().create_future()
            self._reader = fut
            try:
                await fut
            finally:
                self._reader = None
        return self._take()

    def _take(self) -> bytes:
        """Every queued byte, reading resumed if it was paused."""
        chunks = self.chunks
        data = chunks.popleft() if len(chunks) == 1 else b"".join(chunks)
        chunks.clear()
        if self.buffered > TcpPipe.MAX_READ_BUFFER and not self.lost:
            self.transport.resume_reading()
        self.buffered = 0
        return data

    def write(self, data: bytes) -> bool:
        """Queue ``data`` on the transport; False if the connection is closing."""
        if self.transport.is_closing() or self.lost:
            return False
        self.transport.write(data)
        return True

    async def drain(self) -> None:
        if self.writable or self.lost:
            return
        fut = asyncio.get_running_loop().create_future()
        self._drainers.append(fut)
        await fut

    async def aclose(self) -> None:
        self.transport.close()


class _StreamPipe:
    """The same interface over an anyio socket stream (event loops other than asyncio)."""

    def __init__(self, stream: anyio.abc.SocketStream) -> None:
        self.stream = stream

    async def receive(self) -> bytes:
        return await self.stream.receive(65536)

    async def send(self, data: bytes) -> None:
        await self.stream.send(data)

    async def aclose(self) -> None:
        await self.stream.aclose()


def _asyncio_loop() -> asyncio.AbstractEventLoop | None:
    try:
        return asyncio.get_running_loop()
    except RuntimeError:
        return None


class TcpClientLink(ByteLink):
    """TCP client that reconnects with exponential backoff when the connection drops (on
    asyncio through :class:`TcpPipe`); over :attr:`MAX_WRITE_BUFFER` unsent bytes (a
    peer that stopped reading), new writes are dropped and counted."""

    MAX_WRITE_BUFFER = 1 << 20

    def __init__(
        self,
        endpoint: Endpoint,
        *,
        connect_timeout: float = 3.0,
        backoff_initial: float = 0.2,
        backoff_max: float = 5.0,
    ) -> None:
        super().__init__(endpoint)
        self.connect_timeout = connect_timeout
        self._backoff = _Backoff(backoff_initial, backoff_max)
        self.pipe: TcpPipe | _StreamPipe | None = None
        """The live connection (None while there is none)."""
        self._receiver: Receiver | None = None
        self._closed = False
        self._connected_once = False
        self.connected_event = anyio.Event()
        self.attempts = 0
        """Failed connection attempts (refused, unreachable, timed out)."""
        self.last_error: OSError | None = None
        """Why the last attempt failed (None before any failure)."""

    def set_receiver(self, receiver: Receiver | None) -> bool:
        """On asyncio, every connection (and reconnection) hands its bytes to ``receiver``."""
        self._receiver = receiver
        pipe = self.pipe
        if isinstance(pipe, TcpPipe):
            pipe.set_receiver(receiver)
        return _asyncio_loop() is not None

    @property
    def is_connected(self) -> bool:
        return self.pipe is not None

    @property
    def connected_once(self) -> bool:
        """A connection was made at least once (since the link was created)."""
        return self._connected_once

    async def open(self) -> None:
        self._closed = False
        try:
            await self._connect_once()
        except OSError as exc:
            logger.warning(
                "TCP %s: first connection attempt failed (%s); retrying in the background",
                self.endpoint,
                exc,
            )

    async def _connect_once(self) -> None:
        try:
            await self._connect_attempt()
        except OSError as exc:  # TimeoutError included
            self.attempts += 1
            self.last_error = exc
            if not self._connected_once:  # nothing there yet: try again soon
                self._backoff.delay = min(self._backoff.delay, self.FIRST_CONNECT_RETRY)
            raise

    FIRST_CONNECT_RETRY = 0.5
    """Longest pause (s) between attempts before the first connection (a starting simulator)."""

    async def _connect_attempt(self) -> None:
        loop = _asyncio_loop()
        pipe: TcpPipe | _StreamPipe
        with anyio.fail_after(self.connect_timeout):
            if loop is not None:
                _, pipe = await loop.create_connection(
                    TcpPipe, self.endpoint.host, self.endpoint.port
                )
                if self._receiver is not None:
                    pipe.set_receiver(self._receiver)
            else:
                pipe = _StreamPipe(await anyio.connect_tcp(self.endpoint.host, self.endpoint.port))
        self.pipe = pipe
        if self._connected_once:
            self.reconnects += 1
            logger.info("TCP %s: reconnected", self.endpoint)
        else:
            logger.info("TCP %s: connected", self.endpoint)
        self._connected_once = True
        self._backoff.reset()
        self.connected_event.set()

    async def _drop(self, reason: object) -> None:
        pipe, self.pipe = self.pipe, None
        if pipe is not None:
            logger.warning("TCP %s: connection lost (%s); reconnecting", self.endpoint, reason)
            with contextlib.suppress(Exception):
                await pipe.aclose()
        self.connected_event = anyio.Event()

    async def aclose(self) -> None:
        self._closed = True
        pipe, self.pipe = self.pipe, None
        if pipe is not None:
            with contextlib.suppress(Exception):
                await pipe.aclose()

    async def receive(self) -> tuple[bytes, Peer]:
        while True:
            if self._closed:
                raise anyio.ClosedResourceError
            pipe = self.pipe
            if pipe is None:
                try:
                    await self._connect_once()
                except (OSError, TimeoutError) as exc:
                    delay = self._backoff.next()
                    logger.debug(
                        "TCP %s: connect failed (%s), next try in %.1f s", self, exc, delay
                    )
                    await anyio.sleep(delay)
                continue
            try:
                return await pipe.receive(), None
            except (anyio.EndOfStream, anyio.BrokenResourceError, OSError) as exc:
                if self._closed:  # aclose() ended the connection under us
                    raise anyio.ClosedResourceError from None
                cause = exc.__cause__ if exc.__cause__ is not None else exc
                await self._drop(str(cause) or type(cause).__name__)
                await anyio.sleep(self._backoff.next())
            except anyio.ClosedResourceError:
                if self._closed:
                    raise
                await self._drop("closed")

    def send_nowait(self, data: bytes, peer: Peer | None = None) -> bool | None:
        pipe = self.pipe
        if pipe is None:
            return self._dropped()
        if not isinstance(pipe, TcpPipe):
            return None
        if pipe.transport.get_write_buffer_size() > self.MAX_WRITE_BUFFER or not pipe.write(data):
            # a peer that stopped reading, or a connection going down (the receive
            # side notices and reconnects)
            return self._dropped()
        return True

    async def send(self, data: bytes, peer: Peer | None = None) -> bool:
        pipe = self.pipe
        if pipe is None:
            return self._dropped()
        if isinstance(pipe, TcpPipe):
            if not pipe.write(data):
                return self._dropped()
            await pipe.drain()
            return True
        try:
            await pipe.send(data)
        except (anyio.BrokenResourceError, anyio.ClosedResourceError, OSError) as exc:
            self.send_dropped += 1
            await self._drop(exc)
            return False
        return True


class TcpServerLink(ByteLink):
    """TCP server: accepts any number of clients; each is a peer."""

    def __init__(self, endpoint: Endpoint) -> None:
        super().__init__(endpoint)
        self._listener: anyio.abc.Listener[anyio.abc.SocketStream] | None = None
        self._tg: anyio.abc.TaskGroup | None = None
        self._clients: dict[int, anyio.abc.SocketStream] = {}
        self._next_id = 0
        self._tx: MemoryObjectSendStream[tuple[bytes, Peer]] | None = None
        self._rx: MemoryObjectReceiveStream[tuple[bytes, Peer]] | None = None

    async def open(self) -> None:
        listener = await anyio.create_tcp_listener(
            local_host=self.endpoint.host, local_port=self.endpoint.port
        )
        self._listener = listener
        self._tx, self._rx = anyio.create_memory_object_stream[tuple[bytes, Peer]](256)
        self._tg = anyio.create_task_group()
        await self._tg.__aenter__()
        self._tg.start_soon(listener.serve, self._handle)

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._listener is None:
            return None
        addr = self._listener.extra(anyio.abc.SocketAttribute.local_address)
        return (str(addr[0]), int(addr[1]))

    async def _handle(self, stream: anyio.abc.SocketStream) -> None:
        cid = self._next_id
        self._next_id += 1
        self._clients[cid] = stream
        logger.info("TCP server %s: client %d connected", self.endpoint, cid)
        tx = self._tx
        assert tx is not None
        try:
            while True:
                data = await stream.receive(65536)
                await tx.send((data, cid))
        except (anyio.EndOfStream, anyio.BrokenResourceError, anyio.ClosedResourceError, OSError):
            pass
        finally:
            self._clients.pop(cid, None)
            logger.info("TCP server %s: client %d disconnected", self.endpoint, cid)
            with contextlib.suppress(Exception):
                await stream.aclose()

    async def aclose(self) -> None:
        tg, self._tg = self._tg, None
        if tg is not None:
            tg.cancel_scope.cancel()
            await tg.__aexit__(None, None, None)
        for stream in list(self._clients.values()):
            with contextlib.suppress(Exception):
                await stream.aclose()
        self._clients.clear()
        if self._listener is not None:
            listener, self._listener = self._listener, None
            with contextlib.suppress(Exception):
                await listener.aclose()
        if self._tx is not None:
            self._tx.close()
        if self._rx is not None:
            self._rx.close()

    async def receive(self) -> tuple[bytes, Peer]:
        if self._rx is None:
            raise anyio.ClosedResourceError
        try:
            return await self._rx.receive()
        except anyio.EndOfStream:
            raise anyio.ClosedResourceError from None

    async def receive_batch(self) -> list[tuple[bytes, Peer]]:
        batch = [await self.receive()]
        rx = self._rx
        while rx is not None and len(batch) < _BATCH_MAX:
            try:
                batch.append(rx.receive_nowait())
            except (anyio.WouldBlock, anyio.EndOfStream, anyio.ClosedResourceError):
                break
        return batch

    async def send(self, data: bytes, peer: Peer | None = None) -> bool:
        if peer is not None and isinstance(peer, int):
            targets = [self._clients[peer]] if peer in self._clients else []
        else:
            targets = list(self._clients.values())
        if not targets:
            return self._dropped()
        for stream in targets:
            with contextlib.suppress(anyio.BrokenResourceError, anyio.ClosedResourceError, OSError):
                await stream.send(data)
        return True


class SerialLink(ByteLink):
    """A serial device (or pty), raw termios, non-blocking (POSIX); reopened with backoff."""

    def __init__(self, endpoint: Endpoint) -> None:
        super().__init__(endpoint)
        self._fd: int | None = None
        self._closed = False
        self._backoff = _Backoff(0.2, 2.0)

    def _open_fd(self) -> int:
        import termios
        import tty

        fd = os.open(self.endpoint.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            if os.isatty(fd):
                tty.setraw(fd)
                attrs = termios.tcgetattr(fd)
                speed = getattr(termios, f"B{self.endpoint.baudrate}", None)
                if speed is None:
                    raise ValueError(
                        f"baud rate {self.endpoint.baudrate} is not supported by this system's "
                        "serial driver; use a standard rate such as 57600 or 115200"
                    )
                attrs[4] = attrs[5] = speed
                attrs[2] |= termios.CLOCAL | termios.CREAD
                termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except BaseException:
            os.close(fd)
            raise
        return fd

    async def open(self) -> None:
        if sys.platform == "win32":  # pragma: no cover - POSIX only
            raise OSError("serial links need a POSIX system (termios)")
        self._closed = False
        self._fd = self._open_fd()
        logger.info("serial %s opened", self.endpoint)

    async def aclose(self) -> None:
        self._closed = True
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)

    async def _reopen(self, reason: object) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            logger.warning("serial %s: %s; reopening", self.endpoint, reason)
            with contextlib.suppress(OSError):
                os.close(fd)
        while not self._closed:
            await anyio.sleep(self._backoff.next())
            try:
                self._fd = self._open_fd()
            except OSError as exc:
                logger.debug("serial %s: reopen failed: %s", self.endpoint, exc)
                continue
            self.reconnects += 1
            self._backoff.reset()
            return

    async def receive(self) -> tuple[bytes, Peer]:
        while True:
            if self._closed:
                raise anyio.ClosedResourceError
            fd = self._fd
            if fd is None:
                await self._reopen("device closed")
                continue
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                await anyio.wait_readable(fd)
                continue
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.ENXIO, errno.EBADF, errno.ENODEV):
                    await self._reopen(exc)
                    continue
                raise
            if not data:
                await self._reopen("end of file")
                continue
            return data, None

    async def send(self, data: bytes, peer: Peer | None = None) -> bool:
        view = memoryview(data)
        while view:
            fd = self._fd
            if fd is None:
                return self._dropped()
            try:
                n = os.write(fd, view)
            except BlockingIOError:
                with anyio.move_on_after(1.0):
                    await anyio.wait_writable(fd)
                continue
            except OSError as exc:
                logger.debug("serial write failed: %s", exc)
                return self._dropped()
            view = view[n:]
        return True


def open_link(endpoint: Endpoint | str) -> ByteLink:
    """The (unopened) byte link for an endpoint or connection string."""
    ep = parse_connection_string(endpoint) if isinstance(endpoint, str) else endpoint
    if ep.kind == "udpin":
        return UdpListenLink(ep)
    if ep.kind == "udpout":
        return UdpConnectedLink(ep)
    if ep.kind == "tcpout":
        return TcpClientLink(ep)
    if ep.kind == "tcpin":
        return TcpServerLink(ep)
    if ep.kind == "serial":
        return SerialLink(ep)
    raise ValueError(f"unsupported link kind {ep.kind!r}")  # pragma: no cover


# --------------------------------------------------------------------------- errors

WELL_KNOWN_PORTS: dict[int, str] = {
    14540: "PX4 SITL and the built-in simulator send there, so another nectar-async, "
    "MAVSDK or MAVROS script listening for PX4 usually holds it",
    14550: "the ground-station port: QGroundControl, MAVProxy or Mission Planner usually holds it",
    14580: "PX4 SITL's own port: PX4 (or `nectar-async sim --firmware px4`) holds it",
    5760: "ArduPilot SITL's port: sim_vehicle.py or `nectar-async sim --firmware ardupilot` "
    "holds it",
}
"""Who usually holds the ports a MAVLink user meets first (for the port-in-use hint)."""

_SERIAL_GLOBS = ("/dev/ttyACM*", "/dev/ttyUSB*", "/dev/serial/by-id/*", "/dev/tty.usb*")


def _serial_candidates() -> list[str]:
    import glob

    found: list[str] = []
    for pattern in _SERIAL_GLOBS:
        found += sorted(glob.glob(pattern))
    return found[:8]


def link_open_error(endpoint: Endpoint, exc: OSError, *, attempts: int = 1) -> LinkOpenError:
    """The typed error (a ``NotConnectedError``) for a link that could not be opened:
    the cause in words and what usually causes it (docs/transports.md#errors)."""
    code = exc.errno
    where = str(endpoint)
    if isinstance(exc, socket.gaierror):
        return LinkOpenError(
            f"cannot open {where}: cannot resolve host {endpoint.host!r} ({exc.strerror}); "
            "check the host name, or use an IP address",
            "unknown host",
            code,
        )
    if endpoint.kind == "serial":
        dev = endpoint.device
        if code in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
            seen = _serial_candidates()
            there = f"serial devices present: {', '.join(seen)}" if seen else "none is present"
            return DeviceNotFoundError(
                f"cannot open {where}: no such serial device {dev!r} ({there}); is the flight "
                "controller or radio plugged in and powered, and is it the right name?",
                "no such device",
                code,
            )
        if code in (errno.EACCES, errno.EPERM):
            return LinkOpenError(
                f"cannot open {where}: permission denied on {dev!r}; on Linux add yourself to "
                "the group that owns it (`sudo usermod -aG dialout $USER`, then log in again)",
                "permission denied",
                code,
            )
        if code == errno.EBUSY:
            return LinkOpenError(
                f"cannot open {where}: {dev!r} is busy: another program (a ground station, "
                "MAVProxy, ModemManager) has it open; close it first",
                "device busy",
                code,
            )
    elif code == errno.EADDRINUSE:
        proto = "UDP" if endpoint.kind.startswith("udp") else "TCP"
        usual = WELL_KNOWN_PORTS.get(endpoint.port)
        who = f"; {usual}" if usual else ""
        return PortInUseError(
            f"cannot open {where}: {proto} port {endpoint.port} is already in use by another "
            f"program{who}. Stop it (on Linux `ss -{proto[0].lower()}lnp | grep "
            f":{endpoint.port}` shows which), pick another port, or let both share the "
            "vehicle through a MAVLink router (mavlink-routerd, MAVProxy --out)",
            "port in use",
            code,
        )
    elif code == errno.EADDRNOTAVAIL:
        return LinkOpenError(
            f"cannot open {where}: {endpoint.host!r} is not an address of this machine; "
            "listen on 0.0.0.0 (every interface) or 127.0.0.1",
            "address not available",
            code,
        )
    elif code in (errno.EACCES, errno.EPERM):
        return LinkOpenError(
            f"cannot open {where}: permission denied (ports below 1024 need privileges); "
            "use a port above 1023",
            "permission denied",
            code,
        )
    elif code == errno.ECONNREFUSED:
        return LinkRefusedError(
            f"cannot connect to {where}: connection refused ({attempts} attempt(s)); nothing "
            "listens on that port: is the autopilot, SITL or `nectar-async sim` running, and "
            "is the port right (ArduPilot SITL: 5760 + 10 per instance)?",
            "connection refused",
            code,
        )
    elif isinstance(exc, TimeoutError):
        return LinkOpenError(
            f"cannot connect to {where}: no answer to {attempts} connection attempt(s) "
            "(a firewall, or a host that is down or unreachable)",
            "connection timed out",
            code,
        )
    reason = exc.strerror or str(exc) or type(exc).__name__
    return LinkOpenError(f"cannot open {where}: {reason}", reason, code)
