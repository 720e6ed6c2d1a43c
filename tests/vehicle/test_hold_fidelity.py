"""Hold what is not moved, judged by the estimate and by the simulator's ground truth.

On real PX4 a zero-velocity setpoint is not a hold: the velocity loop tracks an
estimate whose error walks by about ±0.15 m/s, and a mission whose ``z=None``
moves sent vz = 0 sank to the ground mid-flight
(``data/px4-sih-1.16/velocity-hold.md``). The simulator's defaults reproduce
that estimator; these flights check, on the true position, that every
``z=None`` move, the yaw-first phase, every hold between motions and a 10 s
``move_velocity(vx=1)`` keep the altitude within 0.3 m of its starting value
and the held horizontal axis (the cross-track of the straight path) within
0.5 m: the tolerances of the issue, taken from the recorded position hold
(±0.3 m).

Those tolerances judge the autopilot's *estimate* (what a real user can see, and
what PX4 holds). In flight PX4's estimate is off the truth by -0.9 .. +0.4 m
vertically and up to 0.8 m horizontally, wandering over tens of seconds
(``data/px4-sih-1.16/altitude-in-flight.md``; the simulator reproduces it), so the
truth is judged within the tolerance plus that error: no client can hold the
truth tighter than the estimate allows.
"""

from __future__ import annotations

import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from typing import Any

import anyio
import pytest

from nectar_async.types import MoveReference
from nectar_async.vehicle import VehicleDrone

from .flight_helpers import FIRMWARES, enu, flight

pytestmark = [pytest.mark.flight, pytest.mark.timeout(200)]

ALT_TOL = 0.3
CROSS_TOL = 0.5
EST_ERR_V = 0.9  # recorded in-flight |truth - estimate|, PX4 SIH (ArduPilot: ~0)
EST_ERR_H = 0.8
HOLD_S = 3.0
BRAKE_S = 1.0  # a hold is judged once the vehicle has braked from the motion before it
BOTH_AXES = (math.nan, math.nan)  # a move that drives x and y: no held horizontal axis


@dataclass
class Truth:
    """The simulator's true position, sampled at 25 Hz while the mission runs."""

    v: Any
    samples: list[tuple[float, tuple[float, float, float]]] = field(default_factory=list)
    estimates: list[tuple[float, tuple[float, float, float]]] = field(default_factory=list)

    async def run(self) -> None:
        while True:
            now = anyio.current_time()
            self.samples.append((now, enu(self.v)))
            e = self.v.estimate
            self.estimates.append((now, (float(e[0]), float(e[1]), float(e[2]))))
            await anyio.sleep(0.04)

    def since(self, t0: float, estimate: bool = False) -> list[tuple[float, float, float]]:
        return [p for t, p in (self.estimates if estimate else self.samples) if t >= t0]


@dataclass
class Verdict:
    name: str
    alt_dev: float
    cross_dev: float
    estimate: bool = False  # judged on the estimate (else the truth)


@dataclass
class Mission:
    drone: VehicleDrone
    truth: Truth
    verdicts: list[Verdict] = field(default_factory=list)

    def _judge(
        self, name: str, t0: float, start: tuple, direction: tuple | None, est: bool = False
    ) -> None:
        track = self.truth.since(t0, est)
        assert track, name
        alt = max(abs(p[2] - start[2]) for p in track)
        if direction is BOTH_AXES:  # nothing horizontal is held: judge the altitude only
            cross = 0.0
        elif direction is None:  # a hold: horizontal distance from the start
            cross = max(math.hypot(p[0] - start[0], p[1] - start[1]) for p in track)
        else:  # a straight path: distance from the line through start along direction
            dx, dy = direction
            n = math.hypot(dx, dy)
            ux, uy = dx / n, dy / n
            cross = max(abs((p[0] - start[0]) * uy - (p[1] - start[1]) * ux) for p in track)
        self.verdicts.append(Verdict(name, alt, cross, est))

    def _start(self) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        return enu(self.truth.v), tuple(float(c) for c in self.truth.v.estimate)

    async def segment(self, name: str, coro: Any, direction: tuple | None) -> None:
        t0 = anyio.current_time()
        start, start_est = self._start()
        await coro
        self._judge(name, t0, start, direction)
        self._judge(name, t0, start_est, direction, est=True)
        # the hold that follows the motion, once braked
        await anyio.sleep(BRAKE_S)
        t1 = anyio.current_time()
        start, start_est = self._start()
        await anyio.sleep(HOLD_S)
        self._judge(f"hold after {name}", t1, start, None)
        self._judge(f"hold after {name}", t1, start_est, None, est=True)

    def failures(self) -> list[Verdict]:
        """The estimate within the tolerances; the truth within them plus the recorded
        in-flight estimate error."""
        return [
            v
            for v in self.verdicts
            if v.alt_dev > ALT_TOL + (0.0 if v.estimate else EST_ERR_V)
            or v.cross_dev > CROSS_TOL + (0.0 if v.estimate else EST_ERR_H)
        ]


@asynccontextmanager
async def mission(firmware: str, **sim_kwargs: Any) -> AsyncIterator[tuple[Any, Mission]]:
    async with flight(firmware, sim_kwargs=sim_kwargs) as (_sim, v, drone):
        truth = Truth(v)
        async with anyio.create_task_group() as tg:
            tg.start_soon(truth.run)
            yield v, Mission(drone, truth)
            tg.cancel_scope.cancel()


def _forward(v: Any) -> tuple[float, float]:
    return math.cos(v.yaw), math.sin(v.yaw)


async def _fly(v: Any, m: Mission) -> None:
    d = m.drone
    assert await d.takeoff(2.0)
    await m.segment("takeoff settle", anyio.sleep(0.1), None)
    await m.segment("move_to(x=3)", d.move_to(x=3.0), _forward(v))
    # yaw first: phase 1 turns in place (held), phase 2 flies 2 m along the *original* heading
    await m.segment("move_to(x=2, yaw=90)", d.move_to(x=2.0, yaw=90.0), _forward(v))
    tk = d.takeoff_pose
    assert tk is not None
    await m.segment(
        "return move_to(x=0, y=0, TAKEOFF)",
        d.move_to(x=0.0, y=0.0, reference=MoveReference.TAKEOFF, precision=0.2),
        BOTH_AXES,
    )
    await m.segment("move_velocity(vx=1, 10 s)", d.move_velocity(vx=1.0, duration=10.0),
                    _forward(v))  # fmt: skip
    assert await d.land()


def _report(m: Mission) -> str:
    return "; ".join(
        f"{v.name}{' (estimate)' if v.estimate else ''}: alt {v.alt_dev:.2f} cross "
        f"{v.cross_dev:.2f}"
        for v in m.verdicts
    )


async def test_px4_recorded_worst_case_velocity_error_does_not_sink_the_vehicle() -> None:
    """The recorded 0.15 m/s velocity-estimate error, pinned: a zero vertical velocity would
    sink the vehicle 0.15 m every second of every z=None move (today's code lost > 0.5 m)."""
    async with mission("px4") as (v, m):
        v.set_velocity_error(east=0.1, north=-0.1, up=0.15)
        await _fly(v, m)
        print(_report(m))  # the figures, for -s
        assert not m.failures(), _report(m)
        assert len(m.verdicts) == 20  # ten segments, each on the truth and the estimate


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_realistic_defaults_hold_every_unmoved_axis(firmware: str) -> None:
    async with mission(firmware, seed=11) as (v, m):
        await _fly(v, m)
        print(_report(m))  # the figures, for -s
        assert not m.failures(), _report(m)
