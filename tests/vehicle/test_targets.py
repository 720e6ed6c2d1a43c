"""Unit tests of the stateless target computer (SPEC section 7)."""

from __future__ import annotations

import logging
import math

import pytest

from nectar_async.types import AltitudeSource, MoveReference, Vec3
from nectar_async.vehicle.targets import (
    LIDAR_ALTITUDE_LIMIT,
    AxisValues,
    ReferencePose,
    compute_pid_target,
    compute_position_target,
    ground_guard,
    resolve_altitude,
    resolve_yaw,
    validate_axes,
)

ORIGIN = ReferencePose(Vec3(0.0, 0.0, 0.0), 0.0)


def approx_vec(v: Vec3, x: float, y: float, z: float) -> None:
    assert v.x == pytest.approx(x, abs=1e-9)
    assert v.y == pytest.approx(y, abs=1e-9)
    assert v.z == pytest.approx(z, abs=1e-9)


def test_spec_example_takeoff_none_axis_keeps_current() -> None:
    # Drone at (3, -2) in the takeoff frame.
    current = ReferencePose(Vec3(3.0, -2.0, 1.5), 0.0)
    t = compute_position_target(AxisValues(x=0.0), MoveReference.TAKEOFF, current, ORIGIN)
    assert (t.x, t.y) == pytest.approx((0.0, -2.0))
    t = compute_position_target(AxisValues(x=0.0, y=0.0), MoveReference.TAKEOFF, current, ORIGIN)
    assert (t.x, t.y) == pytest.approx((0.0, 0.0))
    # PID: the same world target, y disabled.
    p = compute_pid_target(AxisValues(x=0.0), MoveReference.TAKEOFF, current, ORIGIN)
    assert (p.position.x, p.position.y) == pytest.approx((0.0, -2.0))
    assert p.active == (True, False, False)


def test_spec_example_with_rotated_takeoff_frame() -> None:
    # Takeoff at (10, 5) heading north (ENU yaw pi/2): takeoff-frame x is world +y.
    takeoff = ReferencePose(Vec3(10.0, 5.0, 0.0), math.pi / 2)
    # Current in takeoff frame (3, -2) -> world (10 + 2, 5 + 3).
    current = ReferencePose(Vec3(12.0, 8.0, 1.5), math.pi / 2)
    t = compute_position_target(AxisValues(x=0.0), MoveReference.TAKEOFF, current, takeoff)
    # takeoff-frame (0, -2) -> world (10 + 2, 5 + 0)
    assert (t.x, t.y) == pytest.approx((12.0, 5.0))
    t = compute_position_target(AxisValues(x=0.0, y=0.0), MoveReference.TAKEOFF, current, takeoff)
    assert (t.x, t.y) == pytest.approx((10.0, 5.0))


def test_body_offsets_rotate_by_current_yaw_and_chain() -> None:
    pose = ReferencePose(Vec3(1.0, 1.0, 2.0), math.pi / 2)  # facing north
    t = compute_position_target(AxisValues(x=2.0), MoveReference.BODY, pose, None)
    approx_vec(t.position, 1.0, 3.0, 2.0)
    # chain: from the new position, 2 m left (facing north -> west)
    pose2 = ReferencePose(t.position, math.pi / 2)
    t2 = compute_position_target(AxisValues(y=2.0), MoveReference.BODY, pose2, None)
    approx_vec(t2.position, -1.0, 3.0, 2.0)
    assert t2.yaw == pytest.approx(math.pi / 2)  # None yaw holds the current yaw


def test_body_pid_none_axes_disabled() -> None:
    pose = ReferencePose(Vec3(0.0, 0.0, 1.0), 0.3)
    p = compute_pid_target(AxisValues(z=0.5), MoveReference.BODY, pose, None)
    assert p.active == (False, False, True)
    approx_vec(p.position, 0.0, 0.0, 1.5)
    assert p.yaw is None
    assert p.frame_yaw == pytest.approx(0.3)
    assert p.altitude.source is AltitudeSource.AUTO and p.altitude.altitude_target is None


def test_yaw_plus_position_activates_both_xy() -> None:
    pose = ReferencePose(Vec3(0.0, 0.0, 1.0), 0.0)
    p = compute_pid_target(AxisValues(x=3.0, yaw_deg=45.0), MoveReference.BODY, pose, None)
    assert p.active == (True, True, False)
    # Target computed in the original heading direction.
    approx_vec(p.position, 3.0, 0.0, 1.0)
    assert p.yaw == pytest.approx(math.radians(45.0))


def test_yaw_only_is_not_translation() -> None:
    pose = ReferencePose(Vec3(0.0, 0.0, 1.0), math.radians(170.0))
    p = compute_pid_target(AxisValues(yaw_deg=20.0), MoveReference.BODY, pose, None)
    assert p.active == (False, False, False)
    assert p.yaw == pytest.approx(math.radians(-170.0))  # wrapped


def test_takeoff_yaw_relative_to_takeoff_heading() -> None:
    takeoff = ReferencePose(Vec3(0.0, 0.0, 0.0), math.radians(30.0))
    current = ReferencePose(Vec3(1.0, 1.0, 1.0), math.radians(80.0))
    t = compute_position_target(AxisValues(yaw_deg=0.0), MoveReference.TAKEOFF, current, takeoff)
    assert t.yaw == pytest.approx(math.radians(30.0))
    assert resolve_yaw(None, 1.0) is None


def test_takeoff_z_is_height_above_takeoff_ground() -> None:
    takeoff = ReferencePose(Vec3(0.0, 0.0, 0.2), 0.0)
    current = ReferencePose(Vec3(0.0, 0.0, 3.0), 0.0)
    p = compute_pid_target(AxisValues(z=1.5), MoveReference.TAKEOFF, current, takeoff)
    assert p.position.z == pytest.approx(1.7)
    # None z: holds the current value
    t = compute_position_target(AxisValues(x=1.0), MoveReference.TAKEOFF, current, takeoff)
    assert t.z == pytest.approx(3.0)


def test_takeoff_reference_requires_takeoff_pose() -> None:
    with pytest.raises(ValueError, match="set_takeoff_position"):
        compute_pid_target(AxisValues(x=1.0), MoveReference.TAKEOFF, ORIGIN, None)


def test_world_reference_rejected_by_target_computer() -> None:
    with pytest.raises(ValueError, match="BODY or TAKEOFF"):
        compute_position_target(AxisValues(x=1.0), MoveReference.WORLD, ORIGIN, None)


def test_ground_guard(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="nectar_async.vehicle.targets"):
        assert ground_guard(0.0, MoveReference.TAKEOFF, 2.0) is None
        assert "ground-collision guard" in caplog.text
        caplog.clear()
        assert ground_guard(-1.0, MoveReference.TAKEOFF, 5.0) is None
        assert ground_guard(0.5, MoveReference.TAKEOFF, 0.0) == 0.5
        assert ground_guard(-1.5, MoveReference.BODY, 1.5) is None
        assert "1.50" in caplog.text
        caplog.clear()
        assert ground_guard(-1.0, MoveReference.BODY, 1.5) == -1.0
        assert ground_guard(-1.0, MoveReference.BODY, None) == -1.0
        assert ground_guard(None, MoveReference.BODY, 1.0) is None
        assert caplog.text == ""


def test_lidar_altitude_resolution() -> None:
    r = resolve_altitude(0.5, MoveReference.BODY, AltitudeSource.LIDAR, lidar=2.0, rel_alt=None)
    assert r.source is AltitudeSource.LIDAR and r.altitude_target == pytest.approx(2.5)
    r = resolve_altitude(2.0, MoveReference.TAKEOFF, AltitudeSource.LIDAR, lidar=5.0, rel_alt=1.0)
    assert r.source is AltitudeSource.LIDAR and r.altitude_target == pytest.approx(2.0)
    r = resolve_altitude(None, MoveReference.BODY, AltitudeSource.LIDAR, lidar=5.0, rel_alt=1.0)
    assert r.altitude_target is None


def test_lidar_cap_falls_back_to_position(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        r = resolve_altitude(
            1.0, MoveReference.BODY, AltitudeSource.LIDAR, lidar=LIDAR_ALTITUDE_LIMIT + 1, rel_alt=0
        )
        assert r.source is AltitudeSource.AUTO and r.altitude_target is None
        r = resolve_altitude(
            LIDAR_ALTITUDE_LIMIT + 2,
            MoveReference.TAKEOFF,
            AltitudeSource.LIDAR,
            lidar=3.0,
            rel_alt=0,
        )
        assert r.source is AltitudeSource.AUTO
        r = resolve_altitude(1.0, MoveReference.BODY, AltitudeSource.LIDAR, lidar=None, rel_alt=0)
        assert r.source is AltitudeSource.AUTO
    assert "LIDAR" in caplog.text
    r = resolve_altitude(
        14.0,
        MoveReference.TAKEOFF,
        AltitudeSource.LIDAR,
        lidar=LIDAR_ALTITUDE_LIMIT - 1,
        rel_alt=0,
    )
    assert r.source is AltitudeSource.LIDAR


def test_rel_alt_resolution() -> None:
    r = resolve_altitude(2.0, MoveReference.BODY, AltitudeSource.REL_ALT, lidar=None, rel_alt=3.0)
    assert r.source is AltitudeSource.REL_ALT and r.altitude_target == pytest.approx(5.0)
    r = resolve_altitude(4.0, MoveReference.TAKEOFF, AltitudeSource.REL_ALT, lidar=None, rel_alt=3)
    assert r.altitude_target == pytest.approx(4.0)
    with pytest.raises(ValueError, match="REL_ALT"):
        resolve_altitude(2.0, MoveReference.BODY, AltitudeSource.REL_ALT, lidar=1.0, rel_alt=None)


def test_auto_and_vision_are_position_based() -> None:
    for src in (AltitudeSource.AUTO, AltitudeSource.VISION):
        r = resolve_altitude(1.0, MoveReference.BODY, src, lidar=2.0, rel_alt=2.0)
        assert r.source is src and r.altitude_target is None


def test_pid_target_carries_lidar_resolution() -> None:
    pose = ReferencePose(Vec3(0.0, 0.0, 2.0), 0.0)
    p = compute_pid_target(
        AxisValues(x=1.0, z=0.0),
        MoveReference.BODY,
        pose,
        None,
        altitude_source=AltitudeSource.LIDAR,
        lidar=1.8,
    )
    assert p.altitude.source is AltitudeSource.LIDAR
    assert p.altitude.altitude_target == pytest.approx(1.8)
    assert p.active == (True, False, True)


@pytest.mark.parametrize("field", ["x", "y", "z", "yaw"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_validate_axes_rejects_non_finite(field: str, bad: float) -> None:
    kwargs: dict[str, float | None] = {"x": None, "y": None, "z": None, "yaw": None}
    kwargs[field] = bad
    with pytest.raises(ValueError, match=field):
        validate_axes(**kwargs)  # type: ignore[arg-type]
    assert validate_axes(1, None, 2, 3) == AxisValues(1.0, None, 2.0, 3.0)
