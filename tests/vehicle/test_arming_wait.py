"""Waiting for a vehicle that is not armable yet speaks like a person.

ArduPilot SITL refuses to arm for about 40 s after boot ("PreArm: Need Position
Estimate"). Here the simulated EKF becomes ready 20 s after boot: the wait is
one line when it starts (with the autopilot's reason), an update every 5 s, and
one line when the vehicle armed; the autopilot's repeated refusals are logged
once. At most 6 lines for the whole wait, not one per second.
"""

from __future__ import annotations

import logging

import pytest

from .flight_helpers import flight

pytestmark = [pytest.mark.flight, pytest.mark.timeout(90)]


async def test_arming_wait_of_20_s_logs_at_most_six_lines(
    caplog: pytest.LogCaptureFixture,
) -> None:
    async with flight("ardupilot", sim_kwargs={"ekf_time": 20.0}) as (_sim, _v, drone):
        with caplog.at_level(logging.INFO, logger="nectar_async"):
            caplog.clear()
            assert await drone.takeoff(1.0, timeout=45.0)
        lines = [r.getMessage() for r in caplog.records if r.levelno >= logging.INFO]
    armed_at = next(i for i, m in enumerate(lines) if m.startswith("armed after waiting"))
    # the wait: the autopilot's refusals and the SDK's lines, up to "armed after waiting"
    # (the autopilot's own "Arming motors" confirms the end, it is not part of the wait)
    wait = [m for m in lines[: armed_at + 1] if "arm" in m.lower() and "Arming motors" not in m]
    assert lines[0].startswith("takeoff attempt 1/")
    assert any(m.startswith("waiting for the vehicle to become armable: ") for m in wait)
    assert "Position Estimate" in wait[0] or "Position Estimate" in wait[1]
    assert any(m.startswith("still not armable after") for m in wait)
    assert len(wait) <= 6, wait
