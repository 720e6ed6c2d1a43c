"""ArduCopter personality: acceptance rules, GUIDED behaviours, RTL, auto-disarm.

Expected values cite ardupilot-copter-4.7-sitl/observations.md (the recording).
"""

from __future__ import annotations

import math
import time

import pytest
from simhelpers import FAST, Client, ap_takeoff, run_client

from nectar_async.sim import Simulator

pytestmark = [pytest.mark.flight]

# fast landing for tests: LAND_SPEED 50 cm/s is the recorded default
FAST_LAND = {"LAND_SPEED": 150}


def _refusals(url: str) -> dict[str, object]:
    c = Client(url)
    r: dict[str, object] = {}
    try:
        # pre-arm refusal while the EKF has no position (GUIDED)
        c.wait("HEARTBEAT", lambda m: m.system_status == 3, timeout=3)  # boot done
        assert c.set_mode_ap(4) == 0
        r["arm_early"] = c.command(400, 1)
        c.collect(0.2)
        r["arm_text"] = c.find_seen("STATUSTEXT", lambda m: m.text.startswith("Arm:")).text
        # takeoff while disarmed, in GUIDED and in STABILIZE
        r["takeoff_guided_disarmed"] = c.command(22, 0, 0, 0, 0, 0, 0, 3)
        assert c.set_mode_ap(0) == 0
        r["takeoff_stab_disarmed"] = c.command(22, 0, 0, 0, 0, 0, 0, 3)
        c.arm()  # STABILIZE arms once ready
        r["takeoff_stab_armed"] = c.command(22, 0, 0, 0, 0, 0, 0, 3)
        # unknown command, with and without confirmation
        r["unknown"] = (c.command(31999), c.command(31999, confirmation=1))
        r["unknown_int"] = c.command_int(31999)
        r["bad_mode"] = c.set_mode_ap(99)
        c.collect(0.2)
        r["bad_mode_text"] = c.find_seen("STATUSTEXT", lambda m: "No such" in m.text).text
        # SET_MODE message is answered with a COMMAND_ACK for command 11
        c.m.mav.set_mode_send(1, 1, 2)  # ALT_HOLD (GUIDED would need a position while armed)
        r["set_mode_ack"] = c.wait("COMMAND_ACK", lambda a: a.command == 11, 2).result
        r["disarm"] = c.command(400, 0)
        r["disarm_again"] = c.command(400, 0)
        assert c.set_mode_ap(4) == 0
        # AUTOPILOT_VERSION on REQUEST_MESSAGE: ACK first, then the message
        c.m.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
        first = c.wait(["COMMAND_ACK", "AUTOPILOT_VERSION"], timeout=2)
        av = c.wait("AUTOPILOT_VERSION", timeout=2)
        r["av_order"] = first.get_type()
        r["caps"] = av.capabilities
        r["sw"] = av.flight_sw_version
        # GET_MESSAGE_INTERVAL
        c.interval(30, 10)
        c.m.mav.command_long_send(1, 1, 510, 0, 30, 0, 0, 0, 0, 0, 0)
        r["mi"] = c.wait("MESSAGE_INTERVAL", lambda m: m.message_id == 30, 2).interval_us
        hb = c.wait("HEARTBEAT", timeout=2)
        r["hb"] = (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status)
    finally:
        c.close()
    return r


async def test_refusal_rules_and_command_results() -> None:
    async with Simulator(firmware="ardupilot", tcp_base_port=0, boot_time=0.3, ekf_time=2.5) as sim:
        r = await run_client(_refusals, sim.vehicles[0].connection_string)
    assert r["arm_early"] == 4  # FAILED
    assert r["arm_text"] == "Arm: Need Position Estimate"
    assert r["takeoff_guided_disarmed"] == 4
    assert r["takeoff_stab_disarmed"] == 4
    assert r["takeoff_stab_armed"] == 4
    assert r["unknown"] == (3, 3)  # UNSUPPORTED, confirmation ignored
    assert r["unknown_int"] == 3
    assert r["bad_mode"] == 4 and r["bad_mode_text"] == "No such mode 99"
    assert r["set_mode_ack"] == 0
    assert r["disarm"] == 0 and r["disarm_again"] == 0
    assert r["av_order"] == "COMMAND_ACK"
    assert r["caps"] == 0xFBEF  # no PARAM_ENCODE_* bit, as recorded
    assert r["sw"] == 0x04070000
    assert r["mi"] == 100000
    assert r["hb"] == (2, 3, 0x59, 4, 3)  # GUIDED disarmed, STANDBY


def _boot_and_streams(url: str) -> dict[str, object]:
    c = Client(url)
    r: dict[str, object] = {}
    try:
        hb = next(m for m in c.seen if m.get_type() == "HEARTBEAT")
        r["boot_hb"] = (hb.base_mode, hb.system_status)
        c.interval(32, 10)  # LOCAL_POSITION_NED: none until the EKF has a position
        c.interval(33, 10)
        early = c.collect(0.6)
        r["early_lpn"] = sum(m.get_type() == "LOCAL_POSITION_NED" for m in early)
        r["early_gpi"] = sum(m.get_type() == "GLOBAL_POSITION_INT" for m in early)
        c.wait("STATUSTEXT", lambda m: "using GPS" in m.text, timeout=10)
        r["home_once"] = c.wait("HOME_POSITION", timeout=2).altitude
        r["lpn_after"] = c.wait("LOCAL_POSITION_NED", timeout=2).z
        # REQUEST_DATA_STREAM POSITION group at 4 Hz, EXTRA1 (ATTITUDE) at 5 Hz
        c.m.mav.request_data_stream_send(1, 1, 10, 5, 1)
        got = c.collect(2.0)
        r["att_rate"] = sum(m.get_type() == "ATTITUDE" for m in got) / 2.0
        r["ess"] = sum(m.get_type() == "EXTENDED_SYS_STATE" for m in got)
        r["rangefinder_none"] = sum(m.get_type() == "DISTANCE_SENSOR" for m in got)
        c.interval(132, 5)
        ds = c.wait("DISTANCE_SENSOR", timeout=2)
        r["ds"] = (ds.id, ds.orientation, ds.min_distance, ds.max_distance, ds.type)
        r["ds_ground"] = ds.current_distance
    finally:
        c.close()
    return r


async def test_boot_heartbeat_and_streams_only_on_request() -> None:
    async with Simulator(firmware="ardupilot", tcp_base_port=0, boot_time=1.5, ekf_time=4.0) as sim:
        r = await run_client(_boot_and_streams, sim.vehicles[0].connection_string)
    assert r["boot_hb"] == (0x59, 1)  # BOOT, recorded
    assert r["early_lpn"] == 0
    assert r["early_gpi"] >= 4
    assert abs(r["home_once"] - 584000) <= 50  # home = the EKF altitude (within cm on SITL)
    assert abs(r["lpn_after"]) < 0.05  # type: ignore[arg-type]
    assert 4.0 <= r["att_rate"] <= 6.0  # type: ignore[operator]
    assert r["ess"] == 0  # EXTENDED_SYS_STATE is in no stream group
    assert r["rangefinder_none"] == 0
    assert r["ds"] == (0, 25, 20, 1000, 4)
    assert r["ds_ground"] == 0  # below min_distance on the ground


def _guided(url: str, sim_v) -> dict[str, object]:  # type: ignore[no-untyped-def]
    c = Client(url)
    r: dict[str, object] = {}
    try:
        c.interval(32, 20)
        ap_takeoff(c, 2.0)
        # one velocity-only setpoint (type_mask 3527): moves, then stops after GUID_TIMEOUT
        x0 = sim_v.position[1]
        c.m.mav.set_position_target_local_ned_send(
            0, 1, 1, 1, 3527, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0
        )
        t0 = time.monotonic()
        c.wait("LOCAL_POSITION_NED", lambda m: m.vx > 0.9, timeout=3)
        speeds = []
        while time.monotonic() - t0 < 6.0:
            m = c.wait("LOCAL_POSITION_NED", timeout=1)
            speeds.append((time.monotonic() - t0, m.vx))
        r["moving_at_2s"] = max(v for t, v in speeds if 1.5 < t < 2.8)
        r["stopped_at_6s"] = abs(speeds[-1][1])
        r["travel"] = sim_v.position[1] - x0
        r["heading_after_north"] = sim_v.heading_deg
        r["mode"] = sim_v.mode
        r["in_air"] = not sim_v.landed
        # east segment at 10 Hz with yaw ignored: yaw follows travel (WP_YAW_BEHAVIOR=2)
        for _ in range(30):
            c.local_ned(vy=1.0)
            time.sleep(0.1)
        r["heading_after_east"] = sim_v.heading_deg
        c.local_ned(vx=0.0, vy=0.0, vz=0.0)
        time.sleep(1.0)
        # BODY_NED forward while facing east moves east
        e0 = sim_v.position[0]
        for _ in range(20):
            c.local_ned(vx=1.0, frame=8)
            time.sleep(0.1)
        r["body_east"] = sim_v.position[0] - e0
        # position target with yaw 0, then DO_CHANGE_SPEED caps the speed
        assert c.command(178, 1, 2.0, -1) == 0
        e1, n1 = sim_v.position[0], sim_v.position[1]
        c.local_ned(x=n1 + 8.0, y=e1, z=-2.0, yaw=0.0)
        peak = 0.0
        t0 = time.monotonic()
        while time.monotonic() - t0 < 7.0:
            m = c.wait("LOCAL_POSITION_NED", timeout=1)
            peak = max(peak, math.hypot(m.vx, m.vy))
        r["peak_capped"] = peak
        r["heading_final"] = sim_v.heading_deg
        r["arrived"] = math.hypot(sim_v.position[1] - (n1 + 8.0), sim_v.position[0] - e1)
        # CONDITION_YAW 90 absolute
        assert c.command(115, 90, 45, 1, 0) == 0
        time.sleep(3.0)
        r["cond_yaw"] = sim_v.heading_deg
    finally:
        c.close()
    return r


async def test_guided_velocity_timeout_yaw_and_speed() -> None:
    async with Simulator(firmware="ardupilot", tcp_base_port=0, **FAST) as sim:
        v = sim.vehicles[0]
        r = await run_client(_guided, v.connection_string, v)
    assert r["moving_at_2s"] > 0.9  # type: ignore[operator]
    assert r["stopped_at_6s"] < 0.1  # type: ignore[operator]
    assert 2.5 < r["travel"] < 4.5  # type: ignore[operator]  # recorded: 3.04 m
    assert r["mode"] == "GUIDED" and r["in_air"]  # holds, no mode change
    assert r["heading_after_north"] < 5 or r["heading_after_north"] > 355  # type: ignore[operator]
    assert abs(r["heading_after_east"] - 90) < 5  # type: ignore[operator]
    assert r["body_east"] > 1.2  # type: ignore[operator]
    assert 1.7 < r["peak_capped"] < 2.15  # type: ignore[operator]  # recorded 2.03
    assert r["arrived"] < 0.3  # type: ignore[operator]
    assert r["heading_final"] < 3 or r["heading_final"] > 357  # type: ignore[operator]
    assert abs(r["cond_yaw"] - 90) < 3  # type: ignore[operator]


def _rtl_and_disarm_delay(url: str, sim_v) -> dict[str, object]:  # type: ignore[no-untyped-def]
    c = Client(url)
    r: dict[str, object] = {}
    try:
        # DISARM_DELAY: armed idle on the ground disarms by itself
        c.m.mav.param_set_send(1, 1, b"DISARM_DELAY", 2, 2)
        c.wait("PARAM_VALUE", lambda m: m.param_id == "DISARM_DELAY", 2)
        c.interval(245, 5)
        assert c.set_mode_ap(4) == 0
        c.arm()
        t0 = time.monotonic()
        c.wait("HEARTBEAT", lambda m: not m.base_mode & 0x80, timeout=6)
        r["disarm_delay"] = time.monotonic() - t0
        # RTL from 6 m north: climbs to RTL_ALT, returns, lands, disarms
        for name, value in ((b"RTL_ALT", 500), (b"RTL_LOIT_TIME", 0), (b"DISARM_DELAY", 10)):
            c.m.mav.param_set_send(1, 1, name, value, 6)
            c.wait("PARAM_VALUE", lambda m, n=name: m.param_id == n.decode(), 2)
        ap_takeoff(c, 2.0)
        c.local_ned(x=6.0, y=0.0, z=-2.0)
        sim_v_wait = time.monotonic()
        while sim_v.position[1] < 5.8 and time.monotonic() - sim_v_wait < 10:
            time.sleep(0.1)
        assert c.command(20) == 0
        top = 0.0
        states = set()
        t0 = time.monotonic()
        while sim_v.armed and time.monotonic() - t0 < 30:
            top = max(top, sim_v.altitude)
            m = c.recv(0.1)
            if m is not None and m.get_type() == "EXTENDED_SYS_STATE":
                states.add(m.landed_state)
        r["top"] = top
        r["end"] = sim_v.position
        r["armed"] = sim_v.armed
        r["states"] = states
        r["mode"] = sim_v.mode
    finally:
        c.close()
    return r


async def test_disarm_delay_and_rtl() -> None:
    async with Simulator(
        firmware="ardupilot", tcp_base_port=0, param_overrides=FAST_LAND, **FAST
    ) as sim:
        v = sim.vehicles[0]
        r = await run_client(_rtl_and_disarm_delay, v.connection_string, v)
    assert 1.5 < r["disarm_delay"] < 3.5  # type: ignore[operator]
    assert 4.8 < r["top"] < 5.3  # type: ignore[operator]  # RTL_ALT 500 cm
    end = r["end"]
    assert math.hypot(end[0], end[1]) < 0.5 and end[2] < 0.05  # type: ignore[index]
    assert not r["armed"]
    assert 4 in r["states"]  # type: ignore[operator]  # LANDING during the final descent
    assert r["mode"] == "RTL"


def _global_frames(url: str, sim_v) -> dict[str, object]:  # type: ignore[no-untyped-def]
    c = Client(url)
    r: dict[str, object] = {}
    try:
        c.interval(33, 10)
        ap_takeoff(c, 3.0)
        lat, lon, _amsl = sim_v.home
        # GLOBAL_RELATIVE_ALT_INT: 5 m north, 4 m above home
        dlat = 5.0 / 111320.0
        c.global_target(lat + dlat, lon, 4.0, 6)
        gpi = c.wait("GLOBAL_POSITION_INT", lambda m: abs(m.relative_alt - 4000) < 50, 12)
        r["rel"] = gpi.relative_alt
        time.sleep(2.0)
        r["north"] = sim_v.position[1]
        # terrain frame: 5 m above the terrain (flat) -> 5 m, not into the ground
        c.global_target(lat + dlat, lon, 5.0, 11)
        gpi = c.wait("GLOBAL_POSITION_INT", lambda m: abs(m.relative_alt - 5000) < 50, 12)
        r["terrain_rel"] = gpi.relative_alt
    finally:
        c.close()
    return r


async def test_global_relative_and_terrain_frames() -> None:
    async with Simulator(firmware="ardupilot", tcp_base_port=0, **FAST) as sim:
        v = sim.vehicles[0]
        r = await run_client(_global_frames, v.connection_string, v)
    assert abs(r["rel"] - 4000) < 50  # type: ignore[operator]
    assert abs(r["north"] - 5.0) < 0.3  # type: ignore[operator]
    assert abs(r["terrain_rel"] - 5000) < 50  # type: ignore[operator]
