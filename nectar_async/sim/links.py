"""Socket endpoints of a simulated vehicle (docs/simulator.md, "Vehicle and links")."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from nectar_async.mavcodec import StreamDecoder

log = logging.getLogger(__name__)

OnMessages = Callable[[list[Any], "Link"], None]

RADIO_STATUS = 109  # accepted unsigned, as autopilots do (radios cannot sign)


class Signing:
    """The MAVLink 2 signing state all links share (docs/simulator.md, "Vehicle and links")."""

    def __init__(self, key: bytes | None = None) -> None:
        self.key = key
        self.rejected = 0


def make_parser(key: bytes | None = None) -> Any:
    p = mav.MAVLink(None)
    p.robust_parsing = True
    if key is not None:
        p.signing.secret_key = key
        p.signing.allow_unsigned_callback = lambda _m, msg_id: msg_id == RADIO_STATUS
    return p


class Link(ABC):
    """One peer connection; ``write`` sends one packed MAVLink packet."""

    def __init__(self, on_messages: OnMessages, signing: Signing | None = None) -> None:
        self.on_messages = on_messages
        self.signing = signing
        self._key = signing.key if signing is not None else None
        self._new_parser()
        self.closed = False

    def _new_parser(self) -> None:
        self.parser = make_parser(self._key)
        # unsigned links decode whole frames directly (thousands of setpoints a second
        # with many vehicles); a signing key needs pymavlink's signature checks
        self._decode = (
            StreamDecoder(self.parser).decode if self._key is None else self.parser.parse_buffer
        )

    @abstractmethod
    def write(self, data: bytes) -> None:
        """Send one packed packet (each endpoint's link writes its own way)."""

    def close(self) -> None:
        self.closed = True

    def feed(self, data: bytes) -> int:
        """Parse and deliver; returns how many messages were accepted."""
        sig = self.signing
        if sig is not None and sig.key != self._key:  # SETUP_SIGNING changed the key
            self._key = sig.key
            self._new_parser()
        try:
            msgs = self._decode(data)
        except Exception:  # a corrupt packet must never kill the vehicle
            log.debug("parse error", exc_info=True)
            self._new_parser()
            return 0
        if not msgs:
            return 0
        good = [m for m in msgs if m.get_type() != "BAD_DATA"]
        if sig is not None and len(good) < len(msgs):
            sig.rejected += sum(
                1 for m in msgs if m.get_type() == "BAD_DATA" and "signature" in str(m.reason)
            )
        if good:
            self.on_messages(good, self)
        return len(good)


class _TcpProtocol(asyncio.Protocol):
    def __init__(self, endpoint: TcpServerEndpoint) -> None:
        self.endpoint = endpoint
        self.link: TcpLink | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        if not self.endpoint.accepting:
            transport.close()
            return
        self.link = TcpLink(transport, self.endpoint.on_messages, self.endpoint.signing)
        self.endpoint.links.append(self.link)
        if self.endpoint.on_connect is not None:
            self.endpoint.on_connect(self.link)

    def data_received(self, data: bytes) -> None:
        if self.link is not None:
            self.link.feed(data)

    def connection_lost(self, exc: Exception | None) -> None:
        if self.link is not None:
            self.link.closed = True
            if self.link in self.endpoint.links:
                self.endpoint.links.remove(self.link)


class TcpLink(Link):
    MAX_BUFFER = 1 << 20

    def __init__(
        self, transport: asyncio.Transport, on_messages: OnMessages, signing: Signing | None
    ) -> None:
        super().__init__(on_messages, signing)
        self.transport = transport
        transport.set_write_buffer_limits(high=self.MAX_BUFFER)

    def write(self, data: bytes) -> None:
        if self.closed or self.transport.is_closing():
            return
        if self.transport.get_write_buffer_size() > self.MAX_BUFFER:
            return  # a client that does not read loses data, like a serial port
        self.transport.write(data)

    def close(self) -> None:
        super().close()
        self.transport.close()


class TcpServerEndpoint:
    def __init__(
        self, host: str, port: int, on_messages: OnMessages, signing: Signing | None = None
    ) -> None:
        self.host = host
        self.port = port
        self.on_messages = on_messages
        self.signing = signing
        self.links: list[TcpLink] = []
        self.server: asyncio.Server | None = None
        self.accepting = True
        self.on_connect: Callable[[Link], None] | None = None

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self.server = await loop.create_server(
            lambda: _TcpProtocol(self), self.host, self.port, reuse_address=True
        )
        sock = self.server.sockets[0]
        self.port = int(sock.getsockname()[1])

    def write(self, data: bytes) -> None:
        for link in self.links:
            link.write(data)

    def drop_clients(self) -> None:
        for link in list(self.links):
            link.close()
        self.links.clear()

    async def stop(self) -> None:
        self.drop_clients()
        if self.server is not None:
            self.server.close()
            await self.server.wait_closed()

    @property
    def connection_string(self) -> str:
        return f"tcp:{self.host}:{self.port}"


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: UdpEndpoint) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        # follow whoever talks to the vehicle, but only with packets it accepted (an
        # unsigned or garbage datagram must not redirect the telemetry)
        link = self.link
        if not link.follow_sender:
            link.feed(data)
            return
        previous, link.remote = link.remote, (addr[0], addr[1])
        if not link.feed(data):
            link.remote = previous

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable etc.
        pass


class UdpEndpoint(Link):
    def __init__(
        self,
        bind_host: str,
        bind_port: int,
        remote: tuple[str, int] | None,
        on_messages: OnMessages,
        follow_sender: bool = True,
        signing: Signing | None = None,
    ) -> None:
        super().__init__(on_messages, signing)
        self.bind_host = bind_host
        self.bind_port = bind_port
        self.remote = remote
        self.default_remote = remote
        self.follow_sender = follow_sender
        self.transport: asyncio.DatagramTransport | None = None
        self._sock: socket.socket | None = None
        self._queued = False  # datagrams wait in the transport's buffer

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        family, kind, proto, _, addr = socket.getaddrinfo(
            self.bind_host, self.bind_port, type=socket.SOCK_DGRAM
        )[0]
        sock = socket.socket(family, kind, proto)
        try:
            sock.setblocking(False)
            sock.bind(addr)
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _UdpProtocol(self), sock=sock
            )
        except BaseException:
            sock.close()
            raise
        self.transport, self._sock = transport, sock
        # bytes waiting in the transport's buffer (asyncio's selector transports have it)
        self._backlog: Callable[[], int] = getattr(transport, "get_write_buffer_size", lambda: 1)
        self.bind_port = int(sock.getsockname()[1])

    def write(self, data: bytes) -> None:
        self.write_many((data,))

    def write_many(self, datagrams: Sequence[bytes]) -> None:
        """One datagram each, in order (docs/simulator.md, "Vehicle and links")."""
        remote = self.remote
        if remote is None or self.closed or self.transport is None:
            return
        if self._queued and not self._backlog():
            self._queued = False
        sock, rest = self._sock, datagrams
        if not self._queued and sock is not None:
            sendto = sock.sendto
            for i, data in enumerate(datagrams):
                try:
                    sendto(data, remote)
                except (BlockingIOError, InterruptedError):
                    self._queued = True  # the socket's buffer is full: the transport queues
                    rest = datagrams[i:]
                    break
                except OSError:
                    continue
            else:
                return
        for data in rest:
            with contextlib.suppress(OSError):
                self.transport.sendto(data, remote)

    def reset_remote(self) -> None:
        self.remote = self.default_remote

    async def stop(self) -> None:
        self.closed = True
        if self.transport is not None:
            self.transport.close()
