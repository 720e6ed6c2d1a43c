"""Indoor flight with no GPS at all: the script is the vision source (a motion-capture
system or a VIO on the companion computer) and feeds poses through the transport's
vision bridge; the drone sets the EKF origin and flies on the vision pose."""

from __future__ import annotations

import anyio
import pytest

from nectar_async.types import GpsFix, LocalPose, MoveReference, Vec3

from .flight_helpers import flight

pytestmark = [pytest.mark.flight]

FEED_HZ = 30.0


@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
async def test_gpsless_indoor_flight_on_bridged_vision(firmware: str) -> None:
    async with flight(firmware, sim_kwargs={"gps": False}, is_indoor=True) as (_sim, v, drone):
        # truly no GPS receiver (connect() waited for the EKF pose, so on ArduPilot the EKF
        # origin is set by then, and the EKF reports its global position from it)
        info = drone.telemetry.gps_info.value
        assert info is None or info.fix is GpsFix.NO_GPS

        async def feed_vision() -> None:
            period = 1.0 / FEED_HZ
            while True:
                x, y, z = v.position
                pose = LocalPose(position=Vec3(float(x), float(y), float(z)), yaw=float(v.yaw))
                await drone.send_vision_pose(pose)
                await anyio.sleep(period)

        async with anyio.create_task_group() as tg:
            tg.start_soon(feed_vision)
            await drone.vision_pose.wait_value(2.0)
            assert await drone.takeoff(1.2)
            assert drone.telemetry.local_pose.value is not None  # the EKF fused the vision
            start = drone.vision_pose.get().position
            assert await drone.move_to(x=1.0, precision=0.15)  # PID on the vision pose
            moved = drone.vision_pose.get().position - start
            assert moved.norm() == pytest.approx(1.0, abs=0.2)
            assert await drone.move_to(x=0.0, y=0.0, reference=MoveReference.TAKEOFF)
            assert await drone.land()
            tg.cancel_scope.cancel()
        x, y, _z = v.position
        assert abs(x) < 0.3 and abs(y) < 0.3
