"""Takeoff does what it says (issue #24, problem 2), on the ManualClock model vehicle.

* ``takeoff(h)`` on a vehicle already in the air goes to ``h`` (it returned True at once,
  having done nothing: ``takeoff(3.0)`` while hovering at 1.5 m ended at 1.48 m);
* an attempt that finds the vehicle at its target height (the previous attempt's climb
  went through without an acknowledgement, over a lossy link) counts as reached;
* the settle time starts at liftoff, not at the attempt's start: an arming wait does not
  eat into the climb (real ArduPilot SITL: 20 s waiting to become armable, then
  "lifted off but did not settle within 25 s" 2.7 s after liftoff).
"""

from __future__ import annotations

import pytest

from nectar_async.errors import CommandRejectedError, CommandTimeoutError
from nectar_async.types import LandedState, Vec3
from nectar_async.vehicle.sequencer import FlightSequencer

from .test_state_machines_clock import ModelPort, ModelVehicle, _kinds, _rig


async def test_takeoff_on_an_airborne_vehicle_goes_to_the_height() -> None:
    _clock, v, port = _rig(armed=True, landed=LandedState.IN_AIR, position=Vec3(0, 0, 1.5))
    assert await FlightSequencer(port).takeoff(3.0)
    climbs = [c.value for c in v.commands if c.kind == "climb_to"]
    assert climbs == [3.0]
    assert "arm" not in _kinds(v)


class _StaleLanded(ModelVehicle):
    """A lossy link: the landed state never updates (still ON_GROUND from before)."""

    def _publish(self) -> None:
        super()._publish()
        self.telemetry.landed_state.publish(LandedState.ON_GROUND)


class _LostAckPort(ModelPort):
    """The first takeoff command climbs but its ACK is lost; a flying vehicle refuses to
    disarm and rejects a second takeoff command (as ArduPilot does)."""

    def __init__(self, vehicle: ModelVehicle) -> None:
        super().__init__(vehicle)
        self.takeoffs = 0

    async def takeoff(self, altitude: float) -> None:
        self.takeoffs += 1
        if self.takeoffs == 1:
            await super().takeoff(altitude)
            await self.v.clock.sleep(4.0)  # the retries of the command while it climbs
            raise CommandTimeoutError("NAV_TAKEOFF", 3, 1.5)
        self._log("takeoff", altitude)

    async def disarm(self) -> None:
        self._log("disarm")
        if self.v.position.z > 0.1:
            raise CommandRejectedError("COMPONENT_ARM_DISARM", 4, "flying")
        await super().disarm()


async def test_an_attempt_that_finds_the_vehicle_at_its_height_counts_as_reached() -> None:
    from nectar_async.clock import ManualClock

    clock = ManualClock()
    v = _StaleLanded(clock)
    port = _LostAckPort(v)
    assert await FlightSequencer(port).takeoff(2.0, timeout=10.0, adjust_altitude=False)
    assert v.position.z == pytest.approx(2.0, abs=0.1)
    assert port.takeoffs == 2  # the second attempt found it there: no third, no error


async def test_takeoff_settle_time_starts_at_liftoff() -> None:
    # 15 s of "not armable yet", then a slow climb (0.4 m/s: 5 s for 2 m) with a 20 s
    # timeout: counted from the attempt's start, the climb had 2.3 s left
    clock, v, port = _rig(refuse_arm=15, CLIMB_RATE=0.4)
    seq = FlightSequencer(port)
    assert await seq.takeoff(2.0, timeout=20.0, max_retries=0, adjust_altitude=False)
    assert v.position.z == pytest.approx(2.0, abs=0.15)
    takeoff_t = next(c.t for c in v.commands if c.kind == "takeoff")
    assert takeoff_t > 15.0
    assert clock.monotonic() > 20.0  # past the old deadline, still settling, then settled


@pytest.mark.flight
@pytest.mark.timeout(120)
@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
async def test_no_call_returns_true_for_nothing(firmware: str) -> None:
    """On the simulator: ``takeoff(3.0)`` while hovering at 1.5 m climbs to 3.0 m, and a
    ``move_to(z=-5)`` the ground guard reduces to nothing raises instead of returning True."""
    from nectar_async.errors import GroundGuardError

    from .flight_helpers import flight

    async with flight(firmware) as (_sim, _v, drone):
        assert await drone.takeoff(1.5)
        tk = drone.takeoff_pose
        assert tk is not None
        assert await drone.takeoff(3.0)
        p = drone.local_pose.value
        assert p is not None
        assert p.z - tk.local.z == pytest.approx(3.0, abs=0.2)
        with pytest.raises(GroundGuardError, match="at or below the ground"):
            await drone.move_to(z=-5.0)
        assert await drone.land()
