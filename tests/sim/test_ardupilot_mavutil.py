"""A plain pymavlink mavutil script flies the ArduCopter personality over TCP."""

from __future__ import annotations

import math

import pytest
from simhelpers import FAST, Client, run_client

from nectar_async.sim import Simulator

pytestmark = [pytest.mark.flight]


def _mavutil_flight(url: str) -> dict[str, object]:
    """GUIDED, arm, takeoff 3 m, land: written as any pymavlink user would."""
    c = Client(url)
    out: dict[str, object] = {}
    try:
        # ArduPilot streams nothing until asked
        quiet = c.collect(1.2)
        out["quiet_types"] = {m.get_type() for m in quiet}
        for mid, hz in ((245, 5), (33, 10), (32, 10), (30, 10)):
            c.interval(mid, hz)
        c.m.set_mode("GUIDED")  # mavutil's own mode mapping for ArduCopter
        c.wait("HEARTBEAT", lambda m: m.custom_mode == 4, timeout=3)
        c.arm()
        hb = c.wait("HEARTBEAT", lambda m: m.base_mode & 0x80, timeout=3)
        out["armed_ground_status"] = hb.system_status
        assert c.command(22, 0, 0, 0, 0, 0, 0, 3.0) == 0
        states = []
        m = c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 3, timeout=10)
        states.append(m.landed_state)
        m = c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 2, timeout=15)
        states.append(m.landed_state)
        gpi = c.wait("GLOBAL_POSITION_INT", timeout=2)
        out["rel_alt_in_air"] = gpi.relative_alt / 1000.0
        hb = c.wait("HEARTBEAT", timeout=2)
        out["flying_hb"] = (hb.base_mode, hb.custom_mode, hb.system_status)
        c.m.set_mode("LAND")
        m = c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 4, timeout=3)
        states.append(m.landed_state)
        m = c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 1, timeout=20)
        states.append(m.landed_state)
        hb = c.wait("HEARTBEAT", lambda m: not m.base_mode & 0x80, timeout=5)
        out["after_hb"] = (hb.base_mode, hb.custom_mode, hb.system_status)
        out["states"] = states
        texts = [m.text for m in c.seen if m.get_type() == "STATUSTEXT"]
        out["texts"] = texts
    finally:
        c.close()
    return out


async def test_mavutil_guided_takeoff_land() -> None:
    async with Simulator(firmware="ardupilot", tcp_base_port=0, **FAST) as sim:
        v = sim.vehicles[0]
        assert v.connection_string.startswith("tcp:127.0.0.1:")
        out = await run_client(_mavutil_flight, v.connection_string, timeout=60)
        allowed = {"HEARTBEAT", "STATUSTEXT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "TIMESYNC"}
        assert out["quiet_types"] <= allowed
        assert out["armed_ground_status"] == 3  # STANDBY while armed on the ground
        assert out["states"] == [3, 2, 4, 1]  # TAKEOFF, IN_AIR, LANDING, ON_GROUND
        assert math.isclose(out["rel_alt_in_air"], 3.0, abs_tol=0.15)  # type: ignore[arg-type]
        assert out["flying_hb"] == (0xD9, 4, 4)
        assert out["after_hb"] == (0x59, 9, 3)  # LAND, disarmed, STANDBY
        assert "Arming motors" in out["texts"]  # type: ignore[operator]
        assert "Disarming motors" in out["texts"]  # type: ignore[operator]
        assert not v.armed and v.landed and v.mode == "LAND"
