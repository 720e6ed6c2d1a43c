"""Monotonic time, sleeping and timeouts behind one small interface.

Nothing in the vehicle core, the telemetry topics, the PID loop or a transport
calls ``time.monotonic``, ``anyio.sleep`` or ``anyio.fail_after`` directly: each
asks the clock it was given, so one clock drives a whole vehicle.

* :data:`system_clock` (:class:`SystemClock`) is the real one, the default
  everywhere. Under asyncio, tasks sleeping until the *same* deadline share one timer
  and wake in one turn of the event loop: the 100 Hz loops of many vehicles keep their
  deadlines on a shared grid (:func:`grid_tick`), so N vehicles cost one wake-up per
  period, not N;
* :class:`ManualClock` is time that only moves when told to (or, with
  ``autojump``, when something sleeps): the sequencer and navigator are tested on
  it without real time passing.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import math
import time
import weakref
from collections.abc import Awaitable, Callable, Generator
from contextlib import AbstractContextManager, contextmanager
from typing import Protocol, runtime_checkable

import anyio
import anyio.lowlevel

__all__ = ["Clock", "ManualClock", "SystemClock", "grid_tick", "system_clock"]


@runtime_checkable
class Clock(Protocol):
    """Monotonic seconds, sleeping and timeouts on the same time base."""

    def monotonic(self) -> float:
        """Seconds on a monotonic time base."""
        ...

    async def sleep(self, seconds: float) -> None:
        """Sleep for ``seconds`` (0 or negative: just yield)."""
        ...

    async def sleep_until(self, deadline: float) -> None:
        """Sleep until ``monotonic() >= deadline``."""
        ...

    def fail_after(self, seconds: float | None) -> AbstractContextManager[anyio.CancelScope]:
        """A scope that raises ``TimeoutError`` when its body runs longer than ``seconds``
        (None: no limit)."""
        ...

    def move_on_after(self, seconds: float | None) -> AbstractContextManager[anyio.CancelScope]:
        """A scope whose body is cancelled after ``seconds``; it yields the
        ``anyio.CancelScope`` (``cancelled_caught`` tells whether time ran out)."""
        ...


def _sleep(seconds: float) -> Awaitable[None]:
    """``anyio.sleep``, straight to ``asyncio.sleep`` under asyncio (the 100 Hz loops of
    many vehicles sleep here: no backend lookup per tick)."""
    if asyncio._get_running_loop() is not None:
        return asyncio.sleep(seconds)
    return anyio.sleep(seconds)


def grid_tick(now: float, period: float) -> int:
    """The index of the first deadline strictly after ``now`` on the grid of ``period``
    (deadline ``k`` is at ``k * period`` on the clock).

    Loops of the same period that schedule their deadlines as ``k * period`` (``k``
    counting up from here) share them exactly, whenever each one started.
    """
    return math.floor(now / period) + 1


_Waiters = dict[float, list["asyncio.Future[None]"]]
_shared_deadlines: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, _Waiters] = (
    weakref.WeakKeyDictionary()
)
"""Per event loop: the futures of the tasks sleeping until each deadline (one timer each)."""


def _wake(waiters: _Waiters, deadline: float) -> None:
    for fut in waiters.pop(deadline, ()):
        if not fut.done():  # a cancelled sleeper
            fut.set_result(None)


_last_loop: list[tuple[weakref.ref[asyncio.AbstractEventLoop], _Waiters]] = []
"""The loop seen last and its waiters (a program runs one loop: no dictionary lookup)."""


async def _sleep_until_shared(loop: asyncio.AbstractEventLoop, deadline: float) -> None:
    """Sleep until ``time.monotonic() >= deadline`` on the timer shared by every task
    sleeping until the same deadline on this loop."""
    last = _last_loop[0] if _last_loop else None
    if last is not None and last[0]() is loop:
        waiters = last[1]
    else:
        found = _shared_deadlines.get(loop)
        waiters = _shared_deadlines[loop] = {} if found is None else found
        _last_loop[:] = [(weakref.ref(loop), waiters)]
    fut = loop.create_future()
    group = waiters.get(deadline)
    if group is None:
        waiters[deadline] = [fut]
        # the loop's time base may differ from time.monotonic (an alternative loop)
        loop.call_at(loop.time() + (deadline - time.monotonic()), _wake, waiters, deadline)
    else:
        group.append(fut)
    await fut


class SystemClock:
    """The real clock: ``time.monotonic``, ``anyio.sleep`` and anyio's cancel scopes.

    Under asyncio, :meth:`sleep_until` shares one event-loop timer between every task
    sleeping until the same deadline (they all wake in one turn of the loop).
    """

    __slots__ = ()

    monotonic = staticmethod(time.monotonic)
    """``time.monotonic`` itself (read on every telemetry message: no wrapper call)."""

    async def sleep(self, seconds: float) -> None:
        await _sleep(seconds if seconds > 0.0 else 0.0)

    async def sleep_until(self, deadline: float) -> None:
        delay = deadline - time.monotonic()
        if delay > 0.0:
            loop = asyncio._get_running_loop()
            if loop is not None:
                await _sleep_until_shared(loop, deadline)
                return
            await anyio.sleep(delay)
            return
        await _sleep(0.0)

    def fail_after(self, seconds: float | None) -> AbstractContextManager[anyio.CancelScope]:
        return anyio.fail_after(seconds)

    def move_on_after(self, seconds: float | None) -> AbstractContextManager[anyio.CancelScope]:
        return anyio.move_on_after(seconds)


system_clock = SystemClock()
"""The shared real clock (stateless, safe to share between vehicles)."""


class ManualClock:
    """A clock whose time moves only when :meth:`advance` is called, or, with
    ``autojump=True``, to the next deadline whenever a task sleeps on it.

    Sleepers and timeouts scheduled on it wake in deadline order as time moves;
    ``on_advance`` callbacks see every step (a test's vehicle model integrates its
    physics there). Autojump suits tests where one task drives the flow (the
    sequencer polling, the PID loop ticking): each sleep moves time forward at once,
    so minutes of flight run in milliseconds.
    """

    def __init__(self, start: float = 0.0, *, autojump: bool = True) -> None:
        if not math.isfinite(start):
            raise ValueError(f"start must be finite, got {start!r}")
        self._now = float(start)
        self.autojump = autojump
        self._timers: list[tuple[float, int, Callable[[], None]]] = []
        self._ids = itertools.count()
        self._listeners: list[Callable[[float, float], None]] = []

    def monotonic(self) -> float:
        return self._now

    def on_advance(self, callback: Callable[[float, float], None]) -> None:
        """Call ``callback(now, dt)`` after every step of time (``advance`` splits a long
        step at every timer deadline, so callbacks see each deadline)."""
        self._listeners.append(callback)

    def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` (>= 0), firing timers and listeners in order."""
        if not math.isfinite(seconds) or seconds < 0.0:
            raise ValueError(f"a clock only moves forward by a finite amount, got {seconds!r}")
        self._advance_to(self._now + seconds)

    def _advance_to(self, target: float) -> None:
        timers = self._timers
        while True:
            step_to = min(target, timers[0][0]) if timers else target
            if step_to > self._now:
                dt = step_to - self._now
                self._now = step_to
                for listener in self._listeners:
                    listener(self._now, dt)
            while timers and timers[0][0] <= self._now:
                heapq.heappop(timers)[2]()
            if self._now >= target:
                return

    def _call_at(self, deadline: float, callback: Callable[[], None]) -> None:
        heapq.heappush(self._timers, (deadline, next(self._ids), callback))

    async def sleep(self, seconds: float) -> None:
        await self.sleep_until(self._now + max(0.0, seconds))

    async def sleep_until(self, deadline: float) -> None:
        if deadline <= self._now:
            await anyio.lowlevel.checkpoint()
            return
        if self.autojump:
            self._advance_to(deadline)
            await anyio.lowlevel.checkpoint()
            return
        event = anyio.Event()
        self._call_at(deadline, event.set)
        await event.wait()

    @contextmanager
    def move_on_after(self, seconds: float | None) -> Generator[anyio.CancelScope]:
        with anyio.CancelScope() as scope:
            if seconds is not None:
                self._call_at(self._now + max(0.0, seconds), scope.cancel)
            yield scope

    @contextmanager
    def fail_after(self, seconds: float | None) -> Generator[anyio.CancelScope]:
        with self.move_on_after(seconds) as scope:
            yield scope
        if scope.cancelled_caught:
            raise TimeoutError
