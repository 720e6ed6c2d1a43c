"""The firmware-agnostic vehicle (docs/behaviour.md).

:class:`VehicleDrone` holds every piece of flight behaviour once: target
computation, capability checks, the navigator and the sequencer. Firmware
subclasses (:class:`~nectar_async.vehicle.ardupilot.ArduPilotDrone`,
:class:`~nectar_async.vehicle.px4.Px4Drone`) override only the hooks of the
docs/behaviour.md#firmware table. The transport below converts to and from the wire.

A drone is an async context manager owning an anyio task group (the setpoint
pump, and whatever a firmware starts): leaving the context stops every task.
Use :func:`nectar_async.connect`, which also opens the transport::

    async with nectar_async.connect("tcp:127.0.0.1:5760") as drone:
        await drone.takeoff(1.5)
        await drone.move_to(x=2.0)
        await drone.land()

Motion coroutines are cancellable: cancelling ``move_to``/``move_velocity``
(e.g. with ``anyio.move_on_after``) sends a hold (zero velocity or a hold
setpoint, shielded from the cancellation) before the cancellation goes on.
"""

from __future__ import annotations

import functools
import inspect
import logging
import math
from abc import ABC, abstractmethod
from collections.abc import AsyncIterator, Awaitable, Callable, Coroutine, Mapping
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Concatenate, Literal, NoReturn, Self

import anyio

from nectar_async._tasks import BackgroundTaskGroup
from nectar_async.clock import Clock, system_clock
from nectar_async.control.pid import PositionPIDConfig
from nectar_async.errors import (
    GroundGuardError,
    MotionTimeoutError,
    NotArmedError,
    NotConnectedError,
    TakeoffError,
    TelemetryNotReadyError,
)
from nectar_async.events import EventStream, FlightEvent
from nectar_async.frames import heading_to_yaw, rotate_xy
from nectar_async.geo.geoid import checked_latitude, checked_longitude
from nectar_async.geo.gps import GPSUtils, offset_of_points
from nectar_async.telemetry import Topic
from nectar_async.transport.base import Feature, SpeedKind, TransportTelemetry, VehicleTransport
from nectar_async.types import (
    AltitudeSource,
    Attitude,
    BatteryState,
    DistanceReading,
    Firmware,
    GeoPoint,
    GlobalTarget,
    GpsInfo,
    HomePosition,
    LandedState,
    LocalPose,
    LocalTarget,
    MoveReference,
    NavigationMethod,
    PoseSource,
    RTLMethod,
    SensorOrientation,
    StatusText,
    TargetFrame,
    Vec3,
    VehicleState,
    require_finite,
)
from nectar_async.vehicle.capabilities import Capabilities
from nectar_async.vehicle.commanded import CommandedPose, FrameOffset
from nectar_async.vehicle.limits import (
    DEFAULT_MAX_ALTITUDE,
    check_ceiling,
    check_move_height,
    check_retries,
)
from nectar_async.vehicle.navigator import VehicleNavigator, altitude_source_reading
from nectar_async.vehicle.params import VehicleParams
from nectar_async.vehicle.readiness import await_motion_telemetry
from nectar_async.vehicle.sequencer import FlightSequencer
from nectar_async.vehicle.setpoint_config import SetpointConfig
from nectar_async.vehicle.setpoints import (
    GuidedChannel,
    HoldTuning,
    Setpoint,
    SetpointChannel,
    VelocitySetpoint,
)
from nectar_async.vehicle.targets import (
    LIDAR_ALTITUDE_LIMIT,
    AxisValues,
    ReferencePose,
    compute_pid_target,
    compute_position_target,
    ground_guard,
    validate_axes,
)

__all__ = ["EXIT_ACTIONS", "ExitAction", "PidSource", "SpeedAxis", "TakeoffPose", "VehicleDrone"]

logger = logging.getLogger(__name__)

_ZERO = Vec3()
"""A zero vector (immutable: shared by the poses that carry no velocity)."""

SpeedAxis = SpeedKind
ExitAction = Literal["land", "hold", "rtl"]
"""What ``connect(url, on_exit=...)`` does with an armed vehicle when the block is left
(docs/behaviour.md#on-exit)."""
EXIT_ACTIONS: tuple[str, ...] = ("land", "hold", "rtl")
PidSource = str | Path | Mapping[str, Any] | PositionPIDConfig | object


@dataclass(frozen=True, slots=True)
class TakeoffPose:
    """Where the vehicle took off: EKF pose, vision pose, GPS point, rel_alt."""

    local: LocalPose
    vision: LocalPose | None = None
    gps: GeoPoint | None = None
    rel_alt: float | None = None

    @property
    def yaw(self) -> float:
        return self.local.yaw


@dataclass(frozen=True, slots=True)
class _Frame:
    """A pose frame for one move: how to read the pose and where takeoff lies in it."""

    name: str
    read: Callable[[], LocalPose | None]
    takeoff: ReferencePose | None


def _done_or_raise[D: "VehicleDrone", **P](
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
        async def run(drone: D, /, *args: P.args, **kwargs: P.kwargs) -> Literal[True]:
            drone.navigator.last_result = None
            started = drone.clock.monotonic()
            if await fn(drone, *args, **kwargs):
                return True
            r = drone.navigator.last_result
            if r is None:
                raise MotionTimeoutError(operation, drone.clock.monotonic() - started)
            raise MotionTimeoutError(operation, r.elapsed, r.distance)

        # what callers get (and the sync facade's typed API shows): True, or an exception
        run.__signature__ = inspect.signature(fn).replace(  # type: ignore[attr-defined]
            return_annotation="Literal[True]"
        )
        return run

    return wrap


class VehicleDrone(ABC):
    """One vehicle: the whole public API over a :class:`VehicleTransport`."""

    firmware: Firmware
    PUMP_RATE_HZ: float = 20.0
    """Rate of the setpoint pump (re-sends the last setpoint; PX4 needs >= 2 Hz)."""
    POSE_MAX_AGE: float = 1.0
    """A pose older than this (s) is not used for navigation."""
    RANGEFINDER_MAX_AGE: float = 0.6
    DEFAULT_MOVE_TIMEOUT: float = 60.0
    MAX_ALTITUDE: float = DEFAULT_MAX_ALTITUDE
    """Altitude ceiling (m above home / the takeoff point) of takeoff, move_to, move_to_gps
    and rtl; ``connect(url, max_altitude=...)`` sets it (docs/behaviour.md#input-checks)."""
    DEFAULT_SETTLE_SPEED: float = 0.2
    """A motion has arrived when within its precision *and* slower than this (m/s), so the
    next one starts from rest (docs/behaviour.md#arrival); ``settle_speed=`` per call."""
    _setpoint_channel: type[SetpointChannel] = GuidedChannel
    """How this firmware holds setpoints (PX4: :class:`OffboardChannel`, which keeps and
    streams the last one and holds with positions; see :mod:`nectar_async.vehicle.setpoints`)."""
    HOLD_BRAKE_DECEL: float = 2.0
    """Deceleration (m/s²) assumed to place a hold point ahead of a moving vehicle."""
    LINK_GRACE: float = 10.0
    """How long (s) a motion or wait rides out a lost link, the vehicle holding, before it
    raises ConnectionLostError."""

    def __init__(
        self,
        transport: VehicleTransport,
        *,
        is_indoor: bool = False,
        pose_source: PoseSource | None = None,
        pid_config: PidSource | None = None,
        pid_config_file: str | Path | None = None,
        simulator: bool = False,
        setpoint_config: SetpointConfig | Mapping[str, Any] | str | Path | None = None,
        clock: Clock = system_clock,
        sequencer_constants: Mapping[str, float] | None = None,
        on_exit: ExitAction | None = None,
    ) -> None:
        self.on_exit: ExitAction | None = exit_action(on_exit)
        """What leaving the drone's context does with an armed vehicle: ``"land"``,
        ``"hold"``, ``"rtl"`` or None (nothing; docs/behaviour.md#on-exit)."""
        self._transport = transport
        self.clock = clock
        self.is_indoor = is_indoor
        self.pose_source = pose_source or (PoseSource.VISION if is_indoor else PoseSource.GPS)
        self._pid_config = self._initial_pid_config(
            pid_config, pid_config_file, is_indoor, simulator
        )
        self._setpoint_config_source = setpoint_config
        self._setpoint_config: SetpointConfig | None = None
        self._port = _DronePort(self)
        self.sequencer = FlightSequencer(self._port, **dict(sequencer_constants or {}))
        self.navigator = VehicleNavigator(self._port)
        self._takeoff: TakeoffPose | None = None
        self._commanded = CommandedPose()
        """Where the mission last told the vehicle to be (docs/behaviour.md#holding)."""
        self._tg: BackgroundTaskGroup | None = None
        self._setpoints = self._setpoint_channel(
            transport,
            clock,
            self._ekf_pose,
            tuning=HoldTuning(self.HOLD_BRAKE_DECEL),
            rate_hz=self.PUMP_RATE_HZ,
        )
        self._speed_caps: dict[str, float] = {}
        self._vision_fallback_warned = False
        self._closed = False
        self.params = VehicleParams(transport)
        """The autopilot's parameters: ``await drone.params.get(name)`` / ``set`` / ``all``."""
        self.events = EventStream("events")
        """Lossless stream of :class:`~nectar_async.events.FlightEvent`: targets, PID
        commands, sequencer phases and progress (what the flight recorder writes)."""

    # ------------------------------------------------------------------ construction helpers

    def _initial_pid_config(
        self,
        pid_config: PidSource | None,
        pid_config_file: str | Path | None,
        is_indoor: bool,
        simulator: bool,
    ) -> PositionPIDConfig:
        if pid_config_file is not None:
            base = PositionPIDConfig.from_yaml(pid_config_file)
        else:
            name = (
                "position_" + ("sim_" if simulator else "") + ("indoor" if is_indoor else "outdoor")
            )
            base = PositionPIDConfig.from_preset(self.firmware.value, name)
            logger.debug("PID preset %s/%s", self.firmware.value, name)
        if pid_config is not None:
            base = base.updated(pid_config)
        return base

    # ------------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> Self:
        if self._closed:
            raise RuntimeError("this drone was closed; connect again")
        tg = BackgroundTaskGroup()  # the pump outlives a cancellation around the block
        await tg.__aenter__()
        self._tg = tg
        try:
            await self._load_firmware_config()
        except BaseException as exc:
            tg.cancel()
            await tg.__aexit__(type(exc), exc, exc.__traceback__)
            self._tg = None
            raise
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool | None:
        if self._tg is not None and self.on_exit is not None:
            await self._leave_safe(self.on_exit, exc)  # while the pump still runs
        tg = self._tg
        self._tg = None
        self._closed = True
        self._last_setpoint = None
        self.events.close()
        if tg is None:
            return None
        tg.cancel()
        # The body's own exception keeps propagating unchanged (not wrapped in a group).
        await tg.__aexit__(None, None, None)
        return None

    EXIT_TIMEOUT: float = 90.0
    """Upper bound (s) of the ``on_exit`` action when the block is left (a landing from
    altitude included); the autopilot carries on with a landing or return after it."""

    async def _leave_safe(self, action: ExitAction, exc: BaseException | None) -> None:
        """The ``on_exit`` action, shielded from the cancellation that may be ending the
        block, bounded by :attr:`EXIT_TIMEOUT`. Never raises: the block's own exception
        matters more, and a clean exit is not turned into an error (it is logged)."""
        why = "the block ended" if exc is None else f"the block ended with {type(exc).__name__}"
        with anyio.CancelScope(shield=True), anyio.move_on_after(self.EXIT_TIMEOUT) as scope:
            try:
                if not (self.is_ready and self.is_armed):
                    logger.debug("on_exit=%s: not armed (or not heard): nothing to do", action)
                    return
                logger.warning(
                    "on_exit=%s: %s, the vehicle armed (mode %s)", action, why, self.mode
                )
                if action == "land":
                    await self.land()
                elif action == "rtl":
                    await self.rtl(method=RTLMethod.NATIVE, land=True)
                else:
                    await self._exit_hold()
                logger.info(
                    "on_exit=%s done: mode %s, armed %s, airborne %s",
                    action, self.mode, self.is_armed, self.is_airborne,
                )  # fmt: skip
            except Exception as err:  # logged: it never masks the block's own error
                logger.error("on_exit=%s failed: %r (mode %s)", action, err, self.mode)
        if scope.cancelled_caught:
            logger.error(
                "on_exit=%s: not done within %.0f s (mode %s); the autopilot carries on",
                action, self.EXIT_TIMEOUT, self.mode,
            )  # fmt: skip

    async def _exit_hold(self) -> None:
        """``on_exit="hold"``: a hold that outlives the script (ArduPilot: GUIDED keeps its
        hold target; PX4 overrides this with its Hold mode, AUTO.LOITER)."""
        await self._retake_control()
        await self._hold()

    def _emit_event(self, kind: str, **data: float | str | None) -> None:
        """Publish a flight event; free when nobody listens (no reader, no object)."""
        events = self.events
        if events.readers:
            events.publish(FlightEvent(kind, data, self.clock.monotonic()))

    def start_task(self, fn: Callable[[], Any], *, name: str) -> None:
        """Start a background task owned by this drone (stops with the context)."""
        if self._tg is None:
            raise RuntimeError("the drone's task group is not running; use `async with`")
        self._tg.start_soon(fn, name=name)

    # ------------------------------------------------------------------ status

    @property
    def transport(self) -> VehicleTransport:
        """The transport this drone flies through."""
        return self._transport

    @property
    def url(self) -> str:
        """The connection string of the transport."""
        return self._transport.url

    @property
    def telemetry(self) -> TransportTelemetry:
        """Every telemetry topic of the vehicle."""
        return self._transport.telemetry

    @property
    def is_fcu_connected(self) -> bool:
        """FCU heartbeats are arriving (raw link state)."""
        return self._transport.is_connected

    @property
    def is_ready(self) -> bool:
        """Connected and the transport is running: the gate of arming and commanding."""
        return self._transport.is_running and self._transport.is_connected

    @property
    def is_armed(self) -> bool:
        """True while the motors are armed (from the latest heartbeat)."""
        s = self.telemetry.state.value
        return bool(s is not None and s.armed)

    @property
    def is_airborne(self) -> bool:
        """In the air, per the docs/behaviour.md#airborne decision tree."""
        return self.sequencer.is_airborne()

    @property
    def is_fcu_landed(self) -> bool:
        """The FCU says landed: ON_GROUND, or STANDBY, or disarmed."""
        return self.sequencer.is_fcu_landed()

    @property
    def mode(self) -> str:
        """Current flight mode name (``"GUIDED"``, ``"OFFBOARD"``, ``"AUTO.LAND"``, ...)."""
        s = self.telemetry.state.value
        return "UNKNOWN" if s is None else s.mode

    @property
    @abstractmethod
    def capabilities(self) -> Capabilities:
        """What this vehicle supports (the capability matrix minus exclusions)."""

    @property
    def pid_config(self) -> PositionPIDConfig:
        """The per-axis PID configuration the navigator uses (see ``set_pid_config``)."""
        return self._pid_config

    @property
    def setpoint_config(self) -> SetpointConfig | None:
        """The setpoint limits applied to the FCU, None until loaded."""
        return self._setpoint_config

    @property
    def takeoff_pose(self) -> TakeoffPose | None:
        """Pose from ``takeoff()`` or ``set_takeoff_position()``: origin of TAKEOFF moves."""
        return self._takeoff

    # telemetry topics -----------------------------------------------------------------

    @property
    def state(self) -> Topic[VehicleState]:
        """Heartbeat view: connected, armed, mode, system status."""
        return self.telemetry.state

    @property
    def local_pose(self) -> Topic[LocalPose]:
        """EKF local pose in world ENU (origin = EKF origin), yaw ENU radians."""
        return self.telemetry.local_pose

    @property
    def vision_pose(self) -> Topic[LocalPose]:
        """External vision pose in world ENU (VIO ODOMETRY or ``send_vision_pose``)."""
        return self.telemetry.vision_pose

    @property
    def gps(self) -> Topic[GeoPoint]:
        """WGS84 position: ``altitude`` is the ellipsoid height; ``amsl`` also filled."""
        return self.telemetry.gps

    @property
    def gps_info(self) -> Topic[GpsInfo]:
        """Receiver fix type, satellites and accuracy."""
        return self.telemetry.gps_info

    @property
    def heading(self) -> Topic[float]:
        """Compass heading, NED degrees in [0, 360)."""
        return self.telemetry.heading

    @property
    def rel_alt(self) -> Topic[float]:
        """Height above home (m)."""
        return self.telemetry.rel_alt

    @property
    def rangefinder(self) -> Topic[float]:
        """Latest down-facing distance (m), AGL."""
        return self.telemetry.rangefinder

    @property
    def attitude(self) -> Topic[Attitude]:
        """Roll/pitch (FLU) and yaw (ENU), radians, with body rates."""
        return self.telemetry.attitude

    @property
    def home(self) -> Topic[HomePosition]:
        """Home position (WGS84 point and its local ENU coordinates)."""
        return self.telemetry.home

    @property
    def battery(self) -> Topic[BatteryState]:
        """Battery voltage, current and remaining fraction (None fields when not measured)."""
        return self.telemetry.battery

    @property
    def landed_state(self) -> Topic[LandedState]:
        """The FCU landed state (ON_GROUND, TAKEOFF, IN_AIR, LANDING)."""
        return self.telemetry.landed_state

    @property
    def status_text(self) -> Topic[StatusText]:
        """Latest STATUSTEXT from the vehicle (also logged)."""
        return self.telemetry.status_text

    @property
    def distance_sensors(self) -> Mapping[int, DistanceReading]:
        """Latest reading per distance sensor id (docs/behaviour.md#distance-sensors)."""
        v = self.telemetry.distance_sensors.value
        return {} if v is None else v

    def get_distance(self, orientation: SensorOrientation) -> DistanceReading | None:
        """Latest reading of a sensor facing ``orientation``, or None."""
        best: DistanceReading | None = None
        for r in self.distance_sensors.values():
            if r.orientation is orientation and (best is None or r.timestamp > best.timestamp):
                best = r
        return best

    # ------------------------------------------------------------------ readings

    def _require_ready(self, operation: str) -> None:
        if not self.is_ready:
            raise NotConnectedError(
                f"{operation}: the vehicle at {self.url} is not ready (transport running: "
                f"{self._transport.is_running}, heartbeat: {self._transport.is_connected}); "
                "check the link"
            )

    def _require_armed(self, operation: str) -> None:
        if not self.is_armed:
            raise NotArmedError(
                f"{operation}: the vehicle at {self.url} is not armed; call takeoff() first"
            )

    def _fresh(self, topic: Topic[Any], max_age: float) -> Any:
        v = topic.value
        if v is None or topic.age() > max_age:
            return None
        return v

    def _fresh_rangefinder(self) -> float | None:
        v: float | None = self._fresh(self.telemetry.rangefinder, self.RANGEFINDER_MAX_AGE)
        return v if v is not None and math.isfinite(v) else None

    def _current_yaw(self) -> float | None:
        p: LocalPose | None = self._fresh(self.telemetry.local_pose, self.POSE_MAX_AGE)
        if p is not None:
            return p.yaw
        a: Attitude | None = self._fresh(self.telemetry.attitude, self.POSE_MAX_AGE)
        if a is not None:
            return a.yaw
        h: float | None = self._fresh(self.telemetry.heading, self.POSE_MAX_AGE)
        return None if h is None else heading_to_yaw(h)

    def _ekf_pose(self) -> LocalPose | None:
        p: LocalPose | None = self._fresh(self.telemetry.local_pose, self.POSE_MAX_AGE)
        return p

    def _vision_pose(self) -> LocalPose | None:
        p: LocalPose | None = self._fresh(self.telemetry.vision_pose, self.POSE_MAX_AGE)
        if p is None:
            if not self._vision_fallback_warned:
                logger.warning(
                    "pose source VISION: no vision pose (send_vision_pose / VIO); "
                    "navigating on the EKF local pose"
                )
                self._vision_fallback_warned = True
            return self._ekf_pose()
        return p

    def _sequencer_altitude_reader(self, target: float | None) -> Callable[[], float | None]:
        """Altitude source for takeoff/landing detection, chosen once per manoeuvre.

        A fresh down rangefinder (when the target is within its range and the
        LIDAR limit), else the EKF local z, else rel_alt.
        """
        rng = self._fresh_rangefinder()
        rng_max = LIDAR_ALTITUDE_LIMIT
        down = self.get_distance(SensorOrientation.DOWN)
        if down is not None:
            rng_max = min(rng_max, down.max_distance)
        ceiling = target if target is not None else (rng if rng is not None else math.inf)
        if rng is not None and ceiling < 0.9 * rng_max:
            return self._fresh_rangefinder
        if self._ekf_pose() is not None:
            return lambda: (lambda p: None if p is None else p.position.z)(self._ekf_pose())
        return lambda: self.telemetry.rel_alt.value

    # ------------------------------------------------------------------ takeoff pose

    def _capture_takeoff_pose(self) -> None:
        p = self.telemetry.local_pose.value
        if p is None:
            yaw = self._current_yaw() or 0.0
            p = LocalPose(Vec3(), yaw)
            logger.warning("takeoff pose: no EKF local pose yet; using the origin")
        self._takeoff = TakeoffPose(
            local=p,
            vision=self.telemetry.vision_pose.value,
            gps=self.telemetry.gps.value,
            rel_alt=self.telemetry.rel_alt.value,
        )
        logger.info(
            "takeoff pose: (%.2f, %.2f, %.2f) yaw %.1f°",
            p.x,
            p.y,
            p.z,
            math.degrees(p.yaw),
        )

    def _takeoff_pose_below(self) -> None:
        """A takeoff pose for a vehicle found in the air: right below it, at home's height
        (``rel_alt`` 0), so that ``takeoff(h)`` goes to ``h`` above home."""
        p, rel = self._ekf_pose(), self.telemetry.rel_alt.value
        if p is None or rel is None:
            missing = "EKF pose" if p is None else "height above home (rel_alt)"
            raise TakeoffError(
                "takeoff on a vehicle already in the air needs its EKF pose and its height "
                f"above home; {self.url} has sent no {missing}"
            )
        below = LocalPose(Vec3(p.x, p.y, p.z - rel), p.yaw)
        self._takeoff = TakeoffPose(local=below, vision=None, gps=self.telemetry.gps.value,
                                    rel_alt=0.0)  # fmt: skip
        logger.info("takeoff pose: %.2f m below the vehicle (home's height)", rel)

    def set_takeoff_position(
        self, position: Vec3 | None = None, yaw: float | None = None
    ) -> TakeoffPose:
        """Set the TAKEOFF reference: the current pose, or ``position`` (ENU m) and
        ``yaw`` (degrees, ENU) in the EKF local frame."""
        if position is None and yaw is None:
            self._capture_takeoff_pose()
        else:
            cur = self.telemetry.local_pose.value
            pos = (position or (cur.position if cur else Vec3())).checked("position")
            yaw_rad = (
                math.radians(require_finite("yaw", yaw))
                if yaw is not None
                else (cur.yaw if cur else 0.0)
            )
            self._takeoff = TakeoffPose(
                local=LocalPose(pos, yaw_rad),
                vision=None,
                gps=self.telemetry.gps.value,
                rel_alt=self.telemetry.rel_alt.value,
            )
        assert self._takeoff is not None
        return self._takeoff

    # ------------------------------------------------------------------ frames

    def _frame(self, method: NavigationMethod) -> _Frame:
        """The pose frame of a move: EKF, vision or GPS (east/north from a reference)."""
        tk = self._takeoff
        if method in (NavigationMethod.PID_EKF, NavigationMethod.POSITION):
            return _Frame(
                "ekf",
                self._ekf_pose,
                None if tk is None else ReferencePose(tk.local.position, tk.local.yaw),
            )
        if self.pose_source is PoseSource.VISION:
            takeoff = None
            if tk is not None:
                src = tk.vision or tk.local
                takeoff = ReferencePose(src.position, tk.local.yaw)
            return _Frame("vision", self._vision_pose, takeoff)
        ref = self.telemetry.gps.value
        if ref is None:
            raise TelemetryNotReadyError(
                f"{method.name} with pose source GPS needs a GPS position; none has arrived "
                f"from {self.url} yet",
                ("gps",),
            )
        return _Frame("gps", self._gps_reader(ref), self._gps_takeoff(ref))

    def _gps_reader(self, ref: GeoPoint) -> Callable[[], LocalPose | None]:
        # read at 100 Hz by a PID move: the topics and constants are looked up once
        t = self.telemetry
        gps, rel_alt, local_pose = t.gps, t.rel_alt, t.local_pose
        max_age = self.POSE_MAX_AGE
        lat0, lon0 = ref.latitude, ref.longitude
        current_yaw = self._current_yaw
        # The GPS fix comes at 10 Hz and the EKF yaw at 30: most 100 Hz reads find the same
        # messages as the one before, and get the same pose object back.
        last_g: GeoPoint | None = None
        last_rel: float | None = None
        last_ekf: LocalPose | None = None
        last_pose: LocalPose | None = None

        def read() -> LocalPose | None:
            nonlocal last_g, last_rel, last_ekf, last_pose
            g = gps.value
            if g is None or gps.age() > max_age:
                return None
            rel = rel_alt.value
            if rel is None:
                return None
            ekf = local_pose.value  # _current_yaw()'s first choice, without the call
            if ekf is not None and local_pose.age() <= max_age:
                if last_pose is not None and g is last_g and ekf is last_ekf and rel == last_rel:
                    return last_pose
                yaw = ekf.yaw
            else:
                other = current_yaw()
                if other is None:
                    return None
                yaw = other
                ekf = None
            # both are GeoPoints (range-checked when built): no validation per tick
            e, n = offset_of_points(lat0, lon0, g.latitude, g.longitude)
            pose = LocalPose(Vec3(e, n, rel), yaw, _ZERO, timestamp=g.timestamp)
            last_g, last_rel, last_ekf, last_pose = g, rel, ekf, pose
            return pose

        return read

    def _gps_takeoff(self, ref: GeoPoint) -> ReferencePose | None:
        tk = self._takeoff
        if tk is None:
            return None
        if tk.gps is None:
            # No GPS fix had arrived when the takeoff pose was taken (a lossy link): place
            # the takeoff point in the GPS frame through the EKF, which saw both.
            now_local = self._ekf_pose()
            now_gps = self._gps_reader(ref)()
            if now_local is None or now_gps is None:
                return None
            d = tk.local.position - now_local.position
            z = tk.rel_alt if tk.rel_alt is not None else now_gps.z + d.z
            return ReferencePose(Vec3(now_gps.x + d.x, now_gps.y + d.y, z), tk.local.yaw)
        e, n = GPSUtils.local_offset(ref.latitude, ref.longitude, tk.gps.latitude, tk.gps.longitude)
        return ReferencePose(Vec3(e, n, tk.rel_alt or 0.0), tk.local.yaw)

    def _current_in(self, frame: _Frame) -> ReferencePose:
        p = frame.read()
        if p is None:
            raise TelemetryNotReadyError(
                f"no fresh {frame.name} pose from {self.url}: cannot compute a target",
                ({"ekf": "local_pose", "vision": "vision_pose"}.get(frame.name, frame.name),),
            )
        return ReferencePose(p.position, p.yaw)

    def _height_above_ground(
        self, source: AltitudeSource, frame: _Frame, current: ReferencePose
    ) -> float | None:
        if source is AltitudeSource.LIDAR:
            rng = self._fresh_rangefinder()
            if rng is not None:
                return rng
        if source is AltitudeSource.REL_ALT:
            return self.telemetry.rel_alt.value
        if frame.takeoff is not None:
            return current.position.z - frame.takeoff.position.z
        rel = self.telemetry.rel_alt.value
        return rel if rel is not None else current.position.z

    # ------------------------------------------------------------------ motion plumbing

    @asynccontextmanager
    async def _motion(self, name: str) -> AsyncIterator[None]:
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
                        if cancelled and self.is_armed and self.is_ready:
                            await self._retake_control()
                        await self._hold()
                    logger.info("%s interrupted: holding", name)
                except Exception as exc:  # the original error matters more
                    logger.warning("%s interrupted and the hold could not be sent: %s", name, exc)
            raise

    # setpoints go through the firmware's channel, which owns the last one ---------------

    @property
    def _last_setpoint(self) -> Setpoint | None:
        return self._setpoints.last

    @_last_setpoint.setter
    def _last_setpoint(self, sp: Setpoint | None) -> None:
        self._setpoints.last = sp

    async def _send(self, sp: Setpoint) -> None:
        await self._setpoints.send(sp)

    def _hold_setpoint(self) -> Setpoint:
        """What "hold" means: where the mission last told the vehicle to be, and on what
        it did not say, a position target where the vehicle can stop (the last pose known
        when the link is quiet), or zero velocity when nothing is known."""
        hp = self._setpoints.hold_point(self.telemetry.local_pose.value)
        t = self._commanded.hold_target(hp if isinstance(hp, LocalTarget) else None)
        return hp if t is None else t

    async def _hold(self) -> None:
        """Stop and hold, the firmware's way: at the commanded pose where the mission has
        one (a position target), else GUIDED: zero velocity, OFFBOARD: a position setpoint
        where the vehicle can stop, kept by the pump."""
        if self._setpoints.keeps_last:
            await self._setpoints.hold(self._hold_setpoint())
        else:
            await self._setpoints.hold(self._commanded.hold_target(None))

    async def hold(self) -> None:
        """Stop any motion and hold where the vehicle was last told to be.

        That is where the last motion arrived; after a velocity command without an end,
        where the vehicle can stop (its commanded height kept)."""
        self._require_ready("hold")
        await self._hold()

    # ------------------------------------------------------------------ firmware hooks

    @abstractmethod
    async def arm(self) -> None:
        """Arm in the firmware's offboard-control mode (GUIDED / OFFBOARD)."""

    async def disarm(self, *, force: bool = False) -> None:
        """Disarm the motors."""
        self._require_ready("disarm")
        await self._transport.disarm(force=force)

    async def _command_takeoff(self, altitude: float) -> None:
        await self._transport.command_takeoff(altitude)

    async def _command_land(self) -> None:
        self._commanded.forget()
        self._last_setpoint = None
        await self._transport.command_land()

    @abstractmethod
    async def _rtl_native(self, altitude: float | None, land: bool) -> None:
        """Switch to the FCU's own return mode (altitude in m above home, or None)."""

    async def _ensure_offboard_ready(self) -> None:
        """Make sure setpoints will be obeyed (no-op by default)."""
        return

    async def _disarm_if_landed_armed(self) -> None:
        """The arming precondition: a vehicle armed on the ground (a landing that has just
        ended, e.g. left in LAND or RTL by an earlier script) is disarmed first, so the
        takeoff arms afresh. Otherwise the arm is a no-op and the autopilot's auto-disarm
        (ArduPilot: LAND, DISARM_DELAY; PX4: COM_DISARM_LAND) can fire between it and the
        takeoff command (ArduPilot then refuses NAV_TAKEOFF with FAILED)."""
        if not (self.is_armed and self.sequencer.is_fcu_landed()):
            return
        logger.info(
            "armed on the ground in %s (a landing that has just ended): disarming first, "
            "then arming afresh",
            self.mode,
        )
        await self._transport.disarm()

    async def _retake_control(self) -> None:
        """Back into the SDK's control mode after a cancelled call (GUIDED / OFFBOARD)."""
        await self._ensure_offboard_ready()

    async def _resume_after_link_loss(self, operation: str) -> None:
        """The link came back during ``operation``: retake control if a failsafe took it
        (no-op by default: ArduPilot keeps GUIDED and its target through an outage)."""
        return

    async def _prepare_position_setpoint(self, precision: float) -> None:
        """Called before a position setpoint move (no-op by default)."""
        return

    @abstractmethod
    async def _change_speed(self, speed: float, axis: SpeedAxis) -> None:
        """Change the FCU's speed for ``axis``."""

    async def _load_firmware_config(self) -> None:
        """Start the setpoint pump; load (and apply, when given) the setpoint configuration."""
        self.start_task(self._setpoints.pump, name=f"setpoint-pump[{self.url}]")
        src = self._setpoint_config_source
        if src is None:
            return
        if isinstance(src, SetpointConfig):
            cfg = src
        elif isinstance(src, str | Path):
            cfg = SetpointConfig.from_yaml(src)
        else:
            cfg = SetpointConfig.from_dict(src)
        self._setpoint_config = cfg
        await self._apply_setpoint_config()

    async def _apply_setpoint_config(self) -> None:
        """Set each FCU parameter of the setpoint configuration."""
        cfg = self._setpoint_config
        if cfg is None:
            return
        for name, value in cfg.to_fcu_params(self.firmware).items():
            await self._transport.set_param(name, value)

    # ------------------------------------------------------------------ public API

    @_done_or_raise("takeoff")
    async def takeoff(
        self,
        altitude: float = 1.5,
        max_retries: int = 2,
        adjust_altitude: bool = True,
        precision: float = 0.12,
        timeout: float = 25.0,
    ) -> bool:
        """Arm and take off to ``altitude`` m. True when done; ``TakeoffError`` when every
        attempt failed (docs/behaviour.md#takeoff). On a vehicle already in the air it
        goes to ``altitude`` (above the takeoff point, or above home without one)."""
        check_ceiling("takeoff", "altitude", _positive("altitude", altitude), self.MAX_ALTITUDE)
        check_retries("max_retries", max_retries)
        _positive("precision", precision), _positive("timeout", timeout)
        async with self._motion("takeoff"):
            if not self.sequencer.is_airborne():
                self._commanded.forget()
            ok = await self.sequencer.takeoff(
                altitude=altitude,
                max_retries=max_retries,
                adjust_altitude=adjust_altitude,
                precision=precision,
                timeout=timeout,
            )
            tk = self._takeoff
            if ok and tk is not None and self._commanded.value.z is None:
                # the takeoff target is the first commanded height (adjust_altitude=False)
                self._commanded.set(z=tk.local.z + altitude)
            return ok

    @_done_or_raise("land")
    async def land(self, timeout: float = 60.0) -> bool:
        """Land and wait for touchdown, FCU confirmation and the disarm. True when on the
        ground and disarmed; ``MotionTimeoutError`` when not landed within ``timeout``;
        ``MotionError`` when landed but the autopilot refused to disarm
        (docs/behaviour.md#landing).
        """
        self._commanded.forget()
        _positive("timeout", timeout)
        async with self._motion("land"):
            return await self.sequencer.land(timeout=timeout)

    @_done_or_raise("move_to")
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
        check_move_height(axes.z, reference, self.telemetry.rel_alt.value, self.MAX_ALTITUDE)
        self.capabilities.check(
            "move_to",
            pose_source=self.pose_source,
            method=method,
            reference=reference,
            altitude_source=altitude_source,
        )
        precision = _positive("precision", precision)
        timeout = _positive("timeout", self.DEFAULT_MOVE_TIMEOUT if timeout is None else timeout)
        settle = self._settle_speed(settle_speed)
        if axes.is_empty:
            logger.info("move_to: no axis given, nothing to do")
            return True
        self._require_ready("move_to")
        self._require_armed("move_to")
        if reference is MoveReference.TAKEOFF and self._takeoff is None:
            raise ValueError(
                "reference=TAKEOFF needs a takeoff pose: call takeoff() or set_takeoff_position()"
            )
        await await_motion_telemetry(self, "move_to", method, timeout)
        async with self._motion("move_to"):
            await self._ensure_offboard_ready()
            self._setpoints.prepare_hold(self._hold_setpoint())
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
                await self._hold()
            return ok

    def _refuse_grounded(self, axes: AxisValues, height: float | None) -> NoReturn:
        raise GroundGuardError(
            f"move_to(z={axes.z}): the target would be at or below the ground (height above "
            f"ground now {'unknown' if height is None else f'{height:.2f} m'}); nothing was "
            "moved: use land() to go down"
        )

    def _settle_speed(self, settle_speed: float | None) -> float:
        if settle_speed is None:
            return self.DEFAULT_SETTLE_SPEED
        return _positive("settle_speed", settle_speed)

    def _reference_in(self, frame: _Frame) -> tuple[ReferencePose, FrameOffset | None]:
        """The move's reference in ``frame`` (the commanded pose where there is one) and
        the frame's offset from the EKF."""
        return self._commanded.reference(self._current_in(frame), self._ekf_pose())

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
        frame = self._frame(method)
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
            lidar=self._fresh_rangefinder(),
            rel_alt=self.telemetry.rel_alt.value,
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
        ok = await self.navigator.navigate_pid(
            target,
            pose=frame.read,
            precision=precision,
            timeout=timeout,
            pid_config=self._pid_config,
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
        frame = self._frame(NavigationMethod.POSITION)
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
        ok = await self.navigator.navigate_setpoint(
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
        ref = self.telemetry.gps.value
        if ref is None:
            raise TelemetryNotReadyError(
                f"POSITION_GLOBAL needs a GPS position from {self.url}", ("gps",)
            )
        frame = _Frame("gps", self._gps_reader(ref), self._gps_takeoff(ref))
        current, off = self._reference_in(frame)
        hag = self._height_above_ground(AltitudeSource.AUTO, frame, current)
        given = axes
        axes = AxisValues(axes.x, axes.y, ground_guard(axes.z, reference, hag), axes.yaw_deg)
        if axes.is_empty:
            self._refuse_grounded(given, hag)
        local = compute_position_target(axes, reference, current, frame.takeoff)
        lat, lon = GPSUtils.destination(ref.latitude, ref.longitude, local.x, local.y)
        target = self._global_target(lat, lon, local.z, local.yaw)
        logger.info(
            "move_to POSITION_GLOBAL: %.7f, %.7f rel %.2f m (AMSL %.2f m)",
            lat,
            lon,
            local.z,
            target.altitude_amsl,
        )
        ok = await self.navigator.navigate_setpoint(
            target, precision=precision, timeout=timeout, target_rel_alt=local.z,
            settle_speed=settle,
        )  # fmt: skip
        if ok:
            self._commit_reached(local.position, local.yaw, current, off)
        return ok

    def _global_target(
        self, lat: float, lon: float, rel_alt: float, yaw: float | None
    ) -> GlobalTarget:
        """AMSL-corrected global target ``rel_alt`` m above home."""
        home = self.telemetry.home.value
        if home is None:
            raise TelemetryNotReadyError(
                f"a global setpoint needs the home position; none has arrived from {self.url}",
                ("home",),
            )
        from nectar_async.frames import yaw_to_heading

        heading = None if yaw is None else yaw_to_heading(yaw)
        return GPSUtils.create_global_target(lat, lon, rel_alt, heading, home.point.altitude)

    @_done_or_raise("move_to_gps")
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
                            self.MAX_ALTITUDE)  # fmt: skip
        heading = None if yaw is None else require_finite("yaw", yaw)
        self.capabilities.check(
            "move_to_gps",
            pose_source=self.pose_source,
            method=method,
            altitude_source=altitude_source,
        )
        precision = _positive("precision", precision)
        timeout = _positive("timeout", self.DEFAULT_MOVE_TIMEOUT if timeout is None else timeout)
        settle = self._settle_speed(settle_speed)
        if alt <= 0.0:
            raise ValueError(
                f"move_to_gps altitude must be above home (> 0 m), got {alt}: use land() to go down"
            )
        self._require_ready("move_to_gps")
        self._require_armed("move_to_gps")
        await await_motion_telemetry(self, "move_to_gps", method, timeout)
        async with self._motion("move_to_gps"):
            await self._ensure_offboard_ready()
            if method is NavigationMethod.POSITION_GLOBAL:
                target = self._global_target(lat, lon, alt, None)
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
                return await self.navigator.navigate_setpoint(
                    target, precision=precision, timeout=timeout, target_rel_alt=alt,
                    settle_speed=settle,
                )  # fmt: skip
            ok = await self._move_gps_pid(lat, lon, alt, heading, method, precision, timeout,
                                          settle)  # fmt: skip
            if not ok:
                self._commanded.forget()
            if ok or self._setpoints.keeps_last:
                await self._hold()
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
        from nectar_async.types import AltitudeSource as _A
        from nectar_async.vehicle.targets import AltitudeResolution, PidTarget

        g = self.telemetry.gps.value
        if g is None:
            raise TelemetryNotReadyError(
                f"move_to_gps needs a GPS position from {self.url}", ("gps",)
            )
        frame = (
            _Frame("ekf", self._ekf_pose, None)
            if method is NavigationMethod.PID_EKF
            else _Frame("gps", self._gps_reader(g), None)
        )
        current = self._current_in(frame)
        ekf_start = self._ekf_pose()
        off = None if ekf_start is None else FrameOffset.between(current, ekf_start)
        e, n = GPSUtils.local_offset(g.latitude, g.longitude, lat, lon)
        target = PidTarget(
            position=Vec3(current.position.x + e, current.position.y + n, current.position.z),
            active=(True, True, True),
            frame_yaw=0.0,
            yaw=None if heading is None else heading_to_yaw(heading),
            altitude=AltitudeResolution(_A.REL_ALT, alt),
        )

        def geodesic(_p: LocalPose) -> float:
            cur = self.telemetry.gps.value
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
        ok = await self.navigator.navigate_pid(
            target,
            pose=frame.read,
            precision=precision,
            timeout=timeout,
            pid_config=self._pid_config,
            altitude_reading=lambda: self.telemetry.rel_alt.value,
            distance_fn=geodesic,
            max_horizontal_speed=self._speed_caps.get("horizontal"),
            max_vertical_speed=self._vertical_cap(),
            settle_speed=settle,
        )
        now, rel = frame.read(), self.telemetry.rel_alt.value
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
            duration = _positive("duration", duration)
        self.capabilities.check("move_velocity", pose_source=self.pose_source, reference=reference)
        if reference is MoveReference.TAKEOFF and self._takeoff is None:
            raise ValueError(
                "reference=TAKEOFF needs a takeoff pose: call takeoff() or set_takeoff_position()"
            )
        self._require_ready("move_velocity")
        self._require_armed("move_velocity")
        sp = self._velocity_setpoint(v, wz, reference)
        moves_xy = v.x != 0.0 or v.y != 0.0
        async with self._motion("move_velocity"):
            await self._ensure_offboard_ready()
            self._last_setpoint = sp
            await self._send(sp)
            # what the velocity moves is no longer where the vehicle was told to be
            self._commanded.forget(horizontal=moves_xy, vertical=v.z != 0.0, yaw=wz != 0.0)
            if duration is None:
                logger.info("move_velocity %s %s: in force until the next command", reference.name,
                            v)  # fmt: skip
                return True
            logger.info("move_velocity %s %s for %.1f s", reference.name, v, duration)
            await self.clock.sleep(duration)
            end = self._setpoints.moving_target()
            if end is not None:
                # PX4: the moving target's end is where the velocity told the vehicle to be
                c = self._commanded
                c.set(xy=(end.x, end.y), z=end.z, yaw=end.yaw)
            await self._hold()  # a position hold (PX4: the pump streams the hold point)
        return True

    def _velocity_setpoint(self, v: Vec3, wz: float, reference: MoveReference) -> VelocitySetpoint:
        """The setpoint of ``move_velocity``: BODY as it is (FLU, turned with the vehicle),
        WORLD and TAKEOFF in the local ENU frame. What the velocity does not move is held by
        the firmware's channel (GUIDED natively; PX4: the moving target's other axes stay)."""
        if reference is MoveReference.BODY:
            return VelocitySetpoint(v, TargetFrame.BODY, wz, None)
        if reference is MoveReference.TAKEOFF:
            assert self._takeoff is not None
            frame_yaw = self._takeoff.yaw
        else:
            frame_yaw = 0.0
        ex, ey = rotate_xy(v.x, v.y, frame_yaw)
        return VelocitySetpoint(Vec3(ex, ey, v.z), TargetFrame.LOCAL, wz, None)

    @_done_or_raise("rtl")
    async def rtl(
        self,
        altitude: float | None = None,
        method: RTLMethod = RTLMethod.NAVIGATE,
        land: bool = True,
        *,
        timeout: float = 120.0,
    ) -> bool:
        """Return to the takeoff position. True when home (and landed if ``land``);
        ``MotionTimeoutError`` when not within ``timeout`` (docs/behaviour.md#rtl)."""
        if altitude is not None:
            altitude = require_finite("altitude", altitude)
            if altitude <= 0.0:
                raise ValueError(f"rtl altitude must be > 0 m, got {altitude}")
            check_ceiling("rtl", "altitude", altitude, self.MAX_ALTITUDE)
        timeout = _positive("timeout", timeout)
        self._require_ready("rtl")
        if method is RTLMethod.NATIVE:
            self._commanded.forget()
            logger.info("rtl NATIVE (altitude %s, land %s)", altitude, land)
            self._last_setpoint = None
            await self._rtl_native(altitude, land)
            if not land:
                return True
            async with self._motion("rtl"):
                read_alt = self._sequencer_altitude_reader(None)
                return await self.sequencer.wait_landed(
                    read_alt(), read_alt, self.clock.monotonic() + timeout
                )
        if self._takeoff is None:
            raise ValueError(
                "rtl(NAVIGATE) needs a takeoff pose: take off or set_takeoff_position()"
            )
        logger.info("rtl NAVIGATE (altitude %s, land %s)", altitude, land)
        ekf = NavigationMethod.PID_EKF
        if altitude is not None:
            await self.move_to(z=altitude, reference=MoveReference.TAKEOFF, method=ekf,
                               timeout=timeout)  # fmt: skip
        # RTL (docs/behaviour.md#rtl) flies move_to(x=0, y=0, z=0, TAKEOFF), whose z=0 the
        # ground-collision guard
        # turns into "hold altitude" with a warning; z=None is that same move, minus the
        # warning a user would otherwise see on every RTL.
        await self.move_to(x=0.0, y=0.0, z=None, reference=MoveReference.TAKEOFF, method=ekf,
                           precision=0.3, timeout=timeout)  # fmt: skip
        if land:
            return await self.land()
        return True

    async def set_speed(self, speed: float, axis: SpeedAxis = "horizontal") -> None:
        """Limit the speed (m/s) of ``axis``: FCU setting and SDK PID moves alike."""
        s = _positive("speed", speed)
        if axis not in ("horizontal", "up", "down"):
            raise ValueError(f"axis must be 'horizontal', 'up' or 'down', got {axis!r}")
        self._require_ready("set_speed")
        await self._change_speed(s, axis)
        self._speed_caps[axis] = s
        logger.info("speed %s set to %.2f m/s", axis, s)

    async def set_actuator(self, index: int, value: float) -> None:
        """Set actuator ``index`` (1-6) to ``value`` in [-1, 1]."""
        if isinstance(index, bool) or not isinstance(index, int) or not 1 <= index <= 6:
            raise ValueError(f"actuator index must be an integer 1..6, got {index!r}")
        v = require_finite("value", value)
        if not -1.0 <= v <= 1.0:
            raise ValueError(f"actuator value must be within [-1, 1], got {v}")
        self._require_ready("set_actuator")
        self._transport.capabilities.require(Feature.ACTUATORS)
        await self._transport.set_actuator(index, v)

    async def set_gripper(self, grab: bool, *, instance: int = 1) -> None:
        """Grab (True) or release (False) with gripper ``instance``."""
        if not isinstance(grab, bool):
            raise ValueError(f"grab must be True (grab) or False (release), got {grab!r}")
        if isinstance(instance, bool) or not isinstance(instance, int) or instance < 1:
            raise ValueError(f"gripper instance must be an integer >= 1, got {instance!r}")
        self._require_ready("set_gripper")
        self._transport.capabilities.require(Feature.GRIPPER)
        await self._transport.set_gripper(grab, instance=instance)

    async def set_setpoint_config(
        self, config: SetpointConfig | Mapping[str, Any] | str | Path
    ) -> SetpointConfig:
        """Merge ``config`` into the setpoint limits and set the FCU parameters."""
        base = self._setpoint_config or SetpointConfig()
        self._setpoint_config = base.updated(config)
        self._require_ready("set_setpoint_config")
        await self._apply_setpoint_config()
        return self._setpoint_config

    def set_pid_config(self, config: PidSource) -> PositionPIDConfig:
        """Update the PID configuration from a YAML path, a dict (merged) or an object.

        Applies from the next move on.
        """
        self._pid_config = self._pid_config.updated(config)
        return self._pid_config

    def configure_sequencer(self, **constants: float) -> None:
        """Override sequencer constants for this drone (``_SPIN_UP_DELAY=1.0``, ...)."""
        self.sequencer.configure(**constants)


def exit_action(value: object) -> ExitAction | None:
    """``on_exit`` checked: None, "land", "hold" or "rtl" (ValueError otherwise)."""
    if value is None:
        return None
    if not isinstance(value, str) or value.lower() not in EXIT_ACTIONS:
        raise ValueError(f"on_exit must be None, 'land', 'hold' or 'rtl', got {value!r}")
    action: ExitAction = value.lower()  # type: ignore[assignment]
    return action


def _positive(name: str, value: float) -> float:
    v = require_finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return v


class _DronePort:
    """The drone as the sequencer, navigator and link watch see it (a
    :class:`~nectar_async.vehicle.ports.FlightPort`): every call goes through the
    drone's firmware hooks, so PX4 and ArduPilot differ behind it."""

    __slots__ = ("_drone",)

    def __init__(self, drone: VehicleDrone) -> None:
        self._drone = drone

    # FlightPort ---------------------------------------------------------------
    @property
    def telemetry(self) -> TransportTelemetry:
        return self._drone.telemetry

    @property
    def clock(self) -> Clock:
        return self._drone.clock

    @property
    def commands(self) -> _DronePort:
        return self

    @property
    def setpoints(self) -> _DronePort:
        return self

    @property
    def events(self) -> _DronePort:
        return self

    @property
    def link(self) -> _DronePort:
        return self

    @property
    def armed(self) -> bool:
        return self._drone.is_armed

    @property
    def mode(self) -> str:
        return self._drone.mode

    @property
    def has_takeoff_pose(self) -> bool:
        return self._drone.takeoff_pose is not None

    def capture_takeoff_pose(self) -> None:
        self._drone._capture_takeoff_pose()

    def require_ready(self, operation: str) -> None:
        self._drone._require_ready(operation)

    def rangefinder(self) -> float | None:
        return self._drone._fresh_rangefinder()

    def yaw(self) -> float | None:
        return self._drone._current_yaw()

    def altitude_reader(self, target: float | None) -> Callable[[], float | None]:
        return self._drone._sequencer_altitude_reader(target)

    async def climb_to(self, altitude: float, precision: float) -> None:
        d = self._drone
        if d._takeoff is None:  # airborne without a takeoff of ours: the ground is home's
            d._takeoff_pose_below()
        await d.move_to(z=altitude, reference=MoveReference.TAKEOFF, precision=precision)

    # CommandSink --------------------------------------------------------------
    async def arm(self) -> None:
        await self._drone.arm()

    async def disarm(self) -> None:
        await self._drone.transport.disarm()

    async def takeoff(self, altitude: float) -> None:
        await self._drone._command_takeoff(altitude)

    async def land(self) -> None:
        await self._drone._command_land()

    # SetpointChannel ----------------------------------------------------------
    def velocity(
        self,
        velocity: Vec3,
        frame: TargetFrame,
        *,
        yaw_rate: float | None = None,
        yaw: float | None = None,
    ) -> Coroutine[Any, Any, None]:
        # the channel's coroutine itself (no wrapper coroutine per PID tick)
        return self._drone._setpoints.velocity(velocity, frame, yaw_rate=yaw_rate, yaw=yaw)

    async def position(self, target: LocalTarget | GlobalTarget) -> None:
        await self._drone._setpoints.position(target)

    async def prepare_position(self, precision: float) -> None:
        await self._drone._prepare_position_setpoint(precision)

    async def hold(self) -> None:
        await self._drone._hold()

    # EventSink ----------------------------------------------------------------
    @property
    def wanted(self) -> bool:
        return bool(self._drone.events.readers)

    def emit(self, kind: str, **data: float | str | None) -> None:
        self._drone._emit_event(kind, **data)

    # LinkPort -----------------------------------------------------------------
    @property
    def url(self) -> str:
        return self._drone.url

    @property
    def connected(self) -> bool:
        return self._drone._transport.is_connected  # is_fcu_connected (read every tick)

    @property
    def reboots(self) -> int:
        return self._drone._transport.reboots

    @property
    def grace(self) -> float:
        return self._drone.LINK_GRACE

    def silence(self) -> float:
        return self._drone.transport.silence()

    async def resume(self, operation: str) -> None:
        await self._drone._resume_after_link_loss(operation)
