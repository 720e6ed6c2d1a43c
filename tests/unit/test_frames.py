"""Frame conversions: property tests (hypothesis) and known values."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from nectar_async.frames import (
    body_to_world,
    enu_to_ned,
    enu_yaw_to_ned,
    flu_to_frd,
    frd_to_flu,
    heading_to_yaw,
    ned_to_enu,
    ned_yaw_to_enu,
    rotate_xy,
    world_to_body,
    wrap_pi,
    yaw_to_heading,
)
from nectar_async.types import Vec3

coord = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
angle = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False, allow_infinity=False)
heading = st.floats(min_value=0.0, max_value=360.0, exclude_max=True, allow_nan=False)
vec = st.builds(Vec3, coord, coord, coord)


def _close(a: Vec3, b: Vec3, tol: float = 1e-9) -> bool:
    scale = max(1.0, a.norm(), b.norm())
    return (a - b).norm() <= tol * scale


def _angle_close(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(wrap_pi(a - b)) <= tol


@given(vec)
def test_enu_ned_round_trip(v: Vec3) -> None:
    assert ned_to_enu(enu_to_ned(v)) == v
    assert enu_to_ned(ned_to_enu(v)) == v


@given(vec)
def test_flu_frd_round_trip(v: Vec3) -> None:
    assert frd_to_flu(flu_to_frd(v)) == v
    assert flu_to_frd(frd_to_flu(v)) == v


@given(vec)
def test_conversions_preserve_length(v: Vec3) -> None:
    assert enu_to_ned(v).norm() == pytest.approx(v.norm())
    assert flu_to_frd(v).norm() == pytest.approx(v.norm())


@given(angle)
def test_yaw_heading_round_trip(yaw: float) -> None:
    h = yaw_to_heading(yaw)
    assert 0.0 <= h < 360.0
    assert _angle_close(heading_to_yaw(h), yaw, 1e-9)


@given(heading)
def test_heading_yaw_round_trip(h: float) -> None:
    yaw = heading_to_yaw(h)
    assert -math.pi <= yaw < math.pi
    back = yaw_to_heading(yaw)
    diff = (back - h + 180.0) % 360.0 - 180.0
    assert abs(diff) < 1e-9


@given(angle)
def test_ned_enu_yaw_round_trip(yaw: float) -> None:
    assert _angle_close(ned_yaw_to_enu(enu_yaw_to_ned(yaw)), yaw)
    assert -math.pi <= enu_yaw_to_ned(yaw) < math.pi


@given(angle)
def test_heading_matches_ned_yaw(yaw: float) -> None:
    # compass heading is the NED yaw in degrees
    ned = enu_yaw_to_ned(yaw)
    assert _angle_close(math.radians(yaw_to_heading(yaw)), ned)


@given(vec, angle)
def test_body_world_round_trip_and_length(v: Vec3, yaw: float) -> None:
    w = body_to_world(v, yaw)
    assert _close(world_to_body(w, yaw), v)
    assert w.norm() == pytest.approx(v.norm(), rel=1e-9, abs=1e-9)
    assert w.z == v.z


@given(coord, coord, angle)
def test_rotate_xy_preserves_length(x: float, y: float, a: float) -> None:
    rx, ry = rotate_xy(x, y, a)
    assert math.hypot(rx, ry) == pytest.approx(math.hypot(x, y), rel=1e-9, abs=1e-9)


@given(angle)
def test_wrap_pi_range(a: float) -> None:
    w = wrap_pi(a)
    assert -math.pi <= w < math.pi
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)


@pytest.mark.parametrize(
    ("yaw", "heading_deg"),
    [
        (0.0, 90.0),  # facing east
        (math.pi / 2, 0.0),  # facing north
        (math.pi, 270.0),  # facing west
        (-math.pi / 2, 180.0),  # facing south
        (math.pi / 4, 45.0),  # north-east
    ],
)
def test_known_yaw_heading(yaw: float, heading_deg: float) -> None:
    assert yaw_to_heading(yaw) == pytest.approx(heading_deg)
    assert _angle_close(heading_to_yaw(heading_deg), yaw)


def test_known_vectors() -> None:
    # 1 m east, 2 m north, 3 m up -> NED (2 north, 1 east, -3 down)
    assert enu_to_ned(Vec3(1, 2, 3)) == Vec3(2, 1, -3)
    # 1 m forward, 2 m left, 3 m up -> FRD (1, -2 right, -3 down)
    assert flu_to_frd(Vec3(1, 2, 3)) == Vec3(1, -2, -3)
    # facing north (yaw pi/2): forward is north (+y ENU), left is west (-x)
    w = body_to_world(Vec3(1, 0, 0), math.pi / 2)
    assert _close(w, Vec3(0, 1, 0))
    w = body_to_world(Vec3(0, 1, 0), math.pi / 2)
    assert _close(w, Vec3(-1, 0, 0))
    assert ned_yaw_to_enu(0.0) == pytest.approx(math.pi / 2)  # NED north = ENU +90°
    assert enu_yaw_to_ned(0.0) == pytest.approx(math.pi / 2)  # ENU east = NED +90°
    assert heading_to_yaw(360.0) == pytest.approx(math.pi / 2)
