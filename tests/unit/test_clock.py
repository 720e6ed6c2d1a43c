"""The Clock interface, the real SystemClock and the ManualClock tests run on."""

from __future__ import annotations

import asyncio
import time

import anyio
import pytest

from nectar_async.clock import Clock, ManualClock, SystemClock, system_clock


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


async def test_manual_clock_without_autojump_wakes_sleepers_in_deadline_order() -> None:
    clock = ManualClock(autojump=False)
    woke: list[tuple[str, float]] = []

    async def sleeper(name: str, delay: float) -> None:
        await clock.sleep(delay)
        woke.append((name, clock.monotonic()))

    async with anyio.create_task_group() as tg:
        tg.start_soon(sleeper, "late", 2.0)
        tg.start_soon(sleeper, "early", 0.5)
        await anyio.wait_all_tasks_blocked()
        clock.advance(1.0)
        await anyio.wait_all_tasks_blocked()
        assert woke == [("early", 1.0)]  # woken by the step past its deadline
        clock.advance(0.5)
        await anyio.wait_all_tasks_blocked()
        assert woke == [("early", 1.0)]
        clock.advance(0.5)
    assert woke == [("early", 1.0), ("late", 2.0)]
    assert clock.monotonic() == 2.0


async def test_manual_clock_timeouts_follow_its_time_not_real_time() -> None:
    clock = ManualClock()
    never = anyio.Event()
    started = time.monotonic()
    with pytest.raises(TimeoutError), clock.fail_after(3600.0):
        while True:  # a poll loop on the clock: the hour passes at once
            await clock.sleep(60.0)
            if never.is_set():
                break
    assert clock.monotonic() == pytest.approx(3600.0)
    assert time.monotonic() - started < 5.0
    with clock.move_on_after(10.0) as scope:
        await clock.sleep(5.0)
    assert not scope.cancelled_caught
    with clock.move_on_after(10.0) as scope:
        await clock.sleep(20.0)
        await clock.sleep(0.0)
    assert scope.cancelled_caught


def test_manual_clock_listeners_see_every_step_and_refuse_going_back() -> None:
    clock = ManualClock(start=10.0)
    steps: list[tuple[float, float]] = []
    clock.on_advance(lambda now, dt: steps.append((now, dt)))
    clock.advance(0.25)
    clock.advance(0.0)
    assert steps == [(10.25, 0.25)]
    with pytest.raises(ValueError):
        clock.advance(-1.0)
    with pytest.raises(ValueError):
        clock.advance(float("nan"))


async def test_sleepers_until_one_deadline_share_one_timer() -> None:
    """Under asyncio, tasks sleeping until the same deadline are woken by one event-loop
    timer, and none before the deadline."""
    loop = asyncio.get_running_loop()
    # far enough ahead that a loaded machine still starts every sleeper before it
    deadline = system_clock.monotonic() + 0.3
    woke: list[float] = []

    async def sleeper() -> None:
        await system_clock.sleep_until(deadline)
        woke.append(system_clock.monotonic())

    def timers() -> int:
        scheduled = loop._scheduled  # type: ignore[attr-defined]
        return sum(1 for h in scheduled if not h.cancelled())

    before = timers()
    async with anyio.create_task_group() as tg:
        for _ in range(5):
            tg.start_soon(sleeper)
        await asyncio.sleep(0)
        await asyncio.sleep(0)
        assert timers() == before + 1
    assert len(woke) == 5 and min(woke) >= deadline


async def test_a_cancelled_sleeper_leaves_the_others_sleeping() -> None:
    deadline = system_clock.monotonic() + 0.03
    woke: list[int] = []

    async def sleeper(i: int) -> None:
        await system_clock.sleep_until(deadline)
        woke.append(i)

    async with anyio.create_task_group() as tg:
        tg.start_soon(sleeper, 0)
        async with anyio.create_task_group() as inner:
            inner.start_soon(sleeper, 1)
            await asyncio.sleep(0)
            inner.cancel_scope.cancel()
        tg.start_soon(sleeper, 2)
    assert sorted(woke) == [0, 2]
    assert system_clock.monotonic() >= deadline


def test_sleep_until_on_successive_event_loops() -> None:
    """The shared timers belong to their loop: a new loop (another asyncio.run) sleeps too."""

    async def nap() -> float:
        deadline = time.monotonic() + 0.01
        await system_clock.sleep_until(deadline)
        return time.monotonic() - deadline

    for _ in range(3):
        assert asyncio.run(nap()) >= 0.0
