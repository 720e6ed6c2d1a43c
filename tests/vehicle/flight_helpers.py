"""Helpers for end-to-end flights: the built-in simulator on ephemeral loopback ports.

The simulator runs on the test's event loop (its own task), the client is the
real PymavlinkTransport over real sockets: nothing is mocked.
"""

from __future__ import annotations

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


def sim_ports(firmware: str) -> dict[str, Any]:
    if firmware == "ardupilot":
        return {"tcp_base_port": 0}
    return {"udp_local_base_port": 0, "udp_remote_base_port": None}


@asynccontextmanager
async def simulator(firmware: str, count: int = 1, **kwargs: Any) -> AsyncIterator[Any]:
    opts = {**SIM_FAST, **kwargs}
    async with Simulator(firmware=firmware, count=count, **sim_ports(firmware), **opts) as sim:
        yield sim


@asynccontextmanager
async def flight(
    firmware: str,
    *,
    sim_kwargs: dict[str, Any] | None = None,
    fast: bool = True,
    **connect_kwargs: Any,
) -> AsyncIterator[tuple[Any, Any, VehicleDrone]]:
    """(sim, sim vehicle 0, drone) with the simulator running and the drone connected."""
    async with simulator(firmware, **(sim_kwargs or {})) as sim:
        v = sim.vehicles[0]
        kwargs: dict[str, Any] = {"simulator": True, "timeout": 10.0}
        if fast:
            kwargs["sequencer_constants"] = SEQ_FAST
        kwargs.update(connect_kwargs)
        async with connect(v.connection_string, **kwargs) as drone:
            yield sim, v, drone


def enu(v: Any) -> tuple[float, float, float]:
    """Simulator truth position of a vehicle, ENU metres from home."""
    x, y, z = v.position
    return float(x), float(y), float(z)
