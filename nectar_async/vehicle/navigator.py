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

import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from nectar_async.clock import grid_tick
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
        """
        port = self._port
        clock = port.clock
        monotonic = clock.monotonic
        sleep_until = clock.sleep_until
        pid_x = PID(pid_config.axis("x"), name="x", clock=clock)
        pid_y = PID(pid_config.axis("y"), name="y", clock=clock)
        pid_z = PID(pid_config.axis("z"), name="z", clock=clock)
        pid_yaw = PID(pid_config.axis("yaw"), name="yaw", clock=clock)
        pids = (pid_x, pid_y, pid_z, pid_yaw)
        ax, ay, az = target.active
        yaw_target = target.yaw
        yaw_first = yaw_target is not None and (ax or ay)
        alt_target = target.altitude.altitude_target
        if alt_target is not None and altitude_reading is None:
            raise ValueError("navigate_pid: an altitude target needs an altitude reading")
        # per move, not per tick: the target, the arrival frame's rotation, the bounds
        tx, ty, tz = target.position.x, target.position.y, target.position.z
        frame_cos, frame_sin = math.cos(-target.frame_yaw), math.sin(-target.frame_yaw)
        alt_reading = altitude_reading if az and alt_target is not None else None
        alt_goal = 0.0 if alt_target is None else alt_target
        horizontal_fn = distance_fn if distance_fn is not None and (ax or ay) else None
        dead = precision / 2.0
        yaw_dead = YAW_THRESHOLD / 2.0
        h_cap = max_horizontal_speed
        v_cap = max_vertical_speed
        stats = self.stats
        record_period = stats.periods.append
        events = port.events
        setpoints = port.setpoints
        body = TargetFrame.BODY
        period = 1.0 / self.PID_RATE_HZ
        decimation = self.EVENT_DECIMATION
        start = monotonic()
        deadline = start + timeout
        # Deadlines on the clock's grid of the period (k * period): every loop of the same
        # rate shares them, so N vehicles wake the event loop once per period.
        k = grid_tick(start, period)  # the index of the next deadline
        last_tick: float | None = None
        next_log = start
        no_pose_since: float | None = None
        holding = False
        link = LinkWatch(port, "move_to")
        steady = link.steady
        phase = 1 if yaw_first else 2
        # held during phase 1: the move's reference (where the vehicle was told to be), or
        # the first pose
        hold = target.hold
        hold_x, hold_y, hold_z = (hold.x, hold.y, hold.z) if hold is not None else (0.0, 0.0, 0.0)
        hold_set = hold is not None
        rest = _RestWindow(self.SETTLE_WINDOW) if settle_speed is not None else None
        settling = False
        distance = math.inf
        dyaw: float | None = None
        if events.wanted:
            self._emit_pid_target(target, pose())
        logger.debug(
            "navigate_pid: target %s active %s yaw %s alt %s",
            target.position,
            target.active,
            None if yaw_target is None else round(math.degrees(yaw_target), 1),
            target.altitude,
        )
        while True:
            now = monotonic()
            if last_tick is not None:
                record_period(now - last_tick)
            last_tick = now
            stats.ticks += 1
            link_up = steady() or await link.ok()
            if link_up and not port.armed:
                raise NotArmedError(
                    f"move_to: the vehicle at {port.link.url} disarmed during the move "
                    f"(mode {port.mode}): a failsafe or the pilot; take off again"
                )
            p = pose() if link_up else None
            if p is None:
                if link_up:
                    if no_pose_since is None:
                        no_pose_since = now
                    elif now - no_pose_since > self.POSE_LOSS_WARN:
                        logger.warning(
                            "navigate_pid: no pose for %.1f s; holding", now - no_pose_since
                        )
                        no_pose_since = now
                if not holding:
                    # a position hold (PX4: at the last known pose), not a zero velocity
                    holding = True
                    await setpoints.hold()
                    for pid in pids:
                        pid.reset()
            else:
                no_pose_since = None
                holding = False
                position = p.position
                px, py, pz = position.x, position.y, position.z
                if not hold_set:
                    hold_x, hold_y, hold_z, hold_set = px, py, pz, True
                if rest is not None:
                    rest.add(now, px, py, pz)
                # ---- world errors; inactive axes of the target hold their call-time value
                ex_w = tx - px
                ey_w = ty - py
                ez = tz - pz
                if alt_reading is not None:
                    reading = alt_reading()
                    ez = 0.0 if reading is None else alt_goal - reading
                # ---- arrival: active axes only, masked in the reference frame
                if horizontal_fn is not None:
                    horiz = horizontal_fn(p)
                else:
                    rx = frame_cos * ex_w - frame_sin * ey_w if ax else 0.0
                    ry = frame_sin * ex_w + frame_cos * ey_w if ay else 0.0
                    horiz = math.hypot(rx, ry)
                distance = math.hypot(horiz, ez) if az else horiz
                if yaw_target is None:
                    dyaw = None
                    yaw_ok = True
                else:
                    dyaw = (yaw_target - p.yaw + math.pi) % _TWO_PI - math.pi  # wrap_pi
                    yaw_ok = abs(dyaw) <= YAW_THRESHOLD
                if phase == 1 and yaw_ok:
                    logger.info("yaw aligned (%.1f°); translating", math.degrees(dyaw or 0.0))
                    phase = 2
                    for pid in pids:
                        pid.reset()
                    continue
                at_rest = True
                if rest is not None and phase == 2 and distance <= precision and yaw_ok:
                    v_now = rest.speed()
                    at_rest = v_now is not None and v_now <= (settle_speed or 0.0)
                    if not at_rest and not settling:
                        settling = True
                        logger.debug("within %.2f m; settling (%s m/s)", distance, v_now)
                if phase == 2 and distance <= precision and yaw_ok and at_rest:
                    await setpoints.velocity(Vec3(), body, yaw_rate=0.0)
                    self.last_result = NavigationResult(True, distance, dyaw, now - start)
                    logger.info(
                        "target reached: distance %.3f m%s in %.1f s",
                        distance,
                        "" if dyaw is None else f", yaw error {math.degrees(dyaw):.1f}°",
                        now - start,
                    )
                    return True
                # ---- control: world -> current body frame (phase 1 holds the start point)
                if phase == 1:
                    ex_w = hold_x - px
                    ey_w = hold_y - py
                    ez = hold_z - pz
                c = math.cos(-p.yaw)
                s = math.sin(-p.yaw)
                bx = c * ex_w - s * ey_w
                by = s * ex_w + c * ey_w
                vx = pid_x.update(bx, now=now) if abs(bx) >= dead else 0.0
                vy = pid_y.update(by, now=now) if abs(by) >= dead else 0.0
                vz = pid_z.update(ez, now=now) if abs(ez) >= dead else 0.0
                if dyaw is not None and abs(dyaw) >= yaw_dead:
                    wz = pid_yaw.update(dyaw, now=now)
                else:
                    wz = 0.0
                if h_cap is not None:
                    h = math.hypot(vx, vy)
                    if h > h_cap > 0.0:
                        vx, vy = vx * h_cap / h, vy * h_cap / h
                if v_cap is not None:
                    vz = max(-v_cap, min(v_cap, vz))
                await setpoints.velocity(Vec3(vx, vy, vz), body, yaw_rate=wz)
                if stats.ticks % decimation == 0 and events.wanted:
                    events.emit(
                        "pid", vx=vx, vy=vy, vz=vz, yaw_rate=wz, ex=bx, ey=by, ez=ez, eyaw=dyaw
                    )
                if now >= next_log:
                    events.emit("progress", task="navigate", distance=distance)
                    logger.info(
                        "distance to go %.2f m%s",
                        distance,
                        "" if dyaw is None else f", yaw error {math.degrees(dyaw):.1f}°",
                    )
                    next_log = now + self.PROGRESS_LOG_INTERVAL
            if now >= deadline:
                await setpoints.velocity(Vec3(), body, yaw_rate=0.0)
                self.last_result = NavigationResult(False, distance, dyaw, now - start)
                logger.warning(
                    "navigate_pid: timeout after %.1f s, %.2f m to go; holding", timeout, distance
                )
                return False
            if k * period < now - period:
                # Fell behind by more than one period: resynchronise instead of bursting.
                stats.overruns += 1
                k = grid_tick(now, period)
            await sleep_until(k * period)
            k += 1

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


def altitude_source_reading(port: FlightPort, source: AltitudeSource) -> ReadingFn | None:
    """The live reading of a LIDAR / REL_ALT altitude source (None for position-based)."""
    if source is AltitudeSource.LIDAR:
        return port.rangefinder
    if source is AltitudeSource.REL_ALT:
        return lambda: port.telemetry.rel_alt.value
    return None
