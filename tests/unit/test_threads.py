"""The thread-to-loop bridge (nectar_async.interfaces.threads): no sockets, sub-second."""

from __future__ import annotations

import asyncio
import concurrent.futures
import threading
import time
from collections.abc import Callable

import pytest

from nectar_async.interfaces.threads import (
    BlockingCalls,
    LoopInbox,
    loop_future,
    post,
    run_on_loop,
)


async def _settle(predicate: Callable[[], object], timeout: float = 2.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "the loop never got the items"
        await asyncio.sleep(0.001)


async def test_inbox_batches_items_from_threads_in_order() -> None:
    batches: list[list[tuple[int, int]]] = []
    loop_thread = threading.get_ident()
    seen_threads: set[int] = set()

    def drain(batch: list[tuple[int, int]]) -> None:
        seen_threads.add(threading.get_ident())
        batches.append(batch)

    inbox: LoopInbox[tuple[int, int]] = LoopInbox(drain)
    inbox.open()

    def produce(tid: int) -> None:
        for i in range(500):
            assert inbox.push((tid, i))

    threads = [threading.Thread(target=produce, args=(t,)) for t in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    await _settle(lambda: sum(map(len, batches)) == 2000)
    assert seen_threads == {loop_thread}
    # each producer's items arrive in its push order
    for tid in range(4):
        assert [i for b in batches for (t, i) in b if t == tid] == list(range(500))
    # batched: far fewer loop wake-ups than items
    assert inbox.batches == len(batches) < 2000
    assert inbox.dropped == 0


async def test_inbox_one_wakeup_for_a_burst() -> None:
    batches: list[list[int]] = []
    inbox: LoopInbox[int] = LoopInbox(batches.append)
    inbox.open()
    for i in range(100):  # all pushed before the loop runs: one batch
        inbox.push(i)
    await _settle(lambda: batches)
    await asyncio.sleep(0)
    assert batches == [list(range(100))]
    assert inbox.batches == 1


async def test_inbox_bounded_drops_oldest_and_counts() -> None:
    batches: list[list[int]] = []
    inbox: LoopInbox[int] = LoopInbox(batches.append, maxlen=3)
    inbox.open()
    for i in range(5):
        inbox.push(i)
    assert len(inbox) == 3
    await _settle(lambda: batches)
    assert batches == [[2, 3, 4]]
    assert inbox.dropped == 2


async def test_inbox_closed_refuses_and_forgets() -> None:
    batches: list[list[int]] = []
    inbox: LoopInbox[int] = LoopInbox(batches.append)
    assert not inbox.push(1)  # not open yet
    inbox.open()
    assert inbox.is_open
    assert inbox.push(2)
    inbox.close()
    inbox.close()  # idempotent
    assert not inbox.is_open
    assert not inbox.push(3)
    await asyncio.sleep(0.01)
    assert batches == []  # the scheduled drain found the inbox closed


async def test_inbox_survives_a_failing_drain(caplog: pytest.LogCaptureFixture) -> None:
    got: list[int] = []

    def drain(batch: list[int]) -> None:
        if batch == [0]:
            raise ValueError("boom")
        got.extend(batch)

    inbox: LoopInbox[int] = LoopInbox(drain)
    inbox.open()
    inbox.push(0)
    await asyncio.sleep(0.01)
    inbox.push(1)
    await _settle(lambda: got)
    assert got == [1]
    assert "thread inbox drain failed" in caplog.text


def test_inbox_rejects_a_zero_bound() -> None:
    with pytest.raises(ValueError, match="maxlen"):
        LoopInbox(lambda b: None, maxlen=0)


async def test_inbox_closed_loop_push_is_refused() -> None:
    other = asyncio.new_event_loop()
    other.close()
    inbox: LoopInbox[int] = LoopInbox(lambda b: None)
    inbox.open(other)
    assert not inbox.push(1)
    assert len(inbox) == 0


async def test_post_runs_on_the_loop_and_tolerates_a_closed_one() -> None:
    loop = asyncio.get_running_loop()
    got: list[int] = []
    t = threading.Thread(target=post, args=(loop, got.append, 7))
    t.start()
    t.join()
    await _settle(lambda: got)
    assert got == [7]
    closed = asyncio.new_event_loop()
    closed.close()
    assert post(closed, got.append, 8) is False


async def test_loop_future_result_and_exception_from_a_thread() -> None:
    loop = asyncio.get_running_loop()
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        ok = loop_future(loop, pool.submit(lambda: 41 + 1))
        assert await asyncio.wait_for(ok, 2.0) == 42

        def fail() -> int:
            raise KeyError("nope")

        bad = loop_future(loop, pool.submit(fail))
        with pytest.raises(KeyError):
            await asyncio.wait_for(bad, 2.0)


async def test_loop_future_cancelled_drops_the_late_result() -> None:
    loop = asyncio.get_running_loop()
    foreign: concurrent.futures.Future[int] = concurrent.futures.Future()
    fut = loop_future(loop, foreign)
    fut.cancel()
    foreign.set_result(1)
    await asyncio.sleep(0.01)  # settle() finds the future done and returns
    assert fut.cancelled()


async def test_run_on_loop_from_a_thread() -> None:
    loop = asyncio.get_running_loop()

    async def answer() -> int:
        await asyncio.sleep(0)
        return 5

    async def never() -> int:
        await asyncio.sleep(10)
        return 6

    async def broken() -> int:
        raise RuntimeError("inside")

    out: dict[str, int] = {}

    def worker() -> None:
        out["ok"] = run_on_loop(loop, answer, 2.0, -1)
        out["slow"] = run_on_loop(loop, never, 0.05, -1)
        out["broken"] = run_on_loop(loop, broken, 2.0, -1)
        out["none"] = run_on_loop(None, answer, 2.0, -1)

    t = threading.Thread(target=worker)
    t.start()
    await _settle(lambda: not t.is_alive())
    assert out == {"ok": 5, "slow": -1, "broken": -1, "none": -1}


def test_run_on_loop_closed_loop_returns_the_default() -> None:
    closed = asyncio.new_event_loop()
    closed.close()

    async def answer() -> int:
        return 5

    assert run_on_loop(closed, answer, 1.0, -1) == -1


async def test_blocking_calls_count_in_flight() -> None:
    calls = BlockingCalls()
    release = threading.Event()
    started = threading.Event()

    def block() -> str:
        started.set()
        release.wait(2.0)
        return "done"

    task = asyncio.ensure_future(calls.run(block))
    await _settle(started.is_set)
    assert calls.in_flight == 1
    assert not await calls.wait_idle(0.05, asyncio.sleep)
    release.set()
    assert await task == "done"
    assert calls.in_flight == 0
    assert await calls.wait_idle(1.0, asyncio.sleep)


async def test_blocking_calls_error_and_cancellation_release_the_count() -> None:
    calls = BlockingCalls()

    def fail() -> None:
        raise OSError("io")

    with pytest.raises(OSError, match="io"):
        await calls.run(fail)
    assert calls.in_flight == 0
    release = threading.Event()
    task = asyncio.ensure_future(calls.run(release.wait, 2.0))
    await asyncio.sleep(0.02)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    release.set()  # the abandoned thread finishes on its own and gives its count back
    await _settle(lambda: calls.in_flight == 0)
    # cancelled before the thread started: the count is given back too
    task = asyncio.ensure_future(calls.run(time.sleep, 0))
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert calls.in_flight == 0
