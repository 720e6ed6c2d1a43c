"""The drone's motions: ``move_to``, ``move_to_gps``, ``move_velocity``, the hold, and the
frames and targets they fly (docs/behaviour.md#navigation).

:class:`Motion` turns a call into a target in a pose frame (EKF, vision or GPS
east/north; :class:`Frame`), hands it to the navigator (the SDK's PID loop or the
autopilot's own setpoint navigation) and keeps the commanded pose that the following
holds and ``None`` axes use (:mod:`nectar_async.vehicle.commanded`). The drone owns
one and forwards its public motion calls to it; firmware differences come in through
:class:`FirmwareControl`, the drone's hooks.
"""

from __future__ import annotations

import functools
import inspect
import logging
import math
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Concatenate, Literal, NoReturn, Protocol

import anyio

from nectar_async.clock import Clock
from nectar_async.control.pid import PositionPIDConfig
from nectar_async.errors import GroundGuardError, MotionTimeoutError, TelemetryNotReadyError
from nectar_async.frames import heading_to_yaw, rotate_xy, yaw_to_heading
from nectar_async.geo.geoid import checked_latitude, checked_longitude
from nectar_async.geo.gps import GPSUtils, offset_of_points
from nectar_async.transport.base import SpeedKind, TransportTelemetry
from nectar_async.types import (
    AltitudeSource,
    GeoPoint,
    GlobalTarget,
    LocalPose,
    LocalTarget,
    MoveReference,
    NavigationMethod,
    PoseSource,
    TargetFrame,
    Vec3,
    require_finite,
)
from nectar_async.vehicle.capabilities import Capabilities
from nectar_async.vehicle.commanded import CommandedPose, FrameOffset
from nectar_async.vehicle.limits import check_ceiling, check_move_height
from nectar_async.vehicle.navigator import VehicleNavigator, altitude_source_reading
from nectar_async.vehicle.readiness import await_motion_telemetry
from nectar_async.vehicle.readings import DroneStatus, Readings, require_armed, require_ready
from nectar_async.vehicle.setpoints import Setpoint, SetpointChannel, VelocitySetpoint
from nectar_async.vehicle.targets import (
    AltitudeResolution,
    AxisValues,
    PidTarget,
    ReferencePose,
    compute_pid_target,
    compute_position_target,
    ground_guard,
    validate_axes,
)

if TYPE_CHECKING:
    from nectar_async.vehicle.ports import FlightPort

__all__ = ["FirmwareControl", "Frame", "Motion", "MotionHost", "done_or_raise", "positive"]

logger = logging.getLogger(__name__)

_ZERO = Vec3()
"""A zero vector (immutable: shared by the poses that carry no velocity)."""


def positive(name: str, value: float) -> float:
    """``value`` checked finite and > 0 (ValueError otherwise)."""
    v = require_finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return v


class _Timed(Protocol):
    @property
    def navigator(self) -> VehicleNavigator: ...

    @property
    def clock(self) -> Clock: ...


def done_or_raise[D: _Timed, **P](
    operation: str,
) -> Callable[
    [Callable[Concatenate[D, P], Awaitable[bool]]],
    Callable[Concatenate[D, P], Awaitable[Literal[True]]],
]:
    """The motion-call policy: return True when done; a timeout raises
    :class:`~nectar_async.errors.MotionTimeoutError` (the vehicle holds), every other
    failure its own error. No motion call reports failure through its return value."""

    def wrap(
        fn: Callable[Concatenate[D, P], Awaitable[bool]],
    ) -> Callable[Concatenate[D, P], Awaitable[Literal[True]]]:
        @functools.wraps(fn)
        async def run(owner: D, /, *args: P.args, **kwargs: P.kwargs) -> Literal[True]:
            owner.navigator.last_result = None
            started = owner.clock.monotonic()
            if await fn(owner, *args, **kwargs):
                return True
            r = owner.navigator.last_result
            if r is None:
                raise MotionTimeoutError(operation, owner.clock.monotonic() - started)
            raise MotionTimeoutError(operation, r.elapsed, r.distance)

        # what callers get (and the sync facade's typed API shows): True, or an exception
        run.__signature__ = inspect.signature(fn).replace(  # type: ignore[attr-defined]
            return_annotation="Literal[True]"
        )
        return run

    return wrap


@dataclass(frozen=True, slots=True)
class Frame:
    """A pose frame for one move: how to read the pose and where takeoff lies in it."""

    name: str
    read: Callable[[], LocalPose | None]
    takeoff: ReferencePose | None


class MotionHost(DroneStatus, Protocol):
    """The drone as its motions see it (public members only; read on every call)."""

    MAX_ALTITUDE: float
    DEFAULT_MOVE_TIMEOUT: float
    DEFAULT_SETTLE_SPEED: float
    POSE_MAX_AGE: float
    pose_source: PoseSource
    clock: Clock

    @property
    def telemetry(self) -> TransportTelemetry: ...

    @property
    def navigator(self) -> VehicleNavigator: ...

    @property
    def pid_config(self) -> PositionPIDConfig: ...

    @property
    def capabilities(self) -> Capabilities: ...


@dataclass(frozen=True, slots=True)
class FirmwareControl:
    """The firmware's hooks the motions and actions call (the drone's
    ``_ensure_offboard_ready``, ``_retake_control``, ``_change_speed``, ``_rtl_native``
    and ``_exit_hold``)."""

    ensure: Callable[[], Awaitable[None]]
    """Make sure setpoints will be obeyed (GUIDED / OFFBOARD)."""
    retake: Callable[[], Awaitable[None]]
    """Back into the SDK's control mode after a cancelled call."""
    change_speed: Callable[[float, SpeedKind], Awaitable[None]]
    """Change the FCU's speed for an axis."""
    rtl_native: Callable[[float | None, bool], Awaitable[None]]
    """Switch to the FCU's own return mode (altitude above home or None, land or not)."""
    exit_hold: Callable[[], Awaitable[None]]
    """The hold that outlives the script (``on_exit="hold"``)."""


class Motion:
    """One drone's motion calls, frames and targets (see the module docstring)."""

    def __init__(
        self,
        host: MotionHost,
        readings: Readings,
        commanded: CommandedPose,
        setpoints: SetpointChannel,
        port: FlightPort,
        control: FirmwareControl,
    ) -> None:
        self._host = host
        self._t = host.telemetry
        self._readings = readings
        self._commanded = commanded
        self._setpoints = setpoints
        self._port = port
        self._control = control
        self._speed_caps: dict[str, float] = {}

    @property
    def navigator(self) -> VehicleNavigator:
        return self._host.navigator

    @property
    def clock(self) -> Clock:
        return self._host.clock

    # ------------------------------------------------------------------ frames

    def frame(self, method: NavigationMethod) -> Frame:
        """The pose frame of a move: EKF, vision or GPS (east/north from a reference)."""
        tk = self._readings.takeoff
        if method in (NavigationMethod.PID_EKF, NavigationMethod.POSITION):
            return Frame(
                "ekf",
                self._readings.ekf_pose,
                None if tk is None else ReferencePose(tk.local.position, tk.local.yaw),
            )
        if self._host.pose_source is PoseSource.VISION:
            takeoff = None
            if tk is not None:
                src = tk.vision or tk.local
                takeoff = ReferencePose(src.position, tk.local.yaw)
            return Frame("vision", self._readings.vision_pose, takeoff)
        ref = self._t.gps.value
        if ref is None:
            raise TelemetryNotReadyError(
                f"{method.name} with pose source GPS needs a GPS position; none has arrived "
                f"from {self._host.url} yet",
                ("gps",),
            )
        return Frame("gps", self.gps_reader(ref), self._gps_takeoff(ref))

    def gps_reader(self, ref: GeoPoint) -> Callable[[], LocalPose | None]:
        # read at 100 Hz by a PID move: the topics and constants are looked up once
        t = self._t
        gps, rel_alt, local_pose = t.gps, t.rel_alt, t.local_pose
        max_age = self._host.POSE_MAX_AGE
        lat0, lon0 = ref.latitude, ref.longitude
        current_yaw = self._readings.yaw
        fresh_gps, fresh_ekf = gps.fresh, local_pose.fresh
        # The GPS fix comes at 10 Hz and the EKF yaw at 30 (the EKF pose itself at 60: its
        # position and its attitude): most 100 Hz reads find the same fix, height and yaw as
        # the one before, and get the same pose object back.
        last_g: GeoPoint | None = None
        last_rel: float | None = None
        last_yaw: float | None = None
        last_pose: LocalPose | None = None

        def read() -> LocalPose | None:
            nonlocal last_g, last_rel, last_yaw, last_pose
            g = fresh_gps(max_age)
            if g is None:
                return None
            rel = rel_alt.value
            if rel is None:
                return None
            ekf = fresh_ekf(max_age)  # Readings.yaw()'s first choice, without the call
            if ekf is not None:
                yaw = ekf.yaw
            else:
                other = current_yaw()
                if other is None:
                    return None
                yaw = other
            if last_pose is not None and g is last_g and rel == last_rel and yaw == last_yaw:
                return last_pose
            # both are GeoPoints (range-checked when built): no validation per tick
            e, n = offset_of_points(lat0, lon0, g.latitude, g.longitude)
            pose = LocalPose(Vec3(e, n, rel), yaw, _ZERO, timestamp=g.timestamp)
            last_g, last_rel, last_yaw, last_pose = g, rel, yaw, pose
            return pose

        return read

    def _gps_takeoff(self, ref: GeoPoint) -> ReferencePose | None:
        tk = self._readings.takeoff
        if tk is None:
            return None
        if tk.gps is None:
            # No GPS fix had arrived when the takeoff pose was taken (a lossy link): place
            # the takeoff point in the GPS frame through the EKF, which saw both.
            now_local = self._readings.ekf_pose()
            now_gps = self.gps_reader(ref)()
            if now_local is None or now_gps is None:
                return None
            d = tk.local.position - now_local.position
            z = tk.rel_alt if tk.rel_alt is not None else now_gps.z + d.z
            return ReferencePose(Vec3(now_gps.x + d.x, now_gps.y + d.y, z), tk.local.yaw)
        e, n = GPSUtils.local_offset(ref.latitude, ref.longitude, tk.gps.latitude, tk.gps.longitude)
        return ReferencePose(Vec3(e, n, tk.rel_alt or 0.0), tk.local.yaw)

    def _current_in(self, frame: Frame) -> ReferencePose:
        p = frame.read()
        if p is None:
            raise TelemetryNotReadyError(
                f"no fresh {frame.name} pose from {self._host.url}: cannot compute a target",
                ({"ekf": "local_pose", "vision": "vision_pose"}.get(frame.name, frame.name),),
            )
        return ReferencePose(p.position, p.yaw)

    def _height_above_ground(
        self, source: AltitudeSource, frame: Frame, current: ReferencePose
    ) -> float | None:
        if source is AltitudeSource.LIDAR:
            rng = self._readings.rangefinder()
            if rng is not None:
                return rng
        if source is AltitudeSource.REL_ALT:
            return self._t.rel_alt.value
        if frame.takeoff is not None:
            return current.position.z - frame.takeoff.position.z
        rel = self._t.rel_alt.value
        return rel if rel is not None else current.position.z

    # ------------------------------------------------------------------ motion plumbing

    @asynccontextmanager
    async def guard(self, name: str) -> AsyncIterator[None]:
        """Wrap a motion: on cancellation or error, hold (shielded) and re-raise.

        A *cancelled* call (not one that failed) also takes the vehicle back into the
        SDK's control mode first: cancelling ``land()`` or a native RTL leaves the
        vehicle holding where it is, in GUIDED / OFFBOARD, ready for the next call. A
        call that failed because the autopilot took over (a failsafe) is not overridden.
        """
        try:
            yield
        except BaseException as exc:
            cancelled = isinstance(exc, anyio.get_cancelled_exc_class() | KeyboardInterrupt)
            self._commanded.forget()  # interrupted: hold where the vehicle is
            with anyio.CancelScope(shield=True):
                try:
                    with anyio.fail_after(3.0 if not cancelled else 6.0):
                        if cancelled and self._host.is_armed and self._host.is_ready:
                            await self._control.retake()
                        await self.hold()
                    logger.info("%s interrupted: holding", name)
                except Exception as exc:  # the original error matters more
                    logger.warning("%s interrupted and the hold could not be sent: %s", name, exc)
            raise

    def hold_setpoint(self) -> Setpoint:
        """What "hold" means: where the mission last told the vehicle to be, and on what
        it did not say, a position target where the vehicle can stop (the last pose known
        when the link is quiet), or zero velocity when nothing is known."""
        hp = self._setpoints.hold_point(self._t.local_pose.value)
        t = self._commanded.hold_target(hp if isinstance(hp, LocalTarget) else None)
        return hp if t is None else t

    async def hold(self) -> None:
        """Stop and hold, the firmware's way: at the commanded pose where the mission has
        one (a position target), else GUIDED: zero velocity, OFFBOARD: a position setpoint
        where the vehicle can stop, kept by the pump."""
        if self._setpoints.keeps_last:
            await self._setpoints.hold(self.hold_setpoint())
        else:
            await self._setpoints.hold(self._commanded.hold_target(None))

    @done_or_raise("move_to")
    async def move_to(
        self,
        x: float | None = None,
        y: float | None = None,
        z: float | None = None,
        yaw: float | None = None,
        *,
        reference: MoveReference = MoveReference.BODY,
        method: NavigationMethod = NavigationMethod.PID,
        altitude_source: AltitudeSource = AltitudeSource.AUTO,
        precision: float = 0.15,
        timeout: float | None = None,
        settle_speed: float | None = None,
    ) -> bool:
        """Move by offsets (m) and a relative yaw (degrees, CCW) from ``reference``.

        ``yaw`` is *relative*, in degrees, counter-clockwise (left) positive, from the
        reference heading (BODY: the heading at call time). Given with ``x`` / ``y`` the
        vehicle turns first, then flies the offsets along the heading it had *before* the
        turn (docs/yaw.md).

        True when reached: within ``precision`` (m) and slower than ``settle_speed`` (m/s,
        default :attr:`DEFAULT_SETTLE_SPEED`); ``MotionTimeoutError`` on timeout (the
        vehicle then holds). A ``None`` axis holds where the last motion told the vehicle
        to be. See docs/behaviour.md#navigation for None semantics, the ground-collision
        guard and the altitude sources.
        """
        axes = validate_axes(x, y, z, yaw)
        check_move_height(axes.z, reference, self._t.rel_alt.value, self._host.MAX_ALTITUDE)
        self._host.capabilities.check(
            "move_to",
            pose_source=self._host.pose_source,
            method=method,
            reference=reference,
            altitude_source=altitude_source,
        )
        precision = positive("precision", precision)
        timeout = self._timeout(timeout)
        settle = self._settle_speed(settle_speed)
        if axes.is_empty:
            logger.info("move_to: no axis given, nothing to do")
            return True
        require_ready(self._host, "move_to")
        require_armed(self._host, "move_to")
        if reference is MoveReference.TAKEOFF and self._readings.takeoff is None:
            raise ValueError(
                "reference=TAKEOFF needs a takeoff pose: call takeoff() or set_takeoff_position()"
            )
        await await_motion_telemetry(self._host, "move_to", method, timeout)
        async with self.guard("move_to"):
            await self._control.ensure()
            self._setpoints.prepare_hold(self.hold_setpoint())
            if method in (NavigationMethod.PID, NavigationMethod.PID_EKF):
                ok = await self._move_pid(axes, reference, method, altitude_source, precision,
                                          timeout, settle)  # fmt: skip
            elif method is NavigationMethod.POSITION:
                ok = await self._move_position(axes, reference, precision, timeout, settle)
            else:
                ok = await self._move_global(axes, reference, precision, timeout, settle)
            if not ok:
                self._commanded.forget()  # timed out: hold where the vehicle is
            if ok or self._setpoints.keeps_last:
                await self.hold()
            return ok

    def _refuse_grounded(self, axes: AxisValues, height: float | None) -> NoReturn:
        raise GroundGuardError(
            f"move_to(z={axes.z}): the target would be at or below the ground (height above "
            f"ground now {'unknown' if height is None else f'{height:.2f} m'}); nothing was "
            "moved: use land() to go down"
        )

    def _timeout(self, timeout: float | None) -> float:
        return positive("timeout", self._host.DEFAULT_MOVE_TIMEOUT if timeout is None else timeout)

    def _settle_speed(self, settle_speed: float | None) -> float:
        if settle_speed is None:
            return self._host.DEFAULT_SETTLE_SPEED
        return positive("settle_speed", settle_speed)

    def _reference_in(self, frame: Frame) -> tuple[ReferencePose, FrameOffset | None]:
        """The move's reference in ``frame`` (the commanded pose where there is one) and
        the frame's offset from the EKF."""
        return self._commanded.reference(self._current_in(frame), self._readings.ekf_pose())

    def _commit_reached(
        self, position: Vec3, yaw: float | None, ref: ReferencePose, off: FrameOffset | None
    ) -> None:
        self._commanded.commit(position, ref.yaw if yaw is None else yaw, off)

    async def _move_pid(
        self,
        axes: AxisValues,
        reference: MoveReference,
        method: NavigationMethod,
        altitude_source: AltitudeSource,
        precision: float,
        timeout: float,
        settle: float,
    ) -> bool:
        frame = self.frame(method)
        current, off = self._reference_in(frame)
        hag = self._height_above_ground(altitude_source, frame, current)
        z = ground_guard(axes.z, reference, hag)
        axes = AxisValues(axes.x, axes.y, z, axes.yaw_deg)
        target = compute_pid_target(
            axes,
            reference,
            current,
            frame.takeoff,
            altitude_source=altitude_source,
            lidar=self._readings.rangefinder(),
            rel_alt=self._t.rel_alt.value,
        )
        if not target.any_active:
            self._refuse_grounded(axes, hag)
        logger.info(
            "move_to %s/%s: target (%.2f, %.2f, %.2f) active %s%s",
            method.name,
            frame.name,
            target.position.x,
            target.position.y,
            target.position.z,
            target.active,
            "" if target.yaw is None else f" yaw {math.degrees(target.yaw):.1f}°",
        )
        reading = altitude_source_reading(self._port, target.altitude.source)
        ok = await self._host.navigator.navigate_pid(
            target,
            pose=frame.read,
            precision=precision,
            timeout=timeout,
            pid_config=self._host.pid_config,
            altitude_reading=reading,
            max_horizontal_speed=self._speed_caps.get("horizontal"),
            max_vertical_speed=self._vertical_cap(),
            settle_speed=settle,
        )
        if ok:
            position = target.position
            goal = target.altitude.altitude_target
            if goal is not None and reading is not None and target.active[2]:
                # a LIDAR / REL_ALT height: where the reading says it is, in the pose frame
                now, r = frame.read(), reading()
                if now is not None and r is not None:
                    position = Vec3(position.x, position.y, now.z + goal - r)
            self._commit_reached(position, target.yaw, current, off)
        return ok

    def _vertical_cap(self) -> float | None:
        caps = [self._speed_caps[k] for k in ("up", "down") if k in self._speed_caps]
        return min(caps) if caps else None

    async def _move_position(
        self,
        axes: AxisValues,
        reference: MoveReference,
        precision: float,
        timeout: float,
        settle: float,
    ) -> bool:
        frame = self.frame(NavigationMethod.POSITION)
        current, off = self._reference_in(frame)
        hag = self._height_above_ground(AltitudeSource.AUTO, frame, current)
        given = axes
        axes = AxisValues(axes.x, axes.y, ground_guard(axes.z, reference, hag), axes.yaw_deg)
        if axes.is_empty:
            self._refuse_grounded(given, hag)
        target = compute_position_target(axes, reference, current, frame.takeoff)
        logger.info(
            "move_to POSITION: local target (%.2f, %.2f, %.2f) yaw %.1f°",
            target.x,
            target.y,
            target.z,
            math.degrees(target.yaw or 0.0),
        )
        ok = await self._host.navigator.navigate_setpoint(
            target, precision=precision, timeout=timeout, settle_speed=settle,
        )  # fmt: skip
        if ok:
            self._commit_reached(target.position, target.yaw, current, off)
        return ok

    async def _move_global(
        self,
        axes: AxisValues,
        reference: MoveReference,
        precision: float,
        timeout: float,
        settle: float,
    ) -> bool:
        ref = self._t.gps.value
        if ref is None:
            raise TelemetryNotReadyError(
                f"POSITION_GLOBAL needs a GPS position from {self._host.url}", ("gps",)
            )
        frame = Frame("gps", self.gps_reader(ref), self._gps_takeoff(ref))
        current, off = self._reference_in(frame)
        hag = self._height_above_ground(AltitudeSource.AUTO, frame, current)
        given = axes
        axes = AxisValues(axes.x, axes.y, ground_guard(axes.z, reference, hag), axes.yaw_deg)
        if axes.is_empty:
            self._refuse_grounded(given, hag)
        local = compute_position_target(axes, reference, current, frame.takeoff)
        lat, lon = GPSUtils.destination(ref.latitude, ref.longitude, local.x, local.y)
        target = self.global_target(lat, lon, local.z, local.yaw)
        logger.info(
            "move_to POSITION_GLOBAL: %.7f, %.7f rel %.2f m (AMSL %.2f m)",
            lat,
            lon,
            local.z,
            target.altitude_amsl,
        )
        ok = await self._host.navigator.navigate_setpoint(
            target, precision=precision, timeout=timeout, target_rel_alt=local.z,
            settle_speed=settle,
        )  # fmt: skip
        if ok:
            self._commit_reached(local.position, local.yaw, current, off)
        return ok

    def global_target(
        self, lat: float, lon: float, rel_alt: float, yaw: float | None
    ) -> GlobalTarget:
        """AMSL-corrected global target ``rel_alt`` m above home."""
        home = self._t.home.value
        if home is None:
            raise TelemetryNotReadyError(
                "a global setpoint needs the home position; none has arrived from "
                f"{self._host.url}",
                ("home",),
            )
        heading = None if yaw is None else yaw_to_heading(yaw)
        return GPSUtils.create_global_target(lat, lon, rel_alt, heading, home.point.altitude)

    @done_or_raise("move_to_gps")
    async def move_to_gps(
        self,
        latitude: float,
        longitude: float,
        altitude: float,
        yaw: float | None = None,
        *,
        method: NavigationMethod = NavigationMethod.PID,
        altitude_source: AltitudeSource = AltitudeSource.AUTO,
        precision: float = 1.0,
        timeout: float | None = None,
        settle_speed: float | None = None,
    ) -> bool:
        """Fly to a GPS waypoint ``altitude`` m above home, ``yaw`` an absolute heading.

        ``yaw`` is an *absolute* compass heading in degrees, clockwise from North (90:
        East; None: not controlled; docs/yaw.md). True when reached (within ``precision`` m and
        slower than ``settle_speed`` m/s); ``MotionTimeoutError`` on timeout (the vehicle
        then holds)."""
        lat = checked_latitude("latitude", latitude)
        lon = checked_longitude("longitude", longitude)  # [-180, 360), 180.. wrapped
        alt = check_ceiling("move_to_gps", "altitude", require_finite("altitude", altitude),
                            self._host.MAX_ALTITUDE)  # fmt: skip
        heading = None if yaw is None else require_finite("yaw", yaw)
        self._host.capabilities.check(
            "move_to_gps",
            pose_source=self._host.pose_source,
            method=method,
            altitude_source=altitude_source,
        )
        precision = positive("precision", precision)
        timeout = self._timeout(timeout)
        settle = self._settle_speed(settle_speed)
        if alt <= 0.0:
            raise ValueError(
                f"move_to_gps altitude must be above home (> 0 m), got {alt}: use land() to go down"
            )
        require_ready(self._host, "move_to_gps")
        require_armed(self._host, "move_to_gps")
        await await_motion_telemetry(self._host, "move_to_gps", method, timeout)
        async with self.guard("move_to_gps"):
            await self._control.ensure()
            if method is NavigationMethod.POSITION_GLOBAL:
                target = self.global_target(lat, lon, alt, None)
                if heading is not None:
                    target = GlobalTarget(
                        target.latitude, target.longitude, target.altitude_amsl,
                        yaw=heading_to_yaw(heading),
                    )  # fmt: skip
                logger.info(
                    "move_to_gps POSITION_GLOBAL: %.7f, %.7f rel %.2f m -> AMSL %.2f m",
                    lat,
                    lon,
                    alt,
                    target.altitude_amsl,
                )
                self._commanded.forget()  # the autopilot holds the global target itself
                return await self._host.navigator.navigate_setpoint(
                    target, precision=precision, timeout=timeout, target_rel_alt=alt,
                    settle_speed=settle,
                )  # fmt: skip
            ok = await self._move_gps_pid(lat, lon, alt, heading, method, precision, timeout,
                                          settle)  # fmt: skip
            if not ok:
                self._commanded.forget()
            if ok or self._setpoints.keeps_last:
                await self.hold()
            return ok

    async def _move_gps_pid(
        self,
        lat: float,
        lon: float,
        alt: float,
        heading: float | None,
        method: NavigationMethod,
        precision: float,
        timeout: float,
        settle: float,
    ) -> bool:
        g = self._t.gps.value
        if g is None:
            raise TelemetryNotReadyError(
                f"move_to_gps needs a GPS position from {self._host.url}", ("gps",)
            )
        frame = (
            Frame("ekf", self._readings.ekf_pose, None)
            if method is NavigationMethod.PID_EKF
            else Frame("gps", self.gps_reader(g), None)
        )
        current = self._current_in(frame)
        ekf_start = self._readings.ekf_pose()
        off = None if ekf_start is None else FrameOffset.between(current, ekf_start)
        e, n = GPSUtils.local_offset(g.latitude, g.longitude, lat, lon)
        target = PidTarget(
            position=Vec3(current.position.x + e, current.position.y + n, current.position.z),
            active=(True, True, True),
            frame_yaw=0.0,
            yaw=None if heading is None else heading_to_yaw(heading),
            altitude=AltitudeResolution(AltitudeSource.REL_ALT, alt),
        )

        def geodesic(_p: LocalPose) -> float:
            cur = self._t.gps.value
            if cur is None:
                return math.inf
            return GPSUtils.distance(cur.latitude, cur.longitude, lat, lon)

        logger.info(
            "move_to_gps %s: %.7f, %.7f rel %.2f m (%.1f m away)",
            method.name,
            lat,
            lon,
            alt,
            math.hypot(e, n),
        )
        ok = await self._host.navigator.navigate_pid(
            target,
            pose=frame.read,
            precision=precision,
            timeout=timeout,
            pid_config=self._host.pid_config,
            altitude_reading=lambda: self._t.rel_alt.value,
            distance_fn=geodesic,
            max_horizontal_speed=self._speed_caps.get("horizontal"),
            max_vertical_speed=self._vertical_cap(),
            settle_speed=settle,
        )
        now, rel = frame.read(), self._t.rel_alt.value
        if ok and now is not None and rel is not None:
            z = now.z + alt - rel  # the commanded height above home, in the pose frame
            yaw = current.yaw if target.yaw is None else target.yaw
            self._commanded.commit(Vec3(target.position.x, target.position.y, z), yaw, off)
        return ok

    async def move_velocity(
        self,
        vx: float = 0.0,
        vy: float = 0.0,
        vz: float = 0.0,
        yaw_rate: float = 0.0,
        *,
        reference: MoveReference = MoveReference.BODY,
        duration: float | None = None,
    ) -> Literal[True]:
        """Velocity command (m/s; ``yaw_rate`` a turn rate in rad/s, counter-clockwise
        (left) positive; docs/yaw.md). True once sent (with
        ``duration``: once done and holding).

        BODY: forward/left/up; WORLD: east/north/up; TAKEOFF: along the takeoff
        heading. With ``duration`` it moves that long then holds position; without,
        the command stays in force (re-sent by the setpoint pump) until the next
        motion command, :meth:`hold` or the end of the drone's context.

        What the command does not move is held: ``vz == 0`` is level flight at the
        commanded height, and a zero horizontal component keeps the cross-track.
        ArduPilot does this natively (GUIDED integrates velocity into a position target);
        on PX4, which tracks a velocity only loosely, the SDK flies a moving position
        target with the velocity as feed-forward (docs/behaviour.md#move-velocity).
        """
        v = Vec3(require_finite("vx", vx), require_finite("vy", vy), require_finite("vz", vz))
        wz = require_finite("yaw_rate", yaw_rate)
        if duration is not None:
            duration = positive("duration", duration)
        host = self._host
        host.capabilities.check("move_velocity", pose_source=host.pose_source, reference=reference)
        if reference is MoveReference.TAKEOFF and self._readings.takeoff is None:
            raise ValueError(
                "reference=TAKEOFF needs a takeoff pose: call takeoff() or set_takeoff_position()"
            )
        require_ready(self._host, "move_velocity")
        require_armed(self._host, "move_velocity")
        sp = self._velocity_setpoint(v, wz, reference)
        moves_xy = v.x != 0.0 or v.y != 0.0
        async with self.guard("move_velocity"):
            await self._control.ensure()
            self._setpoints.last = sp
            await self._setpoints.send(sp)
            # what the velocity moves is no longer where the vehicle was told to be
            self._commanded.forget(horizontal=moves_xy, vertical=v.z != 0.0, yaw=wz != 0.0)
            if duration is None:
                logger.info("move_velocity %s %s: in force until the next command", reference.name,
                            v)  # fmt: skip
                return True
            logger.info("move_velocity %s %s for %.1f s", reference.name, v, duration)
            await self._host.clock.sleep(duration)
            end = self._setpoints.moving_target()
            if end is not None:
                # PX4: the moving target's end is where the velocity told the vehicle to be
                c = self._commanded
                c.set(xy=(end.x, end.y), z=end.z, yaw=end.yaw)
            await self.hold()  # a position hold (PX4: the pump streams the hold point)
        return True

    def _velocity_setpoint(self, v: Vec3, wz: float, reference: MoveReference) -> VelocitySetpoint:
        """The setpoint of ``move_velocity``: BODY as it is (FLU, turned with the vehicle),
        WORLD and TAKEOFF in the local ENU frame. What the velocity does not move is held by
        the firmware's channel (GUIDED natively; PX4: the moving target's other axes stay)."""
        if reference is MoveReference.BODY:
            return VelocitySetpoint(v, TargetFrame.BODY, wz, None)
        if reference is MoveReference.TAKEOFF:
            assert self._readings.takeoff is not None
            frame_yaw = self._readings.takeoff.yaw
        else:
            frame_yaw = 0.0
        ex, ey = rotate_xy(v.x, v.y, frame_yaw)
        return VelocitySetpoint(Vec3(ex, ey, v.z), TargetFrame.LOCAL, wz, None)

    async def set_speed(self, speed: float, axis: SpeedKind = "horizontal") -> None:
        """Limit the speed (m/s) of ``axis``: FCU setting and SDK PID moves alike."""
        s = positive("speed", speed)
        if axis not in ("horizontal", "up", "down"):
            raise ValueError(f"axis must be 'horizontal', 'up' or 'down', got {axis!r}")
        require_ready(self._host, "set_speed")
        await self._control.change_speed(s, axis)
        self._speed_caps[axis] = s
        logger.info("speed %s set to %.2f m/s", axis, s)
