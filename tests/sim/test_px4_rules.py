"""PX4 personality: default streams, arming/OFFBOARD rules, failsafe, takeoff/land, RTL.

Expected values cite px4-sih-1.16/observations.md (the recording). Run on the sans-I/O
harness (the simulated clock, the vehicle's own MAVLink encoding, no sockets); the UDP
link itself is flown in test_mavsdk_px4.py and the transport suites.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav
from simharness import Harness

from nectar_async.sim import Simulator

ARM_TEXT_CHUNKS = ("Arming denied: Resolve system health failures firs", "t\t")
NAN7 = (math.nan,) * 7


def _types(msgs: list[object]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for m in msgs:
        t = m.get_type()  # type: ignore[attr-defined]
        counts[t] = counts.get(t, 0) + 1
    return counts


def _hover_stream(h: Harness, **sp: float) -> int:
    """A LOCAL_NED setpoint at 20 Hz, as an offboard client streams it."""
    return h.stream(0.05, lambda: h.local_ned(**sp))


def test_default_streams_and_refusals() -> None:
    h = Harness("px4", ekf_time=2.5)
    v = h.v
    hb = h.wait("HEARTBEAT", timeout=2)
    assert (hb.custom_mode, hb.base_mode, hb.system_status) == (0x03040000, 0x1D, 0)
    assert h.cmd(400, 1) == 1  # TEMPORARILY_REJECTED before ready
    chunks = [m for m in h.out if m.get_type() == "STATUSTEXT" and m.id != 0]
    assert tuple(m.text for m in sorted(chunks, key=lambda m: m.chunk_seq))[:2] == ARM_TEXT_CHUNKS
    counts = _types(h.collect(1.0))
    assert 80 <= counts["ATTITUDE"] <= 110
    assert 40 <= counts["GLOBAL_POSITION_INT"] <= 55
    assert 3 <= counts["EXTENDED_SYS_STATE"] <= 7  # streamed by default
    assert 8 <= counts["DISTANCE_SENSOR"] <= 12
    assert "POSITION_TARGET_LOCAL_NED" not in counts
    # OFFBOARD while disarmed with no setpoint at all: ACCEPTED, base_mode 0x01, UNINIT
    assert h.cmd(176, 1, 6) == 0
    hb = h.wait("HEARTBEAT", lambda m: m.custom_mode == 0x00060000, timeout=3)
    assert (hb.base_mode, hb.system_status) == (0x01, 0)
    h.run(1.5)  # ready by now
    assert h.cmd(400, 1) == 1  # OFFBOARD without a stream
    assert h.cmd(512, 9999) == 2  # DENIED
    assert (h.cmd(31999), h.cmd(31999, confirmation=1), h.cmd_int(31999)) == (3, 3, 3)
    assert h.cmd(512, 148) == 0
    assert h.find("AUTOPILOT_VERSION", lambda m: True).capabilities == 0xE8FF
    nan = math.nan
    assert h.cmd(187, 0.5, nan, nan, nan, nan, nan, 0) == 0
    assert h.cmd(183, 9, 1900) == 0
    assert h.cmd(211, 1, 1) == 0
    assert v.actuators == {1: 0.5} and v.servos == {9: 1900} and v.grippers == {1: 1}
    # NAV_TAKEOFF while disarmed: ACCEPTED, mode AUTO.TAKEOFF, stays on the ground
    assert h.cmd(22, *NAN7) == 0
    h.wait("HEARTBEAT", lambda m: m.custom_mode == 0x02040000, timeout=3)
    assert h.cmd(21, *NAN7) == 0
    assert h.cmd(400, 1) == 1  # in AUTO.LAND on the ground
    assert h.cmd(176, 1, 4, 3) == 0
    hb = h.wait("HEARTBEAT", lambda m: m.custom_mode == 0x03040000, timeout=3)
    assert (hb.base_mode, hb.system_status) == (0x1D, 3)
    assert h.cmd(176, 1, 3) == 0  # POSCTL disarmed
    hb = h.wait("HEARTBEAT", lambda m: m.custom_mode == 0x00030000, timeout=3)
    assert (hb.base_mode, hb.system_status) == (0x51, 0)
    # interval -1 disables a stream; GET_MESSAGE_INTERVAL then reports -1 (MAVLink:
    # "-1: the stream is disabled"; no recording covers this case)
    assert h.cmd(511, 245, -1) == 0
    assert h.cmd(510, 245) == 0
    assert h.find("MESSAGE_INTERVAL", lambda m: m.message_id == 245).interval_us == -1
    h.collect(0.3)
    assert h.collect(0.6, "EXTENDED_SYS_STATE") == []


def test_offboard_loss_failsafe_lands() -> None:
    h = Harness("px4")
    v = h.v
    h.run(1.2)
    assert h.cmd(176, 1, 6) == 0
    pump = _hover_stream(h, x=0.0, y=0.0, z=-3.0, yaw=0.0)
    hb = h.wait("HEARTBEAT", lambda m: m.base_mode == 0x11, timeout=3)
    assert (hb.base_mode, hb.system_status) == (0x11, 3)  # OFFBOARD with a stream, STANDBY
    h.arm()
    # judged by the estimate, which PX4 holds at the setpoint: the truth is off it by the
    # in-flight estimate error (recorded up to 0.9 m, altitude-in-flight.md)
    h.run(15.0, until=lambda v: v.estimate[2] >= 2.8)
    assert v.estimate[2] > 2.8
    assert h.find("EXTENDED_SYS_STATE", lambda m: m.landed_state == 3) is None  # no TAKEOFF
    h.stop_stream(pump)
    t_stop = h.t
    h._read = len(h.out)
    txt = h.wait("STATUSTEXT", lambda m: m.text.startswith("Failsafe activated"), timeout=3)
    assert 0.9 < h.t - t_stop < 1.6  # COM_OF_LOSS_T 1.0
    assert txt.text == "Failsafe activated\t"
    hb = h.wait("HEARTBEAT", lambda m: m.system_status == 5, timeout=3)
    assert (hb.custom_mode, hb.base_mode) == (0x00030000, 0xD1)  # shown as POSCTL, CRITICAL
    h.run(1.5)
    # the recorded 0.72-0.84 m/s is PX4's own (EKF) velocity; the truth differs by the
    # velocity-estimate error. x/y: PX4 holds its estimate within about +-0.6 m
    assert 0.55 < -v.ap.body.est_vel[2] < 0.85  # MPC_LAND_SPEED 0.7
    assert math.hypot(v.estimate[0], v.estimate[1]) < 1.0
    h.wait("STATUSTEXT", lambda m: m.text.startswith("Disarmed by landing"), timeout=20)
    hb = h.wait("HEARTBEAT", lambda m: not m.base_mode & 0x80, timeout=3)
    # back to OFFBOARD (the mode before arming), UNINIT
    assert (hb.custom_mode, hb.system_status) == (0x00060000, 0)
    assert not v.armed and v.landed


def test_takeoff_land_and_offboard_switch_in_air() -> None:
    h = Harness("px4")
    v = h.v
    h.run(1.2)
    h.arm()
    assert h.cmd(22, *NAN7) == 0
    h.run(0.1)
    assert h.find("STATUSTEXT", lambda m: "default takeoff" in m.text) is not None
    states = []
    for want in (3, 2):
        m = h.wait("EXTENDED_SYS_STATE", lambda m, w=want: m.landed_state == w, 20)
        states.append(m.landed_state)
    h.wait("HEARTBEAT", lambda m: m.custom_mode == 0x03040000, timeout=5)
    # MIS_TAKEOFF_ALT 2.5, reached by the estimate (the truth is off it by the recorded
    # +-0.4 m vertical estimate hold)
    assert 2.3 < v.estimate[2] < 2.6
    # OFFBOARD in the air without a recent setpoint: refused
    n = len(h.out)
    assert h.cmd(176, 1, 6) == 1
    h.run(0.1)
    assert [m for m in h.out[n:] if m.get_type() == "STATUSTEXT" and "Offboard" in m.text]
    assert h.cmd(176, 1, 3) == 1  # POSCTL in the air (no RC)
    # one setpoint, then the switch at once: accepted
    h.local_ned(x=v.position[1], y=v.position[0], z=-v.altitude, yaw=0.0)
    assert h.cmd(176, 1, 6) == 0
    assert h.cmd(21, *NAN7) == 0  # NAV_LAND before the failsafe
    states.append(h.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 4, 3).landed_state)
    states.append(h.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 1, 20).landed_state)
    t_land = h.t
    h.wait("STATUSTEXT", lambda m: m.text.startswith("Disarmed by landing"), timeout=5)
    assert 1.7 < h.t - t_land < 2.6  # COM_DISARM_LAND 2 s
    assert states == [3, 2, 4, 1]
    hb = h.wait("HEARTBEAT", lambda m: not m.base_mode & 0x80, timeout=3)
    assert (hb.custom_mode, hb.system_status) == (0x03040000, 3)  # AUTO.LOITER, STANDBY


def test_rtl_return_alt_and_land() -> None:
    h = Harness("px4", param_overrides={"MPC_LAND_SPEED": 1.5})
    v = h.v
    h.run(1.2)
    h.param_set("RTL_RETURN_ALT", 6.0, mav.MAV_PARAM_TYPE_REAL32)
    assert h.cmd(176, 1, 6) == 0
    pump = _hover_stream(h, x=8.0, y=0.0, z=-3.0, yaw=0.0)
    h.arm()
    h.run(20.0, until=lambda v: v.position[1] >= 7.7)
    assert h.cmd(20) == 0
    h.stop_stream(pump)
    top = 0.0
    t0 = h.t
    while v.armed and h.t - t0 < 40:
        h.run(0.1)
        top = max(top, v.estimate[2])  # PX4 climbs its estimate to RTL_RETURN_ALT
    assert 5.7 < top < 6.4
    x, y, z = v.position
    assert math.hypot(x, y) < 1.2 and z < 0.05
    assert not v.armed
    texts = [m.text for m in h.msgs("STATUSTEXT")]
    assert "Returning to launch\t" in texts
    assert "RTL: land at destination\t" in texts


def test_do_reposition_speed_and_command_int_position() -> None:
    """DO_REPOSITION: param1 is the speed (applied even when param2 is NaN, as
    MAVSDK leaves unused params), -1 keeps it; COMMAND_INT carries degE7."""
    h = Harness("px4")
    h.px4_airborne()
    nan = math.nan
    assert h.cmd(192, 3.0, nan, nan, nan, nan, nan, nan) == 0
    assert h.ap.speed_override == 3.0
    assert h.ap.reposition is not None
    assert h.cmd(192, -1.0, 1, nan, nan, nan, nan, nan) == 0
    assert h.ap.speed_override == 3.0  # -1: speed unchanged
    lat, lon, _ = h.ap.home_geo
    target_lat = lat + 10.0 / 111_320.0  # ~10 m north
    amsl = h.ap.plane.amsl + 4.0
    h.send(
        mav.MAVLink_command_int_message(
            1, 1, 5, 192, 0, 0, -1.0, 0, 0, nan, round(target_lat * 1e7), round(lon * 1e7), amsl
        )
    )
    e, n, u = h.ap.reposition
    assert abs(n - h.ap.home_local[1] - 10.0) < 0.05 and abs(e - h.ap.home_local[0]) < 0.05
    assert abs(u - 4.0) < 1e-6


def test_a_takeoff_before_the_auto_disarm_cancels_it() -> None:
    """PX4 disarms COM_DISARM_LAND after "Landing detected" only while still landed."""
    h = Harness("px4")
    h.px4_airborne()
    h.run(2.0)
    assert h.cmd(21) == 0  # NAV_LAND
    h.run(30.0, until=lambda v: v.landed and v.ap.landed_detected)
    assert h.v.armed
    assert h.cmd(22, *([float("nan")] * 7)) == 0  # take off again at once
    h.run(6.0)
    assert h.v.armed and not h.v.landed


def test_describe_says_where_each_vehicle_sends() -> None:
    """A PX4 with no remote port answers whoever talks first: the line says so (it
    printed "127.0.0.1:None")."""
    waits = Simulator(firmware="px4", udp_local_base_port=0, udp_remote_base_port=None)
    (line,) = waits.describe()
    assert "None" not in line and "whoever sends to it first" in line
    remote = Simulator(firmware="px4", udp_local_base_port=0, udp_remote_base_port=14999)
    assert "to 127.0.0.1:14999" in remote.describe()[0]
