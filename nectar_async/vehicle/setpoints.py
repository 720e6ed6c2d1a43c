"""Setpoint channels: the one place a firmware's way of holding a setpoint lives.

Every setpoint the vehicle core sends goes through a :class:`SetpointChannel`. It owns
the *last* setpoint and the pump that re-sends it, and says what "hold" means:

* :class:`GuidedChannel` (ArduPilot GUIDED): the autopilot keeps the last target
  itself, so nothing is kept; the pump still re-sends a ``move_velocity`` without a
  duration (GUIDED drops a velocity after ``GUID_TIMEOUT``); a hold is a zero velocity,
  which GUIDED turns into a position hold (it integrates velocity into a target);
* :class:`OffboardChannel` (PX4 OFFBOARD): PX4 needs a setpoint stream (>= 2 Hz, or it
  leaves OFFBOARD), so the last setpoint is kept and pumped; a zero velocity is *not* a
  hold there (the velocity loop tracks a wandering estimate) and a velocity is tracked
  only loosely (0.2-0.4 m/s off for tens of seconds, ``px4-sih-1.16/altitude-in-flight.md``
  runs 3-4), so PX4 is never sent a bare velocity: every velocity becomes a *moving
  position target* (:class:`MovingTarget`), a point that moves at the commanded velocity
  from where the vehicle was last told to be, sent with the velocity as feed-forward. That
  is what ArduPilot's GUIDED does with a velocity natively; the axes a velocity does not
  move stay where they were, and a hold is a position.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import anyio

from nectar_async.clock import Clock
from nectar_async.errors import TransportClosedError
from nectar_async.frames import rotate_xy, wrap_pi
from nectar_async.transport.base import VehicleTransport
from nectar_async.types import GlobalTarget, LocalPose, LocalTarget, TargetFrame, Vec3
from nectar_async.vehicle.ports import VelocityWrite

__all__ = [
    "EstimateTrim",
    "GuidedChannel",
    "HoldTuning",
    "MovingTarget",
    "OffboardChannel",
    "Setpoint",
    "SetpointChannel",
    "SetpointsNowait",
    "VelocitySetpoint",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class VelocitySetpoint:
    velocity: Vec3
    frame: TargetFrame
    yaw_rate: float | None
    yaw: float | None


Setpoint = VelocitySetpoint | LocalTarget | GlobalTarget

STOP = VelocitySetpoint(Vec3(), TargetFrame.LOCAL, 0.0, None)
"""A zero velocity in the world frame."""


@runtime_checkable
class SetpointsNowait(Protocol):
    """A transport whose setpoint sends need no waiting (they pack and write): the fused
    setpoint path. A transport without it is sent to through its awaited sends."""

    def velocity_writer(self, frame: TargetFrame) -> Callable[[float, float, float, float], None]:
        """``write(vx, vy, vz, yaw_rate)``: what ``send_velocity_target(Vec3(vx, vy, vz),
        frame, yaw_rate=yaw_rate)`` sends, resolved once."""
        ...

    def send_local_target_nowait(self, target: LocalTarget) -> None:
        """What ``send_local_target(target)`` sends, without waiting."""
        ...


@dataclass(frozen=True, slots=True)
class HoldTuning:
    """How a channel holds (the drone's class constants feed it)."""

    brake_decel: float = 2.0
    """Deceleration (m/s²) assumed to place a hold point ahead of a moving vehicle."""


class SetpointChannel:
    """Sends setpoints to one transport, keeps the last one when the firmware needs it
    re-sent, and pumps it (see the module docstring)."""

    keeps_last: bool = False
    """The last setpoint is kept and re-sent by the pump (PX4 OFFBOARD)."""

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

    async def send(self, sp: Setpoint) -> None:
        """Send one setpoint now (through the transport's setpoint intents)."""
        await self._write(sp)
        self._last_send = self._clock.monotonic()

    async def _write(self, sp: Setpoint) -> None:
        t = self._transport
        if isinstance(sp, VelocitySetpoint):
            await t.send_velocity_target(sp.velocity, sp.frame, yaw_rate=sp.yaw_rate, yaw=sp.yaw)
        elif isinstance(sp, LocalTarget):
            await t.send_local_target(sp)
        else:
            await t.send_global_target(sp)

    def velocity_writer(self, frame: TargetFrame) -> VelocityWrite | None:
        """The fused setpoint path of a PID move (resolved once, at its start): a plain
        function that does what :meth:`velocity` does for a velocity in ``frame`` with a
        yaw rate, or None where the transport's sends must be awaited."""
        t = self._transport
        if not isinstance(t, SetpointsNowait):
            return None
        fused = t.velocity_writer(frame)

        def write(now: float, vx: float, vy: float, vz: float, yaw_rate: float) -> None:
            fused(vx, vy, vz, yaw_rate)
            self._last_send = now

        return write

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
        # nothing kept: what send() does for it, without building the setpoint (the
        # 100 Hz PID loop's path)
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

    def prepare_hold(self, target: Setpoint | None = None) -> None:
        """Put the hold in force without sending (before a mode change, a land command):
        ``target``, or the hold point."""
        if not self.keeps_last:
            self.last = None
            return
        self.last = target if target is not None else self.hold_point()

    async def hold(self, target: Setpoint | None = None) -> None:
        """Stop and hold: at ``target`` (where the mission told the vehicle to be) where the
        firmware holds positions, else where the vehicle stops."""
        self.last = None
        await self.send(STOP)

    def moving_target(self) -> LocalTarget | None:
        """Where the moving target of the velocity in force is now (PX4), else None."""
        return None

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
    """ArduPilot GUIDED: the autopilot keeps its target; a zero velocity holds (where
    GUIDED's own target is: velocity commands are integrated into it, so after a PID move
    it can lie a few decimetres off the vehicle), a position target holds there."""

    async def hold(self, target: Setpoint | None = None) -> None:
        self.last = None
        await self.send(target if isinstance(target, LocalTarget) else STOP)


class MovingTarget:
    """A position target that moves at the commanded velocity (PX4's velocity commands).

    It starts where the vehicle was last told to be (the position target in force, when
    it is recent) or, without one, at the vehicle's pose; every send advances it by the
    velocity times the time since the last send. ``leash_h`` / ``leash_v`` (m) bound how
    far it may run ahead of the vehicle (a vehicle held back by a speed limit or wind does
    not accumulate a target far away), ``leash_yaw`` (rad) the heading likewise.
    """

    STALE: float = 0.5
    """A target older than this (s) is not continued: the next velocity starts afresh."""
    MAX_STEP: float = 0.2
    """Largest time step (s) one send advances the target by (a stalled loop)."""

    def __init__(self, leash_h: float = 1.0, leash_v: float = 0.6, leash_yaw: float = 0.6):
        self.leash_h = leash_h
        self.leash_v = leash_v
        self.leash_yaw = leash_yaw
        self._pos: Vec3 | None = None
        self._yaw: float | None = None
        self._t = -math.inf

    def anchor(self, target: LocalTarget | None, yaw: float | None, now: float) -> None:
        """A position target was sent: a following velocity continues from it (None:
        forget, e.g. a global target)."""
        if target is None or target.frame is not TargetFrame.LOCAL:
            self._pos = None
            return
        self._pos = target.position
        self._yaw = target.yaw if target.yaw is not None else yaw
        self._t = now

    @property
    def current(self) -> LocalTarget | None:
        if self._pos is None:
            return None
        p = self._pos
        return LocalTarget(p.x, p.y, p.z, yaw=self._yaw)

    def advance(self, sp: VelocitySetpoint, pose: LocalPose, now: float) -> LocalTarget:
        """The target for ``sp`` now (ENU), the world velocity as its feed-forward."""
        v = sp.velocity
        if sp.frame is TargetFrame.BODY:
            wx, wy = rotate_xy(v.x, v.y, pose.yaw)
            world = Vec3(wx, wy, v.z)
        else:
            world = v
        pos, yaw = self._pos, self._yaw
        if pos is None or now - self._t > self.STALE:
            pos, yaw, dt = pose.position, pose.yaw, 0.0
        else:
            dt = min(max(now - self._t, 0.0), self.MAX_STEP)
        if yaw is None:
            yaw = pose.yaw
        x, y, z = pos.x + world.x * dt, pos.y + world.y * dt, pos.z + world.z * dt
        # the leash: never further than this ahead of the vehicle
        p = pose.position
        dx, dy = x - p.x, y - p.y
        dh = math.hypot(dx, dy)
        if dh > self.leash_h:
            x, y = p.x + dx * self.leash_h / dh, p.y + dy * self.leash_h / dh
        z = min(p.z + self.leash_v, max(p.z - self.leash_v, z))
        if sp.yaw is not None:
            yaw = wrap_pi(pose.yaw + sp.yaw) if sp.frame is TargetFrame.BODY else sp.yaw
        elif sp.yaw_rate:
            yaw = yaw + sp.yaw_rate * dt
            off = wrap_pi(yaw - pose.yaw)
            if abs(off) > self.leash_yaw:
                off = math.copysign(self.leash_yaw, off)
            yaw = wrap_pi(pose.yaw + off)
        self._pos, self._yaw, self._t = Vec3(x, y, z), yaw, now
        return LocalTarget(x, y, z, yaw=yaw, velocity=world)


class EstimateTrim:
    """A slow integral that makes PX4 hold its *estimate* on the position it was told.

    PX4's own position hold leaves its estimate off the setpoint by a slowly varying amount
    (recorded on PX4 SIH, ``altitude-px4-position-hold.tsv``: east -0.71..+0.49 m, north
    -0.66..-0.03 m, up -0.40..+0.40 m around one setpoint, after 10 s of hold): the velocity
    loop works on a velocity estimate that disagrees with the position estimate by tenths of
    m/s. The trim adds ``gain`` × ∫(intended - estimate) to every local position target sent,
    per axis, bounded by ``max_h`` / ``max_v``. It integrates only on a *hold*: a target
    without velocity, unchanged for ``settled`` seconds, with the estimate within ``near`` of
    it and moving slower than ``rest_speed`` (no windup from the lag of a moving target, a
    climb or an approach); it is forgotten after ``stale`` seconds without a position
    target. The truth stays off the estimate by the estimator's own error: that no client
    can remove.
    """

    def __init__(
        self,
        gain: float = 0.4,
        max_h: float = 0.6,
        max_v: float = 0.4,
        near: float = 0.8,
        stale: float = 1.0,
        settled: float = 1.0,
        rest_speed: float = 0.25,
    ) -> None:
        self.gain, self.max_h, self.max_v, self.near, self.stale = gain, max_h, max_v, near, stale
        self.settled, self.rest_speed = settled, rest_speed
        self.x = self.y = self.z = 0.0
        self._t = -math.inf
        self._target: Vec3 | None = None
        self._since = -math.inf
        self._rest: tuple[float, Vec3] | None = None
        self._still = False

    def apply(self, target: LocalTarget, pose: LocalPose | None, now: float) -> LocalTarget:
        """``target`` trimmed (an intended position in, the position to send out)."""
        dt = now - self._t
        self._t = now
        if dt > self.stale:
            self.x = self.y = self.z = 0.0
            dt = 0.0
        here = target.position
        last = self._target
        if last is None or (here - last).norm() > 0.01 or target.velocity is not None:
            self._since = now  # a new or moving target: not a hold (yet)
        self._target = here
        if pose is not None:
            rest = self._rest
            if rest is None or now - rest[0] >= 0.5:
                if rest is not None:
                    moved = (pose.position - rest[1]).norm() / (now - rest[0])
                    self._still = moved <= self.rest_speed
                self._rest = (now, pose.position)
        if pose is not None and self._still and now - self._since >= self.settled:
            ex, ey, ez = target.x - pose.x, target.y - pose.y, target.z - pose.z
            if math.sqrt(ex * ex + ey * ey + ez * ez) <= self.near:
                k = self.gain * min(dt, 0.2)
                h, v = self.max_h, self.max_v
                self.x = max(-h, min(h, self.x + k * ex))
                self.y = max(-h, min(h, self.y + k * ey))
                self.z = max(-v, min(v, self.z + k * ez))
        if self.x == self.y == self.z == 0.0:
            return target
        return LocalTarget(
            target.x + self.x,
            target.y + self.y,
            target.z + self.z,
            yaw=target.yaw,
            velocity=target.velocity,
        )


class OffboardChannel(SetpointChannel):
    """PX4 OFFBOARD: the last setpoint is kept and streamed; a hold is a position and a
    velocity a :class:`MovingTarget`; local position targets carry the
    :class:`EstimateTrim`."""

    keeps_last = True

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._moving = MovingTarget()
        self.trim = EstimateTrim()

    def _outgoing(self, sp: Setpoint, now: float) -> Setpoint:
        """What goes on the wire for ``sp`` at ``now``: a velocity as its moving target
        (as it is without a pose to move a target from), local targets trimmed."""
        if isinstance(sp, VelocitySetpoint):
            p = self._pose()
            if p is None:
                return sp
            return self.trim.apply(self._moving.advance(sp, p, now), p, now)
        if isinstance(sp, LocalTarget) and sp.frame is TargetFrame.LOCAL:
            p = self._pose()
            self._moving.anchor(sp, None if p is None else p.yaw, now)
            return self.trim.apply(sp, p, now)
        self._moving.anchor(None, None, now)
        return sp

    async def send(self, sp: Setpoint) -> None:
        now = self._clock.monotonic()
        await self._write(self._outgoing(sp, now))
        self._last_send = now

    def velocity_writer(self, frame: TargetFrame) -> VelocityWrite | None:
        t = self._transport
        if not isinstance(t, SetpointsNowait):
            return None
        monotonic, fused, local = (
            self._clock.monotonic,
            t.velocity_writer(frame),
            t.send_local_target_nowait,
        )

        def write(now: float, vx: float, vy: float, vz: float, yaw_rate: float) -> None:
            sp = VelocitySetpoint(Vec3(vx, vy, vz), frame, yaw_rate, None)
            self.last = sp
            now = monotonic()
            out = self._outgoing(sp, now)
            if isinstance(out, LocalTarget):  # the moving target
                local(out)
            else:  # no pose to move a target from: the velocity as it is
                fused(vx, vy, vz, yaw_rate)
            self._last_send = now

        return write

    async def velocity(
        self,
        velocity: Vec3,
        frame: TargetFrame,
        *,
        yaw_rate: float | None = None,
        yaw: float | None = None,
    ) -> None:
        sp = VelocitySetpoint(velocity, frame, yaw_rate, yaw)
        self.last = sp
        await self.send(sp)

    async def hold(self, target: Setpoint | None = None) -> None:
        await self.keep(target if target is not None else self.hold_point())

    def moving_target(self) -> LocalTarget | None:
        if isinstance(self._last, VelocitySetpoint):
            return self._moving.current
        return None
