"""Stateless target computation for ``move_to`` (docs/behaviour.md#navigation).

Everything here is pure: it takes the current pose, the takeoff pose and the
user's axis values and returns a target. No I/O, no telemetry access.

Conventions:

* world positions are ENU metres, yaw is ENU radians (CCW positive);
* the public API gives ``yaw`` in **degrees**, relative to the reference
  heading (BODY: the current heading, TAKEOFF: the takeoff heading), positive
  counter-clockwise (to the left), like the ENU yaw;
* BODY offsets are FLU offsets rotated by the current yaw and added to the
  current position; TAKEOFF offsets are absolute in the takeoff frame (origin
  = takeoff position, x along the takeoff heading) and a ``None`` axis keeps
  the *current* value on that axis of the takeoff frame.

``None`` semantics differ per method (docs/behaviour.md#none-axes):

* PID / PID_EKF: ``None`` takes the axis out of the arrival distance; the
  navigator holds it at its call-time value (the target's value on that axis),
  because a zero velocity is not a hold on PX4. The returned
  :class:`PidTarget` carries an ``active`` mask expressed in the reference
  frame (``frame_yaw``).
* POSITION / POSITION_GLOBAL: ``None`` is a zero offset, i.e. a snapshot of
  the current value at call time; the FCU gets a full target.

Ground-collision guard: a ``z`` whose target altitude would be <= 0 (TAKEOFF:
``z <= 0``; BODY: ``current_altitude + z <= 0``) is turned into ``None`` with a
logged warning; the other axes still move.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from nectar_async.frames import rotate_xy, wrap_pi
from nectar_async.types import (
    AltitudeSource,
    LocalTarget,
    MoveReference,
    Vec3,
    require_finite,
)

__all__ = [
    "LIDAR_ALTITUDE_LIMIT",
    "YAW_THRESHOLD",
    "YAW_THRESHOLD_DEG",
    "AltitudeResolution",
    "AxisValues",
    "PidTarget",
    "ReferencePose",
    "compute_pid_target",
    "compute_position_target",
    "ground_guard",
    "resolve_altitude",
    "resolve_yaw",
    "validate_axes",
]

logger = logging.getLogger(__name__)

LIDAR_ALTITUDE_LIMIT = 15.0
"""Above this AGL (m) the LIDAR altitude source falls back to position-based dz."""

YAW_THRESHOLD_DEG = 3.0
"""Yaw arrival threshold (degrees)."""
YAW_THRESHOLD = math.radians(YAW_THRESHOLD_DEG)
"""Yaw arrival threshold (radians)."""


@dataclass(frozen=True, slots=True)
class ReferencePose:
    """An origin and a heading: the current pose (BODY) or the takeoff pose (TAKEOFF)."""

    position: Vec3
    yaw: float


@dataclass(frozen=True, slots=True)
class AxisValues:
    """The user's axis values: metres for x/y/z, degrees for yaw; None = not given."""

    x: float | None = None
    y: float | None = None
    z: float | None = None
    yaw_deg: float | None = None

    @property
    def has_translation(self) -> bool:
        return self.x is not None or self.y is not None or self.z is not None

    @property
    def is_empty(self) -> bool:
        return not self.has_translation and self.yaw_deg is None


def validate_axes(
    x: float | None, y: float | None, z: float | None, yaw: float | None
) -> AxisValues:
    """Build :class:`AxisValues`, raising ``ValueError`` naming a non-finite axis."""
    return AxisValues(
        x=None if x is None else require_finite("x", x),
        y=None if y is None else require_finite("y", y),
        z=None if z is None else require_finite("z", z),
        yaw_deg=None if yaw is None else require_finite("yaw", yaw),
    )


@dataclass(frozen=True, slots=True)
class AltitudeResolution:
    """How the altitude axis of a PID move is driven.

    ``source`` is the effective source after resolution: LIDAR / REL_ALT mean
    the navigator overrides dz with ``altitude_target - current_reading``;
    AUTO / VISION mean position-based dz (``target.z - pose.z``).
    """

    source: AltitudeSource
    altitude_target: float | None
    """Target reading for LIDAR (AGL) or REL_ALT (above home); None for position-based."""


@dataclass(frozen=True, slots=True)
class PidTarget:
    """The world target of a PID move.

    ``position`` holds a world ENU target for every axis (inactive axes hold
    the move's reference: where the mission last told the vehicle to be, else the
    current value at call time). ``active`` is the (x, y, z) mask; x and y
    are axes of the reference frame whose ENU yaw is ``frame_yaw``. ``hold`` is the
    point held while a yaw-first move turns in place (None: the first pose).
    """

    position: Vec3
    active: tuple[bool, bool, bool]
    frame_yaw: float
    yaw: float | None
    altitude: AltitudeResolution
    hold: Vec3 | None = None

    @property
    def any_active(self) -> bool:
        return any(self.active) or self.yaw is not None


def resolve_yaw(yaw_deg: float | None, reference_yaw: float) -> float | None:
    """Target ENU yaw (rad) for a relative yaw in degrees, or None."""
    if yaw_deg is None:
        return None
    return wrap_pi(reference_yaw + math.radians(yaw_deg))


def ground_guard(
    z: float | None, reference: MoveReference, current_altitude: float | None
) -> float | None:
    """Ground-collision guard: return ``z`` or None (with a warning) if the target is <= 0.

    ``current_altitude`` is the height above ground used for BODY moves (None:
    unknown, only TAKEOFF's rule can apply).
    """
    if z is None:
        return None
    if reference is MoveReference.TAKEOFF:
        if z <= 0.0:
            logger.warning(
                "ground-collision guard: z=%.2f m (TAKEOFF) would put the target at or "
                "below the takeoff ground; the altitude axis is disabled, other axes still move",
                z,
            )
            return None
        return z
    if current_altitude is not None and current_altitude + z <= 0.0:
        logger.warning(
            "ground-collision guard: z=%.2f m from the current altitude %.2f m would put the "
            "target at or below the ground; the altitude axis is disabled, other axes still move",
            z,
            current_altitude,
        )
        return None
    return z


def resolve_altitude(
    z: float | None,
    reference: MoveReference,
    source: AltitudeSource,
    *,
    lidar: float | None,
    rel_alt: float | None,
) -> AltitudeResolution:
    """Resolve the altitude source of a PID move (docs/behaviour.md#altitude-sources table).

    LIDAR: BODY -> ``lidar + z``, TAKEOFF -> ``z`` (absolute AGL); falls back
    to position-based when no reading exists or the reading/target exceeds
    :data:`LIDAR_ALTITUDE_LIMIT`. REL_ALT: BODY -> ``rel_alt + z``, TAKEOFF ->
    ``z``; needs a rel_alt reading (``ValueError`` otherwise). AUTO / VISION:
    position-based. ``z is None``: the axis is disabled, nothing to resolve.
    """
    if z is None:
        return AltitudeResolution(source, None)
    if source is AltitudeSource.LIDAR:
        if lidar is None or not math.isfinite(lidar):
            logger.warning(
                "altitude source LIDAR: no rangefinder reading; using the position-based altitude"
            )
            return AltitudeResolution(AltitudeSource.AUTO, None)
        target = z if reference is MoveReference.TAKEOFF else lidar + z
        if lidar > LIDAR_ALTITUDE_LIMIT or target > LIDAR_ALTITUDE_LIMIT:
            logger.warning(
                "altitude source LIDAR: reading %.2f m / target %.2f m above the %.0f m LIDAR "
                "limit; using the position-based altitude",
                lidar,
                target,
                LIDAR_ALTITUDE_LIMIT,
            )
            return AltitudeResolution(AltitudeSource.AUTO, None)
        return AltitudeResolution(AltitudeSource.LIDAR, target)
    if source is AltitudeSource.REL_ALT:
        if rel_alt is None or not math.isfinite(rel_alt):
            raise ValueError(
                "altitude source REL_ALT needs a relative-altitude reading (GPS/EKF); "
                "none has arrived yet: wait for GPS or use AltitudeSource.AUTO"
            )
        target = z if reference is MoveReference.TAKEOFF else rel_alt + z
        return AltitudeResolution(AltitudeSource.REL_ALT, target)
    return AltitudeResolution(source, None)


def _reference_pose(
    reference: MoveReference, current: ReferencePose, takeoff: ReferencePose | None
) -> ReferencePose:
    if reference is MoveReference.BODY:
        return current
    if reference is MoveReference.TAKEOFF:
        if takeoff is None:
            raise ValueError(
                "reference=TAKEOFF needs a takeoff pose: call takeoff() or "
                "set_takeoff_position() first"
            )
        return takeoff
    raise ValueError(f"move_to does not take reference={reference.name}; use BODY or TAKEOFF")


def _planar(
    axes: AxisValues,
    reference: MoveReference,
    current: ReferencePose,
    ref: ReferencePose,
    *,
    fill_none: bool,
) -> tuple[float, float, bool, bool]:
    """World (x, y) target and the active mask in the reference frame."""
    if reference is MoveReference.BODY:
        ox = axes.x if axes.x is not None else 0.0
        oy = axes.y if axes.y is not None else 0.0
        dx, dy = rotate_xy(ox, oy, current.yaw)
        return (
            current.position.x + dx,
            current.position.y + dy,
            axes.x is not None or fill_none,
            axes.y is not None or fill_none,
        )
    # TAKEOFF: express the current position in the takeoff frame, replace given axes.
    rel_x, rel_y = rotate_xy(
        current.position.x - ref.position.x, current.position.y - ref.position.y, -ref.yaw
    )
    tx = axes.x if axes.x is not None else rel_x
    ty = axes.y if axes.y is not None else rel_y
    wx, wy = rotate_xy(tx, ty, ref.yaw)
    return (
        ref.position.x + wx,
        ref.position.y + wy,
        axes.x is not None or fill_none,
        axes.y is not None or fill_none,
    )


def _z_target(
    z: float | None, reference: MoveReference, current: ReferencePose, ref: ReferencePose
) -> float:
    if z is None:
        return current.position.z
    if reference is MoveReference.BODY:
        return current.position.z + z
    return ref.position.z + z


def compute_pid_target(
    axes: AxisValues,
    reference: MoveReference,
    current: ReferencePose,
    takeoff: ReferencePose | None,
    *,
    altitude_source: AltitudeSource = AltitudeSource.AUTO,
    lidar: float | None = None,
    rel_alt: float | None = None,
) -> PidTarget:
    """Target of a PID / PID_EKF move (None axes disabled).

    ``axes.z`` must already have passed :func:`ground_guard`. With a yaw and a
    horizontal axis, both x and y become active (yaw-first rule): the target
    is computed now, in the original heading direction.
    """
    ref = _reference_pose(reference, current, takeoff)
    yaw_plus_xy = axes.yaw_deg is not None and (axes.x is not None or axes.y is not None)
    tx, ty, ax, ay = _planar(axes, reference, current, ref, fill_none=yaw_plus_xy)
    tz = _z_target(axes.z, reference, current, ref)
    alt = resolve_altitude(axes.z, reference, altitude_source, lidar=lidar, rel_alt=rel_alt)
    return PidTarget(
        position=Vec3(tx, ty, tz),
        active=(ax, ay, axes.z is not None),
        frame_yaw=ref.yaw,
        yaw=resolve_yaw(axes.yaw_deg, ref.yaw),
        altitude=alt,
        hold=current.position,
    )


def compute_position_target(
    axes: AxisValues,
    reference: MoveReference,
    current: ReferencePose,
    takeoff: ReferencePose | None,
) -> LocalTarget:
    """Full local target of a POSITION move: None axes hold the current value.

    A None yaw holds the current yaw (snapshot), so the FCU gets a complete
    3D + yaw target.
    """
    ref = _reference_pose(reference, current, takeoff)
    tx, ty, _, _ = _planar(axes, reference, current, ref, fill_none=True)
    tz = _z_target(axes.z, reference, current, ref)
    yaw = resolve_yaw(axes.yaw_deg, ref.yaw)
    return LocalTarget(tx, ty, tz, yaw=current.yaw if yaw is None else yaw)
