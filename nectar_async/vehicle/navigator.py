"""Navigation loops (docs/behaviour.md#navigation): the 100 Hz PID loop and setpoint navigation.

:meth:`VehicleNavigator.navigate_pid` runs a deadline-scheduled loop
(``next = previous + period``, never ``sleep(period)`` after the work) whose
deadlines are the multiples of the period on the clock (``k * period``, the
first one right after the start; a loop more than a period late resynchronises
to the next multiple): every loop of the same rate sleeps until the same
deadlines, which :class:`~nectar_async.clock.SystemClock` serves with one timer
for all of them (one wake-up of the event loop per period for N vehicles). Each
tick it reads the pose, computes position and yaw errors in the body frame,
updates one PID per axis and publishes a BODY velocity through the port's
setpoint channel, until every active axis is within ``precision`` and
the yaw within 3°.

* yaw first: with a yaw target and a horizontal axis, phase 1 rotates in
  place, holding the call-time position on every axis, until
  ``|dyaw| <= 3°``; phase 2 translates with both x and y active;
* hold what is not moved: an axis given as None is excluded from the arrival
  distance but *held* at its call-time value (the PID drives it back), never
  left at zero velocity. On PX4 a zero-velocity setpoint is not a hold: the
  velocity loop tracks an estimate whose error walks by about ±0.15 m/s and
  the vehicle wanders by metres, down to the ground
  (recorded: ``px4-sih-1.16/velocity-hold.md``). ArduPilot would hold by
  itself (GUIDED integrates velocity into a position target); the rule is the
  same on every firmware;
* dead zone: an axis velocity is zeroed when ``|error| < precision / 2``;
* the arrival mask is applied in the reference frame of the move (BODY: the
  heading at call time, TAKEOFF: the takeoff heading); the control error is
  rotated into the current body frame;
* LIDAR / REL_ALT: the altitude error is ``altitude_target - reading``.

:meth:`navigate_setpoint` hands the FCU a full target (local or global) and
polls arrival (Euclidean on the EKF pose, geodesic on GPS + rel_alt) plus yaw.
"""

from __future__ import annotations

import asyncio
import logging
import math
import weakref
from collections import deque
from collections.abc import Awaitable, Callable, Coroutine, Generator
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any, cast

from nectar_async.clock import Clock, grid_tick
from nectar_async.control.pid import PID, PositionPIDConfig
from nectar_async.errors import NotArmedError
from nectar_async.frames import wrap_pi
from nectar_async.types import (
    AltitudeSource,
    GlobalTarget,
    LocalPose,
    LocalTarget,
    TargetFrame,
    Vec3,
)
from nectar_async.vehicle.link import LinkWatch
from nectar_async.vehicle.targets import YAW_THRESHOLD, PidTarget

if TYPE_CHECKING:
    from nectar_async.vehicle.ports import FlightPort

__all__ = ["LoopStats", "NavigationResult", "VehicleNavigator"]

logger = logging.getLogger(__name__)

_TWO_PI = 2.0 * math.pi

PoseReader = Callable[[], LocalPose | None]
ReadingFn = Callable[[], float | None]
DistanceFn = Callable[[LocalPose], float]


class _RestWindow:
    """Positions of the last ``span`` seconds: how fast the pose moved over them."""

    __slots__ = ("_d", "span")

    def __init__(self, span: float) -> None:
        self.span = span
        self._d: deque[tuple[float, float, float, float]] = deque()

    def add(self, t: float, x: float, y: float, z: float) -> None:
        d = self._d
        if d and d[-1][1:] == (x, y, z):
            return  # the same pose again (a 10 Hz GPS fix read at 100 Hz)
        d.append((t, x, y, z))
        while len(d) > 2 and d[1][0] <= t - self.span:
            d.popleft()

    def speed(self) -> float | None:
        """Mean speed (m/s) over the window; None until it spans 80 % of ``span``."""
        d = self._d
        if len(d) < 2:
            return None
        t0, x0, y0, z0 = d[0]
        t1, x1, y1, z1 = d[-1]
        if t1 - t0 < 0.8 * self.span:
            return None
        return math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2 + (z1 - z0) ** 2) / (t1 - t0)


@dataclass
class LoopStats:
    """Timing of the PID loop: periods (s) of recent ticks, overruns."""

    periods: deque[float] = field(default_factory=lambda: deque(maxlen=20000))
    ticks: int = 0
    overruns: int = 0

    def percentile(self, q: float) -> float | None:
        if not self.periods:
            return None
        data = sorted(self.periods)
        k = min(len(data) - 1, max(0, round(q / 100.0 * (len(data) - 1))))
        return data[k]


@dataclass(frozen=True, slots=True)
class NavigationResult:
    reached: bool
    distance: float
    yaw_error: float | None
    elapsed: float


class VehicleNavigator:
    """PID and setpoint navigation for one drone."""

    PID_RATE_HZ: float = 100.0
    SETPOINT_RATE_HZ: float = 20.0
    PROGRESS_LOG_INTERVAL: float = 1.0
    POSE_LOSS_WARN: float = 1.0
    EVENT_DECIMATION: int = 5
    """Publish one ``pid`` flight event every this many ticks (20 Hz at 100 Hz)."""
    SETTLE_WINDOW: float = 0.5
    """Arrival at rest is judged on the pose's displacement over this many seconds (not on
    the reported velocity: real PX4 SIH hovering reports a vertical velocity up to 0.42 m/s,
    1-sigma 0.21 m/s, while its position estimate moves at most 0.17 m/s; recorded in
    ``px4-sih-1.16/altitude-px4-position-hold.tsv``)."""

    def __init__(self, port: FlightPort) -> None:
        self._port = port
        self.stats = LoopStats()
        self.last_result: NavigationResult | None = None

    # ------------------------------------------------------------------ PID

    async def navigate_pid(
        self,
        target: PidTarget,
        *,
        pose: PoseReader,
        precision: float,
        timeout: float,
        pid_config: PositionPIDConfig,
        altitude_reading: ReadingFn | None = None,
        distance_fn: DistanceFn | None = None,
        max_horizontal_speed: float | None = None,
        max_vertical_speed: float | None = None,
        settle_speed: float | None = None,
    ) -> bool:
        """Fly to ``target`` with the velocity PID. True when reached, False on timeout.

        ``altitude_reading`` returns the LIDAR/REL_ALT reading when
        ``target.altitude.altitude_target`` is set. ``distance_fn`` replaces the
        horizontal part of the arrival distance (geodesic for GPS waypoints).
        Arrival at rest: with ``settle_speed`` the target is reached only once the pose has
        moved no faster than that (m/s) over the last :attr:`SETTLE_WINDOW` seconds.

        The first tick runs at once in the calling task; the following ones are stepped
        by the rate's :class:`_PidDriver` (under asyncio), which hands the move back to
        this task only for what must wait (a lost link, a hold, a send that suspends, the
        last setpoint): the move's errors, result and cancellation stay this task's.
        """
        move = _PidMove(
            self,
            target,
            pose=pose,
            precision=precision,
            timeout=timeout,
            pid_config=pid_config,
            altitude_reading=altitude_reading,
            distance_fn=distance_fn,
            h_cap=max_horizontal_speed,
            v_cap=max_vertical_speed,
            settle_speed=settle_speed,
        )
        if self._port.events.wanted:
            self._emit_pid_target(target, pose())
        logger.debug(
            "navigate_pid: target %s active %s yaw %s alt %s",
            target.position,
            target.active,
            None if target.yaw is None else round(math.degrees(target.yaw), 1),
            target.altitude,
        )
        return await _fly(move, 1.0 / self.PID_RATE_HZ)

    def _emit_pid_target(self, target: PidTarget, p: LocalPose | None) -> None:
        """Publish a PID target as a ``target`` event in the EKF local frame.

        PID moves may run in another frame (raw GPS, vision); the target is
        shifted by the current offset between that frame and the EKF pose, so a
        recorded flight plots targets and the EKF path in one frame.
        """
        port = self._port
        ekf = port.telemetry.local_pose.value
        off = Vec3()
        if p is not None and ekf is not None:
            off = ekf.position - p.position
        ax, ay, az = target.active
        pos = target.position
        port.events.emit(
            "target",
            x=pos.x + off.x if ax else None,
            y=pos.y + off.y if ay else None,
            z=pos.z + off.z if az and target.altitude.altitude_target is None else None,
            yaw=target.yaw,
            method="pid",
        )

    def _emit_setpoint_target(
        self, target: LocalTarget | GlobalTarget, target_rel_alt: float | None
    ) -> None:
        """Publish a setpoint target as a ``target`` event (global: also in EKF ENU)."""
        port = self._port
        if isinstance(target, LocalTarget):
            port.events.emit(
                "target", x=target.x, y=target.y, z=target.z, yaw=target.yaw, method="setpoint"
            )
            return
        from nectar_async.geo.gps import GPSUtils

        x = y = z = None
        ekf = port.telemetry.local_pose.value
        g = port.telemetry.gps.value
        rel = port.telemetry.rel_alt.value
        if ekf is not None and g is not None:
            east, north = GPSUtils.local_offset(
                g.latitude, g.longitude, target.latitude, target.longitude
            )
            x, y = ekf.x + east, ekf.y + north
            if rel is not None and target_rel_alt is not None:
                z = ekf.z + (target_rel_alt - rel)
        port.events.emit(
            "target",
            x=x,
            y=y,
            z=z,
            yaw=target.yaw,
            latitude=target.latitude,
            longitude=target.longitude,
            altitude_amsl=target.altitude_amsl,
            method="setpoint_global",
        )

    # ------------------------------------------------------------------ setpoints

    async def navigate_setpoint(
        self,
        target: LocalTarget | GlobalTarget,
        *,
        precision: float,
        timeout: float,
        target_rel_alt: float | None = None,
        alt_threshold: float | None = None,
        settle_speed: float | None = None,
    ) -> bool:
        """Publish a full target and wait for arrival (plus yaw within 3°, and with
        ``settle_speed`` the EKF pose at rest, as in :meth:`navigate_pid`).

        Local: Euclidean distance on the EKF local pose. Global: geodesic
        distance on GPS and ``|rel_alt - target_rel_alt|`` (``target_rel_alt``
        is required for a global target).
        """
        from nectar_async.geo.gps import GPSUtils

        port = self._port
        clock = port.clock
        if isinstance(target, GlobalTarget) and target_rel_alt is None:
            raise ValueError("navigate_setpoint: a GlobalTarget needs target_rel_alt")
        await port.setpoints.prepare_position(precision)
        period = 1.0 / self.SETPOINT_RATE_HZ
        start = clock.monotonic()
        deadline = start + timeout
        next_tick = start
        next_log = start
        distance = math.inf
        dyaw: float | None = None
        alt_tol = precision if alt_threshold is None else alt_threshold
        rest = _RestWindow(self.SETTLE_WINDOW) if settle_speed is not None else None
        if port.events.wanted:
            self._emit_setpoint_target(target, target_rel_alt)
        link = LinkWatch(port, "move_to")
        while True:
            now = clock.monotonic()
            if not (link.steady() or await link.ok()):
                # the target stays in force (PX4: the pump re-sends it); wait for the link
                if now >= deadline:
                    self.last_result = NavigationResult(False, distance, dyaw, now - start)
                    return False
                next_tick = max(next_tick + period, now)
                await clock.sleep_until(next_tick)
                continue
            await port.setpoints.position(target)
            reached = False
            yaw_now = port.yaw()
            if target.yaw is not None and yaw_now is not None:
                dyaw = wrap_pi(target.yaw - yaw_now)
            if isinstance(target, LocalTarget):
                p = port.telemetry.local_pose.value
                if p is not None:
                    distance = (p.position - target.position).norm()
                    reached = distance <= precision
            else:
                g = port.telemetry.gps.value
                rel = port.telemetry.rel_alt.value
                if g is not None and rel is not None and target_rel_alt is not None:
                    ok, horiz, alt_diff = GPSUtils.check_reached(
                        g.latitude,
                        g.longitude,
                        rel,
                        target.latitude,
                        target.longitude,
                        target_rel_alt,
                        precision_radius=precision,
                        alt_threshold=alt_tol,
                    )
                    distance = math.hypot(horiz, alt_diff)
                    reached = bool(ok)
            yaw_ok = target.yaw is None or (dyaw is not None and abs(dyaw) <= YAW_THRESHOLD)
            if rest is not None:
                ekf = port.telemetry.local_pose.value
                if ekf is not None:
                    rest.add(now, ekf.x, ekf.y, ekf.z)
                if reached and yaw_ok:
                    v_now = rest.speed()
                    reached = v_now is not None and v_now <= (settle_speed or 0.0)
            if reached and yaw_ok:
                self.last_result = NavigationResult(True, distance, dyaw, now - start)
                logger.info("setpoint reached: %.2f m in %.1f s", distance, now - start)
                return True
            if now >= next_log:
                port.events.emit("progress", task="navigate", distance=distance)
                logger.info(
                    "distance to go %.2f m%s",
                    distance,
                    "" if dyaw is None else f", yaw error {math.degrees(dyaw):.1f}°",
                )
                next_log = now + self.PROGRESS_LOG_INTERVAL
            if now >= deadline:
                self.last_result = NavigationResult(False, distance, dyaw, now - start)
                logger.warning(
                    "navigate_setpoint: timeout after %.1f s, %.2f m to go", timeout, distance
                )
                return False
            next_tick += period
            if next_tick < now - period:
                next_tick = now + period
            await clock.sleep_until(next_tick)


# ---------------------------------------------------------------------- the PID driver

Step = Callable[[], Awaitable["Step | None"]]
"""What a tick hands back to its move's own task: an async step (a lost link to wait on,
a hold, a send that suspended, the last setpoint), which may hand back another."""


class _Resume:
    """Finishes, in the awaiting task, a coroutine that another task started and that
    suspended on ``pending`` (what its first ``send`` yielded): the rest of it runs, is
    cancelled and fails in the task that awaits this."""

    __slots__ = ("_coro", "_pending")

    def __init__(self, coro: Coroutine[Any, Any, Any], pending: Any) -> None:
        self._coro = coro
        self._pending = pending

    def __await__(self) -> Generator[Any, Any, Any]:
        coro, pending = self._coro, self._pending
        while True:
            try:
                sent = yield pending
            except GeneratorExit:
                coro.close()
                raise
            except BaseException as exc:
                try:
                    pending = coro.throw(exc)
                except StopIteration as stop:
                    return stop.value
            else:
                try:
                    pending = coro.send(sent)
                except StopIteration as stop:
                    return stop.value


def _start(aw: Awaitable[None]) -> Awaitable[None] | None:
    """Run a setpoint send as far as it goes without waiting: None when it completed (every
    transport's send only packs and writes), else what finishes it in the move's task.
    Its errors are raised here, as the tick's."""
    send = getattr(aw, "send", None)
    if send is None:  # an awaitable that is not a coroutine: awaited in the move's task
        return aw
    try:
        pending = send(None)
    except StopIteration:
        return None
    return _Resume(cast("Coroutine[Any, Any, None]", aw), pending)


class _PidMove:
    """One PID move: its state and its tick, :meth:`step` (see
    :meth:`VehicleNavigator.navigate_pid`).

    :meth:`step` does everything a tick does that needs no waiting and returns None, or
    the :data:`Step` its move's task must await to finish the tick; it raises the move's
    errors (a disarm, a transport error, a pose reader's), which end that move only.
    """

    __slots__ = (
        "alt_goal",
        "alt_reading",
        "ax",
        "ay",
        "az",
        "body",
        "clock",
        "dead",
        "deadline",
        "decimation",
        "distance",
        "dyaw",
        "events",
        "frame_cos",
        "frame_sin",
        "h_cap",
        "hold_set",
        "hold_x",
        "hold_y",
        "hold_z",
        "holding",
        "horizontal_fn",
        "last_tick",
        "link",
        "monotonic",
        "nav",
        "next_log",
        "no_pose_since",
        "phase",
        "pid_x",
        "pid_y",
        "pid_yaw",
        "pid_z",
        "pids",
        "port",
        "pose",
        "precision",
        "record_period",
        "rest",
        "result",
        "setpoints",
        "settle_speed",
        "settling",
        "start",
        "stats",
        "steady",
        "timeout",
        "tx",
        "ty",
        "tz",
        "v_cap",
        "write",
        "yaw_dead",
        "yaw_target",
    )

    def __init__(
        self,
        nav: VehicleNavigator,
        target: PidTarget,
        *,
        pose: PoseReader,
        precision: float,
        timeout: float,
        pid_config: PositionPIDConfig,
        altitude_reading: ReadingFn | None,
        distance_fn: DistanceFn | None,
        h_cap: float | None,
        v_cap: float | None,
        settle_speed: float | None,
    ) -> None:
        port = nav._port
        clock = port.clock
        self.nav = nav
        self.port = port
        self.clock = clock
        self.monotonic = clock.monotonic
        self.pose = pose
        self.precision = precision
        self.timeout = timeout
        self.pid_x = PID(pid_config.axis("x"), name="x", clock=clock)
        self.pid_y = PID(pid_config.axis("y"), name="y", clock=clock)
        self.pid_z = PID(pid_config.axis("z"), name="z", clock=clock)
        self.pid_yaw = PID(pid_config.axis("yaw"), name="yaw", clock=clock)
        self.pids = (self.pid_x, self.pid_y, self.pid_z, self.pid_yaw)
        ax, ay, az = self.ax, self.ay, self.az = target.active
        yaw_target = self.yaw_target = target.yaw
        yaw_first = yaw_target is not None and (ax or ay)
        alt_target = target.altitude.altitude_target
        if alt_target is not None and altitude_reading is None:
            raise ValueError("navigate_pid: an altitude target needs an altitude reading")
        # per move, not per tick: the target, the arrival frame's rotation, the bounds
        self.tx, self.ty, self.tz = target.position.x, target.position.y, target.position.z
        self.frame_cos = math.cos(-target.frame_yaw)
        self.frame_sin = math.sin(-target.frame_yaw)
        self.alt_reading = altitude_reading if az and alt_target is not None else None
        self.alt_goal = 0.0 if alt_target is None else alt_target
        self.horizontal_fn = distance_fn if distance_fn is not None and (ax or ay) else None
        self.dead = precision / 2.0
        self.yaw_dead = YAW_THRESHOLD / 2.0
        self.h_cap = h_cap
        self.v_cap = v_cap
        self.stats = nav.stats
        self.record_period = nav.stats.periods.append
        self.events = port.events
        self.setpoints = setpoints = port.setpoints
        self.body = TargetFrame.BODY
        # the fused setpoint path, resolved once: a function that packs and writes
        self.write: Callable[[float, float, float, float, float], Awaitable[None] | None] = (
            setpoints.velocity_writer(self.body) or self._write_awaited
        )
        self.decimation = nav.EVENT_DECIMATION
        self.start = start = self.monotonic()
        self.deadline = start + timeout
        self.last_tick: float | None = None
        self.next_log = start
        self.no_pose_since: float | None = None
        self.holding = False
        self.link = LinkWatch(port, "move_to")
        self.steady = self.link.steady
        self.phase = 1 if yaw_first else 2
        # held during phase 1: the move's reference (where the vehicle was told to be), or
        # the first pose
        hold = target.hold
        self.hold_x, self.hold_y, self.hold_z = (
            (hold.x, hold.y, hold.z) if hold is not None else (0.0, 0.0, 0.0)
        )
        self.hold_set = hold is not None
        self.rest = _RestWindow(nav.SETTLE_WINDOW) if settle_speed is not None else None
        self.settle_speed = settle_speed
        self.settling = False
        self.distance = math.inf
        self.dyaw: float | None = None
        self.result: bool | None = None
        """True (reached) or False (timed out) once the move has ended."""

    # ------------------------------------------------------------------ the tick

    def step(self, now: float) -> Step | None:
        """One tick at ``now``: None when it is done, else what the move's task awaits."""
        last = self.last_tick
        if last is not None:
            self.record_period(now - last)
        self.last_tick = now
        self.stats.ticks += 1
        if self.steady():
            return self._tick(now, True)
        return partial(self._link_wait, now)

    async def _link_wait(self, now: float) -> Step | None:
        return self._tick(now, await self.link.ok())

    async def _then(self, aw: Awaitable[None], after: Callable[[], Step | None]) -> Step | None:
        await aw
        return after()

    def _tick(self, now: float, link_up: bool) -> Step | None:
        port = self.port
        if link_up and not port.armed:
            raise NotArmedError(
                f"move_to: the vehicle at {port.link.url} disarmed during the move "
                f"(mode {port.mode}): a failsafe or the pilot; take off again"
            )
        p = self.pose() if link_up else None
        if p is None:
            if link_up:
                since = self.no_pose_since
                if since is None:
                    self.no_pose_since = now
                elif now - since > self.nav.POSE_LOSS_WARN:
                    logger.warning("navigate_pid: no pose for %.1f s; holding", now - since)
                    self.no_pose_since = now
            if not self.holding:
                # a position hold (PX4: at the last known pose), not a zero velocity
                self.holding = True
                return partial(self._hold, now)
            return self._end(now)
        self.no_pose_since = None
        self.holding = False
        position = p.position
        px, py, pz = position.x, position.y, position.z
        if not self.hold_set:
            self.hold_x, self.hold_y, self.hold_z, self.hold_set = px, py, pz, True
        rest = self.rest
        if rest is not None:
            rest.add(now, px, py, pz)
        # ---- world errors; inactive axes of the target hold their call-time value
        ex_w = self.tx - px
        ey_w = self.ty - py
        ez = self.tz - pz
        alt_reading = self.alt_reading
        if alt_reading is not None:
            reading = alt_reading()
            ez = 0.0 if reading is None else self.alt_goal - reading
        # ---- arrival: active axes only, masked in the reference frame
        horizontal_fn = self.horizontal_fn
        if horizontal_fn is not None:
            horiz = horizontal_fn(p)
        else:
            fc, fs = self.frame_cos, self.frame_sin
            rx = fc * ex_w - fs * ey_w if self.ax else 0.0
            ry = fs * ex_w + fc * ey_w if self.ay else 0.0
            horiz = math.hypot(rx, ry)
        distance = self.distance = math.hypot(horiz, ez) if self.az else horiz
        yaw_target = self.yaw_target
        dyaw: float | None
        if yaw_target is None:
            dyaw = None
            yaw_ok = True
        else:
            dyaw = (yaw_target - p.yaw + math.pi) % _TWO_PI - math.pi  # wrap_pi
            yaw_ok = abs(dyaw) <= YAW_THRESHOLD
        self.dyaw = dyaw
        phase = self.phase
        if phase == 1 and yaw_ok:
            logger.info("yaw aligned (%.1f°); translating", math.degrees(dyaw or 0.0))
            self.phase = 2
            for pid in self.pids:
                pid.reset()
            return self.step(self.monotonic())  # the first translating tick, now
        precision = self.precision
        at_rest = True
        if rest is not None and phase == 2 and distance <= precision and yaw_ok:
            v_now = rest.speed()
            at_rest = v_now is not None and v_now <= (self.settle_speed or 0.0)
            if not at_rest and not self.settling:
                self.settling = True
                logger.debug("within %.2f m; settling (%s m/s)", distance, v_now)
        if phase == 2 and distance <= precision and yaw_ok and at_rest:
            return partial(self._finish, True, now)
        # ---- control: world -> current body frame (phase 1 holds the start point)
        if phase == 1:
            ex_w = self.hold_x - px
            ey_w = self.hold_y - py
            ez = self.hold_z - pz
        c = math.cos(-p.yaw)
        s = math.sin(-p.yaw)
        bx = c * ex_w - s * ey_w
        by = s * ex_w + c * ey_w
        dead = self.dead
        vx = self.pid_x.update(bx, now=now) if abs(bx) >= dead else 0.0
        vy = self.pid_y.update(by, now=now) if abs(by) >= dead else 0.0
        vz = self.pid_z.update(ez, now=now) if abs(ez) >= dead else 0.0
        if dyaw is not None and abs(dyaw) >= self.yaw_dead:
            wz = self.pid_yaw.update(dyaw, now=now)
        else:
            wz = 0.0
        h_cap = self.h_cap
        if h_cap is not None:
            h = math.hypot(vx, vy)
            if h > h_cap > 0.0:
                vx, vy = vx * h_cap / h, vy * h_cap / h
        v_cap = self.v_cap
        if v_cap is not None:
            vz = max(-v_cap, min(v_cap, vz))
        rest_of_send = self.write(now, vx, vy, vz, wz)
        if rest_of_send is not None:
            after = partial(self._sent, now, vx, vy, vz, wz, bx, by, ez)
            return partial(self._then, rest_of_send, after)
        return self._sent(now, vx, vy, vz, wz, bx, by, ez)

    def _write_awaited(
        self, now: float, vx: float, vy: float, vz: float, wz: float
    ) -> Awaitable[None] | None:
        """A setpoint through the channel's awaited send (a transport whose sends wait)."""
        return _start(self.setpoints.velocity(Vec3(vx, vy, vz), self.body, yaw_rate=wz))

    def _sent(
        self,
        now: float,
        vx: float,
        vy: float,
        vz: float,
        wz: float,
        bx: float,
        by: float,
        ez: float,
    ) -> Step | None:
        """The rest of a tick after its setpoint went out: events, progress, the timeout."""
        events = self.events
        if self.stats.ticks % self.decimation == 0 and events.wanted:
            events.emit(
                "pid", vx=vx, vy=vy, vz=vz, yaw_rate=wz, ex=bx, ey=by, ez=ez, eyaw=self.dyaw
            )
        if now >= self.next_log:
            distance, dyaw = self.distance, self.dyaw
            events.emit("progress", task="navigate", distance=distance)
            logger.info(
                "distance to go %.2f m%s",
                distance,
                "" if dyaw is None else f", yaw error {math.degrees(dyaw):.1f}°",
            )
            self.next_log = now + self.nav.PROGRESS_LOG_INTERVAL
        return self._end(now)

    def _end(self, now: float) -> Step | None:
        if now >= self.deadline:
            return partial(self._finish, False, now)
        return None

    async def _hold(self, now: float) -> Step | None:
        await self.setpoints.hold()
        for pid in self.pids:
            pid.reset()
        return self._end(now)

    async def _finish(self, reached: bool, now: float) -> None:
        """The last setpoint (zero velocity) and the move's result."""
        await self.setpoints.velocity(Vec3(), self.body, yaw_rate=0.0)
        distance, dyaw = self.distance, self.dyaw
        self.nav.last_result = NavigationResult(reached, distance, dyaw, now - self.start)
        self.result = reached
        if reached:
            logger.info(
                "target reached: distance %.3f m%s in %.1f s",
                distance,
                "" if dyaw is None else f", yaw error {math.degrees(dyaw):.1f}°",
                now - self.start,
            )
        else:
            logger.warning(
                "navigate_pid: timeout after %.1f s, %.2f m to go; holding",
                self.timeout,
                distance,
            )


_ALONE: Any = object()
"""What a stopping driver hands its moves: carry on with your own deadlines."""


class _PidDriver:
    """Steps every PID move of one rate on one event loop and clock, from one task.

    Each period it calls :meth:`_PidMove.step` of every move waiting on it, at the
    clock's deadlines ``k * period``; a move whose tick must wait (or that ended, or
    failed) leaves the driver and is handed the rest to its own task (its future's
    result or exception), so a slow or failing move stalls no other and no move's
    exception reaches the driver. A move's task stays asleep on its future while the
    driver steps it: one wake-up of the event loop per period for all of them.
    """

    __slots__ = ("_idle", "_key", "_loop", "clock", "members", "moves", "period", "task")

    def __init__(
        self, loop: asyncio.AbstractEventLoop, clock: Clock, period: float, key: _DriverKey
    ) -> None:
        self._loop = loop
        self._key = key
        self.clock = clock
        self.period = period
        self.moves: dict[_PidMove, asyncio.Future[Step | None]] = {}
        """The moves stepped at the next deadline, each with its task's future."""
        self.members: set[_PidMove] = set()
        """Every move flying with this driver (stepped here or in its own task for now)."""
        self._idle: asyncio.Future[None] | None = None
        self.task = loop.create_task(self._run())

    def add(self, move: _PidMove) -> asyncio.Future[Step | None]:
        """Step ``move`` from the next deadline on; the future brings back what its task
        must do (a :data:`Step`, or :data:`_ALONE`) or raises the move's error."""
        fut: asyncio.Future[Step | None] = self._loop.create_future()
        if self.task.done():  # it stopped (on an error of its own) while the move was away
            fut.set_result(_ALONE)
            return fut
        self.members.add(move)
        self.moves[move] = fut
        idle = self._idle
        if idle is not None:
            self._idle = None
            if not idle.done():
                idle.set_result(None)
        return fut

    def leave(self, move: _PidMove) -> None:
        """``move`` ended (or was cancelled): never step it again; the last one out
        stops the driver."""
        self.moves.pop(move, None)
        self.members.discard(move)
        if not self.members:
            registry = _drivers.get(self._loop)
            if registry is not None and registry.get(self._key) is self:
                del registry[self._key]
            self.task.cancel()

    async def _run(self) -> None:
        clock, period, moves = self.clock, self.period, self.moves
        monotonic = clock.monotonic
        sleep_until = clock.sleep_until
        k = grid_tick(monotonic(), period)
        try:
            while True:
                await sleep_until(k * period)
                k += 1
                for move, fut in list(moves.items()):
                    if fut.done():  # its task was cancelled
                        moves.pop(move, None)
                        continue
                    try:
                        step = move.step(monotonic())
                    except Exception as exc:
                        del moves[move]
                        fut.set_exception(exc)
                        continue
                    if step is not None:
                        del moves[move]
                        fut.set_result(step)
                now = monotonic()
                if k * period < now - period:
                    # fell behind by more than one period: resynchronise instead of bursting
                    for move in moves:
                        move.stats.overruns += 1
                    k = grid_tick(now, period)
                if not moves:  # every move is in its own task for now: wait for one back
                    idle = self._idle = self._loop.create_future()
                    await idle
                    now = monotonic()
                    if k * period < now - period:  # idle for longer than a period
                        k = grid_tick(now, period)
        finally:
            for fut in moves.values():
                if not fut.done():
                    fut.set_result(_ALONE)
            moves.clear()


_DriverKey = tuple[int, float]
"""(the clock's id, the period): a driver holds its clock, so the id stays its own."""
_drivers: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, dict[_DriverKey, _PidDriver]] = (
    weakref.WeakKeyDictionary()
)
"""Per event loop: the driver of each (clock, period)."""


def _driver(clock: Clock, period: float) -> _PidDriver | None:
    """The running driver of this rate and clock on the running event loop (created on
    first use); None outside asyncio (each move then keeps its own deadlines)."""
    loop = asyncio._get_running_loop()
    if loop is None:
        return None
    registry = _drivers.get(loop)
    if registry is None:
        registry = _drivers[loop] = {}
    key = (id(clock), period)
    driver = registry.get(key)
    if driver is None or driver.task.done():
        driver = registry[key] = _PidDriver(loop, clock, period, key)
    return driver


def pid_drivers() -> list[tuple[float, int]]:
    """(period, moves flying) of each PID driver on the running event loop."""
    loop = asyncio._get_running_loop()
    registry = _drivers.get(loop) if loop is not None else None
    return [(d.period, len(d.members)) for d in (registry or {}).values()]


async def _fly(move: _PidMove, period: float) -> bool:
    """Fly ``move`` to its end: its first tick here, the following ones on the rate's
    driver, the waits of a tick in this task; the move's result or error."""
    clock = move.clock
    step = move.step(clock.monotonic())
    driver: _PidDriver | None = None
    alone = False
    k = grid_tick(move.start, period)
    try:
        while True:
            while step is not None:
                step = await step()
            if move.result is not None:
                return move.result
            if not alone:
                if driver is None:
                    driver = _driver(clock, period)
                if driver is not None:
                    got = await driver.add(move)
                    if got is not _ALONE:
                        step = got
                        continue
                    driver.leave(move)
                    driver = None
                alone = True
            # this move's own deadlines on the same grid (no event loop to share, or its
            # driver stopped)
            last = move.last_tick
            if last is not None and k * period < last - period:
                move.stats.overruns += 1
                k = grid_tick(last, period)
            await clock.sleep_until(k * period)
            k += 1
            step = move.step(clock.monotonic())
    finally:
        if driver is not None:
            driver.leave(move)


def altitude_source_reading(port: FlightPort, source: AltitudeSource) -> ReadingFn | None:
    """The live reading of a LIDAR / REL_ALT altitude source (None for position-based)."""
    if source is AltitudeSource.LIDAR:
        return port.rangefinder
    if source is AltitudeSource.REL_ALT:
        return lambda: port.telemetry.rel_alt.value
    return None
