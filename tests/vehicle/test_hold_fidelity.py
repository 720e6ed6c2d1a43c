"""Hold what is not moved, judged by the simulator's ground truth.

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
HOLD_S = 3.0
BRAKE_S = 1.0  # a hold is judged once the vehicle has braked from the motion before it
BOTH_AXES = (math.nan, math.nan)  # a move that drives x and y: no held horizontal axis


@dataclass
class Truth:
    """The simulator's true position, sampled at 25 Hz while the mission runs."""

    v: Any
    samples: list[tuple[float, tuple[float, float, float]]] = field(default_factory=list)

    async def run(self) -> None:
        while True:
            self.samples.append((anyio.current_time(), enu(self.v)))
            await anyio.sleep(0.04)

    def since(self, t0: float) -> list[tuple[float, float, float]]:
        return [p for t, p in self.samples if t >= t0]


@dataclass
class Verdict:
    name: str
    alt_dev: float
    cross_dev: float


@dataclass
class Mission:
    drone: VehicleDrone
    truth: Truth
    verdicts: list[Verdict] = field(default_factory=list)

    def _judge(self, name: str, t0: float, start: tuple, direction: tuple | None) -> None:
        track = self.truth.since(t0)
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
        self.verdicts.append(Verdict(name, alt, cross))

    async def segment(self, name: str, coro: Any, direction: tuple | None) -> None:
        t0 = anyio.current_time()
        start = enu(self.truth.v)
        await coro
        self._judge(name, t0, start, direction)
        # the hold that follows the motion, once braked
        await anyio.sleep(BRAKE_S)
        t1 = anyio.current_time()
        start = enu(self.truth.v)
        await anyio.sleep(HOLD_S)
        self._judge(f"hold after {name}", t1, start, None)

    def failures(self) -> list[Verdict]:
        return [v for v in self.verdicts if v.alt_dev > ALT_TOL or v.cross_dev > CROSS_TOL]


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
    return "; ".join(f"{v.name}: alt {v.alt_dev:.2f} cross {v.cross_dev:.2f}" for v in m.verdicts)


async def test_px4_recorded_worst_case_velocity_error_does_not_sink_the_vehicle() -> None:
    """The recorded 0.15 m/s velocity-estimate error, pinned: a zero vertical velocity would
    sink the vehicle 0.15 m every second of every z=None move (today's code lost > 0.5 m)."""
    async with mission("px4") as (v, m):
        v.set_velocity_error(east=0.1, north=-0.1, up=0.15)
        await _fly(v, m)
        print(_report(m))  # the figures, for -s
        assert not m.failures(), _report(m)
        assert len(m.verdicts) == 10


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_realistic_defaults_hold_every_unmoved_axis(firmware: str) -> None:
    async with mission(firmware, seed=11) as (v, m):
        await _fly(v, m)
        print(_report(m))  # the figures, for -s
        assert not m.failures(), _report(m)
