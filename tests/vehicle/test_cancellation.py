"""Cancelling a public coroutine at a random moment always leaves a held, usable vehicle.

A seeded sequence picks a motion (PID moves, a yaw-first move, a velocity
segment, a setpoint move, the return home, a landing) and cancels it after a
random delay, many times across one flight. After each cancellation the vehicle
must hold where it is (judged on the simulator's truth), be back in the SDK's
control mode (a cancelled landing climbs no further down), and the next call must
work. Both personalities.
"""

from __future__ import annotations

import math
import random
from collections.abc import Awaitable, Callable
from typing import Any

import anyio
import pytest

from nectar_async.types import MoveReference, NavigationMethod
from nectar_async.vehicle import VehicleDrone

from .flight_helpers import FIRMWARES, enu, flight

pytestmark = [pytest.mark.flight, pytest.mark.timeout(240)]

TAKEOFF = MoveReference.TAKEOFF
Step = Callable[[VehicleDrone], Awaitable[Any]]
STEPS: list[tuple[str, Step]] = [
    ("move_to(x=2)", lambda d: d.move_to(x=2.0)),
    ("move_to(y=-1.5, yaw=60)", lambda d: d.move_to(y=-1.5, yaw=60.0)),
    ("move_to(z=0.7)", lambda d: d.move_to(z=0.7)),
    ("move_velocity(vx=0.8, 3 s)", lambda d: d.move_velocity(vx=0.8, duration=3.0)),
    ("move_to(home)", lambda d: d.move_to(x=0.0, y=0.0, reference=TAKEOFF)),
    ("move_to(x=1.5, POSITION)", lambda d: d.move_to(x=1.5, method=NavigationMethod.POSITION)),
    ("land", lambda d: d.land()),
]
ROUNDS = 8
HOLD_TOL = 0.4  # m over 2 s, after 1.5 s to brake, judged on the estimate
TRUTH_EXTRA = {"ardupilot": 0.0, "px4": 0.5}
"""On the truth, on top: how far PX4's in-flight estimate error moves within 2 s (up to
0.39-0.48 m in the two in-flight recordings, px4-sih-1.16/altitude-in-flight.md)."""


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_random_cancellation_always_leaves_a_hold(firmware: str) -> None:
    rng = random.Random(f"cancel-{firmware}")
    control_mode = "GUIDED" if firmware == "ardupilot" else "OFFBOARD"
    cancelled: list[str] = []
    async with flight(firmware) as (_sim, v, drone):
        assert await drone.takeoff(2.0)
        for _ in range(ROUNDS):
            name, step = rng.choice(STEPS)
            delay = rng.uniform(0.05, 2.0)
            with anyio.move_on_after(delay) as scope:
                await step(drone)
            if not scope.cancelled_caught:
                if not drone.is_airborne:  # the landing completed before the cancel
                    assert await drone.takeoff(2.0)
                continue
            cancelled.append(f"{name} after {delay:.2f} s")
            await anyio.sleep(1.5)  # brake
            p0, e0 = enu(v), drone.local_pose.value
            await anyio.sleep(2.0)
            moved, e1 = math.dist(enu(v), p0), drone.local_pose.value
            assert e0 is not None and e1 is not None
            est = (e1.position - e0.position).norm()
            what = f"{name} cancelled after {delay:.2f} s: drifted {moved:.2f} m ({est:.2f} m est.)"
            assert est < HOLD_TOL, what
            assert moved < HOLD_TOL + TRUTH_EXTRA[firmware], what
            assert drone.mode == control_mode, f"{name}: mode {drone.mode} after the cancel"
            assert drone.is_armed
            if enu(v)[2] < 1.0:  # a cancelled landing: climb back before the next round
                assert await drone.move_to(z=2.0, reference=TAKEOFF)
        assert len(cancelled) >= 3, cancelled
        # still usable: fly home and land
        assert await drone.move_to(x=0.0, y=0.0, reference=TAKEOFF, precision=0.3)
        assert await drone.land()
