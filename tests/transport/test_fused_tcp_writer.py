"""The connection's fused writer (#26) on a TCP client link: ``fields_writer(cls)`` packs and
writes straight into the live connection's transport what ``send_fields(cls, ...)`` sends,
with the same counters, and leaves every other case (signing, raw listeners, a TX backlog,
no live connection, a full buffer, a closed connection) to ``send_fields``."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from functools import partial

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.errors import TransportClosedError
from nectar_async.transport.mavlink.connection import MavlinkConnection
from nectar_async.transport.mavlink.link import TcpPipe

from .test_transport_peer import wait_until

pytestmark = [pytest.mark.flight]

CLS = mavlink.MAVLink_set_position_target_local_ned_message


def _fields(i: int) -> tuple[float | int, ...]:
    return (i, 1, 1, 8, 0x05C7, 0.0, 0.0, 0.0, 0.5 * i, -0.25, 1.0, 0.0, 0.0, 0.0, 0.0, -0.1)


class _Server:
    def __init__(self) -> None:
        self.data = bytearray()

    def messages(self) -> list[object]:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        return parser.parse_buffer(bytes(self.data)) or []


@asynccontextmanager
async def _connected(**options: object) -> AsyncIterator[tuple[MavlinkConnection, _Server]]:
    got = _Server()

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        while chunk := await reader.read(65536):
            got.data += chunk
        writer.close()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    try:
        async with MavlinkConnection(f"tcp:127.0.0.1:{port}", **options) as conn:  # type: ignore[arg-type]
            assert isinstance(conn.link.pipe, TcpPipe)  # type: ignore[attr-defined]
            yield conn, got
    finally:
        server.close()


async def test_the_fused_writer_sends_and_counts_what_send_fields_does() -> None:
    async with _connected() as (conn, got):
        write = conn.fields_writer(CLS)
        assert not isinstance(write, partial)  # the fused one, not send_fields
        for i in range(3):
            write(_fields(i), 1)
            conn.send_fields(CLS, _fields(i), 1)
        stats = conn.stats()
        assert stats.sent == 6 and conn.mav.seq == 6 and conn.mav.total_packets_sent == 6
        await wait_until(lambda: len(got.data) == stats.bytes_sent)
        msgs = got.messages()
        assert [m.get_seq() for m in msgs] == list(range(6))  # type: ignore[attr-defined]
        fused, general = msgs[0::2], msgs[1::2]
        for a, b in zip(fused, general, strict=True):
            assert a.to_dict() == b.to_dict()  # type: ignore[attr-defined]
        assert conn.mav.total_bytes_sent == stats.bytes_sent == len(got.data)


async def test_raw_listeners_signing_and_a_backlog_take_the_general_path() -> None:
    async with _connected() as (conn, got):
        write = conn.fields_writer(CLS)
        seen: list[tuple[bytes, bool]] = []
        listener = lambda packet, _wall, incoming: seen.append((packet, incoming))  # noqa: E731
        conn.add_raw_listener(listener)
        write(_fields(1), 1)
        conn.remove_raw_listener(listener)
        assert len(seen) == 1 and seen[0][1] is False
        conn._tx_queued = 1  # something queued ahead: this one queues behind it
        write(_fields(2), 1)
        conn._tx_queued -= 1
        await wait_until(lambda: conn.stats().sent == 2)
        await wait_until(lambda: len(got.messages()) == 2)
    key = bytes(range(32))
    async with _connected(signing_key=key) as (conn, got):
        conn.fields_writer(CLS)(_fields(3), 1)
        await wait_until(lambda: len(got.data) > 0)
        assert got.data[2] & mavlink.MAVLINK_IFLAG_SIGNED  # signed by pymavlink


async def test_no_connection_a_full_buffer_and_a_closed_connection() -> None:
    async with _connected() as (conn, got):
        write = conn.fields_writer(CLS)
        link = conn.link
        pipe = link.pipe  # type: ignore[attr-defined]
        link.pipe = None  # type: ignore[attr-defined]  # reconnecting
        write(_fields(1), 1)
        link.pipe = pipe  # type: ignore[attr-defined]
        assert conn.send_dropped == 1 and link.send_dropped == 1
        pipe.writable = False
        pipe.transport.get_write_buffer_size = lambda: link.MAX_WRITE_BUFFER + 1  # type: ignore[attr-defined]
        write(_fields(2), 1)
        assert conn.send_dropped == 2 and conn.stats().sent == 0
        del pipe.transport.get_write_buffer_size
        pipe.writable = True
        write(_fields(3), 1)
        assert conn.stats().sent == 1
        await wait_until(lambda: len(got.messages()) == 1)
    with pytest.raises(TransportClosedError):
        write(_fields(4), 1)
