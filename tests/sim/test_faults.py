"""Each injectable fault: link faults over real sockets, sensor/command faults sans-I/O."""

from __future__ import annotations

import itertools
import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from simharness import Harness
from simhelpers import FAST, Client, run_client

from nectar_async.sim import Simulator


def _link_faults(url: str, v) -> dict[str, object]:  # type: ignore[no-untyped-def]
    c = Client(url)
    r: dict[str, object] = {}
    try:
        c.interval(30, 20)
        c.collect(0.3)
        # downlink loss 100 %: silence
        v.set_packet_loss(downlink=1.0)
        c.collect(0.1)  # packets already in flight
        r["down_all"] = len(c.collect(0.6))
        # downlink loss 50 %: about half of ATTITUDE at 20 Hz
        v.set_packet_loss(downlink=0.5)
        r["down_half"] = len(c.collect(2.0, "ATTITUDE"))
        # uplink loss 100 %: commands are never seen (no ACK)
        v.set_packet_loss(uplink=1.0)
        try:
            c.command(31999, timeout=0.6)
            r["up_all"] = "acked"
        except AssertionError:
            r["up_all"] = "no ack"
        v.set_packet_loss()
        assert c.command(31999) == 3
        # latency 0.25 s each way (+ jitter): RTT ~0.5 s
        v.set_latency(0.25, jitter=0.02)
        c.collect(0.4)
        t0 = time.monotonic()
        c.command(31999, timeout=3)
        r["rtt"] = time.monotonic() - t0
        v.set_latency(0.0)
        c.collect(0.4)
        # outage: nothing in either direction, then traffic resumes
        v.outage(1.5)
        stamps = [time.monotonic()]
        while time.monotonic() - stamps[0] < 2.5:
            if c.recv(0.05) is not None:
                stamps.append(time.monotonic())
        r["outage_gap"] = max(b - a for a, b in itertools.pairwise(stamps))
        # refuse the next command with a chosen result, then back to normal
        v.refuse_next_command(result=1)
        r["refused"] = c.command(511, 30, 50000)
        r["normal"] = c.command(511, 30, 50000)
        v.refuse_next_command(result=4, command=400)
        r["other_cmd"] = c.command(31999)
        r["refused_arm"] = c.command(400, 1)
    finally:
        c.close()
    return r


@pytest.mark.flight
async def test_link_faults_loss_latency_outage_refusal() -> None:
    async with Simulator(firmware="ardupilot", tcp_base_port=0, seed=3, **FAST) as sim:
        v = sim.vehicles[0]
        r = await run_client(_link_faults, v.connection_string, v, timeout=60)
    assert r["down_all"] == 0
    assert 12 <= r["down_half"] <= 28  # type: ignore[operator]  # 40 sent, half lost
    assert r["up_all"] == "no ack"
    assert 0.45 < r["rtt"] < 0.8  # type: ignore[operator]
    assert 1.35 < r["outage_gap"] < 1.8  # type: ignore[operator]
    assert r["refused"] == 1 and r["normal"] == 0
    assert r["other_cmd"] == 3 and r["refused_arm"] == 4


def _reboot(url: str, v) -> dict[str, object]:  # type: ignore[no-untyped-def]
    r: dict[str, object] = {}
    c = Client(url)
    c.m.mav.param_set_send(1, 1, b"DISARM_DELAY", 7, 2)
    c.wait("PARAM_VALUE", lambda m: m.param_id == "DISARM_DELAY", 2)
    # MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: ACK, then the TCP connection closes
    r["ack"] = c.command(246, 1)
    host, port = url.split(":")[1], int(url.split(":")[2])
    sock = c.m.port
    sock.settimeout(2.0)
    eof = False
    t0 = time.monotonic()
    while time.monotonic() - t0 < 3.0:
        try:
            data = sock.recv(4096)
        except (TimeoutError, BlockingIOError):
            time.sleep(0.05)
            continue
        except OSError:
            eof = True
            break
        if not data:
            eof = True
            break
    r["eof"] = eof
    c.close()
    time.sleep(1.2)  # reboot downtime
    c = Client(url)
    hb = next(m for m in c.seen if m.get_type() == "HEARTBEAT")
    r["hb_after"] = hb.system_status
    c.m.mav.param_request_read_send(1, 1, b"DISARM_DELAY", -1)
    r["param_kept"] = c.wait("PARAM_VALUE", lambda m: m.param_id == "DISARM_DELAY", 2).param_value
    c.close()
    v.reboot(downtime=0.5)  # the API fault does the same
    r["reboots"] = v.reboots
    _ = host, port
    return r


@pytest.mark.flight
async def test_reboot_drops_tcp_and_keeps_params() -> None:
    async with Simulator(firmware="ardupilot", tcp_base_port=0, boot_time=1.5, ekf_time=2) as sim:
        v = sim.vehicles[0]
        r = await run_client(_reboot, v.connection_string, v, timeout=60)
    assert r["ack"] == 0
    assert r["eof"]
    assert r["hb_after"] == 1  # BOOT again
    assert r["param_kept"] == 7
    assert r["reboots"] == 2


# ---------------------------------------------------------------- sans-I/O faults


def test_gps_loss_refuses_arming_and_lands_in_air() -> None:
    h = Harness("ardupilot")
    h.run(1.5)
    h.v.gps_loss(True)
    h.cmd(511, 24, 200000)
    h.run(1.5)
    gps = h.msgs("GPS_RAW_INT")[-1]
    assert (gps.fix_type, gps.satellites_visible) == (1, 0)
    assert h.cmd(176, 1, 4) == 0
    assert h.cmd(400, 1) == 4
    assert "Arm: Need Position Estimate" in h.texts()
    h.v.gps_loss(False)
    h.run(0.5)
    h.ap_airborne(3.0)
    h.v.gps_loss(True)
    h.run(3.0)
    assert h.v.mode == "LAND" and h.v.failsafe
    assert h.msgs("HEARTBEAT")[-1].system_status == 5  # CRITICAL
    h.run(20, until=lambda v: not v.armed)
    assert h.v.landed and not h.v.armed


def test_px4_gps_loss_failsafe_lands() -> None:
    h = Harness("px4")
    h.px4_airborne()
    h.v.gps_loss(True)
    h.run(2.5)
    assert h.v.failsafe and h.v.mode == "AUTO.LAND"
    h.run(30, until=lambda v: not v.armed)
    assert h.v.landed and not h.v.armed


def test_rangefinder_spikes_within_amplitude() -> None:
    h = Harness("px4", seed=5)
    h.px4_airborne()
    h.run(3.0)  # settle the hover
    h.v.rangefinder_spikes(probability=0.3, amplitude=(0.2, 0.3))
    since = h.t
    h.run(5.0)
    errors = [m.current_distance / 100.0 - m._agl for m in h.msgs("DISTANCE_SENSOR", since)
              if m.id == 0]  # fmt: skip
    spikes = [e for e in errors if abs(e) > 0.1]
    assert 5 <= len(spikes) <= 30
    assert all(0.18 <= abs(e) <= 0.32 for e in spikes)
    assert any(e > 0 for e in spikes) and any(e < 0 for e in spikes)


def test_fail_next_liftoff_then_retry_works() -> None:
    h = Harness("ardupilot")
    h.run(1.2)
    h.v.fail_next_liftoff()
    assert h.cmd(176, 1, 4) == 0
    assert h.cmd(400, 1) == 0
    assert h.cmd(22, 0, 0, 0, 0, 0, 0, 2.0) == 0  # accepted, motors spin...
    h.run(4.0)
    assert h.v.armed and h.v.altitude == 0.0 and h.v.landed  # ...but no climb
    assert h.cmd(400, 0) == 0  # the client retries: disarm, arm, takeoff
    assert h.cmd(400, 1) == 0
    assert h.cmd(22, 0, 0, 0, 0, 0, 0, 2.0) == 0
    h.run(15, until=lambda v: v.landed_state == 2)
    assert h.v.altitude == pytest.approx(2.0, abs=0.1)


def test_px4_fail_next_liftoff() -> None:
    h = Harness("px4")
    h.run(1.2)
    h.v.fail_next_liftoff()
    assert h.cmd(400, 1) == 0
    assert h.cmd(22, *([math.nan] * 7)) == 0
    h.run(4.0)
    assert h.v.armed and h.v.landed


def test_wind_is_rejected_and_ekf_drift_moves_the_truth() -> None:
    h = Harness("ardupilot")
    h.ap_airborne(3.0)
    start = h.v.position
    h.v.set_wind(east=4.0)
    worst = 0.0
    for _ in range(100):
        h.run(0.1)
        worst = max(worst, math.dist(h.v.position, start))
    assert 0.05 < worst < 1.5  # pushed a little, then the controller holds
    assert math.dist(h.v.position, start) < 0.3
    h.v.set_wind()
    # EKF drift 0.2 m/s north for 5 s: the estimate walks, the vehicle holds the estimate
    e0 = h.v.estimate
    h.v.set_ekf_drift(north=0.2)
    h.run(5.0)
    h.v.set_ekf_drift()
    h.run(3.0)
    offset = h.v.estimate[1] - h.v.position[1]
    assert offset == pytest.approx(1.0, abs=0.05)
    assert h.v.estimate[1] == pytest.approx(e0[1], abs=0.2)
    assert h.v.position[1] == pytest.approx(e0[1] - 1.0, abs=0.2)


def test_gps_noise_spreads_gps_raw_int() -> None:
    h = Harness("px4", seed=9)
    h.run(1.5)
    h.v.set_gps_noise(1.0)
    since = h.t
    h.run(5.0)
    lats = [m.lat * 1e-7 for m in h.msgs("GPS_RAW_INT", since)]
    mean = sum(lats) / len(lats)
    sd_m = math.sqrt(sum((x - mean) ** 2 for x in lats) / len(lats)) * 111_200
    assert 0.6 < sd_m < 1.5
    gpi = [m.lat * 1e-7 for m in h.msgs("GLOBAL_POSITION_INT", since)]
    gmean = sum(gpi) / len(gpi)
    gsd_m = math.sqrt(sum((x - gmean) ** 2 for x in gpi) / len(gpi)) * 111_200
    assert gsd_m < 0.1 * sd_m  # the EKF output does not carry the receiver's noise


def test_setpoint_message_types_and_messages_never_crash() -> None:
    h = Harness("ardupilot")
    h.run(1.0)
    # garbage-ish messages must be ignored
    h.send(mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, 99, 0, *[0.0] * 11))
    h.send(mav.MAVLink_set_position_target_global_int_message(0, 1, 1, 99, 0, 0, 0, *[0.0] * 9))
    h.send(mav.MAVLink_command_long_message(1, 1, 400, 0, *([math.nan] * 7)))
    h.run(0.5)
    assert h.v.ap.boot_ms() > 0


def test_fault_settings_refuse_out_of_range_values() -> None:
    """A loss in percent (or a negative delay) is refused before it silently breaks the link."""
    h = Harness("ardupilot")
    v = h.v
    for bad in (20.0, -0.1, math.nan):
        with pytest.raises(ValueError, match=r"uplink must be a fraction in \[0, 1\]"):
            v.set_packet_loss(uplink=bad)
        with pytest.raises(ValueError, match="probability must be a fraction"):
            v.rangefinder_spikes(probability=bad)
    with pytest.raises(ValueError, match="downlink must be a fraction"):
        v.set_packet_loss(uplink=0.5, downlink=50)
    assert v.link_faults.uplink_loss == 0.0  # nothing applied by a refused call
    for latency, jitter in ((-0.1, 0.0), (math.inf, 0.0), (0.1, -0.01)):
        with pytest.raises(ValueError, match="must be a finite number of seconds"):
            v.set_latency(latency, jitter)
    with pytest.raises(ValueError, match="seconds"):
        v.outage(math.nan)
    v.set_packet_loss(uplink=1.0, downlink=0.25)
    v.set_latency(0.2, 0.05)
    assert (v.link_faults.uplink_loss, v.link_faults.downlink_loss) == (1.0, 0.25)
    assert (v.link_faults.latency, v.link_faults.jitter) == (0.2, 0.05)
