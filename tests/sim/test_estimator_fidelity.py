"""The simulator's default imperfections replay the recorded autopilots.

``data/px4-sih-1.16/velocity-hold.md``: on PX4 SIH a zero-velocity OFFBOARD
setpoint lets the vehicle wander by metres (down to the ground) while position
setpoints hold; GPS_RAW_INT is noisy, separate from the EKF.
``data/ardupilot-copter-4.7-sitl/velocity-hold.md``: ArduPilot's GUIDED
velocity control holds (it integrates the velocity into a position target).

The scenario of the probe script is replayed on the sans-I/O harness (no
sockets, synthetic clock): OFFBOARD + arm on a zero-velocity stream, 6 s of a
position setpoint 2 m up, 40 s of velocity (0, 0, 0), then 15 s of position
hold. Judged by the simulator's ground truth.
"""

from __future__ import annotations

import math
import statistics
from pathlib import Path

import pytest
from pymavlink import mavutil
from simharness import Harness

from nectar_async.sim.estimator import IDEAL, PX4_SIH

DATA = Path(__file__).resolve().parents[1] / "data" / "px4-sih-1.16"
PX4_TLOG = DATA / "ground-first-17s.tlog"  # excerpt of offboard-flight.tlog
PX4_PROBE = DATA / "velocity-hold-probe.txt"

VEL_ZERO = 0x0DC7  # velocity used, position/accel/yaw-rate ignored (the probe's mask)
POS_ONLY = 0x0DF8  # position used (yaw ignored)


def _stream(
    h: Harness, seconds: float, send: object, rate: float = 25.0, est: list | None = None
) -> list[tuple]:
    """Send a setpoint at ``rate`` (a whole number of 20 ms ticks) for ``seconds``; the
    true positions, one per send (and the estimated ones into ``est``)."""
    truth: list[tuple[float, float, float]] = []
    n = round(seconds * rate)
    for _ in range(n):
        send()  # type: ignore[operator]
        h.run(1.0 / rate)
        truth.append(h.v.position)
        if est is not None:
            est.append(h.v.estimate)
    return truth


def _px4_hover_then_hold(
    seed: int, est_hold: list | None = None, **opts: object
) -> tuple[list[tuple], list[tuple]]:
    h = Harness("px4", seed=seed, **opts)
    h.run(1.5)

    def zero_vel() -> None:
        h.local(VEL_ZERO, vx=0.0, vy=0.0, vz=0.0)

    def climb() -> None:
        h.local(POS_ONLY, x=0.0, y=0.0, z=-2.0)

    _stream(h, 1.0, zero_vel)
    assert h.cmd(176, 1, 6) == 0  # OFFBOARD
    assert h.cmd(400, 1) == 0  # arm
    _stream(h, 6.0, climb)
    hover = _stream(h, 40.0, zero_vel)
    _stream(h, 10.0, climb)  # fly back to the hold point
    hold = _stream(h, 15.0, climb, est=est_hold)
    return hover, hold


def _max_wander(track: list[tuple]) -> float:
    x0 = track[0]
    return max(math.dist(p, x0) for p in track)


def _probe_truth_alt(phase: str) -> list[float]:
    """Truth altitude above the ground (m) of one phase of the recorded probe."""
    rows = [line.split() for line in PX4_PROBE.read_text().splitlines() if line.strip()]
    ground = 489.40  # truth alt AMSL on the ground (velocity-hold.md)
    return [float(r[r.index("truth_alt=") + 1]) - ground for r in rows if r[1] == phase]


def test_the_recording_itself_wanders_with_zero_velocity() -> None:
    """The reference: PX4's zero-velocity hover reached the ground from 1.7 m."""
    hover = _probe_truth_alt("hover-vel0")
    assert len(hover) >= 15
    assert max(hover) - min(hover) > 1.0
    assert min(hover) < 0.05  # on the ground


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_px4_zero_velocity_hover_wanders_and_position_hold_holds(seed: int) -> None:
    est: list[tuple] = []
    hover, hold = _px4_hover_then_hold(seed, est)
    # 40 s of velocity (0, 0, 0): metres of wander (recorded 1.6 m to the ground, 4 m sideways)
    assert _max_wander(hover) > 1.0
    # 15 s of a position setpoint: PX4 holds its *estimate* at the target (recorded within
    # about ±0.25-0.4 m vertically and ±0.6 m horizontally, altitude-in-flight.md run 1)
    target = (0.0, 0.0, 2.0)
    assert all(math.dist(p, target) < 0.7 for p in est)
    # the truth is off the estimate by the in-flight estimate error (recorded up to 0.9 m
    # vertically, 0.8 m horizontally; no client can hold the truth tighter), so it is
    # judged within that, not within the 0.5 m this test allowed before issue #22
    assert all(math.dist(p, target) < 1.5 for p in hold)


def test_ideal_px4_zero_velocity_hover_holds_exactly() -> None:
    hover, hold = _px4_hover_then_hold(0, ideal=True)
    assert _max_wander(hover) < 0.05
    assert _max_wander(hold) < 0.05


def test_pinned_velocity_error_drifts_px4_but_not_ardupilot_guided() -> None:
    """The recorded worst case, 0.15 m/s of velocity-estimate error downwards."""
    px4 = Harness("px4", seed=3)
    px4.run(1.5)
    _stream(px4, 1.0, lambda: px4.local(VEL_ZERO))
    assert px4.cmd(176, 1, 6) == 0 and px4.cmd(400, 1) == 0
    _stream(px4, 8.0, lambda: px4.local(POS_ONLY, z=-3.0))
    px4.v.set_velocity_error(up=0.15)  # the estimate says 0.15 m/s up more than the truth
    track = _stream(px4, 10.0, lambda: px4.local(VEL_ZERO))
    assert track[0][2] - track[-1][2] == pytest.approx(1.5, abs=0.3)  # sinks 1.5 m in 10 s

    ap = Harness("ardupilot", seed=3)
    ap.ap_airborne(3.0)
    ap.v.set_velocity_error(up=0.15, east=0.15)
    track = _stream(ap, 10.0, lambda: ap.local(VEL_ZERO))
    # GUIDED integrates the velocity into a position target: the vehicle holds the estimate,
    # whose position error settles at error x fusion time constant (decimetres), not 1.5 m
    assert _max_wander(track) < 0.7
    assert _max_wander(track[len(track) // 2 :]) < 0.1
    ap.v.release_velocity_error()


def test_ardupilot_guided_velocity_integrates_to_a_position_target() -> None:
    h = Harness("ardupilot", seed=1)
    h.ap_airborne(3.0)
    start = h.v.position
    _stream(h, 4.0, lambda: h.local(VEL_ZERO, vx=1.0))  # 1 m/s north for 4 s
    track = _stream(h, 8.0, lambda: h.local(VEL_ZERO))
    moved = track[-1][1] - start[1]
    assert moved == pytest.approx(4.0, abs=0.6)
    assert _max_wander(track[len(track) // 2 :]) < 0.05  # stopped and held
    assert abs(track[-1][2] - start[2]) < 0.1


def _gps_alt_sd(msgs: list) -> float:
    return statistics.pstdev(m.alt / 1000.0 for m in msgs)


def test_px4_gps_raw_int_altitude_spread_matches_the_recording() -> None:
    rec = mavutil.mavlink_connection(str(PX4_TLOG))
    recorded = []
    t0 = None
    while (m := rec.recv_match(type=["GPS_RAW_INT", "HEARTBEAT"])) is not None:
        t0 = t0 if t0 is not None else m._timestamp
        if m._timestamp - t0 > 17.0:
            break  # on the ground, before the first arming: the truth does not move
        if m.get_type() == "GPS_RAW_INT" and m.fix_type >= 3 and m._timestamp - t0 > 4.0:
            recorded.append(m)
    assert len(recorded) > 50
    h = Harness("px4", seed=5)
    h.run(2.0)
    since = h.t
    h.run(15.0)
    simulated = [m for m in h.msgs("GPS_RAW_INT", since) if m.fix_type >= 3]
    ratio = _gps_alt_sd(simulated) / _gps_alt_sd(recorded)
    assert 0.5 < ratio < 2.0, ratio
    # the EKF output (GLOBAL_POSITION_INT) is much steadier than the receiver
    gpi = h.msgs("GLOBAL_POSITION_INT", since)
    assert _gps_alt_sd(gpi) < 0.5 * _gps_alt_sd(simulated)


def test_ardupilot_gps_is_noise_free_by_default_as_sitl() -> None:
    h = Harness("ardupilot", seed=2)
    h.run(3.0)
    assert h.cmd(511, 24, 100_000) == 0  # SET_MESSAGE_INTERVAL GPS_RAW_INT 10 Hz
    h.run(3.0)
    alts = {m.alt for m in h.msgs("GPS_RAW_INT", 3.5)}
    assert len(alts) == 1


def test_px4_ekf_altitude_is_offset_after_landing() -> None:
    h = Harness("px4", seed=4)
    h.px4_airborne()
    h.run(3.0)
    assert h.cmd(21) == 0  # NAV_LAND
    h.run(40.0, until=lambda v: not v.armed)
    h.run(3.0)
    assert h.v.landed
    ekf_z = -h.msgs("LOCAL_POSITION_NED", h.t - 1.0)[-1].z
    truth_z = h.v.position[2]
    # recorded: EKF z -0.4 to -1.1 m on the ground after landing ("back on the ground"
    # cannot be judged from EKF z ~ 0 on PX4)
    assert -1.4 < ekf_z - truth_z < -0.25


def test_models_are_what_the_docs_say() -> None:
    assert IDEAL.is_ideal and not PX4_SIH.is_ideal
