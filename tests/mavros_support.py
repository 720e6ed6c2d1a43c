"""Test support for the MAVROS transport: the interface build, a fresh ROS domain and
namespace per test, and the simulator's MAVROS personality around a transport.

Isolation between the parallel test workers: every test gets its own MAVROS namespace
(``/t<pid>_<n>/mavros``: unique across workers and concurrent runs), each xdist worker its
own ROS domain in 98..101 (the DDS transport's tests use Cyclone DDS domains 1..97; these
domains' RTPS ports, 7400 + 250 * domain + ..., stay below the kernel's ephemeral port range,
so no ephemeral socket of another test can take one), and discovery stays on this host
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, set before any rclpy context exists).
"""

from __future__ import annotations

import importlib
import importlib.util
import itertools
import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

DOMAINS = range(98, 102)
_counter = itertools.count(1)
BUILD_ON_DEMAND = True
"""Whether a test that needs MAVROS's types may compile them (a minute or more of CMake
and gcc); ``tests/conftest.py`` turns it off for a run without the flight tests (the fast
lane), where such a test skips unless this machine keeps a build (:func:`build_is_kept`)."""


def ros_available() -> bool:
    """True when rclpy is installed (the ``ros`` extra)."""
    return importlib.util.find_spec("rclpy") is not None


def require_mavros() -> None:
    """Skip without rclpy; build the interface subset when it is missing (the build is
    cached and locked, so parallel workers build once)."""
    if not ros_available():
        pytest.skip("rclpy is not installed (pip install -e '.[ros]')")
    try:
        importlib.import_module("mavros_msgs.srv")
        importlib.import_module("geographic_msgs.msg")
    except ImportError:
        from nectar_async.tools.build_ros_interfaces import ensure_built

        if not BUILD_ON_DEMAND and not build_is_kept():
            pytest.skip(
                "MAVROS's message types are not built yet and the fast lane compiles "
                "nothing: the whole suite builds them (or: python -m "
                "nectar_async.tools.build_ros_interfaces)"
            )
        ensure_built()
        importlib.invalidate_caches()
        importlib.import_module("mavros_msgs.srv")


def build_is_kept() -> bool:
    """True when this machine keeps a finished interface build for these inputs (another
    environment built them): installing it takes seconds, not a compile."""
    from nectar_async.tools import build_ros_interfaces as build

    where = build.cache_dir()
    key = build.cache_key(build.inputs_hash())
    return where is not None and (where / f"{key}.tar.gz").is_file()


def worker_domain() -> int:
    """This xdist worker's ROS domain (gw0 -> 98, ..., gw3 -> 101)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")
    return DOMAINS[(int(worker) if worker.isdigit() else 0) % len(DOMAINS)]


def fresh_endpoint() -> tuple[str, int]:
    """A namespace no other test uses, in this worker's domain."""
    return f"/t{os.getpid()}_{next(_counter)}/mavros", worker_domain()


def mavros_url(namespace: str, domain: int) -> str:
    return f"mavros://{namespace}?domain={domain}"


@asynccontextmanager
async def personality(vehicle: Any) -> AsyncIterator[str]:
    """The MAVROS personality of ``vehicle`` on a fresh endpoint; yields the URL."""
    require_mavros()
    from nectar_async.sim.mavros import MavrosPersonality

    namespace, domain = fresh_endpoint()
    async with MavrosPersonality(vehicle, namespace=namespace, domain_id=domain):
        yield mavros_url(namespace, domain)


def transport_with_personality(vehicle: Any) -> Any:
    """A MavrosTransport whose start/stop also start/stop the vehicle's MAVROS
    personality (for suites that build a transport from a simulator vehicle)."""
    require_mavros()
    from nectar_async.sim.mavros import MavrosPersonality
    from nectar_async.transport.mavros import MavrosTransport

    namespace, domain = fresh_endpoint()

    class WithPersonality(MavrosTransport):
        def __init__(self, url: str, companion: MavrosPersonality) -> None:
            super().__init__(url)
            self.personality = companion

        async def start(self) -> None:
            await self.personality.start()
            try:
                await super().start()
            except BaseException:
                await self.personality.stop()
                raise

        async def stop(self) -> None:
            try:
                await super().stop()
            finally:
                await self.personality.stop()

    companion = MavrosPersonality(vehicle, namespace=namespace, domain_id=domain)
    return WithPersonality(mavros_url(namespace, domain), companion)
