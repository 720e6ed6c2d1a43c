"""The one bridge between foreign threads and the event loop.

Middleware libraries (MAVSDK, rclpy, Cyclone DDS) call back on their own threads. Nothing
they hand over may touch loop state there; it crosses to the loop here, one way for all:

* :class:`LoopInbox` — a foreign thread :meth:`~LoopInbox.push`-es items (thread-safe,
  bounded: the oldest item goes when it is full and is counted in ``dropped``); the loop
  drains them in batches, one ``call_soon_threadsafe`` wake-up per batch however many items
  arrive before the loop gets to it.
* :func:`post` — one callable onto the loop, quietly dropped once the loop has closed.
* :func:`loop_future` — a foreign future (``add_done_callback``/``result``/``exception``, as
  rclpy's and ``concurrent.futures``' are) as an asyncio future settled on the loop.
* :func:`run_on_loop` — from a foreign thread: run a coroutine on the loop and wait for its
  result, with a timeout and a default instead of an exception.
* :class:`BlockingCalls` — run blocking calls in worker threads from the loop, counting the
  calls in flight so that a shutdown can wait for them.

This module imports nothing from the rest of the SDK's transports, vehicle or simulator:
all of them use it.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections import deque
from collections.abc import Callable, Coroutine
from typing import Any, Protocol

import anyio.to_thread

log = logging.getLogger(__name__)

__all__ = ["BlockingCalls", "ForeignFuture", "LoopInbox", "loop_future", "post", "run_on_loop"]


def post(loop: asyncio.AbstractEventLoop, fn: Callable[..., object], *args: Any) -> bool:
    """From any thread: call ``fn(*args)`` soon on ``loop``; False when the loop has closed."""
    try:
        loop.call_soon_threadsafe(fn, *args)
    except RuntimeError:  # the loop closed under us
        return False
    return True


class LoopInbox[T]:
    """Items pushed from foreign threads, handed to ``drain(batch)`` on the event loop.

    ``drain`` runs on the loop with every item pushed since the last batch, in push order.
    Pushes are accepted between :meth:`open` and :meth:`close` only (before and after, they
    are ignored and :meth:`push` returns False). At most ``maxlen`` items wait: pushing into
    a full inbox drops the oldest one and counts it in :attr:`dropped`. An exception raised
    by ``drain`` is logged and the items of that batch after the failing one are lost; the
    inbox keeps working.
    """

    def __init__(self, drain: Callable[[list[T]], None], *, maxlen: int = 8192) -> None:
        if maxlen < 1:
            raise ValueError(f"maxlen must be >= 1, got {maxlen}")
        self._drain_batch = drain
        self._items: deque[T] = deque()
        self._maxlen = maxlen
        self._lock = threading.Lock()
        self._scheduled = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self.dropped = 0
        """Items dropped because the inbox was full."""
        self.batches = 0
        """Batches drained so far (one loop wake-up each)."""

    @property
    def is_open(self) -> bool:
        return self._loop is not None

    def open(self, loop: asyncio.AbstractEventLoop | None = None) -> None:
        """Accept pushes; ``loop`` (default: the running loop) drains them."""
        with self._lock:
            self._loop = loop if loop is not None else asyncio.get_running_loop()

    def close(self) -> None:
        """Refuse further pushes and forget the waiting items (idempotent)."""
        with self._lock:
            self._loop = None
            self._items.clear()

    def __len__(self) -> int:
        return len(self._items)

    def push(self, item: T) -> bool:
        """From any thread (the loop's too): queue ``item``; False when the inbox is closed."""
        with self._lock:
            loop = self._loop
            if loop is None:
                return False
            if len(self._items) >= self._maxlen:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            if self._scheduled:
                return True
            self._scheduled = True
        if not post(loop, self._drain):
            with self._lock:
                self._scheduled = False
                self._items.clear()
            return False
        return True

    def _drain(self) -> None:
        with self._lock:
            self._scheduled = False
            if self._loop is None or not self._items:
                self._items.clear()
                return
            batch = list(self._items)
            self._items.clear()
        self.batches += 1
        try:
            self._drain_batch(batch)
        except Exception:
            log.exception("a thread inbox drain failed; %d item(s) in the batch", len(batch))


class ForeignFuture[T_co](Protocol):
    """What :func:`loop_future` needs of a future settled on another thread."""

    def add_done_callback(self, fn: Callable[[Any], object], /) -> object: ...
    def result(self) -> T_co: ...
    def exception(self) -> BaseException | None: ...


def loop_future[T](loop: asyncio.AbstractEventLoop, foreign: ForeignFuture[T]) -> asyncio.Future[T]:
    """An asyncio future on ``loop`` that settles like ``foreign`` (settled on any thread).

    Cancelling the returned future does not cancel ``foreign``; a result arriving after that
    is dropped.
    """
    done: asyncio.Future[T] = loop.create_future()

    def settle() -> None:
        if done.done():
            return
        exc = foreign.exception()
        if exc is not None:
            done.set_exception(exc)
        else:
            done.set_result(foreign.result())

    foreign.add_done_callback(lambda _f: post(loop, settle))
    return done


def run_on_loop[R](
    loop: asyncio.AbstractEventLoop | None,
    coro_fn: Callable[[], Coroutine[Any, Any, R]],
    timeout: float,
    default: R,
    *,
    what: str = "a call on the loop",
) -> R:
    """From a foreign thread: the result of ``coro_fn()`` run on ``loop``, waited for at most
    ``timeout`` seconds (this thread blocks). ``default`` when the loop is gone, the call
    fails (logged as a warning) or does not finish in time (then it is cancelled).

    Never call it from the loop's own thread: it would wait on itself.
    """
    if loop is None or loop.is_closed():
        return default
    coro = coro_fn()
    try:
        fut = asyncio.run_coroutine_threadsafe(coro, loop)
    except RuntimeError:
        coro.close()
        return default
    try:
        return fut.result(timeout)
    except Exception as exc:
        fut.cancel()
        log.warning("%s failed: %r", what, exc)
        return default


class BlockingCalls:
    """Blocking calls run in worker threads, with a count of the calls in flight.

    :meth:`run` returns the call's result on the loop; a cancelled caller abandons the
    thread (it finishes on its own; :attr:`in_flight` counts it until it does).
    :meth:`wait_idle` waits (polling, on the given sleep) until no call is in flight.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._in_flight = 0

    @property
    def in_flight(self) -> int:
        with self._lock:
            return self._in_flight

    async def run[R](self, fn: Callable[..., R], *args: Any) -> R:
        started = False

        def work() -> R:
            nonlocal started
            started = True
            try:
                return fn(*args)
            finally:
                with self._lock:
                    self._in_flight -= 1

        with self._lock:
            self._in_flight += 1
        try:
            return await anyio.to_thread.run_sync(work, abandon_on_cancel=True)
        except BaseException:
            if not started:  # refused before the thread ran (cancelled already)
                with self._lock:
                    self._in_flight -= 1
            raise

    async def wait_idle(
        self, timeout: float, sleep: Callable[[float], Coroutine[Any, Any, object]]
    ) -> bool:
        """Wait up to ``timeout`` seconds (by ``sleep``) for no call in flight; False if some
        are still running then."""
        waited = 0.0
        while self.in_flight and waited < timeout:
            await sleep(0.05)
            waited += 0.05
        return not self.in_flight
