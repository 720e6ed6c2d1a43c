"""Shared fixtures: a manual clock, and the built-in simulator on free loopback ports, in a
thread. Plain helpers (no fixture needed) live in ``tests/helpers.py``."""

from __future__ import annotations

import asyncio
import os
import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from helpers import sim_ports

from nectar_async.clock import ManualClock


@pytest.fixture
def manual_clock() -> ManualClock:
    """A clock at 0.0 that moves only when a task sleeps on it (autojump) or the test
    moves it (``advance``, ``helpers.elapse``): wall-clock waits without the waiting."""
    return ManualClock()


class SimThread:
    """The simulator running on its own event loop in a thread (for sync code under test)."""

    def __init__(self, firmware: str, count: int, **kwargs: Any) -> None:
        from nectar_async.sim import Simulator

        self.sim = Simulator(firmware=firmware, count=count, **sim_ports(firmware), **kwargs)
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="sim", daemon=True)

    def _main(self) -> None:
        async def body() -> None:
            self._loop = asyncio.get_running_loop()
            self._stop = asyncio.Event()
            async with self.sim:
                self._ready.set()
                await self._stop.wait()

        try:
            asyncio.run(body())
        except BaseException as exc:
            self._error = exc
            self._ready.set()

    def start(self) -> SimThread:
        self._thread.start()
        if not self._ready.wait(20) or self._error is not None:
            raise RuntimeError(f"simulator did not start: {self._error!r}")
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(20)

    @property
    def urls(self) -> list[str]:
        return [v.connection_string for v in self.sim.vehicles]


@pytest.fixture
def sim_thread() -> Iterator[Callable[..., SimThread]]:
    pytest.importorskip("nectar_async.sim")
    started: list[SimThread] = []

    def start(firmware: str = "ardupilot", count: int = 1, **kwargs: Any) -> SimThread:
        st = SimThread(firmware, count, **kwargs).start()
        started.append(st)
        return st

    yield start
    for st in started:
        st.stop()


def selects_flight(config: pytest.Config) -> bool:
    """Whether this run's ``-m`` expression keeps the tests marked ``flight`` (the fast
    lane, ``-m "not flight"``, does not)."""
    markexpr = str(config.getoption("markexpr", "") or "").strip()
    if not markexpr:
        return True
    try:  # pytest's own parser of -m (private: any change in it means "build")
        from _pytest.mark.expression import Expression

        return Expression.compile(markexpr).evaluate(lambda name, **kw: name == "flight")
    except (ImportError, SyntaxError):  # pytest reports a bad expression itself
        return True


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook turns -n into workers
def pytest_cmdline_main(config: pytest.Config) -> None:
    """The fast lane runs no more xdist workers than the machine has cores, unless ``-n``
    is given on the command line. Its tests are CPU-bound, and every worker collects the
    whole tree first (about 10 s of CPU each here, assertion rewriting), so ``addopts``'
    four workers, chosen for the flights that mostly wait on the wall clock, made the lane
    ~25 s of CPU and ~30 s of wall time slower on two cores."""
    if selects_flight(config) or not hasattr(config.option, "maxprocesses"):
        return  # the whole suite, or no xdist (-p no:xdist)
    if config.option.maxprocesses is not None:
        return  # --maxprocesses given: as asked
    args = [str(a) for a in config.invocation_params.args]
    if any(a == "--numprocesses" or a.startswith(("-n", "--numprocesses=")) for a in args):
        return
    config.option.maxprocesses = os.cpu_count() or 1


def pytest_configure(config: pytest.Config) -> None:
    """Build the ROS interface subset the MAVROS tests use, once, before the test workers
    start (cached in the venv by input hash; a no-op without rclpy). Building here keeps
    the compile off the cores the timed flights run on.

    A run without the flight tests (the fast lane) compiles nothing: it only installs a
    build this machine already keeps (seconds), and the two MAVROS tests outside the
    flight mark that need the types skip, saying so, when there is none (a first clone's
    fast lane would otherwise spend a minute or more on CMake and gcc)."""
    import importlib.util

    import mavros_support

    if not selects_flight(config):
        mavros_support.BUILD_ON_DEMAND = False
    if hasattr(config, "workerinput") or importlib.util.find_spec("rclpy") is None:
        return
    import logging
    import time

    from nectar_async.tools.build_ros_interfaces import BuildError, ensure_built

    if not mavros_support.BUILD_ON_DEMAND and not mavros_support.build_is_kept():
        return
    t0 = time.monotonic()
    try:
        built = ensure_built()
    except BuildError as exc:  # the MAVROS tests try again and fail with this reason
        logging.getLogger(__name__).error("the ROS interface build failed: %s", exc)
        return
    if built:
        logging.getLogger(__name__).warning(
            "built the ROS interfaces (mavros_msgs subset) in %.0f s", time.monotonic() - t0
        )
