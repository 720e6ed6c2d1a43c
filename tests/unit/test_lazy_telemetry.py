"""Telemetry built when read: ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT are
published unbuilt (the transport receives thousands a second; most are never read) and
give a reader exactly what an eager decode gives; a stream still sees every value."""

from __future__ import annotations

import math
import random

import anyio
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.clock import ManualClock
from nectar_async.telemetry import Topic
from nectar_async.transport.base import TransportTelemetry
from nectar_async.transport.mavlink.decode import TelemetryDecoder
from tests.transport.mavwire import Wire

AP = Wire(1, 1)
TOPICS = ("attitude", "heading", "local_pose", "gps", "rel_alt")


class _Sink:
    def __init__(self) -> None:
        self.seen: list[tuple[str, object]] = []

    def push(self, name: str, value: object) -> None:
        self.seen.append((name, value))


def _messages(rng: random.Random, n: int) -> list[object]:
    out: list[object] = []
    for k in range(n):
        t = 1000 + 10 * k
        u = rng.uniform
        out.append(
            mavlink.MAVLink_attitude_message(
                t, u(-1, 1), u(-1, 1), u(-math.pi, math.pi), u(-1, 1), u(-1, 1), u(-1, 1)
            )
        )
        out.append(
            mavlink.MAVLink_local_position_ned_message(
                t, u(-50, 50), u(-50, 50), u(-30, 0), u(-5, 5), u(-5, 5), u(-2, 2)
            )
        )
        out.append(
            mavlink.MAVLink_global_position_int_message(
                t, int(u(-89, 89) * 1e7), int(u(-179, 179) * 1e7), int(u(0, 2000) * 1e3),
                int(u(0, 100) * 1e3), 0, 0, 0, 0,
            )
        )  # fmt: skip
    return out


def _decoder(stream: bool) -> tuple[TelemetryDecoder, TransportTelemetry, _Sink]:
    t = TransportTelemetry(ManualClock())  # the same timestamps for both decoders
    sink = _Sink()
    d = TelemetryDecoder(t, sinks=[sink] if stream else [])  # type: ignore[list-item]
    d.system_id, d.component_id = 1, 1
    return d, t, sink


def test_values_read_after_each_message_equal_the_eager_decode() -> None:
    """Unbuilt (no stream) and eager (a stream open) decodes of the same messages give the
    same values after every message, and the stream saw each of them."""
    lazy, t_lazy, _ = _decoder(stream=False)
    eager, t_eager, sink = _decoder(stream=True)
    rng = random.Random(26)
    for k, msg in enumerate(_messages(rng, 60)):
        m = AP(msg)
        now = 1.0 + 0.01 * k
        lazy.handlers[m._header.msgId](m, now)
        eager.handlers[m._header.msgId](m, now)
        if k % 3 == 2 or rng.random() < 0.3:  # read now and then, not after every message
            for name in TOPICS:
                a, b = getattr(t_lazy, name), getattr(t_eager, name)
                assert a.value == b.value, name
                assert (a.sequence, a.timestamp) == (b.sequence, b.timestamp), name
    assert t_lazy.local_pose.get().yaw == t_eager.attitude.get().yaw
    names = [n for n, _ in sink.seen]
    assert names.count("attitude") == names.count("heading") == 60
    assert names.count("local_pose") == names.count("gps") == 60


def test_nothing_is_built_until_read_and_a_read_builds_once() -> None:
    built: list[int] = []
    topic: Topic[int] = Topic("x")

    def build(v: int) -> int:
        built.append(v)
        return v * 10

    for v in range(5):
        topic.publish_built(build, (v,))
    assert built == [] and topic.sequence == 5
    assert topic.value == 40 and topic.get() == 40 and built == [4]
    topic.publish(7)  # an eager publish replaces an unbuilt value
    assert topic.value == 7 and built == [4]
    topic.publish_built(build, (8,))
    assert repr(topic) == "Topic('x', value=80, seq=7)" and built == [4, 8]


async def test_waiting_readers_get_the_built_value() -> None:
    clock = ManualClock(autojump=False)
    topic: Topic[tuple[int, ...]] = Topic("x", clock=clock)
    got: list[object] = []

    async def read() -> None:
        got.append(await topic.next(timeout=None))
        got.append(await topic.wait_for(lambda v: v[0] > 1, timeout=None))
        async for v in topic:
            got.append(v)
            break

    async with anyio.create_task_group() as tg:
        tg.start_soon(read)
        await anyio.lowlevel.checkpoint()
        topic.publish_built(tuple, ([1],))
        for _ in range(3):
            await anyio.lowlevel.checkpoint()
        topic.publish_built(tuple, ([2, 2],))
    assert got == [(1,), (2, 2), (2, 2)]


def test_an_impossible_position_is_still_refused_by_the_handler() -> None:
    """A latitude of 91 degrees is refused when the message arrives (the transport drops
    it), not when a reader reads the topic; the last good value stays."""
    d, t, _ = _decoder(stream=False)
    good = AP(mavlink.MAVLink_global_position_int_message(1, 473977000, 85456000, 500000,
                                                          10000, 0, 0, 0, 0))  # fmt: skip
    d.handlers[good._header.msgId](good, 1.0)
    bad = AP(mavlink.MAVLink_global_position_int_message(2, 910000000, 85456000, 500000,
                                                         10000, 0, 0, 0, 0))  # fmt: skip
    with pytest.raises(ValueError, match="latitude"):
        d.handlers[bad._header.msgId](bad, 2.0)
    g = t.gps.get()
    assert g.latitude == pytest.approx(47.3977) and g.timestamp == 1.0
