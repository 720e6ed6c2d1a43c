"""The argument checks every transport makes: each returns the value or raises ``ValueError``."""

from __future__ import annotations

import math

from nectar_async.types import (
    Firmware,
    GlobalTarget,
    LocalPose,
    LocalTarget,
    TargetFrame,
    Vec3,
    require_finite,
)


def firmware(firmware: Firmware | str | None) -> Firmware | None:
    """``Firmware``, its name (any case) or None; anything else is a ``ValueError``."""
    if isinstance(firmware, str) and not isinstance(firmware, Firmware):
        try:
            return Firmware(firmware.lower())
        except ValueError:
            raise ValueError(
                f"firmware must be 'ardupilot', 'px4' or None, got {firmware!r}"
            ) from None
    return firmware


def ids(**ids: int | None) -> None:
    """Each MAVLink id given (None: not given) is an int in 1..255."""
    for name, ident in ids.items():
        if ident is not None and (isinstance(ident, bool) or not isinstance(ident, int)
                                  or not 1 <= ident <= 255):  # fmt: skip
            raise ValueError(f"{name} must be an int in 1..255, got {ident!r}")


def positive(**seconds: float) -> None:
    """Each duration given is a finite number of seconds > 0."""
    for name, value in seconds.items():
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be > 0 s, got {value!r}")


def takeoff_altitude(altitude: float) -> float:
    alt = require_finite("altitude", altitude)
    if alt <= 0:
        raise ValueError(f"takeoff altitude must be > 0 m, got {alt}")
    return alt


def reposition(target: GlobalTarget, speed: float | None) -> float:
    """The speed param of a reposition (-1: the autopilot's default)."""
    if not isinstance(target, GlobalTarget):
        raise ValueError(f"reposition needs a GlobalTarget, got {type(target).__name__}")
    v = -1.0 if speed is None else require_finite("speed", speed)
    if speed is not None and v <= 0.0:
        raise ValueError(f"speed must be > 0 m/s, got {speed}")
    return v


def position(latitude: float, longitude: float, altitude_amsl: float) -> tuple[float, ...]:
    lat = require_finite("latitude", latitude)
    lon = require_finite("longitude", longitude)
    alt = require_finite("altitude_amsl", altitude_amsl)
    if not -90 <= lat <= 90 or not -180 <= lon <= 180:
        raise ValueError(f"origin ({lat}, {lon}) is outside [-90, 90] x [-180, 180]")
    return lat, lon, alt


def velocity_target(
    velocity: Vec3, frame: TargetFrame, yaw: float | None, yaw_rate: float | None
) -> None:
    velocity.checked("velocity")
    if yaw is not None:
        require_finite("yaw", yaw)
    if yaw_rate is not None:
        require_finite("yaw_rate", yaw_rate)
    if frame not in (TargetFrame.BODY, TargetFrame.LOCAL):
        raise ValueError("velocity targets take TargetFrame.BODY or TargetFrame.LOCAL")


def local_target(target: LocalTarget) -> None:
    if not isinstance(target, LocalTarget):
        raise ValueError(f"send_local_target needs a LocalTarget, got {type(target).__name__}")
    target.position.checked("target")


def global_target(target: GlobalTarget) -> None:
    if not isinstance(target, GlobalTarget):
        raise ValueError(f"send_global_target needs a GlobalTarget, got {type(target).__name__}")
    require_finite("altitude_amsl", target.altitude_amsl)


def vision_pose(pose: LocalPose) -> None:
    if not isinstance(pose, LocalPose):
        raise ValueError(f"send_vision_pose needs a LocalPose, got {type(pose).__name__}")
    pose.position.checked("pose.position")
    for name in ("yaw", "roll", "pitch"):
        require_finite(f"pose.{name}", getattr(pose, name))


def stamped(pose: LocalPose, now: float) -> LocalPose:
    """``pose`` with ``now`` as its timestamp when it has none."""
    if pose.timestamp:
        return pose
    return LocalPose(pose.position, pose.yaw, pose.velocity, pose.roll, pose.pitch, now)
