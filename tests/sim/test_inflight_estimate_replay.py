"""The PX4 personality's in-flight estimate and velocity tracking replay PX4 SIH (issue #22).

Recordings (``data/px4-sih-1.16/altitude-in-flight.md``; the TSVs are copied in
``tests/data/px4-sih-1.16/``): SIH ground truth against PX4's EKF output at 10 Hz while
a pymavlink client flew.

* run 1 (``altitude-px4-position-hold.tsv``): a position setpoint at 20 Hz, 2 m up for
  40 s, then 3 m east for 30 s. PX4 holds its *estimate* near the setpoint while the
  estimate is off the truth by up to 0.9 m.
* run 2 (``altitude-sdk-mission.tsv``): the SDK's mission (takeoff, three moves and a
  2 s velocity, 10 s holds). Its estimate error is replayed with the same profile flown
  as position setpoints (what the SDK does is not what is judged here).
* runs 3-4 (``velocity-tracking-run*.tsv``): height as a position, north/east as
  velocities (type_mask 0x0DE3): 10 s east at 0.5 m/s, 10 s north, 20 s at zero.

Each profile is flown on the sans-I/O harness (real MAVLink setpoints in, real
LOCAL_POSITION_NED / GLOBAL_POSITION_INT out, synthetic clock: about a second of CPU per
minute of flight), the recording's statistics are computed from the TSVs at test time,
and the simulator's must match them within a factor of two. Every replay also runs with
the in-flight error at its size before issue #22
(``PX4_SIH.without_inflight_error()``) and must then *not* match: a replay that passes
with the feature deleted is not a test.
"""

from __future__ import annotations

import csv
import math
import statistics
from collections.abc import Callable, Iterable
from dataclasses import replace
from pathlib import Path

import pytest
from simharness import Harness

from nectar_async.sim.estimator import PX4_SIH, EstimatorModel

DATA = Path(__file__).resolve().parents[1] / "data" / "px4-sih-1.16"
RUN1 = DATA / "altitude-px4-position-hold.tsv"
SDK = DATA / "altitude-sdk-mission.tsv"
VEL_RUNS = (DATA / "velocity-tracking-run1.tsv", DATA / "velocity-tracking-run2.tsv")

POS = 0x0DF8  # position used, yaw ignored
MIXED = 0x0DE3  # z as a position, north/east as velocities (the recorder's px4mixed mask)
TODAY = PX4_SIH.without_inflight_error()  # the in-flight error's size before issue #22
FACTOR = 2.0
SEEDS = (0, 1, 2)
SDK_SEEDS = (3, 4, 5)  # other draws than run 1's: the error processes do not depend on the path
TODAY_SEEDS = (0, 1)  # the negative replays miss by a factor of 3-5: fewer flights suffice
Row = dict[str, float | str]


# ----------------------------------------------------------------- statistics
def load(path: Path) -> list[Row]:
    with path.open() as f:
        return [
            {k: (v if k == "phase" else float(v)) for k, v in r.items()}
            for r in csv.DictReader(f, delimiter="\t")
        ]


def _f(r: Row, key: str) -> float:
    v = r[key]
    assert isinstance(v, float)
    return v


def in_flight(rows: Iterable[Row], phases: Iterable[str]) -> list[Row]:
    """Rows of these phases with the vehicle more than 0.3 m up (truth)."""
    ph = set(phases)
    return [r for r in rows if r["phase"] in ph and _f(r, "truth_up") > 0.3]


def error_stats(rows: list[Row]) -> dict[str, float]:
    """Truth minus estimate in flight: vertical spread and 1-sigma, horizontal median,
    max and wander (per-axis 1-sigma about the flight's mean, combined), and the spread
    of ``ekf_up - rel_alt`` (LOCAL_POSITION_NED against GLOBAL_POSITION_INT)."""
    dv = [_f(r, "truth_up") - _f(r, "ekf_up") for r in rows]
    de = [_f(r, "truth_e") - _f(r, "ekf_e") for r in rows]
    dn = [_f(r, "truth_n") - _f(r, "ekf_n") for r in rows]
    dh = [math.hypot(e, n) for e, n in zip(de, dn, strict=True)]
    off = [_f(r, "ekf_up") - _f(r, "rel_alt") for r in rows]
    return {
        "v_spread": max(dv) - min(dv),
        "v_sd": statistics.pstdev(dv),
        "h_median": statistics.median(dh),
        "h_max": max(dh),
        "h_wander": math.hypot(statistics.pstdev(de), statistics.pstdev(dn)),
        "rel_offset_spread": max(off) - min(off),
    }


def hold_stats(rows: list[Row], windows: list[tuple[str, float, float, float]]) -> dict:
    """How far PX4 held its *estimate* from a position setpoint: for each (phase, seconds
    from the phase's end, setpoint east, north), the largest vertical and horizontal
    distance of the estimate from the setpoint in that window (2 m up)."""
    v: list[float] = []
    h: list[float] = []
    for phase, last, sp_e, sp_n in windows:
        rs = [r for r in rows if r["phase"] == phase]
        t_end = _f(rs[-1], "t")
        for r in rs:
            if _f(r, "t") >= t_end - last:
                v.append(abs(_f(r, "ekf_up") - 2.0))
                h.append(math.hypot(_f(r, "ekf_e") - sp_e, _f(r, "ekf_n") - sp_n))
    return {"v_hold": max(v), "h_hold": max(h)}


def mismatches(sim: dict[str, float], rec: dict[str, float], keys: Iterable[str]) -> list[str]:
    """The statistics outside a factor of two of the recording's."""
    out = []
    for k in keys:
        ratio = sim[k] / rec[k]
        if not 1.0 / FACTOR <= ratio <= FACTOR:
            out.append(f"{k}: sim {sim[k]:.2f} vs recorded {rec[k]:.2f} (x{ratio:.2f})")
    return out


def pooled(stats: list[dict[str, float]]) -> dict[str, float]:
    return {k: statistics.mean(s[k] for s in stats) for k in stats[0]}


# ----------------------------------------------------------------- flights
class Flight:
    """A pymavlink-style client on the harness: a setpoint stream, a log with the
    recorder's columns (truth from the simulator, EKF from the messages)."""

    def __init__(self, seed: int, model: EstimatorModel | None) -> None:
        opts = {} if model is None else {"estimator": model}
        # the other streams at 1/10 of PX4's rates: the log needs only these two (fast)
        self.h = Harness("px4", seed=seed, telemetry_scale=0.1, **opts)
        self.rows: list[Row] = []
        self.h.run(5.0)  # the recorder waited for ready + 3 s
        # LOCAL_POSITION_NED and GLOBAL_POSITION_INT at 10 Hz, sent in the same tick (off
        # first: a new interval keeps the old phase), so their heights can be compared
        for mid in (32, 33):
            assert self.h.cmd(511, mid, -1) == 0
        for mid in (32, 33):
            assert self.h.cmd(511, mid, 100_000) == 0
        self.h.run(0.5)
        self._latest()
        self.n0, self.e0 = self.lp.x, self.lp.y  # the recorder's hold point: the EKF at start

    def _latest(self) -> None:
        """Keep the latest EKF messages (as the recorder does), drop the rest."""
        for m in self.h.out:
            t = m.get_type()
            if t == "LOCAL_POSITION_NED":
                self.lp = m
            elif t == "GLOBAL_POSITION_INT":
                self.gp = m
        self.h.out.clear()

    def stream(self, phase: str, seconds: float, send: Callable[[], None]) -> None:
        """Send a setpoint at 25 Hz (two 20 ms ticks apart; the recorder sent 20 Hz) for
        ``seconds``, logging at 12.5 Hz."""
        h = self.h
        for i in range(round(seconds * 25)):
            send()
            h.run(0.04)
            self._latest()
            if i % 2:
                lp, gp = self.lp, self.gp
                te, tn, tu = h.v.position
                self.rows.append(
                    {
                        "t": h.t,
                        "phase": phase,
                        "truth_up": tu,
                        "ekf_up": -lp.z,
                        "rel_alt": gp.relative_alt / 1000.0,
                        "truth_e": te,
                        "truth_n": tn,
                        "ekf_e": lp.y,
                        "ekf_n": lp.x,
                    }
                )

    def pos(self, north: float, east: float) -> Callable[[], None]:
        n, e = self.n0 + north, self.e0 + east
        return lambda: self.h.local(POS, x=n, y=e, z=-2.0)

    def mixed(self, vn: float, ve: float) -> Callable[[], None]:
        return lambda: self.h.local(MIXED, vx=vn, vy=ve, z=-2.0)

    def arm_offboard(self) -> None:
        self.stream("arm", 1.0, self.pos(0.0, 0.0))
        assert self.h.cmd(176, 1, 6) == 0  # OFFBOARD
        assert self.h.cmd(400, 1) == 0  # arm


def fly_run1(seed: int, model: EstimatorModel | None) -> Flight:
    f = Flight(seed, model)
    f.arm_offboard()
    f.stream("climb_hold_2m", 40.0, f.pos(0.0, 0.0))
    f.stream("east_3m_hold", 30.0, f.pos(0.0, 3.0))
    return f


SDK_PHASES = (
    # (phase, seconds, north, east) of the estimate's path in run 2 (the SDK moved
    # 2.8 m north, 1.8 m west, 3.0 m south and 0.6 m east, holding 10 s after each)
    ("takeoff", 12.0, 0.0, 0.0),
    ("hold", 10.0, 0.0, 0.0),
    ("move_x3", 4.0, 3.0, 0.0),
    ("hold", 10.0, 3.0, 0.0),
    ("move_y2", 3.0, 3.0, -2.0),
    ("hold", 10.0, 3.0, -2.0),
    ("move_x-3_yaw90", 5.0, 0.0, -2.0),
    ("hold", 10.0, 0.0, -2.0),
    ("velocity_east_2s", 2.0, 0.0, -1.0),
    ("hold", 10.0, 0.0, -1.0),
)
SDK_JUDGED = sorted({p for p, *_ in SDK_PHASES})


def fly_sdk_profile(seed: int, model: EstimatorModel | None) -> list[Row]:
    f = Flight(seed, model)
    f.arm_offboard()
    for phase, seconds, n, e in SDK_PHASES:
        f.stream(phase, seconds, f.pos(n, e))
    return f.rows


VEL_PHASES = (("mixed_east_0.5_z2", (0.0, 0.5)), ("mixed_north_0.5_z2", (0.5, 0.0)))
ZERO_PHASE = "mixed_zero_z2"


def fly_mixed(seed: int, model: EstimatorModel | None) -> list[Row]:
    f = Flight(seed, model)
    f.arm_offboard()
    f.stream("climb_hold_2m", 20.0, f.pos(0.0, 0.0))
    for phase, (vn, ve) in VEL_PHASES:
        f.stream(phase, 10.0, f.mixed(vn, ve))
    f.stream(ZERO_PHASE, 20.0, f.mixed(0.0, 0.0))
    return f.rows


def displacement(rows: list[Row], phase: str) -> tuple[float, float]:
    """The estimate's east/north displacement over one phase."""
    rs = [r for r in rows if r["phase"] == phase]
    return (
        _f(rs[-1], "ekf_e") - _f(rs[0], "ekf_e"),
        _f(rs[-1], "ekf_n") - _f(rs[0], "ekf_n"),
    )


def tracking_stats(runs: list[list[Row]]) -> dict[str, float]:
    """Velocity tracking over runs: the mean distance along and across the commanded
    direction in the 10 s phases, the mean distance moved in the 20 s at zero velocity,
    and the largest height-estimate error from 2 m while flying velocities."""
    along, cross, zero, height = [], [], [], []
    for rows in runs:
        for phase, (vn, ve) in VEL_PHASES:
            de, dn = displacement(rows, phase)
            ue, un = ve / math.hypot(ve, vn), vn / math.hypot(ve, vn)
            along.append(de * ue + dn * un)
            cross.append(abs(-de * un + dn * ue))
        zero.append(math.hypot(*displacement(rows, ZERO_PHASE)))
        height += [abs(_f(r, "ekf_up") - 2.0) for r in rows if str(r["phase"]).startswith("mixed")]
    return {
        "along": statistics.mean(along),
        "cross": statistics.mean(cross),
        "zero": statistics.mean(zero),
        "height": max(height),
    }


# ----------------------------------------------------------------- run 1
RUN1_PHASES = ("climb_hold_2m", "east_3m_hold")
ERROR_KEYS = ("v_spread", "v_sd", "h_median", "h_max", "h_wander")


def run1_windows(e0: float = 0.0, n0: float = 0.0) -> list[tuple[str, float, float, float]]:
    # the last 25 s of each phase (after the climb and the 3 m step)
    return [("climb_hold_2m", 25.0, e0, n0), ("east_3m_hold", 25.0, e0 + 3.0, n0)]


def _run1_stats(
    model: EstimatorModel | None, seeds: tuple[int, ...] = SEEDS
) -> tuple[dict[str, float], dict[str, float]]:
    err, hold = [], []
    for seed in seeds:
        f = fly_run1(seed, model)
        err.append(error_stats(in_flight(f.rows, RUN1_PHASES)))
        hold.append(hold_stats(f.rows, run1_windows(f.e0, f.n0)))
    return pooled(err), pooled(hold)


@pytest.fixture(scope="module")
def run1_recorded() -> tuple[dict[str, float], dict[str, float]]:
    rows = load(RUN1)
    first = rows[0]  # the recorder's hold point: the EKF when it started
    return (
        error_stats(in_flight(rows, RUN1_PHASES)),
        hold_stats(rows, run1_windows(_f(first, "ekf_e"), _f(first, "ekf_n"))),
    )


def test_run1_recording_is_what_the_notes_say(run1_recorded: tuple) -> None:
    err, hold = run1_recorded
    assert err["v_spread"] == pytest.approx(1.29, abs=0.05)  # -0.87 .. +0.42
    assert err["h_median"] == pytest.approx(0.38, abs=0.02)
    assert err["h_max"] == pytest.approx(0.79, abs=0.02)
    assert err["rel_offset_spread"] <= 0.03  # ekf_up - rel_alt a constant 0.19-0.21
    assert hold["v_hold"] < 0.45  # PX4 holds its estimate near the setpoint


def test_run1_position_hold_estimate_error_replays(run1_recorded: tuple) -> None:
    rec_err, rec_hold = run1_recorded
    sim_err, sim_hold = _run1_stats(None)
    bad = mismatches(sim_err, rec_err, ERROR_KEYS)
    bad += mismatches(sim_hold, rec_hold, ("v_hold", "h_hold"))
    assert not bad, bad
    # LOCAL_POSITION_NED and GLOBAL_POSITION_INT are the same EKF output: their height
    # differs by the constant home offset (set at arming), as recorded
    assert sim_err["rel_offset_spread"] < 0.01


def test_run1_replay_fails_with_todays_inflight_error(run1_recorded: tuple) -> None:
    rec_err, rec_hold = run1_recorded
    sim_err, sim_hold = _run1_stats(TODAY, TODAY_SEEDS)
    bad = mismatches(sim_err, rec_err, ERROR_KEYS)
    bad += mismatches(sim_hold, rec_hold, ("v_hold", "h_hold"))
    failed = {b.split(":")[0] for b in bad}
    # the estimate stays within a few decimetres of the truth, and PX4 holds it tighter
    assert {"v_spread", "v_sd", "h_max", "v_hold", "h_hold"} <= failed, bad


# ----------------------------------------------------------------- run 2
@pytest.fixture(scope="module")
def sdk_recorded() -> dict[str, float]:
    return error_stats(in_flight(load(SDK), SDK_JUDGED))


def _sdk_stats(
    model: EstimatorModel | None, seeds: tuple[int, ...] = SDK_SEEDS
) -> dict[str, float]:
    return pooled([error_stats(in_flight(fly_sdk_profile(s, model), SDK_JUDGED)) for s in seeds])


def test_sdk_mission_recording_is_what_the_notes_say(sdk_recorded: dict) -> None:
    assert sdk_recorded["v_spread"] > 1.2  # -0.9 .. +0.6 m
    assert sdk_recorded["h_max"] == pytest.approx(0.79, abs=0.03)
    assert sdk_recorded["rel_offset_spread"] <= 0.03


def test_sdk_mission_estimate_error_replays(sdk_recorded: dict) -> None:
    sim = _sdk_stats(None)
    bad = mismatches(sim, sdk_recorded, ERROR_KEYS)
    assert not bad, bad
    assert sim["rel_offset_spread"] < 0.01


def test_sdk_mission_replay_fails_with_todays_inflight_error(sdk_recorded: dict) -> None:
    bad = mismatches(_sdk_stats(TODAY, SDK_SEEDS[:2]), sdk_recorded, ERROR_KEYS)
    failed = {b.split(":")[0] for b in bad}
    assert {"v_spread", "v_sd", "h_max"} <= failed, bad


# ----------------------------------------------------------------- runs 3-4
VEL_SEEDS = (0, 1, 2, 3, 4, 5)


@pytest.fixture(scope="module")
def tracking_recorded() -> dict[str, float]:
    return tracking_stats([load(p) for p in VEL_RUNS])


def test_velocity_recordings_are_what_the_notes_say(tracking_recorded: dict) -> None:
    # 0.36, 0.94 m east and 3.66, 1.59 m north of 5 m; 1.52, 1.60, 0.65, 2.00 m across
    assert tracking_recorded["along"] == pytest.approx((0.35 + 0.94 + 3.65 + 1.59) / 4, abs=0.05)
    assert tracking_recorded["cross"] == pytest.approx((1.51 + 1.60 + 0.65 + 2.00) / 4, abs=0.05)
    assert tracking_recorded["height"] < 0.36  # the height, a position, held meanwhile


def test_px4_tracks_velocity_setpoints_as_loosely_as_recorded(tracking_recorded: dict) -> None:
    sim = tracking_stats([fly_mixed(s, None) for s in VEL_SEEDS])
    bad = mismatches(sim, tracking_recorded, ("along", "cross", "zero", "height"))
    assert not bad, bad


def test_velocity_replay_fails_with_todays_inflight_error(tracking_recorded: dict) -> None:
    sim = tracking_stats([fly_mixed(s, TODAY) for s in VEL_SEEDS[:3]])
    bad = mismatches(sim, tracking_recorded, ("along", "cross", "zero", "height"))
    failed = {b.split(":")[0] for b in bad}
    assert "along" in failed, bad  # today a velocity setpoint is flown almost exactly


def test_only_local_frame_velocities_are_over_read() -> None:
    """Recorded 1 m/s for 3 s: LOCAL_NED moved 0.57-0.82 m, BODY_NED 1.86 m
    (observations.md §4), and the SDK's BODY_NED velocity PID moved 3 m in 3 s (run 2)."""
    model = replace(TODAY, vel_sp_overread=PX4_SIH.vel_sp_overread)
    moved = {}
    for frame in (1, 8):  # LOCAL_NED, BODY_NED (heading north: forward is north)
        f = Flight(0, model)
        f.arm_offboard()
        f.stream("climb_hold_2m", 12.0, f.pos(0.0, 0.0))
        n0 = f.h.v.estimate[1]
        h = f.h
        f.stream("north", 3.0, lambda h=h, fr=frame: h.local(0x0DC7, frame=fr, vx=1.0))
        moved[frame] = f.h.v.estimate[1] - n0
    assert 0.6 < moved[1] < 1.6, moved
    assert moved[8] > 2.2, moved
