"""MAVSDK (NED/FRD) <-> nectar (ENU/FLU), pure functions (frames: docs/concepts.md, "Frames")."""

from __future__ import annotations

import math

from nectar_async.frames import body_to_world, enu_yaw_to_ned, world_to_body
from nectar_async.transport.common import attitude_from_ned
from nectar_async.types import Attitude, LocalPose, Vec3

__all__ = [
    "NedVelocityYaw",
    "attitude_from_frd",
    "body_offset_to_world",
    "ned_to_enu_vec",
    "pose_from_ned",
    "pose_to_ned",
    "position_setpoint",
    "velocity_setpoint",
    "yaw_enu_to_ned_deg",
]

NedVelocityYaw = tuple[str, float, float, float, float]
"""``("ned", north, east, down, yaw_deg)`` or ``("body", fwd, right, down, yawspeed_deg_s)``."""


def ned_to_enu_vec(north: float, east: float, down: float) -> Vec3:
    """A NED world vector as ENU."""
    return Vec3(east, north, -down)


def pose_from_ned(
    position: tuple[float, float, float],
    velocity: tuple[float, float, float],
    roll: float,
    pitch: float,
    yaw: float,
    timestamp: float,
) -> LocalPose:
    """PositionVelocityNed -> an ENU LocalPose (roll, pitch, yaw: the latest attitude's)."""
    return LocalPose(
        ned_to_enu_vec(*position), yaw, ned_to_enu_vec(*velocity), roll, pitch, timestamp
    )


def attitude_from_frd(
    roll_deg: float,
    pitch_deg: float,
    yaw_deg: float,
    roll_rate: float,
    pitch_rate: float,
    yaw_rate: float,
    timestamp: float,
) -> tuple[Attitude, float]:
    """EulerAngle (deg) and body rates (rad/s), FRD/NED -> FLU/ENU Attitude, heading (deg)."""
    angles = (math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))
    return attitude_from_ned(*angles, (roll_rate, pitch_rate, yaw_rate), timestamp)


def yaw_enu_to_ned_deg(yaw_enu: float) -> float:
    """ENU yaw (rad) -> NED yaw in degrees, as MAVSDK's Offboard setpoints take it."""
    return math.degrees(enu_yaw_to_ned(yaw_enu))


def velocity_setpoint(
    velocity: Vec3,
    *,
    body: bool,
    current_yaw: float,
    yaw: float | None,
    yaw_rate: float | None,
) -> NedVelocityYaw:
    """The Offboard velocity setpoint for a target (docs/transports.md, "MavsdkTransport")."""
    if yaw is not None:
        target = current_yaw + yaw if body else yaw
        world = body_to_world(velocity, current_yaw) if body else velocity
        return ("ned", world.y, world.x, -world.z, yaw_enu_to_ned_deg(target))
    rate = 0.0 if yaw_rate is None else yaw_rate
    if body or rate != 0.0:
        flu = velocity if body else world_to_body(velocity, current_yaw)
        return ("body", flu.x, -flu.y, -flu.z, -math.degrees(rate))
    return ("ned", velocity.y, velocity.x, -velocity.z, yaw_enu_to_ned_deg(current_yaw))


def body_offset_to_world(
    offset: Vec3, position: Vec3, current_yaw: float, yaw: float | None
) -> tuple[Vec3, float]:
    """A BODY LocalTarget -> ENU position and yaw (MAVSDK has no BODY_OFFSET_NED setpoint)."""
    world = position + body_to_world(offset, current_yaw)
    return world, current_yaw + (yaw if yaw is not None else 0.0)


def position_setpoint(position: Vec3, yaw: float) -> tuple[float, float, float, float]:
    """An ENU position and yaw -> PositionNedYaw's (north, east, down, yaw degrees)."""
    return position.y, position.x, -position.z, yaw_enu_to_ned_deg(yaw)


def pose_to_ned(
    pose: LocalPose,
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """An ENU/FLU pose -> VISION_POSITION_ESTIMATE's NED position, FRD/NED angles (rad)."""
    p = pose.position
    return (p.y, p.x, -p.z), (pose.roll, -pose.pitch, enu_yaw_to_ned(pose.yaw))
