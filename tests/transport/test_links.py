"""Byte links over real loopback sockets and a real pty pair."""

from __future__ import annotations

import os

import anyio
import pytest

from nectar_async.transport.mavlink.link import (
    SerialLink,
    TcpClientLink,
    TcpServerLink,
    UdpConnectedLink,
    UdpListenLink,
    open_link,
    parse_connection_string,
)

from .mavwire import Wire, heartbeat

pytestmark = [pytest.mark.flight]

HB = Wire(1, 1).pack(heartbeat())


async def test_udp_listen_learns_peers_and_replies() -> None:
    async with UdpListenLink(parse_connection_string("udpin://127.0.0.1:0")) as link:
        host, port = link.local_address or ("", 0)
        assert not await link.send(b"nobody")  # no peer yet: dropped and counted
        assert link.send_dropped == 1
        async with await anyio.create_udp_socket(local_host="127.0.0.1") as peer:
            await peer.sendto(HB, host, port)
            with anyio.fail_after(5):
                data, who = await link.receive()
            assert data == HB and who == peer.extra(anyio.abc.SocketAttribute.local_address)
            assert await link.send(b"reply")
            with anyio.fail_after(5):
                reply, _ = await peer.receive()
            assert reply == b"reply"


async def test_udp_connected() -> None:
    async with await anyio.create_udp_socket(local_host="127.0.0.1") as peer:
        port = peer.extra(anyio.abc.SocketAttribute.local_port)
        link = open_link(f"udpout://127.0.0.1:{port}")
        assert isinstance(link, UdpConnectedLink)
        async with link:
            assert await link.send(HB)
            with anyio.fail_after(5):
                data, addr = await peer.receive()
            assert data == HB
            await peer.sendto(b"back", addr[0], addr[1])
            with anyio.fail_after(5):
                assert await link.receive() == (b"back", None)


async def test_tcp_client_reconnects_with_backoff() -> None:
    connections = 0

    async def serve(stream: anyio.abc.SocketStream) -> None:
        nonlocal connections
        connections += 1
        n = connections
        async with stream:
            await stream.send(f"hello{n}".encode())
            if n == 1:
                return  # drop the first connection at once
            await anyio.sleep(10)

    listener = await anyio.create_tcp_listener(local_host="127.0.0.1", local_port=0)
    port = listener.extra(anyio.abc.SocketAttribute.local_port)
    async with anyio.create_task_group() as tg:
        tg.start_soon(listener.serve, serve)
        link = TcpClientLink(
            parse_connection_string(f"tcp://127.0.0.1:{port}"), backoff_initial=0.05
        )
        async with link:
            with anyio.fail_after(10):
                assert (await link.receive())[0] == b"hello1"
                assert (await link.receive())[0] == b"hello2"
            assert link.reconnects == 1 and link.is_connected
        tg.cancel_scope.cancel()
    await listener.aclose()


async def test_tcp_client_waits_for_a_server_that_starts_later() -> None:
    probe = await anyio.create_tcp_listener(local_host="127.0.0.1", local_port=0)
    port = probe.extra(anyio.abc.SocketAttribute.local_port)
    await probe.aclose()  # nothing listens there now
    link = TcpClientLink(parse_connection_string(f"tcp:127.0.0.1:{port}"), backoff_initial=0.05)
    async with link:
        assert not link.is_connected
        assert not await link.send(b"x")  # dropped while down
        listener = await anyio.create_tcp_listener(local_host="127.0.0.1", local_port=port)

        async def serve(stream: anyio.abc.SocketStream) -> None:
            async with stream:
                await stream.send(b"late")
                await anyio.sleep(5)

        async with anyio.create_task_group() as tg:
            tg.start_soon(listener.serve, serve)
            with anyio.fail_after(10):
                assert (await link.receive())[0] == b"late"
            tg.cancel_scope.cancel()
        await listener.aclose()


async def test_tcp_server_many_clients() -> None:
    async with TcpServerLink(parse_connection_string("tcpin://127.0.0.1:0")) as link:
        _, port = link.local_address or ("", 0)
        a = await anyio.connect_tcp("127.0.0.1", port)
        b = await anyio.connect_tcp("127.0.0.1", port)
        async with a, b:
            await a.send(b"from-a")
            with anyio.fail_after(5):
                data_a, peer_a = await link.receive()
            await b.send(b"from-b")
            with anyio.fail_after(5):
                data_b, peer_b = await link.receive()
            assert (data_a, data_b) == (b"from-a", b"from-b") and peer_a != peer_b
            assert await link.send(b"only-b", peer_b)
            with anyio.fail_after(5):
                assert await b.receive() == b"only-b"
            assert await link.send(b"all")
            with anyio.fail_after(5):
                assert await a.receive() == b"all"


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pty")
async def test_serial_over_a_pty_pair() -> None:
    master, slave = os.openpty()
    try:
        name = os.ttyname(slave)
        link = open_link(f"serial://{name}:115200")
        assert isinstance(link, SerialLink)
        async with link:
            os.write(master, HB)
            with anyio.fail_after(5):
                data = b""
                while len(data) < len(HB):
                    data += (await link.receive())[0]
            assert data == HB
            assert await link.send(b"to-master")
            with anyio.fail_after(5):
                got = b""
                while len(got) < 9:
                    await anyio.wait_readable(master)
                    got += os.read(master, 100)
            assert got == b"to-master"
    finally:
        os.close(master)
        os.close(slave)


async def test_serial_bad_baud_and_missing_device() -> None:
    with pytest.raises(FileNotFoundError):
        await open_link("serial:///dev/does-not-exist:57600").open()
    master, slave = os.openpty()
    try:
        with pytest.raises(ValueError, match="baud rate 12345"):
            await open_link(f"{os.ttyname(slave)},12345").open()
    finally:
        os.close(master)
        os.close(slave)


async def test_tcp_client_send_nowait_keeps_order_and_close_ends_receive() -> None:
    got = bytearray()
    done = anyio.Event()

    async def serve(stream: anyio.abc.SocketStream) -> None:
        async with stream:
            while len(got) < 3 * 200:
                got.extend(await stream.receive())
            done.set()
            await anyio.sleep(10)

    listener = await anyio.create_tcp_listener(local_host="127.0.0.1", local_port=0)
    port = listener.extra(anyio.abc.SocketAttribute.local_port)
    async with anyio.create_task_group() as tg:
        tg.start_soon(listener.serve, serve)
        link = TcpClientLink(parse_connection_string(f"tcp://127.0.0.1:{port}"))
        async with link:
            for i in range(200):  # synchronous writes interleaved with awaited ones
                chunk = b"%03d" % i
                if i % 3:
                    assert link.send_nowait(chunk) is True
                else:
                    assert await link.send(chunk)
            with anyio.fail_after(5):
                await done.wait()
            assert bytes(got) == b"".join(b"%03d" % i for i in range(200))

            async def close_soon() -> None:
                await anyio.sleep(0.1)
                await link.aclose()

            tg.start_soon(close_soon)
            with anyio.fail_after(2), pytest.raises(anyio.ClosedResourceError):
                await link.receive()
        assert link.send_nowait(b"late") is False and link.send_dropped == 1
        tg.cancel_scope.cancel()
    await listener.aclose()


async def test_tcp_client_hands_bytes_to_its_receiver_in_order() -> None:
    """With a receiver set (as the MAVLink connection sets one on asyncio), received bytes
    go to it from the event loop's read callback: what was queued before first, then each
    chunk as it arrives, in order, with no receive() call; without one they queue again."""
    send: list[anyio.abc.SocketStream] = []
    ready = anyio.Event()

    async def serve(stream: anyio.abc.SocketStream) -> None:
        send.append(stream)
        ready.set()
        await anyio.sleep(10)

    listener = await anyio.create_tcp_listener(local_host="127.0.0.1", local_port=0)
    port = listener.extra(anyio.abc.SocketAttribute.local_port)
    got: list[bytes] = []
    expected = b"queued-" + b"".join(b"%02d" % i for i in range(20))
    complete = anyio.Event()

    def receiver(data: bytes, peer: object) -> None:
        got.append(data)
        if b"".join(got) == expected:
            complete.set()

    async with anyio.create_task_group() as tg:
        tg.start_soon(listener.serve, serve)
        link = TcpClientLink(parse_connection_string(f"tcp://127.0.0.1:{port}"))
        async with link:
            with anyio.fail_after(5):
                await ready.wait()
            await send[0].send(b"queued-")
            await anyio.sleep(0.1)
            assert link.set_receiver(receiver) is True
            assert b"".join(got) == b"queued-"  # handed over at once
            for i in range(20):
                await send[0].send(b"%02d" % i)
            with anyio.fail_after(5):
                await complete.wait()
            assert link.set_receiver(None) is True
            await send[0].send(b"later")
            with anyio.fail_after(5):
                data, _peer = await link.receive()
            assert data == b"later" and got[-1] != b"later"
        tg.cancel_scope.cancel()
    await listener.aclose()


async def test_udp_burst_is_drained_in_batches_in_order() -> None:
    """A burst that waits in the socket comes out per wake-up, not one datagram each:
    up to the batch cap at once, in order, each with its sender; the rest next."""
    import socket

    async with UdpListenLink(parse_connection_string("udpin://127.0.0.1:0")) as link:
        addr = link.local_address
        assert addr is not None
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
            peer.bind(("127.0.0.1", 0))
            for i in range(300):
                peer.sendto(i.to_bytes(2, "big"), addr)
            got: list[int] = []
            sizes: list[int] = []
            with anyio.move_on_after(1.0):  # until the burst is drained
                while len(got) < 300:
                    batch = await link.receive_batch()
                    sizes.append(len(batch))
                    for data, who in batch:
                        assert who == peer.getsockname()
                        got.append(int.from_bytes(data, "big"))
        # a small kernel buffer may drop the tail of the burst; what came is in order
        assert len(got) >= 150 and got == sorted(got) and got[:150] == list(range(150))
        assert sizes[0] == min(256, len(got)) and max(sizes) <= 256


async def test_udp_receiver_gets_runs_per_peer_from_the_read_callback() -> None:
    """On asyncio a receiver takes the datagrams from the loop's read callback: joined
    per run of one sender, in order, each run with its sender; receive_batch() waits
    until the link closes."""
    import socket

    link = UdpListenLink(parse_connection_string("udpin://127.0.0.1:0"))
    await link.open()
    addr = link.local_address
    assert addr is not None
    got: list[tuple[bytes, object]] = []
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b,
    ):
        a.bind(("127.0.0.1", 0))
        b.bind(("127.0.0.1", 0))
        a.sendto(b"q", addr)  # queued before the receiver: delivered first
        await anyio.sleep(0.05)
        assert [d for d, _ in await link.receive_batch()] == [b"q"]
        for data, sender in ((b"a1", a), (b"q0", b)):
            sender.sendto(data, addr)
        await anyio.sleep(0.05)
        link._pending.append((b"p", None))
        assert link.set_receiver(lambda data, peer: got.append((data, peer)))
        assert got[0] == (b"p", None)
        for data, sender in ((b"a2", a), (b"a3", a), (b"b1", b), (b"a4", a)):
            sender.sendto(data, addr)
        await anyio.sleep(0.1)  # the loop's read callback runs meanwhile
        pa, pb = a.getsockname(), b.getsockname()
        # all six wait in the socket when the loop first calls back: one drain
        assert got[1:] == [(b"a1", pa), (b"q0", pb), (b"a2a3", pa), (b"b1", pb), (b"a4", pa)]
    with anyio.fail_after(5):
        async with anyio.create_task_group() as tg:
            tg.start_soon(link.aclose)
            with pytest.raises(anyio.ClosedResourceError):
                await link.receive_batch()


async def test_udp_connected_burst_and_single_receive_share_the_queue() -> None:
    async with await anyio.create_udp_socket(local_host="127.0.0.1") as peer:
        port = peer.extra(anyio.abc.SocketAttribute.local_port)
        async with UdpConnectedLink(parse_connection_string(f"udpout://127.0.0.1:{port}")) as link:
            assert await link.send(b"hi")
            with anyio.fail_after(5):
                _, addr = await peer.receive()
            for i in range(5):
                await peer.sendto(bytes([i]), addr[0], addr[1])
            with anyio.fail_after(5):
                assert await link.receive() == (b"\x00", None)  # one, the rest queued
                rest = await link.receive_batch()
            assert [d for d, _ in rest] == [b"\x01", b"\x02", b"\x03", b"\x04"]


async def test_udp_receive_ends_when_the_link_closes() -> None:
    link = UdpListenLink(parse_connection_string("udpin://127.0.0.1:0"))
    await link.open()

    async def close_soon() -> None:
        await anyio.sleep(0.1)
        await link.aclose()

    with anyio.fail_after(5):
        async with anyio.create_task_group() as tg:
            tg.start_soon(close_soon)
            with pytest.raises(anyio.ClosedResourceError):
                await link.receive_batch()
