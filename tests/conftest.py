"""Shared fixtures: the built-in simulator on free loopback ports, in a thread."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest


def sim_kwargs(firmware: str) -> dict[str, Any]:
    """Simulator arguments that bind ephemeral loopback ports (parallel-safe)."""
    if firmware == "ardupilot":
        return {"tcp_base_port": 0}
    return {"udp_local_base_port": 0, "udp_remote_base_port": None}


class SimThread:
    """The simulator running on its own event loop in a thread (for sync code under test)."""

    def __init__(self, firmware: str, count: int, **kwargs: Any) -> None:
        from nectar_async.sim import Simulator

        self.sim = Simulator(firmware=firmware, count=count, **sim_kwargs(firmware), **kwargs)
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


def pytest_configure(config: pytest.Config) -> None:
    """Build the ROS interface subset the MAVROS tests use, once, before the test workers
    start (cached in the venv by input hash; a no-op without rclpy). Building here keeps
    the compile off the cores the timed flights run on."""
    import importlib.util

    if hasattr(config, "workerinput") or importlib.util.find_spec("rclpy") is None:
        return
    import logging
    import time

    from nectar_async.tools.build_ros_interfaces import BuildError, ensure_built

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
