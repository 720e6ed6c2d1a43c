"""The GPS-frame pose reader of a PID move (``Motion.gps_reader``): read at 100 Hz, it
builds a pose only when the fix, the height or the yaw changed."""

from __future__ import annotations

from nectar_async.types import Firmware, GeoPoint, LocalPose, Vec3

from .kinematic import HOME
from .test_core_fake import flying


async def test_a_new_ekf_position_with_the_same_yaw_reuses_the_pose() -> None:
    async with flying(Firmware.ARDUPILOT) as (drone, t):
        now = drone.clock.monotonic()
        read = drone._motion.gps_reader(GeoPoint(HOME[0], HOME[1], 0.0))
        tel = t.telemetry
        tel.gps.publish(GeoPoint(HOME[0] + 1e-5, HOME[1], 600.0, timestamp=now))
        tel.rel_alt.publish(2.0)
        tel.local_pose.publish(LocalPose(Vec3(0.0, 1.0, 2.0), 0.5, timestamp=now))
        first = read()
        assert first is not None and first.yaw == 0.5 and first.position.z == 2.0
        assert abs(first.position.y - 1.11) < 0.01  # 1e-5 deg of latitude north
        # the EKF's position moves (LOCAL_POSITION_NED) but its yaw does not: same pose
        tel.local_pose.publish(LocalPose(Vec3(0.0, 1.2, 2.1), 0.5, timestamp=now))
        assert read() is first
        # a new yaw (ATTITUDE), a new height or a new fix each make a new pose
        tel.local_pose.publish(LocalPose(Vec3(0.0, 1.2, 2.1), 0.6, timestamp=now))
        turned = read()
        assert turned is not first and turned is not None and turned.yaw == 0.6
        tel.rel_alt.publish(2.5)
        higher = read()
        assert higher is not turned and higher is not None and higher.position.z == 2.5
        tel.gps.publish(GeoPoint(HOME[0] + 2e-5, HOME[1], 600.0, timestamp=now))
        moved = read()
        assert moved is not higher and moved is not None
        assert abs(moved.position.y - 2.22) < 0.01
