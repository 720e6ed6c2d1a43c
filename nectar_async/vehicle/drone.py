"""The firmware-agnostic vehicle (docs/behaviour.md).

:class:`VehicleDrone` is the whole public API of one vehicle. It holds the lifecycle,
the status, the actions (arm, takeoff, land, rtl, hold) and the firmware hooks, and
delegates the rest, each piece written once:

* motions, their frames and targets, the hold: :mod:`nectar_async.vehicle.motion`;
* fresh poses, yaw, rangefinder and the takeoff reference:
  :mod:`nectar_async.vehicle.readings`;
* actuators, gripper, vision pose: :mod:`nectar_async.vehicle.payload`;
* the ports the sequencer and navigator run on: :mod:`nectar_async.vehicle.port_adapter`;
* the options: :class:`~nectar_async.vehicle.options.DroneOptions`.

Firmware subclasses (:class:`~nectar_async.vehicle.ardupilot.ArduPilotDrone`,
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

import dataclasses
import functools
import logging
from abc import ABC, abstractmethod
from collections.abc import Awaitable, Callable, Coroutine, Mapping
from types import TracebackType
from typing import Any, Concatenate, Self

from nectar_async._tasks import BackgroundTaskGroup
from nectar_async.clock import Clock
from nectar_async.control.pid import PositionPIDConfig
from nectar_async.events import EventStream
from nectar_async.telemetry import Topic
from nectar_async.transport.base import SpeedKind, TransportTelemetry, VehicleTransport
from nectar_async.types import (
    Attitude,
    BatteryState,
    DistanceReading,
    Firmware,
    GeoPoint,
    GpsInfo,
    HomePosition,
    LandedState,
    LocalPose,
    SensorOrientation,
    StatusText,
    Vec3,
    VehicleState,
)
from nectar_async.vehicle.actions import Actions
from nectar_async.vehicle.capabilities import Capabilities
from nectar_async.vehicle.commanded import CommandedPose
from nectar_async.vehicle.limits import DEFAULT_MAX_ALTITUDE
from nectar_async.vehicle.motion import FirmwareControl, Motion
from nectar_async.vehicle.navigator import VehicleNavigator
from nectar_async.vehicle.options import (
    EXIT_ACTIONS,
    DroneOptions,
    ExitAction,
    PidSource,
    SetpointSource,
    exit_action,
    setpoint_config_of,
)
from nectar_async.vehicle.params import VehicleParams
from nectar_async.vehicle.payload import DronePayload
from nectar_async.vehicle.port_adapter import (
    DroneCommands,
    DroneEvents,
    DroneLink,
    DronePort,
    DroneSetpoints,
)
from nectar_async.vehicle.readings import Readings, TakeoffPose, require_ready
from nectar_async.vehicle.sequencer import FlightSequencer
from nectar_async.vehicle.setpoint_config import SetpointConfig
from nectar_async.vehicle.setpoints import GuidedChannel, HoldTuning, Setpoint, SetpointChannel

__all__ = [
    "EXIT_ACTIONS",
    "DroneOptions",
    "ExitAction",
    "PidSource",
    "TakeoffPose",
    "VehicleDrone",
    "exit_action",
]

logger = logging.getLogger(__name__)


def _via[O, **P, R](
    helper: str, method: Callable[Concatenate[O, P], Awaitable[R]]
) -> Callable[Concatenate[Any, P], Coroutine[Any, Any, R]]:
    """A drone method that is ``method`` of the drone's ``helper`` object, with its
    signature and docstring (what the docs and the sync facade show)."""

    @functools.wraps(method)
    async def call(drone: Any, /, *args: P.args, **kwargs: P.kwargs) -> R:
        return await method(getattr(drone, helper), *args, **kwargs)

    return call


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
        self, transport: VehicleTransport, options: DroneOptions | None = None, /, **changes: Any
    ) -> None:
        """A drone on ``transport`` with ``options`` (:class:`DroneOptions`), any of its
        fields given by name in ``changes`` replacing it (``is_indoor=True``, ...)."""
        opts = options or DroneOptions()
        if changes:
            opts = dataclasses.replace(opts, **changes)
        self._options = opts
        self.on_exit: ExitAction | None = opts.on_exit
        """What leaving the drone's context does with an armed vehicle: ``"land"``,
        ``"hold"``, ``"rtl"`` or None (nothing; docs/behaviour.md#on-exit)."""
        self._transport = transport
        self.clock: Clock = opts.clock
        """The time base of every wait and loop (``connect(url, clock=...)``)."""
        self.is_indoor = opts.is_indoor
        self.pose_source = opts.resolved_pose_source
        self._pid_config = opts.pid_config_for(self.firmware)
        self._setpoint_config: SetpointConfig | None = None
        self._readings = Readings(self)
        self._commanded = CommandedPose()
        """Where the mission last told the vehicle to be (docs/behaviour.md#holding)."""
        self._tg: BackgroundTaskGroup | None = None
        self._setpoints = self._setpoint_channel(
            transport,
            self.clock,
            self._readings.ekf_pose,
            tuning=HoldTuning(self.HOLD_BRAKE_DECEL),
            rate_hz=self.PUMP_RATE_HZ,
        )
        self._closed = False
        self.params = VehicleParams(transport)
        """The autopilot's parameters: ``await drone.params.get(name)`` / ``set`` / ``all``."""
        self.events = EventStream("events")
        """Lossless stream of :class:`~nectar_async.events.FlightEvent`: targets, PID
        commands, sequencer phases and progress (what the flight recorder writes)."""
        self._port = DronePort(
            self,
            self._readings,
            commands=DroneCommands(
                arm=self.arm,
                disarm=transport.disarm,
                takeoff=self._command_takeoff,
                land=self._command_land,
            ),
            setpoints=DroneSetpoints(
                self._setpoints, prepare=self._prepare_position_setpoint, hold=self._hold
            ),
            events=DroneEvents(self.events, self.clock),
            link=DroneLink(self, resume=self._resume_after_link_loss),
        )
        self.sequencer = FlightSequencer(self._port, **dict(opts.sequencer_constants or {}))
        self.navigator = VehicleNavigator(self._port)
        control = FirmwareControl(
            ensure=self._ensure_offboard_ready,
            retake=self._retake_control,
            change_speed=self._change_speed,
            rtl_native=self._rtl_native,
            exit_hold=self._exit_hold,
        )
        self._motion = Motion(
            self, self._readings, self._commanded, self._setpoints, self._port, control
        )
        self._actions = Actions(
            self, self._motion, self._readings, self._commanded, self._setpoints, control
        )
        self._payload = DronePayload(self)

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
            await self._actions.leave_safe(self.on_exit, exc)  # while the pump still runs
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

    async def _exit_hold(self) -> None:
        """``on_exit="hold"``: a hold that outlives the script (ArduPilot: GUIDED keeps its
        hold target; PX4 overrides this with its Hold mode, AUTO.LOITER)."""
        await self._retake_control()
        await self._hold()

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
        s = self._transport.telemetry.state.value  # (read by every PID tick)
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
        return self._readings.takeoff

    # telemetry topics (the same as ``drone.telemetry.<name>``) ------------------------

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
        return self._readings.distance_sensors()

    def get_distance(self, orientation: SensorOrientation) -> DistanceReading | None:
        """Latest reading of a sensor facing ``orientation``, or None."""
        return self._readings.distance(orientation)

    def set_takeoff_position(
        self, position: Vec3 | None = None, yaw: float | None = None
    ) -> TakeoffPose:
        """Set the TAKEOFF reference: the current pose, or ``position`` (ENU m) and
        ``yaw`` (degrees, ENU) in the EKF local frame."""
        if position is None and yaw is None:
            return self._readings.capture_takeoff()
        return self._readings.set_takeoff(position, yaw)

    # ------------------------------------------------------------------ for the firmware hooks

    def _require_ready(self, operation: str) -> None:
        require_ready(self, operation)

    def _ekf_pose(self) -> LocalPose | None:
        return self._readings.ekf_pose()

    @property
    def _last_setpoint(self) -> Setpoint | None:
        """The setpoint the firmware's channel keeps (and PX4's pump re-sends)."""
        return self._setpoints.last

    @_last_setpoint.setter
    def _last_setpoint(self, sp: Setpoint | None) -> None:
        self._setpoints.last = sp

    async def _send(self, sp: Setpoint) -> None:
        await self._setpoints.send(sp)

    def _hold_setpoint(self) -> Setpoint:
        return self._motion.hold_setpoint()

    async def _hold(self) -> None:
        await self._motion.hold()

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
    async def _change_speed(self, speed: float, axis: SpeedKind) -> None:
        """Change the FCU's speed for ``axis``."""

    async def _load_firmware_config(self) -> None:
        """Start the setpoint pump; load (and apply, when given) the setpoint configuration."""
        self.start_task(self._setpoints.pump, name=f"setpoint-pump[{self.url}]")
        cfg = setpoint_config_of(self._options.setpoint_config)
        if cfg is None:
            return
        self._setpoint_config = cfg
        await self._apply_setpoint_config()

    async def _apply_setpoint_config(self) -> None:
        """Set each FCU parameter of the setpoint configuration."""
        cfg = self._setpoint_config
        if cfg is None:
            return
        for name, value in cfg.to_fcu_params(self.firmware).items():
            await self.params.set(name, value)

    # actions, motions and payload (vehicle/actions.py, motion.py, payload.py) -----------

    takeoff = _via("_actions", Actions.takeoff)
    land = _via("_actions", Actions.land)
    rtl = _via("_actions", Actions.rtl)
    move_to = _via("_motion", Motion.move_to)
    move_to_gps = _via("_motion", Motion.move_to_gps)
    move_velocity = _via("_motion", Motion.move_velocity)
    set_speed = _via("_motion", Motion.set_speed)
    set_actuator = _via("_payload", DronePayload.set_actuator)
    set_gripper = _via("_payload", DronePayload.set_gripper)
    send_vision_pose = _via("_payload", DronePayload.send_vision_pose)

    # ------------------------------------------------------------------ tuning

    async def set_setpoint_config(self, config: SetpointSource) -> SetpointConfig:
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
