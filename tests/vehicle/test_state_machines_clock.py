"""The sequencer and the navigator on a ManualClock: deterministic, no real time.

Both state machines run on a :class:`~nectar_async.vehicle.ports.FlightPort`, not on a
drone. Here the port is a small kinematic vehicle integrated on the clock's steps
(``ManualClock.on_advance``); with ``autojump`` every sleep of the state machine moves
time at once, so a takeoff with a retry (about a minute of flight logic) runs in
milliseconds and the same inputs give the same outputs every time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import anyio
import anyio.lowlevel
import pytest

from nectar_async.clock import ManualClock
from nectar_async.control.pid import PositionPIDConfig
from nectar_async.errors import CommandRejectedError, NotArmedError, TakeoffError
from nectar_async.frames import rotate_xy, wrap_pi
from nectar_async.transport.base import TransportTelemetry
from nectar_async.types import (
    AltitudeSource,
    GlobalTarget,
    LandedState,
    LocalPose,
    LocalTarget,
    SystemStatus,
    TargetFrame,
    Vec3,
    VehicleState,
)
from nectar_async.vehicle.navigator import VehicleNavigator
from nectar_async.vehicle.sequencer import FlightSequencer
from nectar_async.vehicle.targets import AltitudeResolution, PidTarget

STEP = 0.01
"""Integration step of the model (s)."""


@dataclass
class Command:
    t: float
    kind: str
    value: object = None


@dataclass
class ModelVehicle:
    """A first-order multirotor: velocity follows the command with time constant TAU."""

    clock: ManualClock
    TAU: float = 0.25
    CLIMB_RATE: float = 1.0
    DESCENT_RATE: float = 0.7
    position: Vec3 = field(default_factory=Vec3)
    velocity: Vec3 = field(default_factory=Vec3)
    yaw: float = 0.0
    yaw_rate_cmd: float = 0.0
    armed: bool = False
    mode: str = "OFFBOARD"
    landed: LandedState = LandedState.ON_GROUND
    vel_cmd_world: Vec3 = field(default_factory=Vec3)
    climb_to: float | None = None
    landing: bool = False
    refuse_arm: int = 0
    """Refuse this many arm commands (not armable yet)."""
    ignore_takeoffs: int = 0
    """Accept but ignore this many takeoff commands (a vehicle that does not lift off)."""
    disarm_after_land: float = 1.0
    commands: list[Command] = field(default_factory=list)
    telemetry: TransportTelemetry = field(init=False)
    _landed_at: float | None = None
    _acc: float = 0.0

    def __post_init__(self) -> None:
        self.telemetry = TransportTelemetry(self.clock)
        self.clock.on_advance(self._advance)
        self._publish()

    # ---- physics on the clock
    def _advance(self, now: float, dt: float) -> None:
        self._acc += dt
        while self._acc >= STEP - 1e-12:
            self._acc -= STEP
            self._step(STEP)
        self._publish()

    def _step(self, dt: float) -> None:
        now = self.clock.monotonic()
        if not self.armed:
            self.velocity = Vec3()
            return
        cmd = self.vel_cmd_world
        if self.climb_to is not None:
            err = self.climb_to - self.position.z
            cmd = Vec3(0.0, 0.0, max(-self.CLIMB_RATE, min(self.CLIMB_RATE, 1.5 * err)))
            if abs(err) < 0.02:
                self.climb_to = None
                self.landed = LandedState.IN_AIR
                self.vel_cmd_world = Vec3()
        if self.landing:
            cmd = Vec3(0.0, 0.0, -self.DESCENT_RATE)
        a = dt / self.TAU
        v = self.velocity
        self.velocity = Vec3(
            v.x + (cmd.x - v.x) * a, v.y + (cmd.y - v.y) * a, v.z + (cmd.z - v.z) * a
        )
        p = self.position + self.velocity * dt
        if p.z <= 0.0:
            p = Vec3(p.x, p.y, 0.0)
            self.velocity = Vec3(self.velocity.x, self.velocity.y, 0.0)
            if self.landing and self._landed_at is None:
                self._landed_at = now
                self.landed = LandedState.ON_GROUND
        self.position = p
        self.yaw = wrap_pi(self.yaw + self.yaw_rate_cmd * dt)
        if self._landed_at is not None and now - self._landed_at >= self.disarm_after_land:
            self.armed = False
            self.landing = False
            self._landed_at = None

    def _publish(self) -> None:
        now = self.clock.monotonic()
        t = self.telemetry
        status = SystemStatus.ACTIVE if self.armed else SystemStatus.STANDBY
        t.state.publish(VehicleState(True, self.armed, self.mode, status, timestamp=now))
        t.local_pose.publish(LocalPose(self.position, self.yaw, self.velocity, timestamp=now))
        t.rel_alt.publish(self.position.z)
        t.landed_state.publish(self.landed)


class ModelPort:
    """The FlightPort of a ModelVehicle: the model is the command sink, the setpoint
    channel and the link; events are recorded."""

    def __init__(self, vehicle: ModelVehicle) -> None:
        self.v = vehicle
        self.events_seen: list[tuple[str, dict[str, object]]] = []
        self.takeoff_pose: LocalPose | None = None
        self.link_up = True

    # FlightPort
    @property
    def telemetry(self) -> TransportTelemetry:
        return self.v.telemetry

    @property
    def clock(self) -> ManualClock:
        return self.v.clock

    @property
    def commands(self) -> ModelPort:
        return self

    @property
    def setpoints(self) -> ModelPort:
        return self

    @property
    def events(self) -> ModelPort:
        return self

    @property
    def link(self) -> ModelPort:
        return self

    @property
    def armed(self) -> bool:
        return self.v.armed

    @property
    def mode(self) -> str:
        return self.v.mode

    @property
    def has_takeoff_pose(self) -> bool:
        return self.takeoff_pose is not None

    def capture_takeoff_pose(self) -> None:
        self.takeoff_pose = self.v.telemetry.local_pose.value

    def require_ready(self, operation: str) -> None:
        return None

    def rangefinder(self) -> float | None:
        return None

    def yaw(self) -> float | None:
        return self.v.yaw

    def altitude_reader(self, target: float | None) -> Callable[[], float | None]:
        return lambda: self.v.position.z

    async def climb_to(self, altitude: float, precision: float) -> None:
        self._log("climb_to", altitude)

    def _log(self, kind: str, value: object = None) -> None:
        self.v.commands.append(Command(self.v.clock.monotonic(), kind, value))

    # CommandSink
    async def arm(self) -> None:
        self._log("arm")
        if self.v.refuse_arm > 0:
            self.v.refuse_arm -= 1
            raise CommandRejectedError("COMPONENT_ARM_DISARM", 1, "PreArm: EKF not ready")
        self.v.armed = True

    async def disarm(self) -> None:
        self._log("disarm")
        self.v.armed = False
        self.v.climb_to = None

    async def takeoff(self, altitude: float) -> None:
        self._log("takeoff", altitude)
        if self.v.ignore_takeoffs > 0:
            self.v.ignore_takeoffs -= 1
            return
        self.v.climb_to = altitude
        self.v.landed = LandedState.TAKEOFF

    async def land(self) -> None:
        self._log("land")
        self.v.landing = True
        self.v.landed = LandedState.LANDING

    # SetpointSink
    async def velocity(
        self,
        velocity: Vec3,
        frame: TargetFrame,
        *,
        yaw_rate: float | None = None,
        yaw: float | None = None,
    ) -> None:
        if frame is TargetFrame.BODY:
            e, n = rotate_xy(velocity.x, velocity.y, self.v.yaw)
            velocity = Vec3(e, n, velocity.z)
        self.v.vel_cmd_world = velocity
        self.v.yaw_rate_cmd = yaw_rate or 0.0
        self._log("velocity", (velocity, yaw_rate))

    def velocity_writer(self, frame: TargetFrame) -> None:
        return None  # every setpoint through velocity()

    async def position(self, target: LocalTarget | GlobalTarget) -> None:
        self._log("position", target)

    async def prepare_position(self, precision: float) -> None:
        return None

    async def hold(self) -> None:
        self._log("hold")
        self.v.vel_cmd_world = Vec3()
        self.v.yaw_rate_cmd = 0.0

    # EventSink
    @property
    def wanted(self) -> bool:
        return True

    def emit(self, kind: str, **data: float | str | None) -> None:
        self.events_seen.append((kind, data))

    # LinkPort
    @property
    def url(self) -> str:
        return "model://1"

    @property
    def connected(self) -> bool:
        return self.link_up

    @property
    def reboots(self) -> int:
        return 0

    @property
    def grace(self) -> float:
        return 10.0

    def silence(self) -> float:
        return 0.0 if self.link_up else math.inf

    async def resume(self, operation: str) -> None:
        self._log("resume", operation)


def _rig(**vehicle: object) -> tuple[ManualClock, ModelVehicle, ModelPort]:
    clock = ManualClock()
    v = ModelVehicle(clock, **vehicle)  # type: ignore[arg-type]
    return clock, v, ModelPort(v)


def _kinds(v: ModelVehicle) -> list[str]:
    return [c.kind for c in v.commands if c.kind != "velocity"]


# ---------------------------------------------------------------------------- sequencer


async def test_takeoff_retries_after_no_liftoff_then_settles() -> None:
    _clock, v, port = _rig(ignore_takeoffs=1)
    seq = FlightSequencer(port)
    real = time.monotonic()
    assert await seq.takeoff(2.0, timeout=20.0, adjust_altitude=False)
    # attempt 1: armed, commanded, never lifted -> disarmed at its deadline; attempt 2 flew
    assert _kinds(v) == ["arm", "takeoff", "disarm", "arm", "takeoff"]
    disarm = next(c for c in v.commands if c.kind == "disarm")
    # the attempt's full timeout, counted from the takeoff command (after the spin-up)
    assert disarm.t == pytest.approx(seq._SPIN_UP_DELAY + 20.0, abs=0.15)
    assert v.position.z == pytest.approx(2.0, abs=0.1)
    phases = [d["name"] for k, d in port.events_seen if k == "phase"]
    assert phases.count("arming") == 2 and "retry" in phases and phases[-1] == "takeoff_complete"
    assert time.monotonic() - real < 5.0  # ~30 s of flight logic, no real time


async def test_takeoff_settle_waits_for_the_climb_to_stop() -> None:
    clock, v, port = _rig()
    seq = FlightSequencer(port)
    assert await seq.takeoff(3.0, adjust_altitude=False)
    takeoff_t = next(c.t for c in v.commands if c.kind == "takeoff")
    climb_time = 3.0 / v.CLIMB_RATE
    # settled: after the climb and at least one settle window of slow samples
    assert clock.monotonic() >= takeoff_t + climb_time * 0.8 + seq._SETTLE_WINDOW
    assert abs(v.velocity.z) < seq._SETTLE_VELOCITY
    assert v.position.z >= 3.0 - min(seq._SETTLE_ALT_TOLERANCE, 0.3 * 3.0)


async def test_takeoff_gives_up_after_every_attempt_is_refused() -> None:
    clock, v, port = _rig(refuse_arm=1000)
    seq = FlightSequencer(port)
    with pytest.raises(TakeoffError, match="arming failed"):
        await seq.takeoff(1.5, max_retries=1, timeout=8.0)
    arms = [c.t for c in v.commands if c.kind == "arm"]
    assert len(arms) >= 10  # retried once a second within each attempt
    # each attempt gives up when the next retry (1 s on) would pass its 8 s deadline
    assert clock.monotonic() == pytest.approx(2 * 7.0, abs=0.5)


async def test_landing_waits_for_touchdown_and_the_fcu() -> None:
    clock, v, port = _rig()
    seq = FlightSequencer(port)
    await seq.takeoff(2.0, adjust_altitude=False)
    t0 = clock.monotonic()
    assert await seq.land(timeout=30.0)
    phases = [d["name"] for k, d in port.events_seen if k == "phase"]
    assert phases[-3:] == ["landing", "touchdown", "landed"]
    assert v.position.z == 0.0
    # the descent takes ~2/0.7 s; then the stop window
    assert clock.monotonic() - t0 >= 2.0 / v.DESCENT_RATE


async def test_landing_times_out_when_the_vehicle_never_comes_down() -> None:
    clock, v, port = _rig()
    seq = FlightSequencer(port)
    await seq.takeoff(2.0, adjust_altitude=False)
    v.DESCENT_RATE = 0.0  # a land command that does nothing
    t0 = clock.monotonic()
    assert not await seq.land(timeout=12.0)
    assert clock.monotonic() - t0 == pytest.approx(12.0, abs=0.2)


# ---------------------------------------------------------------------------- navigator


def _target(
    x: float,
    y: float,
    z: float,
    yaw: float | None = None,
    *,
    frame_yaw: float = 0.0,
    active: tuple[bool, bool, bool] = (True, True, True),
) -> PidTarget:
    return PidTarget(
        Vec3(x, y, z), active, frame_yaw, yaw, AltitudeResolution(AltitudeSource.AUTO, None)
    )


async def _airborne(z: float = 2.0) -> tuple[ManualClock, ModelVehicle, ModelPort]:
    clock, v, port = _rig()
    v.armed, v.landed, v.position = True, LandedState.IN_AIR, Vec3(0.0, 0.0, z)
    clock.advance(0.1)
    return clock, v, port


PID_CFG = PositionPIDConfig.from_preset("px4", "position_sim_outdoor")


async def test_yaw_first_turns_in_place_then_translates() -> None:
    clock, v, port = await _airborne()
    nav = VehicleNavigator(port)
    target = _target(3.0, 0.0, 2.0, yaw=math.radians(90.0))

    def pose() -> LocalPose | None:
        return port.telemetry.local_pose.value

    track: list[tuple[float, float, float]] = []

    def record(now: float, dt: float) -> None:
        yaw_error = abs(wrap_pi(math.radians(90) - v.yaw))
        track.append((now, math.hypot(v.position.x, v.position.y), yaw_error))

    clock.on_advance(record)
    assert await nav.navigate_pid(
        target, pose=pose, precision=0.1, timeout=60.0, pid_config=PID_CFG
    )
    aligned_at = next(t for t, _d, e in track if e <= math.radians(3.0))
    # phase 1: the call-time position held while turning (within the dead zone)
    assert max(d for t, d, _e in track if t <= aligned_at) < 0.1
    # phase 2: translation only after alignment, arriving within precision
    assert math.hypot(v.position.x - 3.0, v.position.y) <= 0.1 + 1e-9
    assert abs(wrap_pi(math.radians(90) - v.yaw)) <= math.radians(3.0)
    assert nav.last_result is not None and nav.last_result.reached


async def test_dead_zone_zeroes_small_axis_errors() -> None:
    clock, v, port = await _airborne()
    v.position = Vec3(0.0, 0.04, 2.0)  # y error 0.04 < precision / 2
    clock.advance(0.01)
    nav = VehicleNavigator(port)
    target = _target(2.0, 0.0, 2.0)
    assert await nav.navigate_pid(
        target,
        pose=lambda: port.telemetry.local_pose.value,
        precision=0.2,
        timeout=30.0,
        pid_config=PID_CFG,
    )
    sent = [c.value for c in v.commands if c.kind == "velocity"]
    assert sent, "the loop sent no velocity"
    vy = [vel.y for vel, _w in sent]  # type: ignore[attr-defined]
    assert all(abs(y) < 1e-12 for y in vy)  # the y error never left the dead zone
    assert max(vel.x for vel, _w in sent) > 0.3  # type: ignore[attr-defined]


async def test_navigator_holds_inactive_axes_and_stops_when_disarmed() -> None:
    clock, v, port = await _airborne()
    nav = VehicleNavigator(port)
    target = _target(5.0, 0.0, 2.0, active=(True, False, False))

    def disarm_midway(now: float, dt: float) -> None:
        if v.position.x > 2.0:
            v.armed = False

    clock.on_advance(disarm_midway)
    with pytest.raises(NotArmedError, match="disarmed during the move"):
        await nav.navigate_pid(
            target,
            pose=lambda: port.telemetry.local_pose.value,
            precision=0.1,
            timeout=30.0,
            pid_config=PID_CFG,
        )


async def test_navigator_holds_while_the_link_is_lost_then_resumes() -> None:
    clock, v, port = await _airborne()
    nav = VehicleNavigator(port)

    def outage(now: float, dt: float) -> None:
        port.link_up = not (1.0 <= now < 4.0)

    clock.on_advance(outage)
    assert await nav.navigate_pid(
        _target(3.0, 0.0, 2.0),
        pose=lambda: port.telemetry.local_pose.value,
        precision=0.1,
        timeout=60.0,
        pid_config=PID_CFG,
    )
    kinds = _kinds(v)
    assert "hold" in kinds and kinds[-1] == "resume"
    hold_t = next(c.t for c in v.commands if c.kind == "hold")
    assert 1.0 <= hold_t < 1.1


class _DeadlineClock(ManualClock):
    """A ManualClock (no autojump) recording the deadline each task sleeps until."""

    def __init__(self) -> None:
        super().__init__(autojump=False)
        self.deadlines: dict[int, list[float]] = {}

    async def sleep_until(self, deadline: float) -> None:
        self.deadlines.setdefault(anyio.get_current_task().id, []).append(deadline)
        await super().sleep_until(deadline)


async def test_pid_loops_started_apart_share_their_deadlines() -> None:
    """Two 100 Hz loops started 6.8 ms apart (neither on a tick) sleep until the same
    deadlines: the clock's grid of the period, so the event loop wakes once for both."""
    clock = _DeadlineClock()
    ports = []
    for y in (0.0, 10.0):
        v = ModelVehicle(clock)  # type: ignore[arg-type]
        v.armed, v.landed, v.position = True, LandedState.IN_AIR, Vec3(0.0, y, 2.0)
        ports.append(ModelPort(v))
    ticks: list[list[float]] = []

    async def fly(port: ModelPort, y: float) -> None:
        times: list[float] = []
        ticks.append(times)

        def pose() -> LocalPose | None:
            times.append(clock.monotonic())  # read once per tick
            return port.telemetry.local_pose.value

        nav = VehicleNavigator(port)
        reached = await nav.navigate_pid(
            _target(50.0, y, 2.0),
            pose=pose,
            precision=0.1,
            timeout=0.3,
            pid_config=PID_CFG,
        )
        assert not reached

    async def run_until(t: float) -> None:
        while clock.monotonic() < t:
            clock.advance(0.0005)
            for _ in range(10):
                await anyio.lowlevel.checkpoint()

    async with anyio.create_task_group() as tg:
        await run_until(0.1003)
        tg.start_soon(fly, ports[0], 0.0)
        await run_until(0.1071)
        tg.start_soon(fly, ports[1], 10.0)
        await run_until(0.5)
    first, second = (t[2:] for t in ticks)  # (the first pose read is the target event's)
    period = 1.0 / VehicleNavigator.PID_RATE_HZ
    # every deadline slept until is a tick of the grid, and after its first tick (at the
    # call) each loop ticks in the same turns of the event loop as the other
    deadlines = [d for ds in clock.deadlines.values() for d in ds]
    assert len(deadlines) >= 30
    assert all(d == round(d / period) * period for d in deadlines)
    overlap = [t for t in first if second[0] <= t <= second[-1]]
    assert len(overlap) >= 20
    assert overlap == second[: len(overlap)]
