"""Issue #24, problem 1: a vehicle is ready to move when ``connect()`` returns.

A script restarted mid-flight connects to a vehicle already in the air and moves at once:
``move_to`` right after ``connect()`` must fly, not raise because the first GPS fix or
pose has not arrived yet. And a stream that never arrives raises
``TelemetryNotReadyError`` naming it, not ``NotConnectedError`` (the link is up).
"""

from __future__ import annotations

import anyio
import pytest

from nectar_async import connect
from nectar_async.errors import NotConnectedError, TelemetryNotReadyError
from nectar_async.telemetry import Topic
from nectar_async.types import Firmware, GeoPoint
from nectar_async.vehicle import ArduPilotDrone

from .flight_helpers import FIRMWARES, SEQ_FAST, enu, simulator
from .kinematic import KinematicFake, driven


@pytest.mark.flight
@pytest.mark.timeout(120)
@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_move_right_after_connect_to_an_airborne_vehicle_flies(firmware: str) -> None:
    async with simulator(firmware) as sim:
        v = sim.vehicles[0]
        url = v.connection_string
        opts = {"simulator": True, "sequencer_constants": SEQ_FAST, "timeout": 10.0}
        async with connect(url, **opts) as first:  # type: ignore[arg-type]
            if firmware == "px4":  # the offboard-loss failsafe holds instead of descending
                await first.params.set("COM_OBL_RC_ACT", 5)
            assert await first.takeoff(1.5)
        # the first script has ended; the vehicle hovers. A second one connects and moves
        # at once, as a script restarted mid-flight does.
        await anyio.sleep(0.5)
        before = enu(v)
        async with connect(url, **opts) as drone:  # type: ignore[arg-type]
            assert drone.gps.value is not None  # the first fix is there when connect returns
            assert drone.local_pose.value is not None
            assert await drone.move_to(x=0.3, timeout=30)
        after = enu(v)
        moved = ((after[0] - before[0]) ** 2 + (after[1] - before[1]) ** 2) ** 0.5
        assert 0.1 < moved < 0.8, (before, after)
        assert after[2] > 0.8  # still flying


class _Silent(Topic[GeoPoint]):
    """A topic whose stream never arrives (publishing does nothing)."""

    def publish(self, value: GeoPoint) -> None:
        return None


async def test_a_stream_that_never_arrives_is_named_and_is_not_a_link_error() -> None:
    t = KinematicFake(Firmware.ARDUPILOT)  # on a manual clock
    t.telemetry.gps = _Silent("gps", clock=t.clock)  # no GPS fix ever arrives; all else does
    async with driven(t.clock), t:
        drone = ArduPilotDrone(
            t, simulator=True, sequencer_constants={"_SPIN_UP_DELAY": 0.1}, clock=t.clock
        )
        async with drone:
            assert await drone.takeoff(1.0, adjust_altitude=False)  # (a PID move: GPS)
            started = t.clock.monotonic()
            with pytest.raises(TelemetryNotReadyError, match="gps") as info:
                await drone.move_to(x=0.3, timeout=1.5)
            assert t.clock.monotonic() - started < 5.0  # waited within the move's timeout
            assert not isinstance(info.value, NotConnectedError)
            assert "gps" in info.value.streams
