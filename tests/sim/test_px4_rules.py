"""PX4 personality: default streams, arming/OFFBOARD rules, failsafe, takeoff/land, RTL.

Expected values cite px4-sih-1.16/observations.md (the recording).
"""

from __future__ import annotations

import math
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from simharness import Harness
from simhelpers import FAST, Client, free_udp_port, run_client

from nectar_async.sim import Simulator

ARM_TEXT_CHUNKS = ("Arming denied: Resolve system health failures firs", "t\t")


def px4_sim(**kw: object) -> tuple[Simulator, str]:
    port = free_udp_port()
    opts = {**FAST, **kw}
    sim = Simulator(firmware="px4", udp_local_base_port=0, udp_remote_base_port=port, **opts)
    return sim, f"udpin:127.0.0.1:{port}"


class Pump:
    """Streams a LOCAL_NED setpoint at 20 Hz from a thread until stopped."""

    def __init__(self, c: Client, **sp: float) -> None:
        self.c, self.sp = c, sp
        self.stop_evt = threading.Event()
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self) -> None:
        while not self.stop_evt.is_set():
            self.c.local_ned(**self.sp)
            time.sleep(0.05)

    def stop(self) -> None:
        self.stop_evt.set()
        self.t.join(2)


def _defaults_and_refusals(url: str) -> dict[str, object]:
    c = Client(url)
    r: dict[str, object] = {}
    try:
        hb = c.wait("HEARTBEAT", timeout=2)
        r["hb_boot"] = (hb.custom_mode, hb.base_mode, hb.system_status)
        r["arm_early"] = c.command(400, 1)
        c.collect(0.2)
        chunks = [m for m in c.seen if m.get_type() == "STATUSTEXT" and m.id != 0]
        r["arm_chunks"] = tuple(m.text for m in sorted(chunks, key=lambda m: m.chunk_seq))[:2]
        got = c.collect(1.0)
        counts: dict[str, int] = {}
        for m in got:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        r["counts"] = counts
        # OFFBOARD while disarmed with no setpoint at all: ACCEPTED, base_mode 0x01, UNINIT
        r["offboard_disarmed"] = c.set_mode_px4(6)
        hb = c.wait("HEARTBEAT", lambda m: m.custom_mode == 0x00060000, timeout=3)
        r["hb_offboard"] = (hb.base_mode, hb.system_status)
        time.sleep(1.5)  # ready by now
        r["arm_offboard_nostream"] = c.command(400, 1)
        r["req_9999"] = c.command(512, 9999)
        r["unknown"] = (c.command(31999), c.command(31999, confirmation=1), c.command_int(31999))
        c.m.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
        r["caps"] = c.wait("AUTOPILOT_VERSION", timeout=2).capabilities
        r["actuator"] = c.command(187, 0.5, math.nan, math.nan, math.nan, math.nan, math.nan, 0)
        r["servo"] = c.command(183, 9, 1900)
        r["gripper"] = c.command(211, 1, 1)
        # NAV_TAKEOFF while disarmed: ACCEPTED, mode AUTO.TAKEOFF, stays on the ground
        r["takeoff_disarmed"] = c.command(22, *([math.nan] * 7))
        hb = c.wait("HEARTBEAT", lambda m: m.custom_mode == 0x02040000, timeout=3)
        r["land_disarmed"] = c.command(21, *([math.nan] * 7))
        r["arm_in_land_on_ground"] = c.command(400, 1)
        assert c.set_mode_px4(4, 3) == 0
        hb = c.wait("HEARTBEAT", lambda m: m.custom_mode == 0x03040000, timeout=3)
        r["hb_loiter_ready"] = (hb.base_mode, hb.system_status)
        r["posctl_disarmed"] = c.set_mode_px4(3)
        hb = c.wait("HEARTBEAT", lambda m: m.custom_mode == 0x00030000, timeout=3)
        r["hb_posctl"] = (hb.base_mode, hb.system_status)
        # interval -1 disables a stream; GET_MESSAGE_INTERVAL then reports -1 (MAVLink:
        # "-1: the stream is disabled"; no recording covers this case)
        assert c.command(511, 245, -1) == 0
        c.m.mav.command_long_send(1, 1, 510, 0, 245, 0, 0, 0, 0, 0, 0)
        r["mi_disabled"] = c.wait("MESSAGE_INTERVAL", lambda m: m.message_id == 245, 2).interval_us
        c.collect(0.3)
        r["ess_after_disable"] = len(c.collect(0.6, "EXTENDED_SYS_STATE"))
    finally:
        c.close()
    return r


@pytest.mark.flight
async def test_default_streams_and_refusals() -> None:
    sim, url = px4_sim(ekf_time=2.5)
    async with sim:
        v = sim.vehicles[0]
        r = await run_client(_defaults_and_refusals, url)
    assert r["hb_boot"] == (0x03040000, 0x1D, 0)  # AUTO.LOITER, UNINIT before ready
    assert r["arm_early"] == 1  # TEMPORARILY_REJECTED
    assert r["arm_chunks"] == ARM_TEXT_CHUNKS
    counts = r["counts"]
    assert 80 <= counts["ATTITUDE"] <= 110  # type: ignore[index]
    assert 40 <= counts["GLOBAL_POSITION_INT"] <= 55  # type: ignore[index]
    assert 3 <= counts["EXTENDED_SYS_STATE"] <= 7  # type: ignore[index]  # streamed by default
    assert 8 <= counts["DISTANCE_SENSOR"] <= 12  # type: ignore[index]
    assert "POSITION_TARGET_LOCAL_NED" not in counts  # type: ignore[operator]
    assert r["offboard_disarmed"] == 0
    assert r["hb_offboard"] == (0x01, 0)
    assert r["arm_offboard_nostream"] == 1
    assert r["req_9999"] == 2  # DENIED
    assert r["unknown"] == (3, 3, 3)
    assert r["caps"] == 0xE8FF
    assert r["actuator"] == 0 and r["servo"] == 0 and r["gripper"] == 0
    assert v.actuators == {1: 0.5} and v.servos == {9: 1900} and v.grippers == {1: 1}
    assert r["takeoff_disarmed"] == 0 and r["land_disarmed"] == 0
    assert r["arm_in_land_on_ground"] == 1
    assert r["hb_loiter_ready"] == (0x1D, 3)
    assert r["posctl_disarmed"] == 0 and r["hb_posctl"] == (0x51, 0)
    assert r["mi_disabled"] == -1
    assert r["ess_after_disable"] == 0


def _offboard_loss(url: str, v) -> dict[str, object]:  # type: ignore[no-untyped-def]
    c = Client(url)
    r: dict[str, object] = {}
    try:
        assert c.set_mode_px4(6) == 0
        pump = Pump(c, x=0.0, y=0.0, z=-3.0, yaw=0.0)
        hb = c.wait("HEARTBEAT", lambda m: m.base_mode == 0x11, timeout=3)
        r["hb_stream"] = (hb.base_mode, hb.system_status)
        c.arm()
        t0 = time.monotonic()
        # judged by the estimate, which PX4 holds at the setpoint: the truth is off it by the
        # in-flight estimate error (recorded up to 0.9 m, altitude-in-flight.md)
        while v.estimate[2] < 2.8 and time.monotonic() - t0 < 15:
            time.sleep(0.1)
        r["alt"] = v.estimate[2]
        r["skipped_takeoff_state"] = c.find_seen(
            "EXTENDED_SYS_STATE", lambda m: m.landed_state == 3
        )
        pump.stop()
        t_stop = time.monotonic()
        txt = c.wait("STATUSTEXT", lambda m: m.text.startswith("Failsafe activated"), timeout=3)
        r["failsafe_after"] = time.monotonic() - t_stop
        r["failsafe_text"] = txt.text
        hb = c.wait("HEARTBEAT", lambda m: m.system_status == 5, timeout=3)
        r["hb_failsafe"] = (hb.custom_mode, hb.base_mode)
        time.sleep(1.5)
        # the recorded 0.72-0.84 m/s is PX4's own (EKF) velocity; the truth differs by the
        # velocity-estimate error. x/y: PX4 holds its estimate within about ±0.6 m
        r["descent_rate"] = -v.ap.body.est_vel[2]
        r["xy_drift"] = math.hypot(v.estimate[0], v.estimate[1])
        c.wait("STATUSTEXT", lambda m: m.text.startswith("Disarmed by landing"), timeout=20)
        hb = c.wait("HEARTBEAT", lambda m: not m.base_mode & 0x80, timeout=3)
        r["hb_after"] = (hb.custom_mode, hb.system_status)
    finally:
        c.close()
    return r


@pytest.mark.flight
async def test_offboard_loss_failsafe_lands() -> None:
    sim, url = px4_sim()
    async with sim:
        v = sim.vehicles[0]
        r = await run_client(_offboard_loss, url, v)
    assert r["hb_stream"] == (0x11, 3)  # OFFBOARD with a stream, STANDBY
    assert r["alt"] > 2.8  # type: ignore[operator]
    assert r["skipped_takeoff_state"] is None  # offboard takeoff skips TAKEOFF
    assert 0.9 < r["failsafe_after"] < 1.6  # type: ignore[operator]  # COM_OF_LOSS_T 1.0
    assert r["failsafe_text"] == "Failsafe activated\t"
    assert r["hb_failsafe"] == (0x00030000, 0xD1)  # shown as POSCTL, CRITICAL
    assert 0.55 < r["descent_rate"] < 0.85  # type: ignore[operator]  # MPC_LAND_SPEED 0.7
    assert r["xy_drift"] < 1.0  # type: ignore[operator]
    assert r["hb_after"] == (0x00060000, 0)  # back to OFFBOARD (mode before arming), UNINIT
    assert not v.armed and v.landed


def _takeoff_land_offboard_in_air(url: str, v) -> dict[str, object]:  # type: ignore[no-untyped-def]
    c = Client(url)
    r: dict[str, object] = {}
    try:
        c.arm()
        assert c.command(22, *([math.nan] * 7)) == 0
        c.collect(0.1)
        r["default_alt_text"] = c.find_seen("STATUSTEXT", lambda m: "default takeoff" in m.text)
        states = []
        for want in (3, 2):
            m = c.wait("EXTENDED_SYS_STATE", lambda m, w=want: m.landed_state == w, 20)
            states.append(m.landed_state)
        c.wait("HEARTBEAT", lambda m: m.custom_mode == 0x03040000, timeout=5)
        r["alt"] = v.altitude
        # OFFBOARD in the air without a recent setpoint: refused
        r["offboard_nosp"] = c.set_mode_px4(6)
        c.collect(0.1)
        r["offboard_text"] = c.find_seen("STATUSTEXT", lambda m: "Offboard" in m.text)
        r["posctl_air"] = c.set_mode_px4(3)
        # one setpoint, then the switch at once: accepted
        c.local_ned(x=v.position[1], y=v.position[0], z=-v.altitude, yaw=0.0)
        r["offboard_sp"] = c.set_mode_px4(6)
        assert c.command(21, *([math.nan] * 7)) == 0  # NAV_LAND before the failsafe
        states.append(c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 4, 3).landed_state)
        states.append(c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 1, 20).landed_state)
        t_land = time.monotonic()
        c.wait("STATUSTEXT", lambda m: m.text.startswith("Disarmed by landing"), timeout=5)
        r["disarm_after_landed"] = time.monotonic() - t_land
        r["states"] = states
        hb = c.wait("HEARTBEAT", lambda m: not m.base_mode & 0x80, timeout=3)
        r["hb_after"] = (hb.custom_mode, hb.system_status)
    finally:
        c.close()
    return r


@pytest.mark.flight
async def test_takeoff_land_and_offboard_switch_in_air() -> None:
    sim, url = px4_sim()
    async with sim:
        v = sim.vehicles[0]
        r = await run_client(_takeoff_land_offboard_in_air, url, v)
    assert r["default_alt_text"] is not None
    assert 2.3 < r["alt"] < 2.6  # type: ignore[operator]  # MIS_TAKEOFF_ALT 2.5
    assert r["offboard_nosp"] == 1 and r["offboard_text"] is not None
    assert r["posctl_air"] == 1
    assert r["offboard_sp"] == 0
    assert r["states"] == [3, 2, 4, 1]
    assert 1.7 < r["disarm_after_landed"] < 2.6  # type: ignore[operator]  # COM_DISARM_LAND 2 s
    assert r["hb_after"] == (0x03040000, 3)  # AUTO.LOITER again, STANDBY


def _rtl(url: str, v) -> dict[str, object]:  # type: ignore[no-untyped-def]
    c = Client(url)
    r: dict[str, object] = {}
    try:
        from pymavlink.dialects.v20 import ardupilotmega as mav

        c.m.mav.param_set_send(1, 1, b"RTL_RETURN_ALT", 6.0, mav.MAV_PARAM_TYPE_REAL32)
        c.wait("PARAM_VALUE", lambda m: m.param_id == "RTL_RETURN_ALT", 2)
        assert c.set_mode_px4(6) == 0
        pump = Pump(c, x=8.0, y=0.0, z=-3.0, yaw=0.0)
        c.arm()
        t0 = time.monotonic()
        while v.position[1] < 7.7 and time.monotonic() - t0 < 20:
            time.sleep(0.1)
        assert c.command(20) == 0
        pump.stop()
        top = 0.0
        t0 = time.monotonic()
        while v.armed and time.monotonic() - t0 < 40:
            top = max(top, v.altitude)
            c.recv(0.05)
        r["top"] = top
        r["end"] = v.position
        r["armed"] = v.armed
        r["texts"] = [m.text for m in c.seen if m.get_type() == "STATUSTEXT"]
    finally:
        c.close()
    return r


@pytest.mark.flight
async def test_rtl_return_alt_and_land() -> None:
    sim, url = px4_sim(param_overrides={"MPC_LAND_SPEED": 1.5})
    async with sim:
        v = sim.vehicles[0]
        r = await run_client(_rtl, url, v)
    assert 5.7 < r["top"] < 6.4  # type: ignore[operator]
    end = r["end"]
    assert math.hypot(end[0], end[1]) < 1.2 and end[2] < 0.05  # type: ignore[index]
    assert not r["armed"]
    texts = r["texts"]
    assert "Returning to launch\t" in texts  # type: ignore[operator]
    assert "RTL: land at destination\t" in texts  # type: ignore[operator]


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
