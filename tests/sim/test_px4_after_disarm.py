"""Issue #24 (smaller point): what the PX4 personality reports after a landing's disarm.

The issue took "mode OFFBOARD, status UNINIT after disarming" for a simulator bug; the
recording says real PX4 1.16 does exactly that (px4-sih-1.16/observations.md §4, the tlog
at t=131.4: HEARTBEAT base_mode 0x11, custom_mode 0x00060000 OFFBOARD, system_status 0,
after "Disarmed by landing", the stream stopped): PX4 restores the mode selected before
arming, and OFFBOARD without a stream cannot arm (UNINIT). Armed from AUTO.LOITER it goes
back to AUTO.LOITER, STANDBY (the NAV_LAND probe). The one difference was base_mode: PX4
keeps the stream's control mode (0x11), the simulator showed 0x01.
"""

from __future__ import annotations

import math

from simharness import POS_YAW, Harness

OFFBOARD = 0x00060000
LOITER = 0x03040000


def _stream(h: Harness, seconds: float) -> None:
    for _ in range(round(seconds / 0.05)):
        h.local(POS_YAW, z=-2.0)
        h.run(0.05)


def _heartbeat(h: Harness) -> tuple[int, int, int]:
    hb = h.msgs("HEARTBEAT")[-1]
    return int(hb.base_mode), int(hb.custom_mode), int(hb.system_status)


def test_after_an_offboard_flight_lands_it_reports_offboard_uninit_as_recorded() -> None:
    h = Harness("px4")
    h.run(1.2)
    _stream(h, 1.0)
    assert h.cmd(176, 1, 6, 0) == 0  # OFFBOARD
    assert h.cmd(400, 1) == 0
    _stream(h, 8.0)
    assert not h.v.landed
    assert h.cmd(21, *([math.nan] * 7)) == 0  # NAV_LAND; the stream goes on
    for _ in range(400):
        if not h.v.armed:
            break
        _stream(h, 0.1)
    assert not h.v.armed and h.v.landed
    _stream(h, 1.5)
    assert _heartbeat(h) == (0x11, OFFBOARD, 3)  # a stream: armable, STANDBY
    h.run(3.0)  # the script has gone: no stream
    assert _heartbeat(h) == (0x11, OFFBOARD, 0)  # the recording: 0x11, OFFBOARD, UNINIT


def test_armed_from_hold_it_goes_back_to_hold() -> None:
    h = Harness("px4")
    h.px4_airborne()  # NAV_TAKEOFF from AUTO.LOITER
    assert h.cmd(21, *([math.nan] * 7)) == 0
    h.run(40, until=lambda v: not v.armed)
    h.run(1.5)
    assert _heartbeat(h) == (0x1D, LOITER, 3)
