"""A tick's messages on a clean link are framed together after the autopilot's tick (issue
#26): every message still leaves in its own datagram, in order, numbered and packed as the
per-message path does; a write that would block waits in the transport's queue, in order
(no sockets opened)."""

from __future__ import annotations

import itertools
import math
import random
import time
from typing import Any

import pytest
from helpers import SIM_FAST
from pymavlink.dialects.v20 import ardupilotmega as mav

from nectar_async.sim import VehicleOptions
from nectar_async.sim.links import UdpEndpoint
from nectar_async.sim.vehicle import SimVehicle


class _Sock:
    def __init__(self, full_after: int | None = None) -> None:
        self.sent: list[bytes] = []
        self.full_after = full_after

    def sendto(self, data: bytes, addr: Any) -> None:
        if self.full_after is not None and len(self.sent) >= self.full_after:
            raise BlockingIOError
        self.sent.append(data)


class _Transport:
    def __init__(self) -> None:
        self.queued: list[bytes] = []

    def sendto(self, data: bytes, addr: Any) -> None:
        self.queued.append(data)


def _endpoint(sock: _Sock) -> tuple[UdpEndpoint, _Transport]:
    ep = UdpEndpoint("127.0.0.1", 0, ("127.0.0.1", 9), lambda msgs, link: None)
    transport = _Transport()
    ep.transport, ep._sock, ep._backlog = transport, sock, lambda: len(transport.queued)  # type: ignore[assignment]
    return ep, transport


def test_write_many_sends_one_datagram_each_in_order() -> None:
    sock = _Sock()
    ep, transport = _endpoint(sock)
    ep.write_many([b"a", b"b", b"c"])
    assert sock.sent == [b"a", b"b", b"c"] and transport.queued == []


def test_write_many_queues_the_rest_when_the_socket_would_block() -> None:
    sock = _Sock(full_after=2)
    ep, transport = _endpoint(sock)
    ep.write_many([b"a", b"b", b"c", b"d"])
    assert sock.sent == [b"a", b"b"] and transport.queued == [b"c", b"d"]
    sock.full_after = None
    ep.write_many([b"e"])  # the queue still holds c, d: e goes behind them
    assert sock.sent == [b"a", b"b"] and transport.queued == [b"c", b"d", b"e"]
    transport.queued.clear()
    ep.write_many([b"f"])  # drained: straight to the socket again
    assert sock.sent == [b"a", b"b", b"f"]


def _px4(listener: bool) -> tuple[SimVehicle, _Sock]:
    opts = VehicleOptions(sysid=1, home=(47.397742, 8.545594, 488.0), **SIM_FAST)
    v = SimVehicle(0, "px4", opts, random.Random(7), "127.0.0.1", None, 0, 14540)
    assert v._udp is not None
    sock = _Sock()
    v._udp.transport, v._udp._sock = _Transport(), sock  # type: ignore[assignment]
    v._udp._backlog = lambda: 0
    if listener:  # an in-process listener: every message is sent on its own, at once
        v.add_listener(lambda msg, src, comp: None)
    return v, sock


def _fly(v: SimVehicle, ticks: int) -> None:
    t = 0.0
    for k in range(ticks):
        t += 0.02
        if k == 80:
            v.ap.arm_disarm(True, False)  # type: ignore[attr-defined]
            v.ap.cmd_takeoff(math.nan)  # type: ignore[attr-defined]
        v.tick(t, 0.02)


def test_a_batched_tick_sends_what_the_per_message_path_sends(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(time, "time", lambda: 1.7e9)  # SYSTEM_TIME's wall clock
    batched, sock = _px4(listener=False)
    single, ref = _px4(listener=True)
    _fly(batched, 300)
    _fly(single, 300)
    assert len(sock.sent) > 300 * 5 and sock.sent == ref.sent
    assert batched.sent_packets == len(sock.sent)
    parser = mav.MAVLink(None)
    seqs = []
    for datagram in sock.sent:  # one whole MAVLink 2 frame per datagram
        msgs = parser.parse_buffer(datagram)
        assert msgs is not None and len(msgs) == 1 and msgs[0].get_type() != "BAD_DATA"
        seqs.append(msgs[0].get_seq())
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))


def test_write_falls_back_to_the_transport_queue_until_it_drains() -> None:
    ep = UdpEndpoint("127.0.0.1", 0, ("127.0.0.1", 9), lambda msgs, link: None)
    sock, transport = _Sock(), _Transport()
    backlog = [0]
    ep.transport, ep._sock, ep._backlog = transport, sock, lambda: backlog[0]  # type: ignore[assignment]
    ep.write(b"a")
    assert sock.sent == [b"a"] and transport.queued == []
    sock.full_after = 1
    ep.write(b"b")  # would block: queued by the transport
    sock.full_after = None
    backlog[0] = 1
    ep.write(b"c")  # the queue still holds b: c goes behind it
    assert sock.sent == [b"a"] and transport.queued == [b"b", b"c"]
    backlog[0] = 0
    ep.write(b"d")  # drained: straight to the socket again
    assert sock.sent == [b"a", b"d"]
    ep.remote = None
    ep.write(b"e")  # nowhere to send yet
    assert sock.sent == [b"a", b"d"] and transport.queued == [b"b", b"c"]
