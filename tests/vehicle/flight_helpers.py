"""Helpers for end-to-end flights: the built-in simulator on ephemeral loopback ports.

The simulator runs on the test's event loop (its own task), the client is the
real PymavlinkTransport over real sockets: nothing is mocked.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import pytest

from nectar_async.vehicle import VehicleDrone, connect

sim_mod = pytest.importorskip("nectar_async.sim.simulator")
Simulator = sim_mod.Simulator

SIM_FAST: dict[str, Any] = {"boot_time": 0.3, "ekf_time": 1.0, "takeoff_spool_delay": 0.5}
SEQ_FAST = {"_SPIN_UP_DELAY": 0.3}
FIRMWARES = ["ardupilot", "px4"]
TRANSPORTS = ["mavlink", "mavsdk", "dds", "mavros"]
"""The transports the end-to-end suite flies with (``flight(..., transport=)``); "dds"
(PX4's uXRCE-DDS bridge) is PX4 only: its ArduPilot cases are skipped by ``flight``."""


def dds_domain() -> int:
    """The DDS domain of this xdist worker, configured to look for no other process
    (``PROCESS_LOCAL_CONFIG``: the simulator and the transport share the process), so that
    workers and concurrent test runs never meet; distinct between the workers of a run, in
    1-95 (96: the cross-process test, 97: the docs, 98-101: the ROS tests; the ports of
    these domains stay below the ephemeral range)."""
    from nectar_async.interfaces import px4_dds

    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")
    index = int(worker) if worker.isdigit() else 0
    run = os.getppid() if os.environ.get("PYTEST_XDIST_WORKER") else os.getpid()
    domain = 1 + ((run * 2654435761 >> 8) + index) % 95
    return px4_dds.domain_for(domain, px4_dds.PROCESS_LOCAL_CONFIG)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def sim_ports(firmware: str, transport: str = "mavlink") -> dict[str, Any]:
    if firmware == "ardupilot":
        return {"tcp_base_port": 0}
    if transport == "dds":  # the DDS personality (the MAVLink side waits for a client)
        return {"udp_local_base_port": 0, "udp_remote_base_port": None, "dds": True,
                "dds_domain": dds_domain()}  # fmt: skip
    if transport == "mavsdk":  # MAVSDK listens (udpin) where PX4 sends, as with SITL
        return {"udp_local_base_port": 0, "udp_remote_base_port": _free_udp_port()}
    return {"udp_local_base_port": 0, "udp_remote_base_port": None}


@asynccontextmanager
async def simulator(
    firmware: str, count: int = 1, *, transport: str = "mavlink", **kwargs: Any
) -> AsyncIterator[Any]:
    opts = {**SIM_FAST, **kwargs}
    ports = sim_ports(firmware, transport)
    async with Simulator(firmware=firmware, count=count, **ports, **opts) as sim:
        yield sim


@asynccontextmanager
async def flight(
    firmware: str,
    *,
    sim_kwargs: dict[str, Any] | None = None,
    fast: bool = True,
    transport: str = "mavlink",
    **connect_kwargs: Any,
) -> AsyncIterator[tuple[Any, Any, VehicleDrone]]:
    """(sim, sim vehicle 0, drone) with the simulator running and the drone connected
    through ``transport`` ("mavlink": the built-in one; "mavsdk": MavsdkTransport)."""
    if transport == "mavsdk":
        pytest.importorskip("mavsdk")
    if transport == "dds":
        pytest.importorskip("cyclonedds")
        if firmware != "px4":
            pytest.skip("the uXRCE-DDS bridge is PX4's: no ArduPilot case")
    async with simulator(firmware, transport=transport, **(sim_kwargs or {})) as sim:
        v = sim.vehicles[0]
        if transport == "dds":
            url = f"px4dds://?domain={dds_domain()}&instance={v.index}"
        elif transport == "mavsdk":
            url = "mavsdk:" + v.mavsdk_address
        else:
            url = v.connection_string
        kwargs: dict[str, Any] = {"simulator": True, "timeout": 10.0}
        if fast:
            kwargs["sequencer_constants"] = SEQ_FAST
        kwargs.update(connect_kwargs)
        async with contextlib.AsyncExitStack() as stack:
            if transport == "mavros":  # the simulator's MAVROS node in front of the vehicle
                from mavros_support import personality

                url = await stack.enter_async_context(personality(v))
            drone = await stack.enter_async_context(connect(url, **kwargs))
            yield sim, v, drone


def enu(v: Any) -> tuple[float, float, float]:
    """Simulator truth position of a vehicle, ENU metres from home."""
    x, y, z = v.position
    return float(x), float(y), float(z)
