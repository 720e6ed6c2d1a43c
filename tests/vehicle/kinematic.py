"""The fake transport (tests/transport/fake.py) with a small kinematic model, for fast tests
of the sequencer, navigator and drone on a manual clock.

A first-order velocity response (``tau``) to the latest motion command, a rangefinder over
a terrain step, and the faults the sequencer must ride out (failed liftoffs, heartbeats
lost after an arm, rangefinder spikes); it adds the parameter and payload parts. Time moves
only when :func:`driven` advances the clock, in small steps, so a flight of seconds runs in
milliseconds. The real proof is the flights against the built-in simulator.
"""

from __future__ import annotations

import random
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio
import anyio.lowlevel
from transport.fake import HOME, HOME_AMSL, FakeTransport

from nectar_async.clock import ManualClock
from nectar_async.errors import CommandRejectedError, ParameterError
from nectar_async.frames import rotate_xy, wrap_pi
from nectar_async.geo.gps import GPSUtils
from nectar_async.transport.base import Params, Payload, ProgressCallback
from nectar_async.types import (
    Attitude,
    DistanceReading,
    Firmware,
    GlobalTarget,
    LandedState,
    LocalPose,
    LocalTarget,
    SensorOrientation,
    SystemStatus,
    TargetFrame,
    Vec3,
    VehicleState,
)

MOTIONS = frozenset({"takeoff", "land", "vel", "pos"})
STEP = 0.005
"""The clock's step (s) while :func:`driven` drives it."""


class KinematicFake(FakeTransport, Params, Payload):
    """A vehicle that accelerates towards what it was told, on the fake's manual clock."""

    def __init__(
        self,
        fw: Firmware = Firmware.ARDUPILOT,
        *,
        climb_speed: float = 2.0,
        tau: float = 0.15,
        rangefinder_spikes: float = 0.0,
        fail_liftoffs: int = 0,
        terrain: float = 0.0,
        state_lag_after_arm: float = 0.0,
    ) -> None:
        super().__init__(fw, ManualClock(autojump=False))
        self.vel, self.yaw_rate = Vec3(), 0.0
        self.climb_speed, self.tau, self.spikes = climb_speed, tau, rangefinder_spikes
        self.fail_liftoffs, self.terrain = fail_liftoffs, terrain
        # heartbeats lost for this long after an arm (a lossy link): the state topic keeps
        # the one from before the arm
        self.state_lag_after_arm, self._state_held_until = state_lag_after_arm, 0.0
        self.motion: tuple[str, object] = ("none", None)
        self.motion_t = 0.0
        self.motors_ok = True
        self.param_values = {"WP_SPD": 5.0, "WP_RADIUS_M": 2.0, "RTL_ALT": 1500.0}
        self.rng = random.Random(1)

    def kinds(self) -> list[str]:
        return [kind for kind, _ in self.sent]

    def values(self, kind: str) -> list[object]:
        return [value for k, value in self.sent if k == kind]

    def terrain_at(self, x: float, y: float) -> float:
        return self.terrain if x > 2.0 else 0.0

    def agl(self) -> float:
        return self.pos.z - self.terrain_at(self.pos.x, self.pos.y)

    async def start(self) -> None:
        await super().start()
        self.tick(self.clock.monotonic(), 0.0)  # heard at once, as a link already up

    # ---------------------------------------------------------------- the model

    async def command(self, kind: str, value: object = None, *, arm: bool | None = None) -> None:
        if kind == "takeoff" and not self.armed:
            raise CommandRejectedError("NAV_TAKEOFF", 4)
        await super().command(kind, value, arm=arm)
        now = self.clock.monotonic()
        if kind == "arm":
            self.motion = ("none", None)
            self._state_held_until = now + self.state_lag_after_arm
            self.motors_ok = self.fail_liftoffs <= 0
            self.fail_liftoffs -= 1
        elif kind in MOTIONS:
            self.motion, self.motion_t = (kind, value), now

    def step(self, dt: float) -> None:
        kind, val = self.motion
        since = self.clock.monotonic() - self.motion_t
        want, want_yaw_rate = Vec3(), 0.0
        if not self.armed or not self.motors_ok:
            want = Vec3(0, 0, -1.0 if self.pos.z > 0 else 0.0)
        elif kind == "takeoff" and isinstance(val, float) and since > 0.2:
            err = val - self.pos.z
            want = Vec3(0, 0, max(-self.climb_speed, min(self.climb_speed, 2 * err)))
        elif kind == "land":
            want = Vec3(0, 0, -1.0)
        elif kind == "vel" and isinstance(val, tuple) and since <= 3.0:
            v, frame, yaw_rate = val
            want = Vec3(*rotate_xy(v.x, v.y, self.yaw), v.z) if frame is TargetFrame.BODY else v
            want_yaw_rate = yaw_rate or 0.0
        elif kind == "pos" and isinstance(val, LocalTarget):
            e = val.position - self.pos
            n = e.norm()
            want = e * (min(2.0, 1.5 * n) / n) if n > 1e-6 else Vec3()
            if val.yaw is not None:
                want_yaw_rate = max(-1.0, min(1.0, 2 * wrap_pi(val.yaw - self.yaw)))
        a = min(1.0, dt / self.tau)
        self.vel = self.vel + (want - self.vel) * a
        self.yaw_rate += (want_yaw_rate - self.yaw_rate) * a
        self.pos = self.pos + self.vel * dt
        ground = self.terrain_at(self.pos.x, self.pos.y)
        if self.pos.z <= ground:
            self.pos = Vec3(self.pos.x, self.pos.y, ground)
            self.vel = Vec3(self.vel.x, self.vel.y, max(0.0, self.vel.z))
        self.yaw = wrap_pi(self.yaw + self.yaw_rate * dt)
        if kind == "land" and self.agl() < 0.05 and self.armed and since > 1.0:
            self.armed = False

    def readings(self, now: float) -> dict[str, object]:
        r = super().readings(now)
        airborne = self.agl() >= 0.05
        status = SystemStatus.ACTIVE if (self.armed and airborne) else SystemStatus.STANDBY
        r["state"] = VehicleState(True, self.armed, self.mode, status, self.fw, 1, now)
        if now < self._state_held_until:
            del r["state"]
        rng = max(0.0, self.agl())
        if self.spikes and self.rng.random() < 0.08:
            rng += self.rng.choice((-1, 1)) * self.spikes
        return r | {
            "local_pose": LocalPose(self.pos, self.yaw, self.vel, timestamp=now),
            "attitude": Attitude(yaw=self.yaw, yaw_rate=self.yaw_rate, timestamp=now),
            "rel_alt": self.pos.z,
            "rangefinder": rng,
            "distance_sensors": {
                0: DistanceReading(rng, SensorOrientation.DOWN, 0.1, 40.0, 0, timestamp=now)
            },
            "landed_state": LandedState.IN_AIR if airborne else LandedState.ON_GROUND,
        }

    # ------------------------------------------------------- setpoints, parts

    async def send_global_target(self, target: GlobalTarget) -> None:
        self.sent.append(("global", target))
        e, n = GPSUtils.local_offset(HOME[0], HOME[1], target.latitude, target.longitude)
        await self.command("pos", LocalTarget(e, n, target.altitude_amsl - HOME_AMSL, target.yaw))

    async def set_param(self, name: str, value: float, *, timeout: float | None = None) -> float:
        self.sent.append(("param", (name, value)))
        self.param_values[name] = value
        return value

    async def get_param(self, name: str, *, timeout: float | None = None) -> float:
        if name not in self.param_values:
            raise ParameterError(name)
        return self.param_values[name]

    async def get_all_params(
        self, *, timeout: float | None = None, progress: ProgressCallback | None = None
    ) -> dict[str, float]:
        return dict(self.param_values)

    async def set_actuator(self, index: int, value: float) -> None:
        self.sent.append(("actuator", (index, value)))

    async def set_gripper(self, grab: bool, *, instance: int = 1) -> None:
        self.sent.append(("gripper", (instance, grab)))


async def settle() -> None:
    """Let every task woken by a step of the clock run until it waits again."""
    for _ in range(8):
        await anyio.lowlevel.checkpoint()


@asynccontextmanager
async def driven(clock: ManualClock, step: float = STEP) -> AsyncIterator[ManualClock]:
    """Advance ``clock`` by ``step`` whenever the tasks have settled, while the block runs."""

    async def drive() -> None:
        while True:
            clock.advance(step)
            await settle()

    async with anyio.create_task_group() as tg:
        tg.start_soon(drive)
        yield clock
        tg.cancel_scope.cancel()
