"""Distance sensors over terrain and obstacles, the VIO component, indoor EKF origin, CLI."""

from __future__ import annotations

import asyncio
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from simharness import Harness
from simhelpers import free_udp_port

from nectar_async.sim import Obstacle, ProximitySensor
from nectar_async.sim.cli import main, make_simulator, parse_args
from nectar_async.sim.estimator import PX4_SIH


def test_down_rangefinder_follows_terrain_profile() -> None:
    h = Harness("px4", terrain=lambda x, y: 1.5 if y > 3.0 else 0.0)
    h.px4_airborne()
    since = h.t
    h.run(1.0)
    flat = [m for m in h.msgs("DISTANCE_SENSOR", since) if m.id == 0]
    # SIH's range is the ground truth (observations.md §7), and PX4 holds its *estimate* at
    # 2.5 m: the truth is off it by the in-flight estimate error (recorded -0.9 .. +0.4 m,
    # altitude-in-flight.md), so 250 cm is judged within that, not within 15 cm
    # (the range is slant: tilted while the hold settles, it reads a few cm long)
    assert flat and all(abs(m.current_distance / 100.0 - m._agl) < 0.1 for m in flat)
    assert all(abs(m.current_distance - 250) < 100 for m in flat)
    # fly north over the 1.5 m step (position hold keeps the height above home)
    h.send(
        mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x9F8, 6, 0, -2.5, *[0] * 8)
    )
    h.cmd(176, 1, 6, 0)
    for _ in range(200):
        h.send(
            mav.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, 0x9F8, 6, 0, -2.5, *[0] * 8
            )
        )
        h.run(0.05)
    # the position hold holds the EKF estimate; the truth is within the in-flight estimate
    # error of it (recorded up to 0.8 m horizontally, 0.9 m vertically)
    assert h.v.estimate[1] == pytest.approx(6.0, abs=0.6)
    assert h.v.position[1] == pytest.approx(6.0, abs=1.5)
    assert h.v.estimate[2] == pytest.approx(2.5, abs=0.45)
    assert h.v.agl == pytest.approx(1.0, abs=1.0)  # 2.5 m above home, 1.0 m above the step
    ds = [m for m in h.msgs("DISTANCE_SENSOR", h.t - 0.5) if m.id == 0]
    assert ds and all(abs(m.current_distance / 100.0 - m._agl) < 0.02 for m in ds)


def test_proximity_sensors_see_obstacles() -> None:
    sensors = [
        ProximitySensor(orientation=0, sensor_id=1, max_range=10.0),
        ProximitySensor(orientation=2, sensor_id=2, max_range=10.0),
        ProximitySensor(orientation=4, sensor_id=3, max_range=10.0),
    ]
    obstacles = [Obstacle(0.0, 6.0, radius=1.0), Obstacle(4.0, -5.0, x2=4.0, y2=5.0)]
    h = Harness("ardupilot", proximity=sensors, obstacles=obstacles)
    h.run(1.5)
    h.cmd(511, 132, 100000)
    h.run(0.5)
    last = {m.id: m for m in h.msgs("DISTANCE_SENSOR")}
    assert h.v.heading_deg == pytest.approx(0.0, abs=1e-6)  # facing north
    assert last[1].current_distance == pytest.approx(500, abs=2)  # cylinder 6 m north, r=1
    assert last[2].current_distance == pytest.approx(400, abs=2)  # wall 4 m east (right)
    assert last[3].current_distance == 1001  # nothing behind: max + 1
    assert (last[1].orientation, last[2].orientation, last[3].orientation) == (0, 2, 4)
    assert last[0].orientation == 25  # the down rangefinder is id 0


def test_vio_component_heartbeat_and_odometry_with_drift() -> None:
    h = Harness("px4", vio=True, vio_drift=0.05, seed=2)
    h.run(10.0)
    vio = [m for m in h.out if m.get_srcComponent() == 197]
    hbs = [m for m in vio if m.get_type() == "HEARTBEAT"]
    odo = [m for m in vio if m.get_type() == "ODOMETRY"]
    assert hbs and (hbs[0].type, hbs[0].autopilot) == (18, 8)
    assert 250 <= len(odo) <= 320  # 30 Hz
    assert (odo[-1].frame_id, odo[-1].child_frame_id, odo[-1].estimator_type) == (20, 12, 3)
    drift = math.hypot(odo[-1].x, odo[-1].y)
    assert 0.0 < drift < 1.0  # the vehicle sits still, the VIO wanders


def test_indoor_ardupilot_needs_origin_and_vision() -> None:
    h = Harness("ardupilot", gps=False)
    h.run(1.5)
    h.cmd(511, 32, 100000)
    h.cmd(511, 24, 200000)
    h.run(0.5)
    assert not h.msgs("LOCAL_POSITION_NED")
    assert h.msgs("GPS_RAW_INT")[-1].fix_type == 0
    assert h.cmd(176, 1, 4) == 0
    assert h.cmd(400, 1) == 4
    # the client sets the EKF origin and feeds vision at 30 Hz
    h.send(mav.MAVLink_set_gps_global_origin_message(1, -353632620, 1491652370, 584000, 0))
    assert h.msgs("GPS_GLOBAL_ORIGIN")
    for _ in range(30):
        h.send(mav.MAVLink_vision_position_estimate_message(0, 0.5, -0.2, 0.0, 0, 0, 0))
        h.run(1 / 30)
    lpn = h.msgs("LOCAL_POSITION_NED")[-1]
    assert (lpn.x, lpn.y) == pytest.approx((0.5, -0.2), abs=0.05)  # the EKF follows vision
    assert h.cmd(400, 1) == 0


def test_cli_parser_and_simulator_config() -> None:
    args = parse_args(
        ["--firmware", "ardupilot", "--count", "3", "--home", "-35.0,149.0,600", "--legacy-params",
         "--udp-out", "14550", "--loss-down", "0.1", "--proximity", "0", "--wind", "1,2"]
    )  # fmt: skip
    sim = make_simulator(args)
    assert [v.sysid for v in sim.vehicles] == [1, 2, 3]
    assert all(v.opts.home == (-35.0, 149.0, 600.0) for v in sim.vehicles)
    assert "WPNAV_SPEED" in sim.vehicles[0].params
    assert sim.vehicles[2].udp_remote_port == 14570
    assert sim.vehicles[1].link_faults.downlink_loss == 0.1
    assert sim.vehicles[0].opts.proximity[0].orientation == 0
    assert not sim.vehicles[0].opts.ideal  # realistic by default
    px4 = make_simulator(parse_args(["--firmware", "px4"]))
    assert px4.vehicles[0].ap.est_err.model is PX4_SIH
    ideal = make_simulator(parse_args(["--firmware", "px4", "--ideal"]))
    assert ideal.vehicles[0].opts.ideal and ideal.vehicles[0].ap.est_err.model.is_ideal


@pytest.mark.flight
async def test_cli_main_runs_and_prints_endpoints(capsys: pytest.CaptureFixture[str]) -> None:
    port = free_udp_port()
    argv = ["--firmware", "px4", "--udp-local", "0", "--udp-remote", str(port), "--duration", "0.3"]
    code = await asyncio.to_thread(main, argv)
    out = capsys.readouterr().out
    assert code == 0
    assert f"udpin://0.0.0.0:{port}" in out
    assert main(["--firmware", "px4", "--count", "0", "--duration", "0"]) == 2


def test_do_set_home_and_ardupilot_heartbeat_table() -> None:
    h = Harness("ardupilot")
    h.run(1.5)
    hb = lambda: h.msgs("HEARTBEAT")[-1]  # noqa: E731
    h.run(1.0)
    assert (hb().base_mode, hb().custom_mode, hb().system_status) == (0x51, 0, 3)  # STABILIZE
    assert h.cmd(176, 1, 6) == 0
    h.run(1.0)
    assert (hb().base_mode, hb().custom_mode) == (0x51, 6)  # RTL disarmed: no GUIDED bit
    assert h.cmd(176, 1, 4) == 0
    assert h.cmd(400, 1) == 0
    h.run(1.0)
    assert (hb().base_mode, hb().custom_mode, hb().system_status) == (0xD9, 4, 3)
    # DO_SET_HOME to a given point (COMMAND_LONG, AMSL), then to the current position
    lat, lon, amsl = h.v.home
    assert h.cmd(179, 0, 0, 0, 0, lat + 1e-4, lon, amsl + 10.0) == 0
    home = h.msgs("HOME_POSITION")[-1]
    # COMMAND_LONG params are float32: ~1e-6 degree resolution here
    assert abs(home.latitude - round((lat + 1e-4) * 1e7)) <= 20
    assert home.altitude == round((amsl + 10) * 1000)
    assert home.x == pytest.approx(11.1, abs=0.2) and home.z == pytest.approx(-10.0, abs=0.05)
    assert h.cmd(179, 1) == 0
    assert h.msgs("HOME_POSITION")[-1].altitude == round(amsl * 1000)


def test_px4_set_mode_message_and_mode_names() -> None:
    h = Harness("px4")
    h.run(1.5)
    h.send(mav.MAVLink_set_mode_message(1, 1, (4 << 16) | (6 << 24)))
    assert h.v.mode == "AUTO.LAND"
    h.send(mav.MAVLink_set_mode_message(1, 1, 6 << 16))
    assert h.v.mode == "OFFBOARD" and h.v.custom_mode == 0x00060000


def test_long_statustext_chunks_end_with_a_short_chunk() -> None:
    """MAVLink: a chunked text ends with a chunk shorter than 50 bytes, an empty one when
    the text fills its last chunk exactly (else a receiver waits for more)."""
    h = Harness("ardupilot")  # (PX4 appends a TAB to its texts, as recorded)
    h.run(0.5)
    for text in ("x" * 100, "y" * 73):
        n = len(h.out)
        h.ap.statustext(6, text)
        chunks = [m for m in h.out[n:] if m.get_type() == "STATUSTEXT"]
        assert len({m.id for m in chunks}) == 1 and chunks[0].id != 0
        assert [m.chunk_seq for m in chunks] == list(range(len(chunks)))
        assert "".join(m.text for m in chunks) == text
        assert len(chunks[-1].text) < 50
