"""Helpers for end-to-end flights: the built-in simulator on ephemeral loopback ports.

The simulator runs on the test's event loop (its own task), the client is the
real PymavlinkTransport over real sockets: nothing is mocked.
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import pytest
from helpers import SIM_FAST, dds_domain, sim_ports

from nectar_async.vehicle import VehicleDrone, connect

sim_mod = pytest.importorskip("nectar_async.sim.simulator")
Simulator = sim_mod.Simulator

SEQ_FAST = {"_SPIN_UP_DELAY": 0.3}
FIRMWARES = ["ardupilot", "px4"]
TRANSPORTS = ["mavlink", "mavsdk", "dds", "mavros"]
"""The transports the end-to-end suite flies with (``flight(..., transport=)``); "dds"
(PX4's uXRCE-DDS bridge) is PX4 only: its ArduPilot cases are skipped by ``flight``."""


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
