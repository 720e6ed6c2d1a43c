"""ArduCopter personality: acceptance rules, GUIDED behaviours, RTL, auto-disarm.

Expected values cite ardupilot-copter-4.7-sitl/observations.md (the recording). Run on
the sans-I/O harness (the simulated clock, the vehicle's own MAVLink encoding, no
sockets); the TCP link itself is flown in test_ardupilot_mavutil.py.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav
from simharness import VEL_ONLY, Harness

# fast landing for tests: LAND_SPEED 50 cm/s is the recorded default
FAST_LAND = {"LAND_SPEED": 150}
DLAT_5M = 5.0 / 111320.0


def test_refusal_rules_and_command_results() -> None:
    h = Harness("ardupilot", ekf_time=2.5)
    h.wait("HEARTBEAT", lambda m: m.system_status == 3, timeout=3)  # boot done
    # pre-arm refusal while the EKF has no position (GUIDED)
    assert h.cmd(176, 1, 4) == 0
    assert h.cmd(400, 1) == 4  # FAILED
    assert h.find("STATUSTEXT", lambda m: m.text.startswith("Arm:")).text == (
        "Arm: Need Position Estimate"
    )
    # takeoff while disarmed, in GUIDED and in STABILIZE; armed in STABILIZE
    assert h.cmd(22, 0, 0, 0, 0, 0, 0, 3) == 4
    assert h.cmd(176, 1, 0) == 0
    assert h.cmd(22, 0, 0, 0, 0, 0, 0, 3) == 4
    h.arm()  # STABILIZE arms once ready
    assert h.cmd(22, 0, 0, 0, 0, 0, 0, 3) == 4
    # unknown command, with and without confirmation: UNSUPPORTED, confirmation ignored
    assert (h.cmd(31999), h.cmd(31999, confirmation=1), h.cmd_int(31999)) == (3, 3, 3)
    assert h.cmd(176, 1, 99) == 4
    assert h.find("STATUSTEXT", lambda m: "No such" in m.text).text == "No such mode 99"
    # the SET_MODE message is answered with a COMMAND_ACK for command 11
    n = len(h.out)
    h.send(mav.MAVLink_set_mode_message(1, 1, 2))  # ALT_HOLD (GUIDED needs a position)
    (ack,) = [m for m in h.out[n:] if m.get_type() == "COMMAND_ACK" and m.command == 11]
    assert ack.result == 0
    assert h.cmd(400, 0) == 0 and h.cmd(400, 0) == 0  # disarm, and again
    assert h.cmd(176, 1, 4) == 0
    # AUTOPILOT_VERSION on REQUEST_MESSAGE: ACK first, then the message
    n = len(h.out)
    assert h.cmd(512, 148) == 0
    order = [
        m.get_type() for m in h.out[n:] if m.get_type() in ("COMMAND_ACK", "AUTOPILOT_VERSION")
    ]
    assert order == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    av = h.out[-1]
    assert av.capabilities == 0xFBEF  # no PARAM_ENCODE_* bit, as recorded
    assert av.flight_sw_version == 0x04070000
    # GET_MESSAGE_INTERVAL
    h.interval(30, 10)
    n = len(h.out)
    assert h.cmd(510, 30) == 0
    (mi,) = [m for m in h.out[n:] if m.get_type() == "MESSAGE_INTERVAL"]
    assert (mi.message_id, mi.interval_us) == (30, 100000)
    hb = h.wait("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status) == (
        2, 3, 0x59, 4, 3,
    )  # fmt: skip  # GUIDED disarmed, STANDBY


def test_boot_heartbeat_and_streams_only_on_request() -> None:
    h = Harness("ardupilot", boot_time=1.5, ekf_time=4.0)
    hb = h.wait("HEARTBEAT")
    assert (hb.base_mode, hb.system_status) == (0x59, 1)  # BOOT, recorded
    h.interval(32, 10)  # LOCAL_POSITION_NED: none until the EKF has a position
    h.interval(33, 10)
    early = h.collect(0.6)
    assert not [m for m in early if m.get_type() == "LOCAL_POSITION_NED"]
    assert len([m for m in early if m.get_type() == "GLOBAL_POSITION_INT"]) >= 4
    h.wait("STATUSTEXT", lambda m: "using GPS" in m.text, timeout=10)
    home = h.wait("HOME_POSITION", timeout=2)
    assert abs(home.altitude - 584000) <= 50  # home = the EKF altitude (within cm on SITL)
    assert abs(h.wait("LOCAL_POSITION_NED", timeout=2).z) < 0.05
    # REQUEST_DATA_STREAM: the POSITION group (10) at 5 Hz
    h.send(mav.MAVLink_request_data_stream_message(1, 1, 10, 5, 1))
    got = h.collect(2.0)
    assert 4.0 <= len([m for m in got if m.get_type() == "ATTITUDE"]) / 2.0 <= 6.0
    assert not [m for m in got if m.get_type() == "EXTENDED_SYS_STATE"]  # in no group
    assert not [m for m in got if m.get_type() == "DISTANCE_SENSOR"]
    h.interval(132, 5)
    ds = h.wait("DISTANCE_SENSOR", timeout=2)
    assert (ds.id, ds.orientation, ds.min_distance, ds.max_distance, ds.type) == (
        0,
        25,
        20,
        1000,
        4,
    )
    assert ds.current_distance == 0  # below min_distance on the ground


def _heading_near(deg: float, want: float, tol: float) -> bool:
    return abs((deg - want + 180.0) % 360.0 - 180.0) < tol


def test_guided_velocity_timeout_yaw_and_speed() -> None:
    h = Harness("ardupilot")
    v = h.v
    h.interval(32, 20)
    h.ap_takeoff(2.0)
    # one velocity-only setpoint: moves, then stops after GUID_TIMEOUT
    x0 = v.position[1]
    h.local(VEL_ONLY, 1, vx=1.0)
    t0 = h.t
    h.wait("LOCAL_POSITION_NED", lambda m: m.vx > 0.9, timeout=3)
    speeds = [(m._t - t0, m.vx) for m in h.collect(6.0 - (h.t - t0), "LOCAL_POSITION_NED")]
    assert max(vx for t, vx in speeds if 1.5 < t < 2.8) > 0.9
    assert abs(speeds[-1][1]) < 0.1
    assert 2.5 < v.position[1] - x0 < 4.5  # recorded: 3.04 m
    assert _heading_near(v.heading_deg, 0.0, 5.0)
    assert v.mode == "GUIDED" and not v.landed  # holds, no mode change
    # east at 10 Hz with yaw ignored: yaw follows travel (WP_YAW_BEHAVIOR=2)
    east = h.stream(0.1, lambda: h.local_ned(vy=1.0))
    h.run(3.0)
    h.stop_stream(east)
    assert _heading_near(v.heading_deg, 90.0, 5.0)
    h.local_ned(vx=0.0, vy=0.0, vz=0.0)
    h.run(1.0)
    # BODY_NED forward while facing east moves east
    e0 = v.position[0]
    forward = h.stream(0.1, lambda: h.local_ned(vx=1.0, frame=8))
    h.run(2.0)
    h.stop_stream(forward)
    assert v.position[0] - e0 > 1.2
    # position target with yaw 0, then DO_CHANGE_SPEED caps the speed
    assert h.cmd(178, 1, 2.0, -1) == 0
    e1, n1 = v.position[0], v.position[1]
    h.local_ned(x=n1 + 8.0, y=e1, z=-2.0, yaw=0.0)
    peak = max(math.hypot(m.vx, m.vy) for m in h.collect(7.0, "LOCAL_POSITION_NED"))
    assert 1.7 < peak < 2.15  # recorded 2.03
    assert math.hypot(v.position[1] - (n1 + 8.0), v.position[0] - e1) < 0.3
    assert _heading_near(v.heading_deg, 0.0, 3.0)
    # CONDITION_YAW 90 absolute
    assert h.cmd(115, 90, 45, 1, 0) == 0
    h.run(3.0)
    assert _heading_near(v.heading_deg, 90.0, 3.0)


def test_disarm_delay_and_rtl() -> None:
    h = Harness("ardupilot", param_overrides=FAST_LAND)
    v = h.v
    h.run(1.2)
    # DISARM_DELAY: armed idle on the ground disarms by itself
    h.param_set("DISARM_DELAY", 2, 2)
    h.interval(245, 5)
    assert h.cmd(176, 1, 4) == 0
    h.arm()
    t0 = h.t
    h.wait("HEARTBEAT", lambda m: not m.base_mode & 0x80, timeout=6)
    assert 1.5 < h.t - t0 < 3.5
    # RTL from 6 m north: climbs to RTL_ALT, returns, lands, disarms
    for name, value in (("RTL_ALT", 500), ("RTL_LOIT_TIME", 0), ("DISARM_DELAY", 10)):
        h.param_set(name, value, 6)
    h.ap_takeoff(2.0)
    h.local_ned(x=6.0, y=0.0, z=-2.0)
    h.run(10.0, until=lambda v: v.position[1] >= 5.8)
    assert h.cmd(20) == 0
    n = len(h.out)
    top = 0.0
    t0 = h.t
    while v.armed and h.t - t0 < 30:
        h.run(0.1)
        top = max(top, v.altitude)
    states = {m.landed_state for m in h.out[n:] if m.get_type() == "EXTENDED_SYS_STATE"}
    assert 4.8 < top < 5.3  # RTL_ALT 500 cm
    x, y, z = v.position
    assert math.hypot(x, y) < 0.5 and z < 0.05
    assert not v.armed
    assert 4 in states  # LANDING during the final descent
    assert v.mode == "RTL"


def test_global_relative_and_terrain_frames() -> None:
    h = Harness("ardupilot")
    h.run(1.2)
    h.interval(33, 10)
    h.ap_takeoff(3.0)
    lat, lon, _amsl = h.v.home
    # GLOBAL_RELATIVE_ALT_INT: 5 m north, 4 m above home
    h.global_target(lat + DLAT_5M, lon, 4.0, 6)
    gpi = h.wait("GLOBAL_POSITION_INT", lambda m: abs(m.relative_alt - 4000) < 50, 12)
    assert abs(gpi.relative_alt - 4000) < 50
    h.run(2.0)
    assert abs(h.v.position[1] - 5.0) < 0.3
    # terrain frame: 5 m above the terrain (flat) -> 5 m, not into the ground
    h.global_target(lat + DLAT_5M, lon, 5.0, 11)
    gpi = h.wait("GLOBAL_POSITION_INT", lambda m: abs(m.relative_alt - 5000) < 50, 12)
    assert abs(gpi.relative_alt - 5000) < 50
