"""One driver per rate: the PID moves of one event loop are stepped by one task.

On a ManualClock (no real time): two moves flying at once have their ticks run by one
task that is neither move's own, in the same turns of the event loop; a move whose tick
fails ends with that error while the other flies on to its target; a move whose
setpoint send suspends finishes that send in its own task while the other keeps its
rate; a cancelled move is never stepped again.
"""

from __future__ import annotations

import anyio
import anyio.lowlevel
import pytest

from nectar_async.clock import ManualClock
from nectar_async.control.pid import PositionPIDConfig
from nectar_async.types import AltitudeSource, LandedState, LocalPose, TargetFrame, Vec3
from nectar_async.vehicle.navigator import VehicleNavigator, pid_drivers
from nectar_async.vehicle.targets import AltitudeResolution, PidTarget
from tests.vehicle.test_state_machines_clock import ModelPort, ModelVehicle

PID_CFG = PositionPIDConfig.from_preset("px4", "position_sim_outdoor")


def _target(x: float, y: float, z: float) -> PidTarget:
    return PidTarget(
        Vec3(x, y, z), (True, True, True), 0.0, None, AltitudeResolution(AltitudeSource.AUTO, None)
    )


def _airborne(clock: ManualClock, y: float) -> ModelPort:
    v = ModelVehicle(clock)
    v.armed, v.landed, v.position = True, LandedState.IN_AIR, Vec3(0.0, y, 2.0)
    v.telemetry.local_pose.publish(LocalPose(v.position, 0.0, Vec3(), timestamp=0.0))
    return ModelPort(v)


class _Reader:
    """A pose reader recording the task and the time of every tick that reads it."""

    def __init__(self, port: ModelPort, fail_at: float | None = None) -> None:
        self.port = port
        self.fail_at = fail_at
        self.calls: list[tuple[float, object]] = []

    def __call__(self) -> LocalPose | None:
        now = self.port.clock.monotonic()
        self.calls.append((now, anyio.get_current_task().id))
        if self.fail_at is not None and now >= self.fail_at:
            raise RuntimeError("pose reader broke")
        return self.port.telemetry.local_pose.value


async def test_two_moves_share_one_driver_and_a_failing_tick_ends_only_its_move() -> None:
    clock = ManualClock()
    port_a, port_b = _airborne(clock, 0.0), _airborne(clock, 10.0)
    read_a, read_b = _Reader(port_a), _Reader(port_b, fail_at=1.0)
    own: dict[str, object] = {}
    outcome: dict[str, object] = {}
    drivers_seen: list[list[tuple[float, int]]] = []

    async def fly(name: str, port: ModelPort, reader: _Reader, x: float, y: float) -> None:
        own[name] = anyio.get_current_task().id
        try:
            outcome[name] = await VehicleNavigator(port).navigate_pid(
                _target(x, y, 2.0), pose=reader, precision=0.1, timeout=30.0, pid_config=PID_CFG
            )
        except RuntimeError as exc:
            outcome[name] = exc

    def watch(now: float, dt: float) -> None:
        if 0.5 <= now < 0.52:
            drivers_seen.append(pid_drivers())

    clock.on_advance(watch)
    async with anyio.create_task_group() as tg:
        tg.start_soon(fly, "a", port_a, read_a, 3.0, 0.0)
        tg.start_soon(fly, "b", port_b, read_b, 3.0, 10.0)
    # a flew to its target; b ended with its reader's error, only b
    assert outcome["a"] is True
    assert isinstance(outcome["b"], RuntimeError) and str(outcome["b"]) == "pose reader broke"
    assert port_a.v.position.x == pytest.approx(3.0, abs=0.15)
    assert read_a.calls[-1][0] > 2.0  # a flew on long after b failed at 1 s
    # one driver for both (100 Hz, two moves) while both flew
    assert drivers_seen and all(d == [(0.01, 2)] for d in drivers_seen)
    # after the first tick (in the caller's task), every tick of both ran in one task that
    # is neither move's, at the same instants
    tick_tasks_a = {task for t, task in read_a.calls[2:]}
    tick_tasks_b = {task for t, task in read_b.calls[2:]}
    assert len(tick_tasks_a) == 1 and tick_tasks_a == tick_tasks_b
    assert own["a"] not in tick_tasks_a and own["b"] not in tick_tasks_b
    times_b = [t for t, _ in read_b.calls[2:]]
    times_a = [t for t, _ in read_a.calls[2:] if t <= times_b[-1]]
    assert times_a == times_b and len(times_b) >= 90
    assert pid_drivers() == []  # the last move out stopped the driver


async def test_a_suspending_send_stalls_only_its_own_move() -> None:
    """b's setpoint send waits 0.3 s at 1 s (a slow transport): b finishes that send in its
    own task; a keeps its 100 Hz meanwhile, and b flies on afterwards (time moved by hand
    in 1 ms steps: every task runs between the steps)."""
    clock = ManualClock(autojump=False)
    port_a, port_b = _airborne(clock, 0.0), _airborne(clock, 10.0)
    read_a, read_b = _Reader(port_a), _Reader(port_b)
    send_b = port_b.velocity
    stalled: list[tuple[float, float]] = []

    async def slow_velocity(velocity: Vec3, frame: TargetFrame, **kw: float | None) -> None:
        now = clock.monotonic()
        if now >= 1.0 and not stalled:
            await clock.sleep(0.3)
            stalled.append((now, clock.monotonic()))
        await send_b(velocity, frame, **kw)  # type: ignore[arg-type]

    port_b.velocity = slow_velocity  # type: ignore[method-assign]
    results: list[bool] = []

    async def fly(port: ModelPort, reader: _Reader, x: float, y: float) -> None:
        results.append(
            await VehicleNavigator(port).navigate_pid(
                _target(x, y, 2.0), pose=reader, precision=0.1, timeout=30.0, pid_config=PID_CFG
            )
        )

    async with anyio.create_task_group() as tg:
        tg.start_soon(fly, port_a, read_a, 4.0, 0.0)
        tg.start_soon(fly, port_b, read_b, 4.0, 10.0)
        while len(results) < 2 and clock.monotonic() < 30.0:
            clock.advance(0.001)
            for _ in range(5):
                await anyio.lowlevel.checkpoint()
    assert results == [True, True]
    ((t0, t1),) = stalled
    assert t1 - t0 == pytest.approx(0.3, abs=0.002)
    during_a = [t for t, _ in read_a.calls if t0 < t < t1]
    during_b = [t for t, _ in read_b.calls if t0 < t < t1]
    assert len(during_a) >= 28 and during_b == []  # a ticked at 100 Hz, b waited
    assert read_b.calls[-1][0] > t1 + 0.5  # and b flew on


async def test_a_cancelled_move_is_not_stepped_again() -> None:
    clock = ManualClock()
    port_a, port_b = _airborne(clock, 0.0), _airborne(clock, 10.0)
    read_a, read_b = _Reader(port_a), _Reader(port_b)
    reached: list[bool] = []

    async def fly_a() -> None:
        reached.append(
            await VehicleNavigator(port_a).navigate_pid(
                _target(4.0, 0.0, 2.0), pose=read_a, precision=0.1, timeout=30.0,
                pid_config=PID_CFG,
            )
        )  # fmt: skip

    async def fly_b() -> None:
        with clock.move_on_after(0.5):
            await VehicleNavigator(port_b).navigate_pid(
                _target(40.0, 10.0, 2.0), pose=read_b, precision=0.1, timeout=30.0,
                pid_config=PID_CFG,
            )  # fmt: skip
        await anyio.lowlevel.checkpoint()

    async with anyio.create_task_group() as tg:
        tg.start_soon(fly_a)
        tg.start_soon(fly_b)
    assert reached == [True]
    assert read_b.calls[-1][0] <= 0.5
    assert read_a.calls[-1][0] > 1.0


class _Boom(BaseException):
    """Not an Exception: the driver does not catch it."""


async def test_moves_fly_on_alone_when_their_driver_stops() -> None:
    """A BaseException out of a tick stops the driver itself; the other move goes on
    with its own deadlines and arrives, the failing one ends with it in its own task."""
    clock = ManualClock()
    port_a, port_b = _airborne(clock, 0.0), _airborne(clock, 10.0)
    read_a = _Reader(port_a)
    outcome: dict[str, object] = {}

    def read_b() -> LocalPose | None:
        if clock.monotonic() >= 1.0:
            raise _Boom
        return port_b.telemetry.local_pose.value

    async def fly(name: str, port: ModelPort, reader: object, x: float, y: float) -> None:
        try:
            outcome[name] = await VehicleNavigator(port).navigate_pid(
                _target(x, y, 2.0), pose=reader, precision=0.1, timeout=30.0,  # type: ignore[arg-type]
                pid_config=PID_CFG,
            )  # fmt: skip
        except _Boom as exc:
            outcome[name] = exc

    async with anyio.create_task_group() as tg:
        tg.start_soon(fly, "a", port_a, read_a, 3.0, 0.0)
        tg.start_soon(fly, "b", port_b, read_b, 3.0, 10.0)
    assert outcome["a"] is True and isinstance(outcome["b"], _Boom)
    assert read_a.calls[-1][0] > 2.0
    later = {task for t, task in read_a.calls if t > 1.1}
    assert len(later) == 1 and later != {task for t, task in read_a.calls[2:10]}
    assert pid_drivers() == []
