"""MAVROS <-> nectar values, in one place.

MAVROS already speaks ENU / FLU (docs/transports.md, section "MavrosTransport"), so what
remains is quaternion <-> Euler math, its altitudes (NavSatFix, HomePosition and gp_origin
are WGS84 *ellipsoid* heights, setpoint_raw/global takes AMSL) and ROS enumerations.
"""

from __future__ import annotations

import math

from nectar_async.types import GpsFix

__all__ = [
    "NAVSAT_FIX",
    "euler_from_quaternion",
    "fix_from_navsat_status",
    "quaternion_from_yaw",
    "sensor_type_from_radiation",
]

NAVSAT_FIX = 0
"""sensor_msgs/NavSatStatus STATUS_FIX (-1 NO_FIX, 1 SBAS_FIX, 2 GBAS_FIX)."""


def euler_from_quaternion(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a base_link->ENU quaternion: FLU roll and pitch, ENU yaw."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"not a rotation quaternion: ({w}, {x}, {y}, {z})")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a level attitude with ENU ``yaw``."""
    return math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """(w, x, y, z) of FLU roll/pitch and ENU yaw (the ZYX convention ROS uses)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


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
