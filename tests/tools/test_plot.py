"""``nectar-async plot`` on synthetic recordings (real MAVLink packets, real matplotlib)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from nectar_async.recording import tlog_record
from nectar_async.tools import plot

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _write_tlog(path: Path) -> None:
    """A 20 s square flight: the vehicle follows four local targets sent by a GCS."""
    fcu = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    t0 = 1_700_000_000.0
    corners = [(0.0, 0.0), (0.0, 4.0), (4.0, 4.0), (4.0, 0.0)]  # (north, east)
    records: list[bytes] = []
    for step in range(200):
        t = t0 + step * 0.1
        leg = min(step // 50, 3)
        frac = (step % 50) / 50
        n0, e0 = corners[leg]
        n1, e1 = corners[(leg + 1) % 4]
        north, east = n0 + (n1 - n0) * frac, e0 + (e1 - e0) * frac
        alt = min(step * 0.05, 2.0)
        if step % 10 == 0:
            mode = 4 if step else 0  # GUIDED after the first second
            base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if step >= 20:
                base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
            hb = mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_QUADROTOR,
                mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                base,
                mode,
                mavlink2.MAV_STATE_ACTIVE,
                3,
            )
            records.append(tlog_record(hb.pack(fcu), t))
            gcs_hb = mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
            )
            records.append(tlog_record(gcs_hb.pack(gcs), t))
        pos = mavlink2.MAVLink_local_position_ned_message(
            int(step * 100), north, east, -alt, 0.0, 0.0, 0.0
        )
        records.append(tlog_record(pos.pack(fcu), t + 0.01))
        if step % 5 == 0:
            tn, te = corners[(leg + 1) % 4]
            sp = mavlink2.MAVLink_set_position_target_local_ned_message(
                int(step * 100),
                1,
                1,
                1,
                0b0000_1111_1111_1000,
                tn,
                te,
                -2.0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )
            records.append(tlog_record(sp.pack(gcs), t + 0.02))
    path.write_bytes(b"".join(records))


def _write_jsonl(path: Path) -> None:
    t0 = 1_700_000_000.0
    rows: list[dict[str, object]] = [{"t": t0, "kind": "meta", "format": "nectar-async-flight"}]
    rows.append({"t": t0 + 0.5, "kind": "phase", "name": "climb"})
    rows.append({"t": t0 + 0.5, "kind": "target", "x": None, "y": None, "z": 1.5})
    rows.append({"t": t0 + 5.0, "kind": "target", "x": 2.0, "y": 1.0, "z": 1.5, "yaw": None})
    rows.append({"t": t0, "kind": "state", "mode": "GUIDED", "armed": False})
    rows.append({"t": t0 + 0.2, "kind": "state", "mode": "GUIDED", "armed": True})
    for i in range(100):
        t = t0 + i * 0.1
        rows.append(
            {
                "t": t,
                "kind": "local_pose",
                "x": 2.0 * max(0.0, (i - 50) / 50),
                "y": max(0.0, (i - 50) / 50),
                "z": min(1.5, i * 0.05),
                "yaw": 0.0,
            }
        )
    rows.append({"t": t0 + 20, "kind": "local_pose", "x": None, "y": 0.0, "z": 0.0})
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_load_tlog_targets_path_and_modes(tmp_path: Path) -> None:
    src = tmp_path / "square.tlog"
    _write_tlog(src)
    track = plot.load_flight(src)
    assert track.system_id == 1  # the GCS heartbeat does not pick the vehicle
    assert len(track.t) == 200
    assert track.duration == pytest.approx(19.9, abs=0.01)
    # NED -> ENU: east is the second coordinate of the corners
    assert max(track.east) == pytest.approx(4.0, abs=0.1)
    assert max(track.up) == pytest.approx(2.0)
    # 40 setpoints sent, but only the changes are targets: the 4 corners in order
    assert [(p.east, p.north, p.up) for p in track.targets] == [
        (4.0, 0.0, 2.0),
        (4.0, 4.0, 2.0),
        (0.0, 4.0, 2.0),
        (0.0, 0.0, 2.0),
    ]
    labels = [label for _t, label in track.events]
    assert labels[0] == "STABILIZE" and "GUIDED" in labels and "ARMED" in labels
    assert track.path_length() > 10.0


def test_load_jsonl(tmp_path: Path) -> None:
    src = tmp_path / "flight.jsonl"
    _write_jsonl(src)
    track = plot.load_flight(src)
    assert len(track.t) == 100  # the row with x=None is skipped
    assert track.targets[0].east is None and track.targets[0].up == 1.5
    assert track.targets[1].east == 2.0
    assert [label for _t, label in track.events] == ["GUIDED", "ARMED", "climb"]


@pytest.mark.parametrize("kind", ["tlog", "jsonl"])
def test_plot_cli_writes_png(tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / f"flight.{kind}"
    (_write_tlog if kind == "tlog" else _write_jsonl)(src)
    out = tmp_path / "out" / "flight.png"
    assert plot.main([str(src), "-o", str(out)]) == 0
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC)
    assert len(data) > 20_000  # two panels with lines and labels, not an empty canvas
    assert "targets" in capsys.readouterr().out


def test_plot_default_output_name(tmp_path: Path) -> None:
    src = tmp_path / "run.jsonl"
    _write_jsonl(src)
    assert plot.main([str(src)]) == 0
    assert (tmp_path / "run.png").read_bytes().startswith(PNG_MAGIC)


def test_plot_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert plot.main([str(tmp_path / "missing.tlog")]) == 1
    assert "no such file" in capsys.readouterr().err
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    assert plot.main([str(empty)]) == 1
    assert "no position samples" in capsys.readouterr().err
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"t": 1, "kind": "meta"}\nnot json\n')
    assert plot.main([str(bad)]) == 1
    assert "bad.jsonl:2" in capsys.readouterr().err


def test_plot_without_matplotlib(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "run.jsonl"
    _write_jsonl(src)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # makes `import matplotlib` fail
    assert plot.main([str(src)]) == 2
    assert "pip install 'nectar-async[plot]'" in capsys.readouterr().err
    assert not (tmp_path / "run.png").exists()


def test_target_dedup_tolerance() -> None:
    a = plot.TargetPoint(0.0, 1.0, 2.0, 3.0)
    assert not plot._moved(a, plot.TargetPoint(1.0, 1.001, 2.0, 3.0))
    assert plot._moved(a, plot.TargetPoint(1.0, 1.0, 2.0, None))
    assert plot._moved(a, plot.TargetPoint(1.0, 1.0, 2.5, 3.0))
    assert math.isclose(plot.FlightTrack(source=Path("x")).duration, 0.0)
