"""Setpoint channels: the one place a firmware's way of holding a setpoint lives.

Every setpoint the vehicle core sends goes through a :class:`SetpointChannel`. It owns
the *last* setpoint and the pump that re-sends it, and says what "hold" means:

* :class:`GuidedChannel` (ArduPilot GUIDED): the autopilot keeps the last target
  itself, so nothing is kept; the pump still re-sends a ``move_velocity`` without a
  duration (GUIDED drops a velocity after ``GUID_TIMEOUT``); a hold is a zero velocity,
  which GUIDED turns into a position hold (it integrates velocity into a target);
* :class:`OffboardChannel` (PX4 OFFBOARD): PX4 needs a setpoint stream (>= 2 Hz, or it
  leaves OFFBOARD), so the last setpoint is kept and pumped; a zero velocity is *not* a
  hold there (the velocity loop tracks a wandering estimate), so a hold is a position
  setpoint where the vehicle can stop, and a velocity command holds the axes it does
  not move with a P correction re-computed on every send.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import anyio

from nectar_async.clock import Clock
from nectar_async.errors import TransportClosedError
from nectar_async.frames import rotate_xy
from nectar_async.transport.base import VehicleTransport
from nectar_async.types import GlobalTarget, LocalPose, LocalTarget, TargetFrame, Vec3

__all__ = [
    "AxisHold",
    "GuidedChannel",
    "HoldTuning",
    "OffboardChannel",
    "Setpoint",
    "SetpointChannel",
    "VelocitySetpoint",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class AxisHold:
    """Axes a velocity command does not move, held at their call-time EKF position.

    ``axes`` is the (x, y, z) mask in a world-fixed frame whose ENU yaw is
    ``frame_yaw`` (x/y are only held when that frame does not turn with the
    vehicle, i.e. not for a BODY velocity with a yaw rate).
    """

    point: Vec3
    frame_yaw: float
    axes: tuple[bool, bool, bool]


@dataclass(frozen=True, slots=True)
class VelocitySetpoint:
    velocity: Vec3
    frame: TargetFrame
    yaw_rate: float | None
    yaw: float | None
    hold: AxisHold | None = None


Setpoint = VelocitySetpoint | LocalTarget | GlobalTarget

STOP = VelocitySetpoint(Vec3(), TargetFrame.LOCAL, 0.0, None)
"""A zero velocity in the world frame."""


@dataclass(frozen=True, slots=True)
class HoldTuning:
    """How a channel holds (the drone's class constants feed it)."""

    gain: float = 1.0
    """Proportional gain (1/s) of the hold of an axis a velocity command does not move."""
    max_speed: float = 1.0
    """Largest correction (m/s) that hold adds to a velocity command."""
    brake_decel: float = 2.0
    """Deceleration (m/s²) assumed to place a hold point ahead of a moving vehicle."""


class SetpointChannel:
    """Sends setpoints to one transport, keeps the last one when the firmware needs it
    re-sent, and pumps it (see the module docstring)."""

    keeps_last: bool = False
    """The last setpoint is kept and re-sent by the pump (PX4 OFFBOARD)."""
    holds_axes: bool = False
    """Velocity commands hold the axes they do not move in the SDK (PX4)."""

    def __init__(
        self,
        transport: VehicleTransport,
        clock: Clock,
        pose: Callable[[], LocalPose | None],
        *,
        tuning: HoldTuning | None = None,
        rate_hz: float = 20.0,
    ) -> None:
        self._transport = transport
        self._clock = clock
        self._pose = pose
        """A fresh EKF pose, or None."""
        self.tuning = tuning or HoldTuning()
        self.rate_hz = rate_hz
        self._last: Setpoint | None = None
        self._wake: anyio.Event | None = None
        self._last_send = -math.inf

    @property
    def last(self) -> Setpoint | None:
        """What the pump re-sends (None: nothing, and the pump sleeps until there is)."""
        return self._last

    @last.setter
    def last(self, sp: Setpoint | None) -> None:
        self._last = sp
        wake = self._wake
        if sp is not None and wake is not None:
            self._wake = None
            wake.set()

    # ------------------------------------------------------------------ sending

    def corrected(self, sp: VelocitySetpoint) -> Vec3:
        """The commanded velocity plus a P correction towards the hold point on held axes."""
        hold = sp.hold
        v = sp.velocity
        p = self._pose() if hold is not None else None
        if hold is None or p is None:
            return v
        k, cap = self.tuning.gain, self.tuning.max_speed
        hx, hy, hz = hold.axes
        cz = max(-cap, min(cap, k * (hold.point.z - p.z))) if hz else 0.0
        if not (hx or hy):
            return Vec3(v.x, v.y, v.z + cz)
        rx, ry = rotate_xy(hold.point.x - p.x, hold.point.y - p.y, -hold.frame_yaw)
        cx = max(-cap, min(cap, k * rx)) if hx else 0.0
        cy = max(-cap, min(cap, k * ry)) if hy else 0.0
        wx, wy = rotate_xy(cx, cy, hold.frame_yaw)
        return Vec3(v.x + wx, v.y + wy, v.z + cz)

    async def send(self, sp: Setpoint) -> None:
        """Send one setpoint now (through the transport's setpoint intents)."""
        t = self._transport
        if isinstance(sp, VelocitySetpoint):
            v = self.corrected(sp)
            await t.send_velocity_target(v, sp.frame, yaw_rate=sp.yaw_rate, yaw=sp.yaw)
        elif isinstance(sp, LocalTarget):
            await t.send_local_target(sp)
        else:
            await t.send_global_target(sp)
        self._last_send = self._clock.monotonic()

    async def keep(self, sp: Setpoint) -> None:
        """Make ``sp`` the setpoint in force (the pump re-sends it) and send it now."""
        self.last = sp
        await self.send(sp)

    async def velocity(
        self,
        velocity: Vec3,
        frame: TargetFrame,
        *,
        yaw_rate: float | None = None,
        yaw: float | None = None,
    ) -> None:
        """A velocity setpoint of the navigator (kept where the firmware needs it)."""
        if self.keeps_last:
            sp = VelocitySetpoint(velocity, frame, yaw_rate, yaw)
            self.last = sp
            await self.send(sp)
            return
        # nothing kept and nothing held (a navigator velocity carries no AxisHold): what
        # send() does for it, without building the setpoint (the 100 Hz PID loop's path)
        await self._transport.send_velocity_target(velocity, frame, yaw_rate=yaw_rate, yaw=yaw)
        self._last_send = self._clock.monotonic()

    async def position(self, target: LocalTarget | GlobalTarget) -> None:
        """A position setpoint (kept where the firmware needs it)."""
        if self.keeps_last:
            self.last = target
        await self.send(target)

    # ------------------------------------------------------------------ holding

    def hold_point(self, last_known: LocalPose | None = None) -> Setpoint:
        """A position target where the vehicle can stop (the current pose plus its braking
        distance; ``last_known`` when no fresh pose), or zero velocity without any pose."""
        p = self._pose() or last_known
        if p is None:
            return STOP
        x, y = p.x, p.y
        vx, vy = p.velocity.x, p.velocity.y
        speed = math.hypot(vx, vy)
        if speed > 0.2:
            # hold where the vehicle can stop, not where it was: no braking-and-coming-back
            d = speed * speed / (2.0 * self.tuning.brake_decel)
            x, y = x + vx / speed * d, y + vy / speed * d
        return LocalTarget(x, y, p.z, yaw=p.yaw)

    def prepare_hold(self, last_known: LocalPose | None = None) -> None:
        """Put the hold in force without sending (before a mode change, a land command)."""
        self.last = self.hold_point(last_known) if self.keeps_last else None

    async def hold(self, last_known: LocalPose | None = None) -> None:
        """Stop and hold where the vehicle is."""
        self.last = None
        await self.send(STOP)

    # ------------------------------------------------------------------ pump

    async def pump(self) -> None:
        """Re-send the setpoint in force at :attr:`rate_hz` while there is one (a task)."""
        period = 1.0 / self.rate_hz
        clock = self._clock
        next_tick = clock.monotonic()
        logger.debug("setpoint pump started at %.0f Hz", self.rate_hz)
        while True:
            sp = self._last
            if sp is None:  # nothing to re-send: no ticks until a setpoint is in force
                wake = self._wake = anyio.Event()
                await wake.wait()
                next_tick = clock.monotonic()
                continue
            now = clock.monotonic()
            if now - self._last_send >= 0.9 * period:
                try:
                    await self.send(sp)
                except TransportClosedError:
                    logger.info("setpoint pump: transport closed, stopping")
                    return
                except Exception as exc:
                    logger.warning("setpoint pump: send failed: %s", exc)
            next_tick += period
            if next_tick < now - period:
                next_tick = now + period
            await clock.sleep_until(next_tick)


class GuidedChannel(SetpointChannel):
    """ArduPilot GUIDED: the autopilot keeps its target; a zero velocity holds."""


class OffboardChannel(SetpointChannel):
    """PX4 OFFBOARD: the last setpoint is kept and streamed; a hold is a position."""

    keeps_last = True
    holds_axes = True

    async def hold(self, last_known: LocalPose | None = None) -> None:
        await self.keep(self.hold_point(last_known))
