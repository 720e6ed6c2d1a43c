"""PX4 uORB (NED/FRD) <-> nectar (ENU/FLU), pure (docs/transports.md, "Px4DdsTransport")."""

from __future__ import annotations

import math
from collections.abc import Sequence

from nectar_async.frames import body_to_world, enu_yaw_to_ned, ned_yaw_to_enu, wrap_pi
from nectar_async.transport.common import (
    attitude_from_ned,
    euler_from_quaternion,
    quaternion_from_euler,
)
from nectar_async.types import (
    Attitude,
    LandedState,
    LocalPose,
    LocalTarget,
    SystemStatus,
    TargetFrame,
    Vec3,
)

__all__ = [
    "Trajectory",
    "attitude_from_q",
    "euler_from_q",
    "landed_state",
    "local_pose",
    "system_status",
    "trajectory_for_position",
    "trajectory_for_velocity",
    "vision_odometry",
]

NAN = math.nan

Trajectory = tuple[tuple[float, float, float], tuple[float, float, float], float, float]
"""A ``trajectory_setpoint``'s (position NED, velocity NED, yaw NED, yawspeed NED)."""


def euler_from_q(q: Sequence[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad of an FRD->NED quaternion (w, x, y, z); zeros for an invalid one."""
    try:
        return euler_from_quaternion(*(float(v) for v in q[:4]))
    except ValueError:
        return 0.0, 0.0, 0.0


def attitude_from_q(
    q: Sequence[float], rates_frd: Sequence[float], timestamp: float
) -> tuple[Attitude, float]:
    """``vehicle_attitude.q``, FRD rates (rad/s) -> an FLU/ENU Attitude and the heading (deg)."""
    rates = [float(v) if math.isfinite(float(v)) else 0.0 for v in rates_frd[:3]]
    return attitude_from_ned(*euler_from_q(q), rates, timestamp)


def local_pose(
    ned: Sequence[float],
    vel_ned: Sequence[float],
    heading_ned: float,
    roll: float,
    pitch: float,
    timestamp: float,
) -> LocalPose:
    """``vehicle_local_position`` -> an ENU LocalPose."""
    x, y, z = (float(v) for v in ned[:3])
    vx, vy, vz = (float(v) for v in vel_ned[:3])
    return LocalPose(
        Vec3(y, x, -z), ned_yaw_to_enu(float(heading_ned)), Vec3(vy, vx, -vz), roll, pitch,
        timestamp,
    )  # fmt: skip


def system_status(armed: bool, failsafe: bool, checks_pass: bool) -> SystemStatus:
    """MAVLink's system status from ``vehicle_status`` (as PX4 derives its heartbeat's)."""
    if failsafe:
        return SystemStatus.CRITICAL
    if armed:
        return SystemStatus.ACTIVE
    return SystemStatus.STANDBY if checks_pass else SystemStatus.UNINIT


def landed_state(landed: bool, in_descend: bool, mode: str) -> LandedState:
    """``vehicle_land_detected`` and the mode -> MAV_LANDED_STATE, as EXTENDED_SYS_STATE's."""
    if landed:
        return LandedState.ON_GROUND
    if mode == "AUTO.TAKEOFF":
        return LandedState.TAKEOFF
    if in_descend or mode == "AUTO.LAND":
        return LandedState.LANDING
    return LandedState.IN_AIR


def trajectory_for_velocity(
    velocity: Vec3,
    frame: TargetFrame,
    current_yaw: float,
    yaw: float | None,
    yaw_rate: float | None,
) -> Trajectory:
    """A velocity target (the contract's frames) -> a ``trajectory_setpoint``, position NaN."""
    if frame is TargetFrame.BODY:
        world = body_to_world(velocity, current_yaw)
        yaw_enu = None if yaw is None else wrap_pi(current_yaw + yaw)
    elif frame is TargetFrame.LOCAL:
        world = velocity
        yaw_enu = yaw
    else:
        raise ValueError("velocity targets take TargetFrame.BODY or TargetFrame.LOCAL")
    return (
        (NAN, NAN, NAN),
        (world.y, world.x, -world.z),
        NAN if yaw_enu is None else enu_yaw_to_ned(yaw_enu),
        NAN if yaw_rate is None else -yaw_rate,
    )


def trajectory_for_position(
    target: LocalTarget, current: Vec3 | None, current_yaw: float | None
) -> Trajectory:
    """A LocalTarget -> a ``trajectory_setpoint``, velocity NaN (or the feed-forward)."""
    if target.frame is TargetFrame.BODY:
        if current is None or current_yaw is None:
            raise ValueError("a BODY position target needs the vehicle's local pose first")
        world = current + body_to_world(target.position, current_yaw)
        yaw_enu = None if target.yaw is None else wrap_pi(current_yaw + target.yaw)
    else:
        world = target.position
        yaw_enu = target.yaw
    ff = target.velocity  # a moving target: its velocity as feed-forward
    return (
        (world.y, world.x, -world.z),
        (NAN, NAN, NAN) if ff is None else (ff.y, ff.x, -ff.z),
        NAN if yaw_enu is None else enu_yaw_to_ned(yaw_enu),
        NAN,
    )


def vision_odometry(
    pose: LocalPose,
) -> tuple[list[float], list[float], list[float]]:
    """An ENU/FLU pose -> ``vehicle_visual_odometry``'s NED position, FRD->NED q, NED velocity."""
    p, v = pose.position, pose.velocity
    q = quaternion_from_euler(pose.roll, -pose.pitch, enu_yaw_to_ned(pose.yaw))
    return [p.y, p.x, -p.z], list(q), [v.y, v.x, -v.z]
