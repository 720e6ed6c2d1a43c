"""Frame conversions, in one place: ENU<->NED, FLU<->FRD, yaw<->heading, rotations.

* ENU world: x East, y North, z Up. NED world: x North, y East, z Down.
* FLU body: x Forward, y Left, z Up. FRD body: x Forward, y Right, z Down.
* yaw: ENU radians, 0 = East, counter-clockwise positive.
* NED yaw (as MAVLink carries it): radians, 0 = North, clockwise positive.
* compass heading: NED degrees in [0, 360).
"""

from __future__ import annotations

import math

from nectar_async.types import Vec3

__all__ = [
    "body_to_world",
    "enu_to_ned",
    "enu_yaw_to_ned",
    "flu_to_frd",
    "frd_to_flu",
    "heading_to_yaw",
    "ned_to_enu",
    "ned_yaw_to_enu",
    "rotate_xy",
    "world_to_body",
    "wrap_pi",
    "yaw_to_heading",
]

_TWO_PI = 2.0 * math.pi


def wrap_pi(angle: float) -> float:
    """Wrap an angle (rad) into [-pi, pi)."""
    return (angle + math.pi) % _TWO_PI - math.pi


def enu_to_ned(v: Vec3) -> Vec3:
    """World vector ENU -> NED."""
    return Vec3(v.y, v.x, -v.z)


def ned_to_enu(v: Vec3) -> Vec3:
    """World vector NED -> ENU (the same swap; the map is its own inverse)."""
    return Vec3(v.y, v.x, -v.z)


def flu_to_frd(v: Vec3) -> Vec3:
    """Body vector FLU -> FRD."""
    return Vec3(v.x, -v.y, -v.z)


def frd_to_flu(v: Vec3) -> Vec3:
    """Body vector FRD -> FLU (its own inverse)."""
    return Vec3(v.x, -v.y, -v.z)


def ned_yaw_to_enu(yaw_ned: float) -> float:
    """NED yaw (rad, 0 North, clockwise) -> ENU yaw (rad, 0 East, counter-clockwise)."""
    return wrap_pi(math.pi / 2.0 - yaw_ned)


def enu_yaw_to_ned(yaw_enu: float) -> float:
    """ENU yaw (rad) -> NED yaw (rad), wrapped to [-pi, pi)."""
    return wrap_pi(math.pi / 2.0 - yaw_enu)


def yaw_to_heading(yaw_enu: float) -> float:
    """ENU yaw (rad) -> compass heading (NED degrees in [0, 360))."""
    h = math.degrees(math.pi / 2.0 - yaw_enu) % 360.0
    return 0.0 if h >= 360.0 else h


def heading_to_yaw(heading_deg: float) -> float:
    """Compass heading (NED degrees) -> ENU yaw (rad) in [-pi, pi)."""
    return wrap_pi(math.pi / 2.0 - math.radians(heading_deg))


def rotate_xy(x: float, y: float, angle: float) -> tuple[float, float]:
    """Rotate (x, y) counter-clockwise by ``angle`` radians."""
    c = math.cos(angle)
    s = math.sin(angle)
    return (c * x - s * y, s * x + c * y)


def body_to_world(v: Vec3, yaw: float) -> Vec3:
    """Body FLU vector -> world ENU for a vehicle at ENU ``yaw`` (level attitude)."""
    x, y = rotate_xy(v.x, v.y, yaw)
    return Vec3(x, y, v.z)


def world_to_body(v: Vec3, yaw: float) -> Vec3:
    """World ENU vector -> body FLU for a vehicle at ENU ``yaw`` (level attitude)."""
    x, y = rotate_xy(v.x, v.y, -yaw)
    return Vec3(x, y, v.z)
