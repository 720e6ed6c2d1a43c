"""UdpEndpoint.write: straight to the socket, through the transport's queue while the
socket would block, in order (no sockets opened)."""

from __future__ import annotations

from typing import Any

from nectar_async.sim.links import UdpEndpoint


class _Sock:
    def __init__(self) -> None:
        self.sent: list[bytes] = []
        self.full = False

    def sendto(self, data: bytes, addr: Any) -> None:
        if self.full:
            raise BlockingIOError
        self.sent.append(data)


class _Transport:
    def __init__(self) -> None:
        self.queued: list[bytes] = []

    def sendto(self, data: bytes, addr: Any) -> None:
        self.queued.append(data)


def test_write_falls_back_to_the_transport_queue_until_it_drains() -> None:
    ep = UdpEndpoint("127.0.0.1", 0, ("127.0.0.1", 9), lambda msgs, link: None)
    sock, transport = _Sock(), _Transport()
    backlog = [0]
    ep.transport, ep._sock, ep._backlog = transport, sock, lambda: backlog[0]  # type: ignore[assignment]
    ep.write(b"a")
    assert sock.sent == [b"a"] and transport.queued == []
    sock.full = True
    ep.write(b"b")  # would block: queued by the transport
    sock.full = False
    backlog[0] = 1
    ep.write(b"c")  # the queue still holds b: c goes behind it
    assert sock.sent == [b"a"] and transport.queued == [b"b", b"c"]
    backlog[0] = 0
    ep.write(b"d")  # drained: straight to the socket again
    assert sock.sent == [b"a", b"d"]
    ep.remote = None
    ep.write(b"e")  # nowhere to send yet
    assert sock.sent == [b"a", b"d"] and transport.queued == [b"b", b"c"]
