"""The MAVLink transport's fused setpoint writer (#26) against a tiny pymavlink autopilot on
real UDP: what ``velocity_writer(frame)(vx, vy, vz, yaw_rate)`` puts on the wire is what
``send_velocity_target(Vec3(vx, vy, vz), frame, yaw_rate=yaw_rate)`` puts there, in both
frames, and a non-finite value is refused before anything is sent."""

from __future__ import annotations

import math

import pytest

from nectar_async.types import TargetFrame, Vec3
from nectar_async.vehicle.setpoints import SetpointsNowait

from .test_transport_peer import running_pair, wait_until

pytestmark = [pytest.mark.flight]

FIELDS = ("target_system", "target_component", "coordinate_frame", "type_mask", "x", "y",
          "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")  # fmt: skip


async def test_the_writer_sends_what_the_awaited_send_sends() -> None:
    async with running_pair() as (t, ap):
        assert isinstance(t, SetpointsNowait)
        for frame in (TargetFrame.BODY, TargetFrame.LOCAL):
            write = t.velocity_writer(frame)
            write(1.0, 0.5, 0.25, 0.2)
            await t.send_velocity_target(Vec3(1.0, 0.5, 0.25), frame, yaw_rate=0.2)
        await wait_until(lambda: len(ap.of_type("SET_POSITION_TARGET_LOCAL_NED")) == 4)
        body_w, body_a, local_w, local_a = ap.of_type("SET_POSITION_TARGET_LOCAL_NED")
        for fused, awaited in ((body_w, body_a), (local_w, local_a)):
            assert [getattr(fused, f) for f in FIELDS] == [getattr(awaited, f) for f in FIELDS]
        assert (body_w.vx, body_w.vy, body_w.vz) == pytest.approx((1.0, -0.5, -0.25))
        assert (local_w.vx, local_w.vy, local_w.vz) == pytest.approx((0.5, 1.0, -0.25))
        assert body_w.yaw_rate == pytest.approx(-0.2)


async def test_the_writer_refuses_non_finite_values_before_the_wire() -> None:
    async with running_pair() as (t, ap):
        write = t.velocity_writer(TargetFrame.BODY)
        with pytest.raises(ValueError, match=r"velocity\.y"):
            write(0.0, math.nan, 0.0, 0.0)
        with pytest.raises(ValueError, match="yaw_rate"):
            write(0.0, 0.0, 0.0, math.inf)
        with pytest.raises(ValueError, match=r"BODY or TargetFrame\.LOCAL"):
            t.velocity_writer(TargetFrame.GLOBAL)
        write(0.1, 0.0, 0.0, 0.0)  # the one that is sent
        await wait_until(lambda: ap.of_type("SET_POSITION_TARGET_LOCAL_NED"))
        (only,) = ap.of_type("SET_POSITION_TARGET_LOCAL_NED")
        assert only.vx == pytest.approx(0.1)


async def test_large_finite_values_fail_as_the_awaited_send_fails() -> None:
    # the writer checks one sum for a NaN or an infinity: finite values whose sum overflows
    # are not refused as non-finite, they fail (float32 packing) as the awaited send does
    async with running_pair() as (t, _ap):
        write = t.velocity_writer(TargetFrame.LOCAL)
        with pytest.raises(Exception) as fused:
            write(1e308, 1e308, 0.0, 0.0)
        with pytest.raises(Exception) as awaited:
            await t.send_velocity_target(Vec3(1e308, 1e308, 0.0), TargetFrame.LOCAL, yaw_rate=0.0)
        assert fused.type is awaited.type and fused.type is not ValueError
