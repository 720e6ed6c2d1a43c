"""An in-memory VehicleTransport driven by a tiny kinematic model.

Only for fast unit tests of sequencer/navigator logic: the real proof is the
end-to-end flights against the built-in simulator over real sockets.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field

import anyio
from anyio.abc import TaskGroup

from nectar_async.errors import CommandRejectedError, NotConnectedError, ParameterError
from nectar_async.frames import rotate_xy, wrap_pi
from nectar_async.geo.gps import GPSUtils
from nectar_async.transport.base import (
    LinkStats,
    Origin,
    Params,
    Payload,
    ProgressCallback,
    SpeedKind,
    StreamRates,
    TransportTelemetry,
    VehicleTransport,
)
from nectar_async.types import (
    Attitude,
    DistanceReading,
    Firmware,
    GeoPoint,
    GlobalTarget,
    HomePosition,
    LandedState,
    LocalPose,
    LocalTarget,
    SensorOrientation,
    SystemStatus,
    TargetFrame,
    Vec3,
    VehicleState,
)

HOME = (-35.0, 149.0, 500.0)


@dataclass
class Sent:
    kind: str
    value: object
    t: float = field(default_factory=time.monotonic)


class FakeTransport(VehicleTransport, Params, Payload, StreamRates, Origin):
    RATE = 50.0

    def __init__(
        self,
        firmware: Firmware = Firmware.ARDUPILOT,
        *,
        climb_speed: float = 2.0,
        tau: float = 0.15,
        rangefinder_spikes: float = 0.0,
        fail_liftoffs: int = 0,
        terrain: float = 0.0,
        state_lag_after_arm: float = 0.0,
    ) -> None:
        self.telemetry = TransportTelemetry()
        self._fw = firmware
        self._running = False
        self._tg: TaskGroup | None = None
        self.pos = Vec3()
        self.vel = Vec3()
        self.yaw = 0.0
        self.yaw_rate = 0.0
        self.armed = False
        self.mode = "GUIDED" if firmware is Firmware.ARDUPILOT else "AUTO.LOITER"
        self.cmd: tuple[str, object] = ("none", None)
        self.cmd_t = 0.0
        self.climb_speed = climb_speed
        self.tau = tau
        self.spikes = rangefinder_spikes
        self.fail_liftoffs = fail_liftoffs
        self.terrain = terrain
        # heartbeats lost for this long after an arm (a lossy link): the state topic keeps
        # the one from before the arm
        self.state_lag_after_arm = state_lag_after_arm
        self._state_held_until = 0.0
        self.sent: list[Sent] = []
        self.params: dict[str, float] = {"WP_SPD": 5.0, "WP_RADIUS_M": 2.0, "RTL_ALT": 1500}
        self.rng = random.Random(1)
        self.landed = LandedState.ON_GROUND
        self._motors_ok = True

    # lifecycle -------------------------------------------------------------------------
    async def start(self) -> None:
        self._tg = anyio.create_task_group()
        await self._tg.__aenter__()
        self._running = True
        self._publish()
        self._tg.start_soon(self._run)

    async def stop(self) -> None:
        if self._tg is not None:
            self._tg.cancel_scope.cancel()
            await self._tg.__aexit__(None, None, None)
            self._tg = None
        self._running = False
        self.telemetry.close()

    @property
    def url(self) -> str:
        return "fake://"

    @property
    def is_running(self) -> bool:
        return self._running

    @property
    def is_connected(self) -> bool:
        return self._running

    @property
    def firmware(self) -> Firmware | None:
        return self._fw

    @property
    def system_id(self) -> int | None:
        return 1

    async def wait_connected(self, timeout: float) -> VehicleState:
        if not self._running:
            raise NotConnectedError("fake transport not started")
        return self.telemetry.state.get()

    def link_stats(self) -> LinkStats:
        return LinkStats()

    async def _stream(self) -> AsyncIterator[tuple[str, object]]:
        async for v in self.telemetry.state:
            yield ("state", v)

    def stream(self) -> AsyncIterator[tuple[str, object]]:
        return self._stream()

    # model -----------------------------------------------------------------------------
    def _agl(self) -> float:
        return self.pos.z - self.terrain_at(self.pos.x, self.pos.y)

    def terrain_at(self, x: float, y: float) -> float:
        return self.terrain if x > 2.0 else 0.0

    async def _run(self) -> None:
        dt = 1.0 / self.RATE
        while True:
            self._step(dt)
            self._publish()
            await anyio.sleep(dt)

    def _step(self, dt: float) -> None:
        kind, val = self.cmd
        want = Vec3()
        want_yaw_rate = 0.0
        if not self.armed or not self._motors_ok:
            want = Vec3(0, 0, -1.0 if self.pos.z > 0 else 0.0)
        elif kind == "takeoff":
            assert isinstance(val, float)
            if time.monotonic() - self.cmd_t > 0.2:
                err = val - self.pos.z
                want = Vec3(0, 0, max(-self.climb_speed, min(self.climb_speed, 2 * err)))
        elif kind == "land":
            want = Vec3(0, 0, -1.0)
        elif kind == "vel":
            assert isinstance(val, tuple)
            v, frame, yr = val
            if frame is TargetFrame.BODY:
                x, y = rotate_xy(v.x, v.y, self.yaw)
                want = Vec3(x, y, v.z)
            else:
                want = v
            want_yaw_rate = yr or 0.0
            if time.monotonic() - self.cmd_t > 3.0:
                want = Vec3()
                want_yaw_rate = 0.0
        elif kind == "pos":
            assert isinstance(val, LocalTarget)
            e = val.position - self.pos
            n = e.norm()
            sp = min(2.0, 1.5 * n)
            want = e * (sp / n) if n > 1e-6 else Vec3()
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
        on_ground = self._agl() < 0.05
        self.landed = LandedState.ON_GROUND if on_ground else LandedState.IN_AIR
        if kind == "land" and on_ground and self.armed and time.monotonic() - self.cmd_t > 1.0:
            self.armed = False

    def _publish(self) -> None:
        t = self.telemetry
        now = time.monotonic()
        airborne = self.landed is not LandedState.ON_GROUND
        status = SystemStatus.ACTIVE if (self.armed and airborne) else SystemStatus.STANDBY
        if now >= self._state_held_until:
            t.state.publish(VehicleState(True, self.armed, self.mode, status, self._fw, 1, now))
        t.local_pose.publish(LocalPose(self.pos, self.yaw, self.vel, timestamp=now))
        t.attitude.publish(Attitude(yaw=self.yaw, yaw_rate=self.yaw_rate, timestamp=now))
        t.rel_alt.publish(self.pos.z)
        lat, lon = GPSUtils.destination(HOME[0], HOME[1], self.pos.x, self.pos.y)
        t.gps.publish(
            GeoPoint(lat, lon, HOME[2] + self.pos.z, relative_altitude=self.pos.z, timestamp=now)
        )
        if t.home.value is None:
            t.home.publish(HomePosition(GeoPoint(*HOME)))
        r = max(0.0, self._agl())
        if self.spikes and self.rng.random() < 0.08:
            r += self.rng.choice((-1, 1)) * self.spikes
        t.rangefinder.publish(r)
        t.distance_sensors.publish(
            {0: DistanceReading(r, SensorOrientation.DOWN, 0.1, 40.0, 0, timestamp=now)}
        )
        t.landed_state.publish(self.landed)

    # commands --------------------------------------------------------------------------
    async def arm(self, *, force: bool = False) -> None:
        self.sent.append(Sent("arm", None))
        self.armed = True
        self._state_held_until = time.monotonic() + self.state_lag_after_arm
        self.cmd = ("none", None)
        if self.fail_liftoffs > 0:
            self.fail_liftoffs -= 1
            self._motors_ok = False
        else:
            self._motors_ok = True

    async def disarm(self, *, force: bool = False) -> None:
        self.sent.append(Sent("disarm", None))
        self.armed = False

    async def set_mode(self, mode: str, *, timeout: float = 5.0) -> None:
        self.sent.append(Sent("mode", mode))
        self.mode = mode
        if mode in ("LAND", "AUTO.LAND"):
            self.cmd = ("land", None)
            self.cmd_t = time.monotonic()

    async def command_takeoff(self, altitude: float) -> None:
        self.sent.append(Sent("takeoff", altitude))
        if not self.armed:
            raise CommandRejectedError("NAV_TAKEOFF", 4)
        self.cmd = ("takeoff", float(altitude))
        self.cmd_t = time.monotonic()

    async def command_land(self) -> None:
        await self.set_mode("LAND")

    async def command_rtl(self) -> None:
        self.sent.append(Sent("rtl", None))

    async def set_actuator(self, index: int, value: float) -> None:
        self.sent.append(Sent("actuator", (index, value)))

    async def set_gripper(self, grab: bool, *, instance: int = 1) -> None:
        self.sent.append(Sent("gripper", (instance, grab)))

    async def change_speed(self, speed: float, kind: SpeedKind) -> None:
        self.sent.append(Sent("change_speed", (speed, kind)))

    async def set_param(self, name: str, value: float, *, timeout: float | None = None) -> float:
        self.sent.append(Sent("param", (name, value)))
        self.params[name] = value
        return value

    async def get_param(self, name: str, *, timeout: float | None = None) -> float:
        if name not in self.params:
            raise ParameterError(name)
        return self.params[name]

    async def get_all_params(
        self, *, timeout: float | None = None, progress: ProgressCallback | None = None
    ) -> dict[str, float]:
        return dict(self.params)

    async def reposition(self, target: GlobalTarget, *, speed: float | None = None) -> None:
        self.sent.append(Sent("reposition", (target, speed)))

    async def set_stream_rate(self, topic: str, rate_hz: float) -> None:
        self.sent.append(Sent("stream_rate", (topic, rate_hz)))

    async def set_origin(self, latitude: float, longitude: float, altitude_amsl: float) -> None:
        self.sent.append(Sent("origin", (latitude, longitude, altitude_amsl)))

    async def send_velocity_target(
        self,
        velocity: Vec3,
        frame: TargetFrame,
        *,
        yaw_rate: float | None = None,
        yaw: float | None = None,
    ) -> None:
        velocity.checked("velocity")
        self.sent.append(Sent("vel", (velocity, frame, yaw_rate)))
        self.cmd = ("vel", (velocity, frame, yaw_rate))
        self.cmd_t = time.monotonic()

    async def send_local_target(self, target: LocalTarget) -> None:
        self.sent.append(Sent("pos", target))
        self.cmd = ("pos", target)
        self.cmd_t = time.monotonic()

    async def send_global_target(self, target: GlobalTarget) -> None:
        self.sent.append(Sent("global", target))
        e, n = GPSUtils.local_offset(HOME[0], HOME[1], target.latitude, target.longitude)
        z = (
            target.altitude_amsl
            + GPSUtils.geoid_height(target.latitude, target.longitude)
            - HOME[2]
        )
        self.cmd = ("pos", LocalTarget(e, n, z, yaw=target.yaw))
        self.cmd_t = time.monotonic()

    async def send_vision_pose(self, pose: LocalPose) -> None:
        self.telemetry.vision_pose.publish(pose)

    def kinds(self) -> list[str]:
        return [s.kind for s in self.sent]

    def _unused(self) -> float:
        return math.pi
