"""PX4's velocity as a moving position target, and the estimate trim (issue #22): pure."""

from __future__ import annotations

import math

import pytest

from nectar_async.types import LocalPose, LocalTarget, TargetFrame, Vec3
from nectar_async.vehicle.setpoints import EstimateTrim, MovingTarget, VelocitySetpoint


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> LocalPose:
    return LocalPose(Vec3(x, y, z), yaw)


def test_a_velocity_moves_the_target_from_where_the_vehicle_was_told_to_be() -> None:
    mt = MovingTarget()
    mt.anchor(LocalTarget(1.0, 2.0, 2.0, yaw=0.5), None, now=0.0)
    sp = VelocitySetpoint(Vec3(0.5, 0.0, 0.0), TargetFrame.LOCAL, 0.0, None)
    out = None
    for k in range(1, 41):  # 2 s at 20 Hz, the vehicle following the target exactly
        pose = _pose(out.x, out.y, out.z) if out is not None else _pose(1.0, 2.0, 2.0)
        out = mt.advance(sp, pose, now=0.05 * k)
    assert out is not None
    assert (out.x, out.y, out.z) == pytest.approx((2.0, 2.0, 2.0))  # 1 m along, on the line
    assert out.yaw == pytest.approx(0.5)  # the heading it was told, not turned
    assert out.velocity == Vec3(0.5, 0.0, 0.0)  # the feed-forward


def test_the_target_is_leashed_to_the_vehicle_and_body_velocities_turn_with_it() -> None:
    mt = MovingTarget(leash_h=1.0)
    sp = VelocitySetpoint(Vec3(2.0, 0.0, 0.0), TargetFrame.BODY, 0.0, None)
    held = _pose(0.0, 0.0, 2.0, yaw=math.pi / 2)  # facing north, not moving
    out = None
    for k in range(40):
        out = mt.advance(sp, held, now=0.05 * k)
    assert out is not None
    assert math.hypot(out.x, out.y) == pytest.approx(1.0)  # never further ahead than that
    assert out.x == pytest.approx(0.0, abs=1e-9) and out.y > 0.9  # forward = north


def test_a_stale_target_starts_afresh_at_the_pose() -> None:
    mt = MovingTarget()
    mt.anchor(LocalTarget(5.0, 5.0, 5.0), None, now=0.0)
    sp = VelocitySetpoint(Vec3(), TargetFrame.LOCAL, 0.0, None)
    out = mt.advance(sp, _pose(0.0, 0.0, 2.0), now=MovingTarget.STALE + 0.1)
    assert (out.x, out.y, out.z) == (0.0, 0.0, 2.0)


def test_the_trim_holds_the_estimate_on_a_settled_hold_only() -> None:
    trim = EstimateTrim(gain=0.4, max_v=0.4, settled=1.0)
    hold = LocalTarget(0.0, 0.0, 2.0)
    below = _pose(0.0, 0.0, 1.7)  # PX4 holding its estimate 0.3 m under the setpoint
    sent = hold
    for k in range(200):  # 10 s at 20 Hz
        sent = trim.apply(hold, below, now=0.05 * k)
    assert sent.z == pytest.approx(2.0 + 0.4)  # integrated up to its bound
    moving = LocalTarget(0.0, 0.0, 2.0, velocity=Vec3(0.5, 0.0, 0.0))
    fresh = EstimateTrim()
    for k in range(200):
        out = fresh.apply(moving, below, now=0.05 * k)
    assert out.z == 2.0  # a moving target's lag is not integrated (no windup)
