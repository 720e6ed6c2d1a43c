"""Issue #24 (8): back-to-back scripts on one vehicle.

* ``land()`` returns once the vehicle is on the ground *and disarmed* (it used to return
  at the autopilot's "landed", armed, before the auto-disarm), so a script leaves a
  disarmed vehicle behind.
* A script that connects to a vehicle an earlier one left in LAND takes off and flies
  (ArduPilot ignored the SDK's GUIDED setpoints in LAND: "disarmed during the move").
* A vehicle armed on the ground is disarmed before the takeoff arms it afresh, so the
  autopilot's auto-disarm cannot fire between a no-op arm and NAV_TAKEOFF (ArduPilot:
  "NAV_TAKEOFF rejected: FAILED (4)").

Judged on the simulator's truth.
"""

from __future__ import annotations

import logging

import anyio
import pytest

from nectar_async.vehicle import connect

from .flight_helpers import FIRMWARES, SEQ_FAST, enu, flight, simulator

pytestmark = [pytest.mark.flight, pytest.mark.timeout(150)]


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_land_returns_on_the_ground_and_disarmed(firmware: str) -> None:
    async with flight(firmware) as (_sim, v, drone):
        assert await drone.takeoff(1.5)
        assert await drone.land()
        assert not drone.is_armed
        assert v.landed and not v.armed, (v.mode, enu(v))


async def test_takeoff_after_a_script_left_the_vehicle_in_land() -> None:
    async with simulator("ardupilot") as sim:
        v = sim.vehicles[0]
        url = v.connection_string
        opts = {"simulator": True, "timeout": 10.0, "sequencer_constants": SEQ_FAST}
        async with connect(url, **opts) as first:  # type: ignore[arg-type]
            assert await first.takeoff(2.5)
            await first.transport.set_mode("LAND")  # the script ends mid-landing
        assert v.mode == "LAND" and v.armed
        async with connect(url, **opts) as second:  # type: ignore[arg-type]
            assert await second.takeoff(1.5)
            assert await second.move_to(x=1.0)
            assert v.mode == "GUIDED" and v.armed and not v.landed, (v.mode, enu(v))
            assert enu(v)[2] > 1.0


async def test_takeoff_rearms_a_vehicle_armed_on_the_ground(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # DISARM_DELAY 5 s, a 2 s spin-up: the auto-disarm of an arm 3.5 s old would fire
    # between the (no-op) arm and NAV_TAKEOFF; a fresh arm leaves 3 s to spare
    async with flight("ardupilot", sequencer_constants={"_SPIN_UP_DELAY": 2.0}) as (
        _sim,
        v,
        drone,
    ):
        await drone.params.set("DISARM_DELAY", 5)
        with anyio.fail_after(20):
            while True:  # armable once the EKF has a position
                try:
                    await drone.arm()
                    break
                except Exception:
                    await anyio.sleep(0.5)
        assert v.armed and v.landed
        await anyio.sleep(3.5)
        assert drone.is_armed and v.armed
        with caplog.at_level(logging.INFO, logger="nectar_async"):
            assert await drone.takeoff(1.5, max_retries=0)
        assert "disarming first" in caplog.text
        assert v.armed and not v.landed
        assert enu(v)[2] > 1.0
