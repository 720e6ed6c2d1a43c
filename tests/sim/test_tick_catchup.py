"""The simulator's catch-up after a stalled event loop must not change the flight.

When the loop that runs the simulator stalls (a loaded machine, the GIL held by another
thread) for less than the skip threshold, ``Simulator._run`` runs the missed ticks back to
back: the same fixed ``dt`` per tick, but wall-clock timestamps bunched at the end of the
stall. The physics is integrated per tick, so the flight must be the one of evenly spaced
ticks; a rule that measured "was this flown on the previous tick?" in seconds saw the
stall as a gap and re-seeded ArduPilot's GUIDED velocity target from the estimate (about
0.12 m lost over a 1.5 s ``move_velocity`` for a 0.2 s stall).
"""

from __future__ import annotations

import math

from simharness import VEL_ONLY, Harness


def _fly_north(stall_at: float | None, stall: float = 0.2) -> tuple[float, float, float]:
    """Airborne, then a velocity-only setpoint (1 m/s north, NED x) re-sent at 20 Hz for
    1.5 s; with ``stall_at``, the ticks of ``stall`` seconds are run late, back to back."""
    h = Harness("ardupilot")
    h.ap_airborne(2.0)
    h.run(2.0)  # settled
    x0 = h.v.position[1]
    per_send = round(0.05 / h.dt)
    late = round(stall / h.dt)
    n = 0
    stalled = False
    while n < round(1.5 / h.dt):
        if n % per_send == 0:
            h.local(VEL_ONLY, vx=1.0)
        if stall_at is not None and not stalled and n * h.dt >= stall_at:
            stalled = True
            t_end = h.t + late * h.dt  # the loop wakes here and catches up
            for k in range(late):
                h.t = t_end + k * 1e-4
                h.v.tick(h.t, h.dt)
            n += late
            continue
        h.t += h.dt
        h.v.tick(h.t, h.dt)
        n += 1
    vn = h.v.velocity[1]
    return h.v.position[1] - x0, vn, h.ap.now


def test_catch_up_ticks_fly_the_same_guided_velocity() -> None:
    even, v_even, _ = _fly_north(None)
    late, v_late, _ = _fly_north(0.6)
    assert even > 0.9  # the reference: about 1.1 m from rest
    assert math.isclose(late, even, abs_tol=0.03), (late, even)
    assert math.isclose(v_late, v_even, abs_tol=0.05), (v_late, v_even)
