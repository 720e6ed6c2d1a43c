"""The setpoint pump: re-sends the setpoint in force at its rate, and sleeps without one."""

from __future__ import annotations

import anyio

from nectar_async.clock import ManualClock
from nectar_async.types import Firmware, LocalTarget
from nectar_async.vehicle.setpoints import OffboardChannel

from .kinematic import KinematicFake as FakeTransport


class CountingClock(ManualClock):
    """A manual clock that counts the sleeps scheduled on it."""

    def __init__(self) -> None:
        super().__init__(autojump=False)
        self.sleeps = 0

    async def sleep_until(self, deadline: float) -> None:
        self.sleeps += 1
        await super().sleep_until(deadline)


async def _settle() -> None:
    for _ in range(20):
        await anyio.lowlevel.checkpoint()


async def test_pump_sleeps_without_a_setpoint_and_streams_one_in_force() -> None:
    clock = CountingClock()
    t = FakeTransport(Firmware.PX4)
    channel = OffboardChannel(t, clock, lambda: None, rate_hz=20.0)
    async with anyio.create_task_group() as tg:
        tg.start_soon(channel.pump)
        for _ in range(50):  # 5 s with nothing in force: no ticks, nothing sent
            clock.advance(0.1)
            await _settle()
        assert clock.sleeps == 0 and t.sent == []
        await channel.keep(LocalTarget(1.0, 2.0, 3.0))
        await _settle()
        for _ in range(20):  # 1 s in force: re-sent at 20 Hz
            clock.advance(0.05)
            await _settle()
        sends = [s for s in t.sent if s[0] == "pos"]
        assert 19 <= len(sends) <= 22
        channel.last = None  # nothing in force again: the pump stops ticking
        await _settle()
        clock.advance(0.05)
        await _settle()
        n, sleeps = len(t.sent), clock.sleeps
        for _ in range(20):
            clock.advance(0.05)
            await _settle()
        assert len(t.sent) == n and clock.sleeps == sleeps
        tg.cancel_scope.cancel()
