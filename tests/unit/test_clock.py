"""The Clock interface and the real SystemClock."""

from __future__ import annotations

import time

import anyio

from nectar_async.clock import Clock, SystemClock, system_clock


class ManualClock:
    """A test clock: time only moves when sleeping (proves the Protocol is usable)."""

    def __init__(self) -> None:
        self.now = 0.0

    def monotonic(self) -> float:
        return self.now

    async def sleep(self, seconds: float) -> None:
        self.now += max(0.0, seconds)
        await anyio.lowlevel.checkpoint()

    async def sleep_until(self, deadline: float) -> None:
        self.now = max(self.now, deadline)
        await anyio.lowlevel.checkpoint()


def test_protocol_conformance() -> None:
    assert isinstance(system_clock, Clock)
    assert isinstance(SystemClock(), Clock)
    assert isinstance(ManualClock(), Clock)
    assert not isinstance(object(), Clock)


def test_system_clock_is_monotonic_and_on_time_monotonic() -> None:
    a = system_clock.monotonic()
    b = time.monotonic()
    c = system_clock.monotonic()
    assert a <= b <= c


async def test_sleep_until_reaches_the_deadline() -> None:
    for delay in (0.0, 0.001, 0.02):
        deadline = system_clock.monotonic() + delay
        await system_clock.sleep_until(deadline)
        assert system_clock.monotonic() >= deadline


async def test_sleep_lasts_at_least_the_duration() -> None:
    start = system_clock.monotonic()
    await system_clock.sleep(0.02)
    assert system_clock.monotonic() - start >= 0.02


async def test_negative_and_past_values_just_yield() -> None:
    # must not raise (anyio.sleep rejects nothing, but negative durations must be safe)
    await system_clock.sleep(-5.0)
    await system_clock.sleep_until(system_clock.monotonic() - 100.0)
    with anyio.fail_after(5):
        await system_clock.sleep(0.0)


async def test_deadline_loop_with_manual_clock() -> None:
    """A loop keeping its rate by deadline (next = previous + period) on an injected clock."""
    clock: Clock = ManualClock()
    period = 0.01
    ticks: list[float] = []
    deadline = clock.monotonic()
    for _ in range(5):
        deadline += period
        await clock.sleep_until(deadline)
        ticks.append(clock.monotonic())
    assert len(ticks) == 5
    assert all(abs(t - period * (i + 1)) < 1e-12 for i, t in enumerate(ticks))
