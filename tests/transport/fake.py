"""An in-memory transport of the contract's link, actions and offboard parts on a manual
clock; its own model is its ground truth in the contract suite (tests/vehicle/kinematic.py
refines the model and adds the parameter and payload parts)."""

from __future__ import annotations

from collections.abc import AsyncIterator

import nectar_async.types as ty
from nectar_async.clock import ManualClock
from nectar_async.geo.gps import GPSUtils
from nectar_async.transport.base import LinkStats, TransportTelemetry, VehicleTransport

HOME = (-35.0, 149.0, 500.0)  # latitude, longitude, ellipsoid height (m)
HOME_AMSL = HOME[2] - GPSUtils.geoid_height(HOME[0], HOME[1])
MODES = {"GUIDED", "LAND", "RTL", "OFFBOARD", "AUTO.LOITER", "AUTO.LAND", "AUTO.RTL"}
LAND = {ty.Firmware.PX4: "AUTO.LAND"}


class FakeTransport(VehicleTransport):
    """At once where it was told (takeoff, position, reposition), moved on by a velocity, set
    down and disarmed by a landing: each step of ``clock`` moves it and publishes telemetry."""

    url, is_running, armed, pos, yaw = "fake://", False, False, ty.Vec3(), 0.0
    cmd, cmd_t = ("none", None), 0.0  # the latest command to the model, and when it came

    def __init__(self, fw: ty.Firmware = ty.Firmware.ARDUPILOT, clock: ManualClock | None = None):
        self.clock = clock = ManualClock() if clock is None else clock
        self.telemetry, self.fw, self.sent = TransportTelemetry(clock), fw, list[tuple]()
        self.mode = "GUIDED" if fw is ty.Firmware.ARDUPILOT else "AUTO.LOITER"
        clock.on_advance(self.tick)

    def tick(self, now: float, dt: float) -> None:
        if self.is_running:
            self.step(dt)
            for name, value in self.readings(now).items():
                self.telemetry.publish(name, value)

    def step(self, dt: float) -> None:
        kind, value = self.cmd
        if kind in ("takeoff", "land") and self.armed:  # a landing ends disarmed
            z, self.armed = (value, True) if kind == "takeoff" else (0.0, False)
            self.pos = ty.Vec3(self.pos.x, self.pos.y, z)
        elif kind == "pos" and self.armed:
            self.pos, self.yaw = value.position, self.yaw if value.yaw is None else value.yaw
        elif kind == "vel" and self.armed:
            self.pos = self.pos + value[0] * dt

    def readings(self, now: float) -> dict[str, object]:
        up, (lat, lon) = self.pos.z > 0.05, GPSUtils.destination(*HOME[:2], self.pos.x, self.pos.y)
        st = ty.SystemStatus.ACTIVE if self.armed and up else ty.SystemStatus.STANDBY
        return {
            "state": ty.VehicleState(True, self.armed, self.mode, st, self.fw, 1, now),
            "local_pose": ty.LocalPose(self.pos, self.yaw, timestamp=now),
            "gps": ty.GeoPoint(lat, lon, HOME[2] + self.pos.z, HOME_AMSL + self.pos.z, self.pos.z),
            "home": ty.HomePosition(ty.GeoPoint(*HOME, amsl=HOME_AMSL)),
            "landed_state": ty.LandedState.IN_AIR if up else ty.LandedState.ON_GROUND,
        }

    async def command(self, kind: str, value: object = None, *, arm: bool | None = None) -> None:
        self.sent.append((kind, value))
        self.cmd, self.cmd_t = (kind, value), self.clock.monotonic()
        self.armed = self.armed if arm is None else arm

    async def stop(self) -> None:
        self.is_running = False
        self.telemetry.close()  # ends every reader

    async def set_mode(self, mode: str, *, timeout: float = 5.0) -> None:
        if mode not in MODES:
            raise ValueError(f"the fake autopilot has no mode {mode!r}")
        self.mode = mode
        await self.command("land" if mode.endswith("LAND") else "mode", mode)

    async def reposition(self, target: ty.GlobalTarget, *, speed: float | None = None) -> None:
        if speed is not None and not speed > 0.0:
            raise ValueError(f"speed must be positive, got {speed}")
        e, n = GPSUtils.local_offset(*HOME[:2], target.latitude, target.longitude)
        await self.command("pos", ty.LocalTarget(e, n, target.altitude_amsl - HOME_AMSL))

    async def _send_velocity(self, velocity: ty.Vec3, frame: ty.TargetFrame,
                             yaw_rate: float | None, yaw: float | None) -> None:  # fmt: skip
        await self.command("vel", (velocity, frame, yaw_rate))

    # fmt: off
    async def start(self) -> None: self.is_running = True  # the clock's next step publishes
    def link_stats(self) -> LinkStats: return LinkStats(sent=len(self.sent))
    def stream(self) -> AsyncIterator[tuple[str, object]]: return self.telemetry.stream()
    async def arm(self, *, force: bool = False) -> None: await self.command("arm", arm=True)
    async def disarm(self, *, force: bool = False) -> None: await self.command("disarm", arm=False)
    async def command_takeoff(self, alt: float) -> None: await self.command("takeoff", alt)
    async def command_land(self) -> None: await self.set_mode(LAND.get(self.fw, "LAND"))
    async def command_rtl(self) -> None: await self.command("rtl")
    async def change_speed(self, speed: float, kind: str) -> None: await self.command(kind, speed)
    async def send_local_target(self, to: ty.LocalTarget) -> None: await self.command("pos", to)
    async def send_global_target(self, to: ty.GlobalTarget) -> None: await self.reposition(to)
    async def send_vision_pose(self, p: ty.LocalPose) -> None: self.telemetry.vision_pose.publish(p)
    # fmt: on
