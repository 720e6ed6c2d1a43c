"""One MAVLink link shared by any number of vehicles: parsing, routing, signing, stats.

A :class:`MavlinkConnection` owns a byte link, one pymavlink codec and one RX task, and routes
each message by its source system id (docs/transports.md, "One link, many vehicles"); bad
bytes never raise: :class:`MavlinkLinkStats` counts them (docs/transports.md, "Link statistics").
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import partial
from types import MappingProxyType
from typing import Any, Literal, Self

import anyio
import anyio.abc
from anyio.streams.memory import MemoryObjectReceiveStream, MemoryObjectSendStream
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async._tasks import BackgroundTaskGroup
from nectar_async.errors import LinkOpenError, TransportClosedError
from nectar_async.mavcodec import FramePacker, StreamDecoder, frame_packer, pack_message
from nectar_async.transport.base import LinkStats
from nectar_async.transport.mavlink.link import (
    ByteLink,
    Endpoint,
    Peer,
    TcpClientLink,
    TcpPipe,
    link_open_error,
    open_link,
)
from nectar_async.transport.mavlink.link import parse_connection_string as _parse
from nectar_async.transport.mavlink.protocol import is_autopilot_heartbeat

__all__ = [
    "MavlinkConnection",
    "MavlinkLinkStats",
    "RawListener",
    "signing_key_from_passphrase",
    "signing_timestamp",
]

logger = logging.getLogger(__name__)

Message = Any
MessageHandler = Callable[[Message, float], None]
RawListener = Callable[[bytes, float, bool], None]
"""Called with one raw MAVLink packet, its unix time, and True for incoming / False outgoing."""


@dataclass(frozen=True, slots=True)
class MavlinkLinkStats(LinkStats):
    """:class:`LinkStats` with MAVLink's counters (docs/transports.md, "Link statistics")."""

    signature_rejected: int = 0
    """Messages dropped because signing is required and they were unsigned or wrongly signed."""
    per_system_gaps: Mapping[int, int] = field(default_factory=lambda: MappingProxyType({}))
    """Sequence gaps counted per source system id."""


_SIGNING_EPOCH = 1420070400  # 2015-01-01, MAVLink 2 signing timestamps count 10 us from here


def signing_key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte MAVLink 2 signing key of a passphrase (its SHA-256, as MAVProxy and QGC)."""
    if not isinstance(passphrase, str) or not passphrase:
        raise ValueError("the signing passphrase must be a non-empty string")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def signing_timestamp(now: float | None = None) -> int:
    """A MAVLink 2 signing timestamp (10 us units since 2015-01-01 UTC) for ``now``."""
    return int(((time.time() if now is None else now) - _SIGNING_EPOCH) * 1e5)


_BAD_DATA = mavlink.MAVLINK_MSG_ID_BAD_DATA
_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT


class MavlinkConnection:
    """A MAVLink endpoint on one byte link, shared by every vehicle on it."""

    def __init__(
        self,
        url: str | Endpoint,
        *,
        source_system: int = 255,
        source_component: int = 190,
        signing_key: bytes | None = None,
        require_signing: bool = False,
        signing_link_id: int = 0,
        link: ByteLink | None = None,
    ) -> None:
        self.endpoint = _parse(url) if isinstance(url, str) else url
        self.url = url if isinstance(url, str) else url.url or str(url)
        if not 1 <= source_system <= 255:
            raise ValueError(f"source_system must be 1..255, got {source_system}")
        if not 0 <= source_component <= 255:
            raise ValueError(f"source_component must be 0..255, got {source_component}")
        if signing_key is not None and (
            not isinstance(signing_key, bytes) or len(signing_key) != 32
        ):
            raise ValueError("signing_key must be 32 bytes (a SHA-256 of the passphrase)")
        if require_signing and signing_key is None:
            raise ValueError("require_signing needs a signing_key")
        self.source_system = source_system
        self.source_component = source_component
        self.link = link if link is not None else open_link(self.endpoint)
        self._buf = io.BytesIO()  # what pymavlink's encoder writes to
        self.mav = mavlink.MAVLink(self._buf, source_system, source_component)
        self.mav.robust_parsing = True
        self.signing = signing_key is not None
        self.require_signing = require_signing
        if signing_key is not None:
            sig = self.mav.signing
            sig.secret_key = signing_key
            sig.link_id = signing_link_id
            sig.sign_outgoing = True
            sig.timestamp = signing_timestamp()
            sig.allow_unsigned_callback = None if require_signing else (lambda _m, _id: True)
        self._routes: dict[int, MessageHandler] = {}
        self._wildcards: list[MessageHandler] = []
        self._raw_listeners: list[RawListener] = []
        self._peers: dict[int, Peer] = {}
        self.autopilots: dict[int, Message] = {}
        """Every autopilot heard: system id -> its latest HEARTBEAT."""
        self._autopilot_event = anyio.Event()
        self._last_seq: dict[int, int] = {}
        self._gaps: dict[int, int] = {}
        self._received = 0
        self._malformed = 0
        self._sig_rejected = 0
        self._bytes_rx = 0
        self._decoder = StreamDecoder(self.mav)
        self._framers: dict[type[Any], FramePacker | Literal[False]] = {}
        self._bytes_tx = 0
        self._sent = 0
        self._dropped_tx = 0
        self._tx_queued = 0
        """Messages queued for (or being sent by) the TX task; direct sends wait for zero."""
        self._tg: BackgroundTaskGroup | None = None
        self._tx_send: MemoryObjectSendStream[tuple[bytes, Peer | None]] | None = None
        self._tx_recv: MemoryObjectReceiveStream[tuple[bytes, Peer | None]] | None = None
        self._running = False
        self._users = 0

    # ------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> Self:
        await self.open()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.aclose()

    @property
    def is_running(self) -> bool:
        return self._running

    async def open(self) -> None:
        """Open the link and start the RX/TX tasks (enter and leave in the same task)."""
        if self._running:
            return
        try:
            await self.link.open()
        except LinkOpenError:
            raise
        except OSError as exc:  # port in use, no such device, ...: say which, and why
            raise link_open_error(self.endpoint, exc) from exc
        self._tx_send, self._tx_recv = anyio.create_memory_object_stream[tuple[bytes, Peer | None]](
            1024
        )
        tg = BackgroundTaskGroup()  # outlives a cancellation around it: only aclose() ends it
        await tg.__aenter__()
        self._tg = tg
        self._running = True
        tg.start_soon(self._rx_loop)
        tg.start_soon(self._tx_loop, self._tx_recv)
        logger.info("MAVLink connection open on %s", self.endpoint)

    async def aclose(self) -> None:
        """Stop the tasks and close the link. Idempotent."""
        if not self._running:
            return
        self._running = False
        tg, self._tg = self._tg, None
        if self._tx_send is not None:
            self._tx_send.close()
        try:  # inside a cancelled scope the task group's exit raises the cancellation
            if tg is not None:
                tg.cancel()
                with contextlib.suppress(Exception):
                    await tg.__aexit__(None, None, None)
        finally:
            with anyio.CancelScope(shield=True), contextlib.suppress(Exception):
                await self.link.aclose()
        logger.info("MAVLink connection on %s closed", self.endpoint)

    def open_failure(self) -> LinkOpenError | None:
        """Why nothing is heard on an open link (a TCP client never connected), else None."""
        link = self.link
        error = link.last_error if isinstance(link, TcpClientLink) else None
        if isinstance(link, TcpClientLink) and not link.connected_once and error is not None:
            return link_open_error(self.endpoint, error, attempts=link.attempts)
        return None

    # ------------------------------------------------------------ routing

    def route(self, system_id: int, handler: MessageHandler) -> None:
        """Send every message from ``system_id`` to ``handler`` (one handler per system)."""
        if system_id in self._routes and self._routes[system_id] != handler:
            raise ValueError(f"system {system_id} already has a transport on this connection")
        self._routes[system_id] = handler

    def unroute(self, system_id: int, handler: MessageHandler) -> None:
        if self._routes.get(system_id) == handler:
            del self._routes[system_id]

    def add_wildcard(self, handler: MessageHandler) -> None:
        """Receive messages of every system nobody routed yet."""
        self._wildcards.append(handler)

    def remove_wildcard(self, handler: MessageHandler) -> None:
        with contextlib.suppress(ValueError):
            self._wildcards.remove(handler)

    def add_raw_listener(self, listener: RawListener) -> None:
        """Call ``listener(packet, unix_time, incoming)`` for every packet in and out."""
        self._raw_listeners.append(listener)

    def remove_raw_listener(self, listener: RawListener) -> None:
        with contextlib.suppress(ValueError):
            self._raw_listeners.remove(listener)

    async def wait_autopilots(self, count: int, timeout: float) -> list[int]:
        """The sorted system ids once ``count`` autopilots were heard (else ``TimeoutError``)."""
        with anyio.move_on_after(timeout):
            while len(self.autopilots) < count:
                ev = self._autopilot_event
                await ev.wait()
        if len(self.autopilots) < count:
            failure = self.open_failure()
            if failure is not None:
                raise failure
            found = sorted(self.autopilots)
            raise TimeoutError(
                f"found {len(found)} autopilot(s) {found} on {self.endpoint} within "
                f"{timeout:.1f} s, expected {count}. Vehicles with a port each (SITL "
                "instances, `nectar-async sim --count N`) need one connect() per port; to "
                "serve them all on one port start the simulator with --shared-port "
                "(Simulator(shared_port=True)), or merge them with a MAVLink router"
            )
        return sorted(self.autopilots)[:count] if count else sorted(self.autopilots)

    # ------------------------------------------------------------ RX

    def feed(self, data: bytes, peer: Peer = None, now: float | None = None) -> None:
        """Parse bytes and dispatch the messages (the RX loop's body; public for tests)."""
        self._bytes_rx += len(data)
        try:  # (frames may span calls)
            msgs = self._decoder.decode(data) if not self.signing else self.mav.parse_buffer(data)
        except Exception as exc:  # pymavlink should not raise with robust parsing; be sure
            logger.debug("parser error: %s", exc)
            self._malformed += 1
            self._decoder.reset()
            return
        if not msgs:  # (None from pymavlink: nothing whole yet)
            return
        if now is None:
            now = time.monotonic()
        listeners = self._raw_listeners
        wall = time.time() if listeners else 0.0
        routes = self._routes
        last_seq = self._last_seq
        self._received += len(msgs)
        for m in msgs:
            hdr = m._header
            mid = hdr.msgId
            if mid < 0:
                self._received -= 1
                if mid == _BAD_DATA:
                    if m.reason == "Invalid signature":
                        self._sig_rejected += 1
                    else:
                        self._malformed += 1
                continue
            src = hdr.srcSystem
            key = (src << 8) | hdr.srcComponent
            seq = hdr.seq
            gap = (seq - last_seq.get(key, seq - 1) - 1) & 0xFF  # 0 for the first
            if 0 < gap < 128:
                self._gaps[src] = self._gaps.get(src, 0) + gap
            last_seq[key] = seq
            if listeners:
                self._to_listeners(bytes(m.get_msgbuf()), wall, True)
            if mid == _HEARTBEAT:
                self._on_heartbeat(m, peer)
            handler = routes.get(src)
            if handler is not None:
                handler(m, now)
            elif self._wildcards:
                for wildcard in list(self._wildcards):
                    wildcard(m, now)

    def _on_heartbeat(self, m: Message, peer: Peer) -> None:
        src = m._header.srcSystem
        if peer is not None:
            self._peers[src] = peer
        if is_autopilot_heartbeat(m):
            new = src not in self.autopilots
            self.autopilots[src] = m
            if new:
                logger.info("autopilot %d heard on %s", src, self.endpoint)
                ev, self._autopilot_event = self._autopilot_event, anyio.Event()
                ev.set()

    async def _rx_loop(self) -> None:
        link = self.link
        # docs/performance.md, "Waking up": a link that can hands its bytes over from the
        # loop's read callback; receive_batch() then returns what was queued, and the close.
        direct = link.set_receiver(self._feed_guarded)
        try:
            while True:
                try:
                    batch = await link.receive_batch()
                except (anyio.ClosedResourceError, anyio.EndOfStream):
                    logger.info("link %s closed", self.endpoint)
                    return
                now = time.monotonic()
                if len(batch) == 1:
                    self._feed_guarded(*batch[0], now)
                    continue
                # one parse per run of chunks from one peer (docs/performance.md, "Parsing")
                run: list[bytes] = []
                run_peer = batch[0][1]
                for data, peer in batch:
                    if peer != run_peer:
                        self._feed_guarded(b"".join(run), run_peer, now)
                        run.clear()
                        run_peer = peer
                    run.append(data)
                self._feed_guarded(b"".join(run), run_peer, now)
        finally:
            if direct:
                link.set_receiver(None)

    def _feed_guarded(self, data: bytes, peer: Peer, now: float | None = None) -> None:
        """:meth:`feed`, and where a link hands its bytes as they arrive (see :meth:`_rx_loop`)."""
        try:
            self.feed(data, peer, now)
        except Exception:  # a handler bug must not kill the link
            logger.exception("error while handling received MAVLink data")

    # ------------------------------------------------------------ TX

    def encode(self, msg: Message) -> bytes:
        """Pack ``msg`` with our ids, the next sequence number and (if set) a signature."""
        mav = self.mav
        if not self.signing:
            data = pack_message(msg, mav.seq, mav.srcSystem, mav.srcComponent)
            if data is not None:
                return self._numbered(data)
        mav.send(msg)
        data = self._buf.getvalue()
        self._buf.seek(0)
        self._buf.truncate()
        return data

    def _numbered(self, data: bytes) -> bytes:
        # What pymavlink's MAVLink.send counts for an unsigned MAVLink 2 frame packed
        # directly, without its header object and bytearray copies (the PID loop sends
        # one setpoint per vehicle per 10 ms).
        mav = self.mav
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(data)
        return data

    def _closed_error(self) -> TransportClosedError:
        return TransportClosedError(f"MAVLink connection {self.endpoint} is closed")

    def send_nowait(self, msg: Message, system_id: int | None = None) -> None:
        """Encode and queue ``msg`` for the autopilot ``system_id`` (None: every peer)."""
        if not self._running or self._tx_send is None:
            raise self._closed_error()
        self._send_bytes(self.encode(msg), system_id, type(msg))

    def send_fields(self, cls: type[Any], fields: tuple[Any, ...], system_id: int | None) -> None:
        """:meth:`send_nowait` of ``cls(*fields)`` (constructor order) without building the
        message where the fast packer applies (a scalar message, no signing)."""
        if not self._running or self._tx_send is None:
            raise self._closed_error()
        pack = self._framer(cls)
        if not pack or self.signing:
            self.send_nowait(cls(*fields), system_id)
            return
        self._send_bytes(self._numbered(pack(self.mav.seq, fields)), system_id, cls)

    def _framer(self, cls: type[Any]) -> FramePacker | Literal[False]:
        pack = self._framers.get(cls)
        if pack is None:  # (False: pymavlink packs this class)
            src, comp = self.source_system, self.source_component
            packer = None if any(cls.array_lengths) else frame_packer(cls, src, comp)
            pack = self._framers[cls] = packer or False
        return pack

    def fields_writer(self, cls: type[Any]) -> Callable[[tuple[Any, ...], int | None], None]:
        """``write(fields, system_id)``: :meth:`send_fields` of ``cls`` resolved once (a PID
        move's setpoints): on a TCP client link on asyncio it packs and writes straight into
        the live connection's transport, and leaves every other case to :meth:`send_fields`."""
        pack, link, mav, general = self._framer(cls), self.link, self.mav, self.send_fields
        numbered = self._numbered
        if not pack or not isinstance(link, TcpClientLink):
            return partial(general, cls)

        def write(fields: tuple[Any, ...], system_id: int | None) -> None:
            pipe = link.pipe
            if (
                type(pipe) is not TcpPipe
                or not self._running
                or self.signing
                or self._tx_queued
                or self._raw_listeners
                or pipe.lost
                or pipe.transport.is_closing()
                or (
                    not pipe.writable
                    and pipe.transport.get_write_buffer_size() > link.MAX_WRITE_BUFFER
                )
            ):
                return general(cls, fields, system_id)  # (raises, queues, or drops and counts)
            data = numbered(pack(mav.seq, fields))
            pipe.transport.write(data)
            self._sent += 1
            self._bytes_tx += len(data)

        return write

    def _send_bytes(self, data: bytes, system_id: int | None, cls: type[Any]) -> None:
        peer = self._peers.get(system_id) if system_id is not None else None
        # Fast path: nothing queued ahead of this message, and the link can write
        # without waiting (TCP into the event loop's buffer, UDP to the socket).
        sent = None
        if not self._tx_queued:
            try:
                sent = self.link.send_nowait(data, peer)
            except (anyio.ClosedResourceError, anyio.BrokenResourceError):
                raise self._closed_error() from None
            except OSError as exc:
                logger.debug("send failed on %s: %s", self.endpoint, exc)
                sent = False
        if sent is None:
            tx = self._tx_send
            assert tx is not None
            try:
                tx.send_nowait((data, peer))
            except anyio.WouldBlock:
                self._dropped_tx += 1
                name = getattr(cls, "msgname", cls.__name__)
                logger.warning("TX queue full on %s: message %s dropped", self.endpoint, name)
                return
            except (anyio.ClosedResourceError, anyio.BrokenResourceError):
                raise self._closed_error() from None
            self._tx_queued += 1
        elif sent:
            self._sent += 1
            self._bytes_tx += len(data)
        else:
            self._dropped_tx += 1
        if self._raw_listeners:
            self._to_listeners(data, time.time(), False)

    def _to_listeners(self, packet: bytes, wall: float, incoming: bool) -> None:
        for listener in self._raw_listeners:
            try:
                listener(packet, wall, incoming)
            except Exception:
                logger.exception("raw listener failed")

    async def _tx_loop(self, rx: MemoryObjectReceiveStream[tuple[bytes, Peer | None]]) -> None:
        link = self.link
        async with rx:
            async for data, peer in rx:
                try:
                    ok = await link.send(data, peer)
                except (anyio.ClosedResourceError, anyio.BrokenResourceError):
                    return
                except OSError as exc:
                    logger.debug("send failed on %s: %s", self.endpoint, exc)
                    ok = False
                finally:
                    self._tx_queued -= 1
                if ok:
                    self._sent += 1
                    self._bytes_tx += len(data)
                else:
                    self._dropped_tx += 1

    # ------------------------------------------------------------ stats

    def stats(self) -> MavlinkLinkStats:
        return MavlinkLinkStats(
            received=self._received,
            sent=self._sent,
            dropped=sum(self._gaps.values()),
            malformed=self._malformed,
            signature_rejected=self._sig_rejected,
            bytes_received=self._bytes_rx,
            bytes_sent=self._bytes_tx,
            per_system_gaps=MappingProxyType(dict(self._gaps)),
        )

    @property
    def send_dropped(self) -> int:
        """Outgoing messages that could not be sent (queue full, no peer, link down)."""
        return self._dropped_tx
