"""Topic[T]: latest value, conflated concurrent readers, wait_for, next, close.

The async tests run the topic on the manual clock: ``settle()`` lets the other tasks reach
their waits, ``elapse()`` moves time, so no test waits on the wall clock and timeouts are
checked to the tick (not early, not late)."""

from __future__ import annotations

import math

import anyio
import anyio.lowlevel
import pytest
from helpers import elapse, settle

from nectar_async.clock import ManualClock
from nectar_async.errors import TransportClosedError
from nectar_async.telemetry import Topic
from nectar_async.types import Vec3


def test_initial_state_and_publish() -> None:
    t: Topic[int] = Topic("alt")
    assert t.value is None and t.sequence == 0 and t.timestamp == 0.0
    assert math.isinf(t.age())
    with pytest.raises(LookupError, match="alt"):
        t.get()
    t.publish(5)
    assert t.value == 5 and t.get() == 5 and t.sequence == 1
    assert t.timestamp > 0.0 and 0.0 <= t.age() < 60.0
    t.publish(6)
    assert t.get() == 6 and t.sequence == 2
    seeded: Topic[int] = Topic("s", initial=3)
    assert seeded.get() == 3 and seeded.sequence == 1


def test_whole_object_replacement() -> None:
    t: Topic[Vec3] = Topic("pos")
    first = Vec3(1, 2, 3)
    t.publish(first)
    held = t.get()
    t.publish(Vec3(4, 5, 6))
    assert held is first and held == Vec3(1, 2, 3)  # a reader's value never changes under it
    assert t.get() == Vec3(4, 5, 6)


async def test_many_concurrent_readers_see_ordered_values_and_end_on_close(
    manual_clock: ManualClock,
) -> None:
    t: Topic[int] = Topic("n", clock=manual_clock)
    n_readers, n_values = 50, 200
    seen: list[list[int]] = [[] for _ in range(n_readers)]

    async def reader(i: int) -> None:
        async for v in t:
            seen[i].append(v)

    with anyio.fail_after(10):
        async with anyio.create_task_group() as tg:
            for i in range(n_readers):
                tg.start_soon(reader, i)
            await anyio.lowlevel.checkpoint()  # let the readers park
            for v in range(1, n_values + 1):
                t.publish(v)
                if v % 10 == 0:
                    await settle()  # give readers turns, the nine values between are skipped
            await settle()
            t.close()
    for values in seen:
        assert values, "every reader got something"
        assert values == sorted(set(values)), "strictly increasing: in order, never twice"
        assert values[-1] == n_values, "every reader ends on the newest value"
        assert values == list(range(10, n_values + 1, 10)), "conflated to the newest"


async def test_slow_reader_gets_newest_value_without_backlog(manual_clock: ManualClock) -> None:
    t: Topic[int] = Topic("n", clock=manual_clock)
    got: list[int] = []
    release = anyio.Event()

    async def slow() -> None:
        async for v in t:
            got.append(v)
            if len(got) == 1:
                await release.wait()  # stuck while 1000 values go by
            if len(got) == 2:
                return

    with anyio.fail_after(10):
        async with anyio.create_task_group() as tg:
            tg.start_soon(slow)
            await settle()
            t.publish(0)
            await settle()
            for v in range(1, 1001):
                t.publish(v)
            release.set()
    assert got == [0, 1000]


async def test_iterator_starts_with_current_value() -> None:
    t: Topic[str] = Topic("mode", initial="GUIDED")
    with anyio.fail_after(5):
        it = aiter(t)
        assert await anext(it) == "GUIDED"
        t.publish("LAND")
        assert await anext(it) == "LAND"


async def test_wait_for_current_future_and_timeout(manual_clock: ManualClock) -> None:
    clock = manual_clock
    t: Topic[float] = Topic("alt", initial=0.5, clock=clock)
    assert await t.wait_for(lambda a: a > 0.1, timeout=1.0) == 0.5  # current value counts

    async def climb() -> None:
        for a in (1.0, 2.0, 3.0, 4.0):
            await elapse(clock, 1.0)
            t.publish(a)

    async with anyio.create_task_group() as tg:
        tg.start_soon(climb)
        assert await t.wait_for(lambda a: a >= 3.0, timeout=5.0) == 3.0
        assert clock.monotonic() == 3.0  # woken by the third value, not by the timeout
    start = clock.monotonic()
    async with anyio.create_task_group() as tg:
        tg.start_soon(elapse, clock, 0.05)
        with pytest.raises(TimeoutError):
            await t.wait_for(lambda a: a > 100.0, timeout=0.05)
    assert clock.monotonic() - start == pytest.approx(0.05)


async def test_wait_value_times_out_on_empty_topic(manual_clock: ManualClock) -> None:
    t: Topic[int] = Topic("empty", clock=manual_clock)

    async def wait() -> None:
        with pytest.raises(TimeoutError):
            await t.wait_value(timeout=0.05)
        timed_out.append(manual_clock.monotonic())

    timed_out: list[float] = []
    async with anyio.create_task_group() as tg:
        tg.start_soon(wait)
        await elapse(manual_clock, 0.04)
        assert not timed_out, "not before its timeout"
        await elapse(manual_clock, 0.01)
        assert timed_out == [pytest.approx(0.05)]
    t.publish(7)
    assert await t.wait_value(timeout=0.05) == 7


async def test_next_waits_for_a_new_value(manual_clock: ManualClock) -> None:
    t: Topic[int] = Topic("n", initial=1, clock=manual_clock)
    async with anyio.create_task_group() as tg:
        tg.start_soon(elapse, manual_clock, 0.05)
        with pytest.raises(TimeoutError):
            await t.next(timeout=0.05)  # the current value does not count

    async def later() -> None:
        await elapse(manual_clock, 0.01)
        t.publish(2)

    async with anyio.create_task_group() as tg:
        tg.start_soon(later)
        assert await t.next(timeout=5.0) == 2


async def test_close_wakes_every_waiter_and_reader(manual_clock: ManualClock) -> None:
    t: Topic[int] = Topic("n", clock=manual_clock)
    outcomes: list[str] = []

    async def waiter() -> None:
        try:
            await t.wait_for(lambda v: v > 10, timeout=30.0)
        except TransportClosedError:
            outcomes.append("wait_for closed")

    async def nexter() -> None:
        try:
            await t.next(timeout=30.0)  # gets 2
            await t.next(timeout=30.0)  # then the close
        except TransportClosedError:
            outcomes.append("next closed")

    async def reader() -> None:
        async for _ in t:
            pass
        outcomes.append("reader ended")

    t.publish(1)
    with anyio.fail_after(5):
        async with anyio.create_task_group() as tg:
            for fn in (waiter, waiter, nexter, reader, reader):
                tg.start_soon(fn)
            await settle()
            t.publish(2)  # wakes everyone once; nobody is satisfied or finished by it
            await settle()
            assert outcomes == []
            t.close()
    assert sorted(outcomes) == sorted(
        ["wait_for closed"] * 2 + ["next closed"] + ["reader ended"] * 2
    )
    assert t.closed


async def test_after_close() -> None:
    t: Topic[int] = Topic("n", initial=1)
    t.close()
    t.publish(2)  # ignored, never raises
    assert t.get() == 1 and t.sequence == 1
    with pytest.raises(TransportClosedError):
        await t.wait_for(lambda v: v > 1, timeout=1.0)
    assert await t.wait_for(lambda v: v == 1, timeout=1.0) == 1  # satisfied already
    with pytest.raises(TransportClosedError):
        await t.next(timeout=1.0)
    # a new iterator yields the last value, then ends
    assert [v async for v in t] == [1]


async def test_reader_cancellation_does_not_break_others(manual_clock: ManualClock) -> None:
    t: Topic[int] = Topic("n", clock=manual_clock)
    got: list[int] = []

    async def reader() -> None:
        async for v in t:
            got.append(v)

    with anyio.fail_after(5):
        async with anyio.create_task_group() as outer:
            outer.start_soon(reader)
            with anyio.CancelScope() as scope:
                async with anyio.create_task_group() as inner:
                    inner.start_soon(reader)
                    await settle()
                    scope.cancel()
            await settle()
            t.publish(42)
            await settle()
            t.close()
    assert got == [42]


async def test_close_wakes_a_waiter_on_an_empty_topic(manual_clock: ManualClock) -> None:
    t: Topic[int] = Topic("empty", clock=manual_clock)

    async def closer() -> None:
        await settle()
        t.close()

    with anyio.fail_after(5):
        async with anyio.create_task_group() as tg:
            tg.start_soon(closer)
            with pytest.raises(TransportClosedError, match="empty"):
                await t.wait_value(timeout=30.0)


def test_fresh_is_value_within_max_age_and_builds_only_what_it_returns() -> None:
    """``fresh(max_age)``: the value while it is at most ``max_age`` old, else None (the
    same as ``value`` and ``age()`` together); a stale unbuilt value is not built."""
    clock = ManualClock()
    t: Topic[Vec3] = Topic("pose", clock=clock)
    assert t.fresh(1.0) is None  # nothing published
    built: list[float] = []

    def build(x: float) -> Vec3:
        built.append(x)
        return Vec3(x, 0.0, 0.0)

    t.publish_built(build, (1.0,))
    clock.advance(0.5)
    assert t.fresh(0.2) is None and built == []  # stale: not built
    assert t.fresh(0.5) == Vec3(1.0, 0.0, 0.0) and built == [1.0]
    assert t.fresh(0.5) is t.value and built == [1.0]  # built once
    t.publish(Vec3(2.0, 0.0, 0.0))
    assert t.fresh(0.0) == Vec3(2.0, 0.0, 0.0)
    clock.advance(1.0)
    assert t.fresh(0.9) is None and t.value == Vec3(2.0, 0.0, 0.0)
