"""A flight on the simulator, recorded with record_flight, read back with pymavlink, plotted."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pymavlink import mavutil

from nectar_async.recording import FLIGHT_FILE_FORMAT, record_flight
from nectar_async.tools import plot
from nectar_async.types import NavigationMethod

sim_mod = pytest.importorskip("nectar_async.sim")
vehicle = pytest.importorskip("nectar_async.vehicle")

GCS_SYSTEM = 255  # the transport's default source system


@pytest.mark.flight
async def test_recorded_flight_reads_back_and_plots(tmp_path: Path) -> None:
    async with sim_mod.Simulator(firmware="ardupilot", tcp_base_port=0) as sim:
        url = sim.vehicles[0].connection_string
        async with vehicle.connect(url, simulator=True, timeout=15) as drone:
            async with record_flight(drone, tmp_path / "run", meta={"test": "e2e"}) as rec:
                assert rec.tlog is not None
                assert await drone.takeoff(1.2, adjust_altitude=False)
                await drone.move_to(x=1.0, method=NavigationMethod.POSITION)
                await drone.move_to(y=1.0)  # PID (the default): 1 m left
                assert await drone.land()
            assert rec.tlog.records_written > 200 and rec.tlog.dropped == 0
            assert rec.view.dropped == 0

    # ---- the tlog opens with pymavlink's reader and holds both directions
    tlog = tmp_path / "run" / "flight.tlog"
    log = mavutil.mavlink_connection(str(tlog))
    counts: dict[tuple[int, str], int] = {}
    stamps: list[float] = []
    targets = 0
    while (msg := log.recv_match()) is not None:
        kind = msg.get_type()
        assert kind != "BAD_DATA", f"corrupt record in the tlog: {msg}"
        key = (msg.get_srcSystem(), kind)
        counts[key] = counts.get(key, 0) + 1
        stamps.append(msg._timestamp)
        if kind == "SET_POSITION_TARGET_LOCAL_NED" and not msg.type_mask & 0b111:
            targets += 1
    log.close()
    for kind in ("HEARTBEAT", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "COMMAND_ACK"):
        assert counts.get((1, kind), 0) > 0, f"no {kind} from the vehicle"
    assert counts.get((GCS_SYSTEM, "HEARTBEAT"), 0) > 0  # our own heartbeats: outgoing side
    assert counts.get((GCS_SYSTEM, "COMMAND_LONG"), 0) > 0  # arm, takeoff, land
    assert targets > 0  # the POSITION move's setpoints
    assert (
        stamps == sorted(stamps)
        or max(b - a for a, b in zip(stamps[1:], stamps, strict=False)) < 0.05
    )
    assert 5.0 < stamps[-1] - stamps[0] < 120.0

    # ---- the drone-view file
    rows = [json.loads(line) for line in (tmp_path / "run" / "flight.jsonl").open()]
    assert rows[0]["kind"] == "meta" and rows[0]["format"] == FLIGHT_FILE_FORMAT
    assert rows[0]["test"] == "e2e" and rows[0]["url"] == url
    kinds = {r["kind"] for r in rows}
    assert {"local_pose", "gps", "state", "landed_state"} <= kinds
    armed = [r["armed"] for r in rows if r["kind"] == "state"]
    assert True in armed and armed[0] is False
    top = max(r["z"] for r in rows if r["kind"] == "local_pose")
    assert top == pytest.approx(1.2, abs=0.4)

    # ---- the drone's own decisions: sequencer phases, targets, PID commands
    phases = [r["name"] for r in rows if r["kind"] == "phase"]
    for name in ("arming", "spin_up", "climb", "settled", "landing", "touchdown", "landed"):
        assert name in phases, f"phase {name!r} missing from {phases}"
    assert phases.index("arming") < phases.index("climb") < phases.index("landing")
    targets_ev = [r for r in rows if r["kind"] == "target"]
    assert [t["method"] for t in targets_ev] == ["setpoint", "pid"]
    setpoint, pid_target = targets_ev
    assert None not in (setpoint["x"], setpoint["y"], setpoint["z"])  # a full local target
    assert setpoint["z"] == pytest.approx(1.2, abs=0.4)  # at the takeoff height
    assert pid_target["x"] is None and pid_target["y"] is not None  # only y given
    pid_rows = [r for r in rows if r["kind"] == "pid"]
    assert len(pid_rows) > 10 and all("vx" in r and "ey" in r for r in pid_rows)
    final = [r for r in rows if r["kind"] == "local_pose"][-1]
    assert final["y"] == pytest.approx(pid_target["y"], abs=0.4)  # flew to the PID target
    assert any(r["kind"] == "progress" for r in rows)
    assert plot.load_flight(tmp_path / "run" / "flight.jsonl").targets

    # ---- both files plot
    track = plot.load_flight(tlog)
    assert track.targets and max(track.up) == pytest.approx(top, abs=0.3)
    for src in (tlog, tmp_path / "run" / "flight.jsonl"):
        out = tmp_path / f"{src.suffix[1:]}.png"
        assert plot.main([str(src), "-o", str(out)]) == 0
        data = out.read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 20_000
