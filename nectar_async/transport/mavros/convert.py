"""MAVROS <-> nectar values: ROS enums, quaternions (docs/transports.md, "MavrosTransport")."""

from __future__ import annotations

from nectar_async.transport.common import euler_from_quaternion, quaternion_from_euler
from nectar_async.types import GpsFix

__all__ = [
    "NAVSAT_FIX",
    "euler_from_quaternion",
    "fix_from_navsat_status",
    "quaternion_from_euler",
    "sensor_type_from_radiation",
]

NAVSAT_FIX = 0
"""sensor_msgs/NavSatStatus STATUS_FIX (-1 NO_FIX, 1 SBAS_FIX, 2 GBAS_FIX)."""


def fix_from_navsat_status(status: int) -> GpsFix:
    """MAVROS fills NavSatStatus from GPS_RAW_INT: STATUS_FIX when the fix type is 3D or
    better, NO_FIX otherwise (the exact fix type is not carried)."""
    if status >= NAVSAT_FIX:
        return GpsFix.FIX_3D
    return GpsFix.NO_FIX


def sensor_type_from_radiation(radiation_type: int) -> int:
    """sensor_msgs/Range radiation type -> MAV_DISTANCE_SENSOR: MAVROS maps ultrasound to
    ULTRASOUND (0) and every other kind (laser, infrared, radar) to INFRARED (1); the
    laser is the common case, so INFRARED reads back as LASER (0)."""
    return 1 if radiation_type == 0 else 0
