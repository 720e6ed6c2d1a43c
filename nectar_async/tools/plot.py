"""``nectar-async plot FILE [-o flight.png]``: the flown path against the targets.

``FILE`` is either a MAVLink telemetry log (``.tlog``, as written by
:class:`~nectar_async.recording.TlogWriter`, MAVProxy or QGroundControl) or a
drone-view file (``.jsonl``, written by
:class:`~nectar_async.recording.FlightRecorder`). The figure has two panels:

* top view: East/North path of the vehicle (ENU metres, EKF origin), with
  the position targets as crosses;
* altitude over time: the Up coordinate and the target altitude, with the
  flight-mode / arming / sequencer-phase changes as labelled vertical lines.

What counts as a target: from a tlog, every position setpoint the client sent
(``SET_POSITION_TARGET_LOCAL_NED`` in ``LOCAL_NED``, and
``SET_POSITION_TARGET_GLOBAL_INT`` placed with the log's own GPS/local pairs);
from a drone-view file, every ``target`` event (which also covers PID moves,
whose wire traffic is velocities only). A tlog that holds no sent setpoints
(a receive-only log) falls back to the autopilot's own
``POSITION_TARGET_LOCAL_NED`` reports in GUIDED/OFFBOARD, thinned to moves
of 0.25 m or more.

matplotlib is an optional dependency (``pip install 'nectar-async[plot]'``);
the Agg backend is used, no display is needed. :func:`load_flight` and
:func:`plot_flight` are usable from Python too.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "FlightTrack",
    "PlotDependencyError",
    "TargetPoint",
    "load_flight",
    "load_jsonl",
    "load_tlog",
    "main",
    "plot_flight",
]

_EARTH_RADIUS = 6_378_137.0
_GCS_TYPE = 6  # MAV_TYPE_GCS
_IGNORE_POSITION = 0b111  # POSITION_TARGET_TYPEMASK X/Y/Z_IGNORE
_FRAME_LOCAL_NED = 1
_FRAMES_GLOBAL_AMSL = (0, 5)  # MAV_FRAME_GLOBAL, GLOBAL_INT
_FRAMES_GLOBAL_RELATIVE = (3, 6)  # GLOBAL_RELATIVE_ALT, GLOBAL_RELATIVE_ALT_INT
_CLIENT_MODES = ("GUIDED", "OFFBOARD")
"""Modes in which the FCU's target echo is the client's target."""
_ECHO_TOLERANCE = 0.25
"""Metres an FCU target echo must move to count as a new target (echoes stream continuously)."""


class PlotDependencyError(RuntimeError):
    """matplotlib is not installed."""


@dataclass(frozen=True, slots=True)
class TargetPoint:
    """A position target in ENU metres; ``None`` on an axis the target did not set."""

    t: float
    east: float | None
    north: float | None
    up: float | None


@dataclass(slots=True)
class FlightTrack:
    """A flight reduced to what the plot shows. Times are seconds since the first sample."""

    source: Path
    t: list[float] = field(default_factory=list)
    east: list[float] = field(default_factory=list)
    north: list[float] = field(default_factory=list)
    up: list[float] = field(default_factory=list)
    targets: list[TargetPoint] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    """(time, label) of mode/arming changes and sequencer phases."""
    system_id: int | None = None

    @property
    def duration(self) -> float:
        return self.t[-1] - self.t[0] if self.t else 0.0

    def path_length(self) -> float:
        """3-D distance flown (m)."""
        total = 0.0
        for i in range(1, len(self.t)):
            total += math.dist(
                (self.east[i - 1], self.north[i - 1], self.up[i - 1]),
                (self.east[i], self.north[i], self.up[i]),
            )
        return total


# =========================================================================== loading


def _finite(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


class _Rebase:
    """Turns absolute times into seconds since the first sample."""

    def __init__(self) -> None:
        self.t0: float | None = None

    def __call__(self, t: float) -> float:
        if self.t0 is None:
            self.t0 = t
        return t - self.t0


def load_jsonl(path: Path) -> FlightTrack:
    """Load a :class:`~nectar_async.recording.FlightRecorder` file."""
    track = FlightTrack(source=path)
    rows: list[dict[str, Any]] = []
    with path.open(encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{lineno}: not a JSON line ({exc.msg})") from None
            if not isinstance(row, dict) or "kind" not in row or "t" not in row:
                raise ValueError(f"{path}:{lineno}: not a flight record (needs 't' and 'kind')")
            rows.append(row)
    if rows and rows[0].get("kind") == "meta":
        rows = rows[1:]
    rows.sort(key=lambda r: float(r["t"]))
    rebase = _Rebase()
    last_mode: str | None = None
    last_armed: bool | None = None
    for row in rows:
        t_abs = _finite(row["t"])
        if t_abs is None:
            continue
        kind = row["kind"]
        if kind == "local_pose":
            e, n, u = _finite(row.get("x")), _finite(row.get("y")), _finite(row.get("z"))
            if e is None or n is None or u is None:
                continue
            track.t.append(rebase(t_abs))
            track.east.append(e)
            track.north.append(n)
            track.up.append(u)
        elif kind == "target":
            track.targets.append(
                TargetPoint(
                    rebase(t_abs),
                    _finite(row.get("x")),
                    _finite(row.get("y")),
                    _finite(row.get("z")),
                )
            )
        elif kind == "phase":
            track.events.append((rebase(t_abs), str(row.get("name", "phase"))))
        elif kind == "state":
            mode, armed = row.get("mode"), row.get("armed")
            if isinstance(mode, str) and mode != last_mode:
                track.events.append((rebase(t_abs), mode))
                last_mode = mode
            if isinstance(armed, bool) and armed != last_armed:
                if last_armed is not None:
                    track.events.append((rebase(t_abs), "ARMED" if armed else "DISARMED"))
                last_armed = armed
    return track


def load_tlog(path: Path, *, system_id: int | None = None) -> FlightTrack:
    """Load a MAVLink ``.tlog``; ``system_id`` picks one vehicle of a multi-vehicle log."""
    from pymavlink import mavutil

    track = FlightTrack(source=path)
    log = mavutil.mavlink_connection(str(path), robust_parsing=True)
    rebase = _Rebase()
    vehicle: int | None = system_id
    last_mode: str | None = None
    last_armed: bool | None = None
    # (lat, lon, amsl, rel_alt) of the latest GLOBAL_POSITION_INT and the latest local NED
    last_global: tuple[float, float, float, float] | None = None
    anchor: tuple[tuple[float, float, float, float], tuple[float, float, float]] | None = None
    pending_global: list[tuple[float, int, float, float, float]] = []
    echoes: list[
        TargetPoint
    ] = []  # the FCU's POSITION_TARGET_LOCAL_NED, used when nothing was sent
    try:
        while True:
            msg = log.recv_match()
            if msg is None:
                break
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                continue
            src = msg.get_srcSystem()
            t_abs = float(getattr(msg, "_timestamp", 0.0))
            if mtype == "HEARTBEAT":
                if msg.type == _GCS_TYPE:
                    continue
                if vehicle is None:
                    vehicle = src
                if src != vehicle:
                    continue
                mode = mavutil.mode_string_v10(msg)
                armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                if mode != last_mode:
                    track.events.append((rebase(t_abs), str(mode)))
                    last_mode = mode
                if armed != last_armed:
                    if last_armed is not None:
                        track.events.append((rebase(t_abs), "ARMED" if armed else "DISARMED"))
                    last_armed = armed
            elif mtype == "LOCAL_POSITION_NED":
                if vehicle is None:
                    vehicle = src
                if src != vehicle:
                    continue
                track.t.append(rebase(t_abs))
                track.east.append(float(msg.y))
                track.north.append(float(msg.x))
                track.up.append(-float(msg.z))
                if anchor is None and last_global is not None:
                    anchor = (last_global, (float(msg.y), float(msg.x), -float(msg.z)))
            elif mtype == "GLOBAL_POSITION_INT":
                if vehicle is not None and src != vehicle:
                    continue
                last_global = (
                    msg.lat * 1e-7,
                    msg.lon * 1e-7,
                    msg.alt * 1e-3,
                    msg.relative_alt * 1e-3,
                )
            elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
                if vehicle is not None and msg.target_system not in (0, vehicle):
                    continue
                if msg.type_mask & _IGNORE_POSITION or msg.coordinate_frame != _FRAME_LOCAL_NED:
                    continue
                point = _ned_target(rebase(t_abs), msg.x, msg.y, msg.z)
                if not track.targets or _moved(track.targets[-1], point):
                    track.targets.append(point)
            elif mtype == "POSITION_TARGET_LOCAL_NED":
                if src != vehicle or msg.type_mask & _IGNORE_POSITION:
                    continue
                if last_mode not in _CLIENT_MODES:  # the FCU's own missions are not targets
                    continue
                if msg.coordinate_frame != _FRAME_LOCAL_NED:
                    continue
                point = _ned_target(rebase(t_abs), msg.x, msg.y, msg.z)
                if point.east is not None and (
                    not echoes or _moved(echoes[-1], point, tol=_ECHO_TOLERANCE)
                ):
                    echoes.append(point)
            elif mtype == "SET_POSITION_TARGET_GLOBAL_INT":
                if vehicle is not None and msg.target_system not in (0, vehicle):
                    continue
                if msg.type_mask & _IGNORE_POSITION:
                    continue
                pending_global.append(
                    (
                        rebase(t_abs),
                        msg.coordinate_frame,
                        msg.lat_int * 1e-7,
                        msg.lon_int * 1e-7,
                        msg.alt,
                    )
                )
    finally:
        log.close()
    track.system_id = vehicle
    if not track.targets and not pending_global:
        track.targets = echoes
    if pending_global and anchor is not None:
        (lat0, lon0, amsl0, rel0), (e0, n0, u0) = anchor
        for t, frame, lat, lon, alt in pending_global:
            east = e0 + math.radians(lon - lon0) * _EARTH_RADIUS * math.cos(math.radians(lat0))
            north = n0 + math.radians(lat - lat0) * _EARTH_RADIUS
            if frame in _FRAMES_GLOBAL_AMSL:
                up: float | None = u0 + (alt - amsl0)
            elif frame in _FRAMES_GLOBAL_RELATIVE:
                up = u0 + (alt - rel0)
            else:
                up = None
            point = TargetPoint(t, east, north, up)
            if not track.targets or _moved(track.targets[-1], point):
                track.targets.append(point)
        track.targets.sort(key=lambda p: p.t)
    return track


def _ned_target(t: float, north: float, east: float, down: float) -> TargetPoint:
    n, e, d = _finite(north), _finite(east), _finite(down)
    return TargetPoint(t, e, n, None if d is None else -d)


def _moved(a: TargetPoint, b: TargetPoint, tol: float = 0.01) -> bool:
    """True when two consecutive setpoints differ (a setpoint stream repeats itself)."""
    for u, v in ((a.east, b.east), (a.north, b.north), (a.up, b.up)):
        if (u is None) != (v is None):
            return True
        if u is not None and v is not None and abs(u - v) > tol:
            return True
    return False


def load_flight(path: str | Path, *, system_id: int | None = None) -> FlightTrack:
    """Load a ``.tlog`` or a drone-view ``.jsonl`` file (chosen by content, then suffix)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such file: {p}")
    with p.open("rb") as fh:
        head = fh.read(1)
    if p.suffix.lower() in (".jsonl", ".json", ".ndjson") or head == b"{":
        return load_jsonl(p)
    return load_tlog(p, system_id=system_id)


# =========================================================================== drawing


def _import_pyplot() -> Any:
    try:
        import matplotlib
    except ImportError as exc:
        raise PlotDependencyError(
            "nectar-async plot needs matplotlib: pip install 'nectar-async[plot]'"
        ) from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_flight(track: FlightTrack, output: str | Path, *, title: str | None = None) -> Path:
    """Draw ``track`` to ``output`` (PNG, or any format matplotlib infers from the suffix)."""
    if not track.t:
        raise ValueError(f"{track.source}: no position samples to plot")
    plt = _import_pyplot()
    out = Path(output)
    fig, (ax_top, ax_alt) = plt.subplots(1, 2, figsize=(13, 5.5))
    try:
        # ---- top view
        ax_top.plot(track.east, track.north, color="tab:blue", lw=1.5, label="flown path")
        ax_top.plot(track.east[0], track.north[0], "o", color="tab:green", label="start")
        ax_top.plot(track.east[-1], track.north[-1], "s", color="tab:red", label="end")
        horiz = [p for p in track.targets if p.east is not None and p.north is not None]
        if horiz:
            ax_top.plot(
                [p.east for p in horiz],
                [p.north for p in horiz],
                "x--",
                color="tab:orange",
                lw=0.8,
                ms=9,
                mew=2,
                label="targets",
            )
        ax_top.set_xlabel("East (m)")
        ax_top.set_ylabel("North (m)")
        ax_top.set_title("Top view (ENU)")
        ax_top.set_aspect("equal", adjustable="datalim")
        ax_top.grid(True, alpha=0.3)
        ax_top.legend(loc="best", fontsize="small")

        # ---- altitude over time
        ax_alt.plot(track.t, track.up, color="tab:blue", lw=1.5, label="altitude (Up)")
        vert = [p for p in track.targets if p.up is not None]
        if vert:
            end = max(track.t[-1], vert[-1].t)
            xs: list[float] = []
            ys: list[float] = []
            for i, p in enumerate(vert):
                stop = vert[i + 1].t if i + 1 < len(vert) else end
                xs += [p.t, stop]
                ys += [p.up, p.up]  # type: ignore[list-item]
            ax_alt.plot(xs, ys, "--", color="tab:orange", lw=1.0, label="target altitude")
            ax_alt.plot([p.t for p in vert], [p.up for p in vert], "x", color="tab:orange")
        low, high = min(track.up), max(track.up)
        span = max(high - low, 1.0)
        for t, label in track.events:
            ax_alt.axvline(t, color="grey", lw=0.6, alpha=0.6)
            ax_alt.text(
                t,
                high + 0.02 * span,
                label,
                rotation=90,
                fontsize=7,
                va="bottom",
                ha="right",
                color="dimgrey",
            )
        ax_alt.set_ylim(low - 0.1 * span, high + 0.35 * span)
        ax_alt.set_xlabel("time (s)")
        ax_alt.set_ylabel("Up (m)")
        ax_alt.set_title("Altitude over time")
        ax_alt.grid(True, alpha=0.3)
        ax_alt.legend(loc="lower right", fontsize="small")

        heading = title or track.source.name
        fig.suptitle(
            f"{heading}: {track.duration:.1f} s, {track.path_length():.1f} m flown, "
            f"{len(track.targets)} targets"
        )
        fig.tight_layout()
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=110)
    finally:
        plt.close(fig)
    return out


# =========================================================================== CLI


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nectar-async plot",
        description="Plot a recorded flight (.tlog or drone-view .jsonl) to an image.",
    )
    p.add_argument("file", type=Path, help="a .tlog or a flight .jsonl recording")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="output image (default: FILE with a .png suffix)",
    )
    p.add_argument("--system", type=int, default=None, help="vehicle system id (tlog only)")
    p.add_argument("--title", default=None, help="figure title (default: the file name)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``nectar-async plot``."""
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    output: Path = args.output if args.output is not None else args.file.with_suffix(".png")
    try:
        _import_pyplot()
        track = load_flight(args.file, system_id=args.system)
        plot_flight(track, output, title=args.title)
    except PlotDependencyError as exc:
        sys.stderr.write(f"nectar-async plot: {exc}\n")
        return 2
    except (OSError, ValueError) as exc:
        sys.stderr.write(f"nectar-async plot: {exc}\n")
        return 1
    sys.stdout.write(
        f"{output}: {len(track.t)} samples, {track.duration:.1f} s, {len(track.targets)} targets\n"
    )
    return 0
