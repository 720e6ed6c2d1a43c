"""The fused setpoint path (#26): a PID move resolves once, at its start, the function that
packs and writes its setpoint, and its ticks call only that.

On a ManualClock: a move on a port whose setpoints offer a writer sends every tick through
it (the awaited ``velocity`` only for the last, zero setpoint), and still arrives; the
firmware channels' writers send exactly what their awaited ``velocity`` sends (ArduPilot's
velocity as it is, PX4's as its moving, trimmed position target); a transport whose sends
must be awaited gets no writer.
"""

from __future__ import annotations

import math
from typing import Any

import anyio
import anyio.lowlevel
import pytest

from nectar_async.clock import ManualClock
from nectar_async.control.pid import PositionPIDConfig
from nectar_async.frames import rotate_xy
from nectar_async.types import (
    AltitudeSource,
    GlobalTarget,
    LandedState,
    LocalPose,
    LocalTarget,
    TargetFrame,
    Vec3,
)
from nectar_async.vehicle.navigator import VehicleNavigator
from nectar_async.vehicle.ports import VelocityWrite
from nectar_async.vehicle.setpoints import (
    GuidedChannel,
    OffboardChannel,
    SetpointChannel,
    SetpointsNowait,
)
from nectar_async.vehicle.targets import AltitudeResolution, PidTarget
from tests.vehicle.test_state_machines_clock import ModelPort, ModelVehicle

PID_CFG = PositionPIDConfig.from_preset("px4", "position_sim_outdoor")


class _WriterPort(ModelPort):
    """A model port whose setpoints offer the fused path; counts both paths."""

    def __init__(self, vehicle: ModelVehicle) -> None:
        super().__init__(vehicle)
        self.writes = 0
        self.awaited: list[Vec3] = []

    def velocity_writer(self, frame: TargetFrame) -> VelocityWrite | None:
        assert frame is TargetFrame.BODY
        v = self.v

        def write(now: float, vx: float, vy: float, vz: float, yaw_rate: float) -> None:
            self.writes += 1
            e, n = rotate_xy(vx, vy, v.yaw)
            v.vel_cmd_world, v.yaw_rate_cmd = Vec3(e, n, vz), yaw_rate

        return write

    async def velocity(self, velocity: Vec3, frame: TargetFrame, **kw: Any) -> None:
        self.awaited.append(velocity)
        await super().velocity(velocity, frame, **kw)


async def test_a_move_ticks_through_the_writer_it_resolved_once() -> None:
    clock = ManualClock()
    v = ModelVehicle(clock)
    v.armed, v.landed, v.position = True, LandedState.IN_AIR, Vec3(0.0, 0.0, 2.0)
    v.telemetry.local_pose.publish(LocalPose(v.position, 0.0, Vec3(), timestamp=0.0))
    port = _WriterPort(v)
    target = PidTarget(
        Vec3(3.0, 1.0, 2.0),
        (True, True, True),
        0.0,
        None,
        AltitudeResolution(AltitudeSource.AUTO, None),
    )
    nav = VehicleNavigator(port)
    reached = await nav.navigate_pid(
        target, pose=lambda: port.telemetry.local_pose.value, precision=0.1, timeout=30.0,
        pid_config=PID_CFG,
    )  # fmt: skip
    result = nav.last_result
    assert reached and result is not None and result.distance <= 0.1
    ticks = nav.stats.ticks
    assert ticks > 50
    assert port.writes >= ticks - 2  # every tick but the last wrote through the writer
    assert port.awaited == [Vec3()]  # only the final stop was awaited


class _Recorder:
    """A transport's setpoint sends, awaited and not, into one list."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, object]] = []

    async def send_velocity_target(
        self, velocity: Vec3, frame: TargetFrame, *, yaw_rate: float | None, yaw: float | None
    ) -> None:
        self.sent.append(("velocity", (velocity, frame, yaw_rate, yaw)))

    async def send_local_target(self, target: LocalTarget) -> None:
        self.send_local_target_nowait(target)

    async def send_global_target(self, target: GlobalTarget) -> None:
        self.sent.append(("global", target))

    def send_local_target_nowait(self, target: LocalTarget) -> None:
        self.sent.append(("local", target))

    def velocity_writer(self, frame: TargetFrame) -> Any:
        def write(vx: float, vy: float, vz: float, yaw_rate: float) -> None:
            self.sent.append(("velocity", (Vec3(vx, vy, vz), frame, yaw_rate, None)))

        return write


class _AwaitOnly:
    async def send_velocity_target(self, *a: object, **k: object) -> None:
        await anyio.lowlevel.checkpoint()


VELOCITIES = [(1.0, 0.5, 0.25, 0.2), (0.8, -0.4, 0.0, -0.1), (0.0, 0.0, -0.3, 0.0)]


def _pose(clock: ManualClock) -> LocalPose:
    t = clock.monotonic()  # a vehicle moving east and turning, so the targets differ
    return LocalPose(Vec3(0.5 * t, 0.1, 2.0), 0.3 + 0.2 * t, Vec3(0.5, 0.0, 0.0), timestamp=t)


@pytest.mark.parametrize("kind", [GuidedChannel, OffboardChannel])
async def test_a_channel_writer_sends_what_its_velocity_sends(kind: type[SetpointChannel]) -> None:
    def run(fused: bool) -> list[tuple[str, object]]:
        clock = ManualClock()
        rec = _Recorder()
        ch = kind(rec, clock, lambda: _pose(clock))  # type: ignore[arg-type]
        write = ch.velocity_writer(TargetFrame.BODY)
        assert write is not None
        for vx, vy, vz, wz in VELOCITIES:
            clock.advance(0.01)
            if fused:
                write(clock.monotonic(), vx, vy, vz, wz)
            else:
                coro = ch.velocity(Vec3(vx, vy, vz), TargetFrame.BODY, yaw_rate=wz)
                with pytest.raises(StopIteration):
                    coro.send(None)
        return rec.sent

    fused, awaited = run(True), run(False)
    assert fused == awaited
    assert len(fused) == len(VELOCITIES)
    if kind is OffboardChannel:  # PX4: moving position targets, never a bare velocity
        assert all(k == "local" for k, _ in fused)
        last = fused[-1][1]
        assert isinstance(last, LocalTarget) and last.velocity is not None
    else:
        assert all(k == "velocity" for k, _ in fused)


def test_a_transport_whose_sends_wait_gets_no_writer() -> None:
    assert isinstance(_Recorder(), SetpointsNowait)
    assert not isinstance(_AwaitOnly(), SetpointsNowait)
    clock = ManualClock()
    for kind in (GuidedChannel, OffboardChannel):
        ch = kind(_AwaitOnly(), clock, lambda: None)  # type: ignore[arg-type]
        assert ch.velocity_writer(TargetFrame.BODY) is None
    assert math.isfinite(clock.monotonic())
