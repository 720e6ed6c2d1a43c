"""The transport contract (docs/behaviour.md#transport-contract, in its async shape).

A transport owns the link to one autopilot. It exposes

* typed telemetry in ENU/FLU as :class:`~nectar_async.telemetry.Topic` objects
  (latest value, conflated, any number of readers), plus one async stream of
  every typed value;
* awaitable commands that return once the autopilot *accepted* them and raise
  :class:`~nectar_async.errors.CommandRejectedError` /
  :class:`~nectar_async.errors.CommandTimeoutError` otherwise;
* setpoints (fire-and-forget by nature, but validated: a non-finite value
  raises ``ValueError`` before anything reaches the wire).

Frame conversion happens inside the transport, at the edge, in one place.
The vehicle core above never sees a wire message.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import AsyncIterator, Callable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from types import MappingProxyType, TracebackType
from typing import Any, Literal, Self

from nectar_async.clock import Clock, system_clock
from nectar_async.errors import CapabilityNotSupportedError
from nectar_async.telemetry import Topic
from nectar_async.types import (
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
    NavigationMethod,
    StatusText,
    TargetFrame,
    Vec3,
    VehicleState,
)

SpeedKind = Literal["horizontal", "up", "down"]
"""Which speed ``change_speed`` sets."""

__all__ = [
    "CommandResult",
    "Feature",
    "LinkStats",
    "ProgressCallback",
    "SpeedKind",
    "TransportCapabilities",
    "TransportTelemetry",
    "VehicleTransport",
]

ProgressCallback = Callable[[float], None]
"""Called with a completion fraction 0..1 (or a percentage for IN_PROGRESS ACKs)."""

EMPTY_SENSORS: Mapping[int, DistanceReading] = MappingProxyType({})


class Feature(StrEnum):
    """What a transport can carry beyond telemetry, arm/disarm and mode changes.

    A transport declares the set it supports (:attr:`VehicleTransport.capabilities`);
    the vehicle core asks before it sends, so an unsupported request raises
    :class:`~nectar_async.errors.CapabilityNotSupportedError` and nothing is sent.
    """

    FCU_TAKEOFF = "fcu_takeoff"
    """The autopilot's own takeoff command."""
    FCU_LAND = "fcu_land"
    FCU_RTL = "fcu_rtl"
    PARAMETERS = "parameters"
    """Read, write and list autopilot parameters."""
    STREAM_RATES = "stream_rates"
    """Change how often a telemetry topic is sent."""
    SPEED_CHANGE = "speed_change"
    ACTUATORS = "actuators"
    GRIPPER = "gripper"
    EKF_ORIGIN = "ekf_origin"
    """Set the EKF origin (GPS-less flight)."""
    VELOCITY_SETPOINT = "velocity_setpoint"
    LOCAL_SETPOINT = "local_setpoint"
    GLOBAL_SETPOINT = "global_setpoint"
    REPOSITION = "reposition"
    """The autopilot's own fly-to-a-point (MAVLink MAV_CMD_DO_REPOSITION)."""
    VISION_POSE = "vision_pose"
    """Forward an external (vision / motion-capture) pose."""


ALL_FEATURES = frozenset(Feature)


@dataclass(frozen=True, slots=True)
class TransportCapabilities:
    """A transport's own declaration of what it can carry.

    ``features`` is what it supports; ``notes`` says why a missing feature is
    missing (shown in the error); ``excluded_methods`` are navigation methods it
    cannot carry (the capability matrix removes them).
    """

    transport: str
    features: frozenset[Feature] = ALL_FEATURES
    notes: Mapping[Feature, str] = field(default_factory=dict)
    excluded_methods: frozenset[NavigationMethod] = frozenset()

    def supports(self, feature: Feature) -> bool:
        """True when the transport carries ``feature``."""
        return feature in self.features

    def require(self, feature: Feature) -> None:
        """Raise ``CapabilityNotSupportedError`` unless the transport carries ``feature``."""
        if feature in self.features:
            return
        why = self.notes.get(feature)
        raise CapabilityNotSupportedError(
            f"the {self.transport} transport cannot carry {feature.value.replace('_', ' ')}"
            + (f": {why}" if why else "")
        )


STREAM_TOPICS = frozenset(
    {
        "local_pose",
        "gps",
        "gps_info",
        "attitude",
        "battery",
        "landed_state",
        "home",
        "distance_sensors",
        "origin",
    }
)
"""Topics whose rate :meth:`VehicleTransport.set_stream_rate` can change (``rel_alt`` and
``heading`` come with ``gps``; ``rangefinder`` with ``distance_sensors``)."""


@dataclass(frozen=True, slots=True)
class CommandResult:
    """The final answer of the autopilot to a command."""

    command: int
    result: int
    progress: int | None = None
    result_param2: int = 0
    attempts: int = 1


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters of one link, as seen by the receiving side."""

    received: int = 0
    """Well-formed messages received (all systems)."""
    sent: int = 0
    dropped: int = 0
    """Messages lost, estimated from sequence-number gaps."""
    malformed: int = 0
    """Bad CRC / unparseable frames."""
    signature_rejected: int = 0
    """Messages dropped because signing is required and they were unsigned or wrongly signed."""
    bytes_received: int = 0
    bytes_sent: int = 0
    per_system_gaps: Mapping[int, int] = EMPTY_SENSORS  # type: ignore[assignment]
    """Sequence gaps counted per source system id."""


class TransportTelemetry:
    """Every telemetry topic of one vehicle (ENU/FLU, SI, radians).

    ``distance_sensors`` holds an immutable mapping sensor id -> latest reading;
    ``rangefinder`` the latest DOWN-facing distance (m); ``heading`` the compass
    heading (NED degrees); ``rel_alt`` the height above home (m); ``origin`` the
    EKF origin the local frame is relative to (when the autopilot reports it).
    """

    __slots__ = (
        "attitude",
        "battery",
        "distance_sensors",
        "gps",
        "gps_info",
        "heading",
        "home",
        "landed_state",
        "local_pose",
        "origin",
        "rangefinder",
        "rel_alt",
        "state",
        "status_text",
        "vision_pose",
    )

    def __init__(self, clock: Clock = system_clock) -> None:
        c = clock
        self.state: Topic[VehicleState] = Topic("state", clock=c)
        self.local_pose: Topic[LocalPose] = Topic("local_pose", clock=c)
        self.vision_pose: Topic[LocalPose] = Topic("vision_pose", clock=c)
        self.gps: Topic[GeoPoint] = Topic("gps", clock=c)
        self.gps_info: Topic[GpsInfo] = Topic("gps_info", clock=c)
        self.heading: Topic[float] = Topic("heading", clock=c)
        self.rel_alt: Topic[float] = Topic("rel_alt", clock=c)
        self.rangefinder: Topic[float] = Topic("rangefinder", clock=c)
        self.distance_sensors: Topic[Mapping[int, DistanceReading]] = Topic(
            "distance_sensors", clock=c
        )
        self.attitude: Topic[Attitude] = Topic("attitude", clock=c)
        self.home: Topic[HomePosition] = Topic("home", clock=c)
        self.battery: Topic[BatteryState] = Topic("battery", clock=c)
        self.landed_state: Topic[LandedState] = Topic("landed_state", clock=c)
        self.status_text: Topic[StatusText] = Topic("status_text", clock=c)
        self.origin: Topic[GeoPoint] = Topic("origin", clock=c)
        """The EKF origin (GPS_GLOBAL_ORIGIN on MAVLink): where local (0, 0, 0) lies."""

    def topics(self) -> dict[str, Topic[Any]]:
        """Every topic by name."""
        return {name: getattr(self, name) for name in self.__slots__}

    def close(self) -> None:
        """Close every topic (ends every reader)."""
        for topic in self.topics().values():
            topic.close()


class VehicleTransport(ABC):
    """One autopilot behind one link. Use as an async context manager.

    ``async with transport:`` starts the link and its tasks (RX, heartbeat,
    stream requests); leaving the block stops them all and closes every topic.
    """

    telemetry: TransportTelemetry
    clock: Clock = system_clock
    """The clock every timeout, retry and topic age of this transport runs on."""

    # ------------------------------------------------------------- lifecycle

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()

    @abstractmethod
    async def start(self) -> None:
        """Open the link and start the background tasks."""

    @abstractmethod
    async def stop(self) -> None:
        """Stop every task, close the link, close every topic. Idempotent."""

    @property
    @abstractmethod
    def url(self) -> str:
        """The connection string this transport was opened with."""

    @property
    @abstractmethod
    def is_running(self) -> bool:
        """True between a successful ``start`` and ``stop``."""

    @property
    @abstractmethod
    def is_connected(self) -> bool:
        """True while the autopilot is heard (raw link state)."""

    @property
    def capabilities(self) -> TransportCapabilities:
        """What this transport can carry (its own declaration; the capability matrix and
        every intent read it). The default is everything; a transport that lacks something
        overrides this, e.g. PX4's uXRCE-DDS bridge has no global setpoint and no
        parameter service."""
        return TransportCapabilities(type(self).__name__)

    @property
    def excluded_methods(self) -> frozenset[NavigationMethod]:
        """Navigation methods this transport cannot carry (from :attr:`capabilities`)."""
        return self.capabilities.excluded_methods

    @property
    def reboots(self) -> int:
        """Autopilot reboots noticed since the transport started (0 if it cannot tell)."""
        return 0

    def silence(self) -> float:
        """Seconds since the autopilot was last heard (0 while connected, inf when lost,
        unless the transport knows better)."""
        return 0.0 if self.is_connected else math.inf

    @property
    @abstractmethod
    def firmware(self) -> Firmware | None:
        """Firmware family from the heartbeat's autopilot field; None before one arrived."""

    @property
    @abstractmethod
    def system_id(self) -> int | None:
        """System id of the autopilot this transport is bound to (None until known)."""

    @abstractmethod
    async def wait_connected(self, timeout: float) -> VehicleState:
        """Wait for a live autopilot heartbeat; ``NotConnectedError`` on timeout."""

    @abstractmethod
    def link_stats(self) -> LinkStats:
        """Counters of the underlying link."""

    @abstractmethod
    def stream(self) -> AsyncIterator[tuple[str, object]]:
        """Every typed telemetry value as ``(topic name, value)``, as it is published.

        Bounded: a reader that falls behind loses the oldest items, never blocks RX.
        """

    # ------------------------------------------------------------- commands

    @abstractmethod
    async def arm(self, *, force: bool = False) -> None:
        """Arm the motors (accepted by the autopilot)."""

    @abstractmethod
    async def disarm(self, *, force: bool = False) -> None:
        """Disarm the motors."""

    @abstractmethod
    async def set_mode(self, mode: str, *, timeout: float = 5.0) -> None:
        """Switch flight mode by name (``"GUIDED"``, ``"OFFBOARD"``, ``"AUTO.LAND"``).

        Returns once the ACK is ACCEPTED *and* a heartbeat shows the new mode.
        Raises ``ValueError`` for a name the firmware does not have.
        """

    @abstractmethod
    async def command_takeoff(self, altitude: float) -> None:
        """FCU takeoff to ``altitude`` metres above home (MAV_CMD_NAV_TAKEOFF)."""

    @abstractmethod
    async def command_land(self) -> None:
        """FCU land at the current position (MAV_CMD_NAV_LAND)."""

    @abstractmethod
    async def command_rtl(self) -> None:
        """FCU return to launch (MAV_CMD_NAV_RETURN_TO_LAUNCH)."""

    @abstractmethod
    async def reposition(self, target: GlobalTarget, *, speed: float | None = None) -> None:
        """Ask the autopilot to fly to ``target`` on its own (WGS84, AMSL altitude; yaw
        ENU rad or None: unchanged), at ``speed`` m/s (None: its default). PX4 goes to
        AUTO.LOITER and flies there; ArduPilot does it in GUIDED (switching to it)."""

    @abstractmethod
    async def set_actuator(self, index: int, value: float) -> None:
        """Set actuator ``index`` (1-6) to ``value`` in [-1, 1] (the caller validated both)."""

    @abstractmethod
    async def set_gripper(self, grab: bool, *, instance: int = 1) -> None:
        """Grab (True) or release (False) with gripper ``instance`` (>= 1)."""

    @abstractmethod
    async def change_speed(self, speed: float, kind: SpeedKind) -> None:
        """Ask the autopilot for ``speed`` m/s: ``"horizontal"``, ``"up"`` or ``"down"``."""

    @abstractmethod
    async def set_param(self, name: str, value: float, *, timeout: float | None = None) -> float:
        """Set a parameter; returns the value the autopilot echoed."""

    @abstractmethod
    async def get_param(self, name: str, *, timeout: float | None = None) -> float:
        """Read one parameter by name; ``ParameterError`` if it does not exist."""

    @abstractmethod
    async def get_all_params(
        self, *, timeout: float | None = None, progress: ProgressCallback | None = None
    ) -> dict[str, float]:
        """Download the whole parameter list (re-requesting missing indices)."""

    @abstractmethod
    async def set_stream_rate(self, topic: str, rate_hz: float) -> None:
        """Ask the autopilot to send telemetry ``topic`` (a name of :data:`STREAM_TOPICS`)
        at ``rate_hz`` (0: its default rate, negative: stop). ``ValueError`` for another
        name or a non-finite rate."""

    @abstractmethod
    async def set_origin(
        self, latitude: float, longitude: float, altitude_amsl: float
    ) -> None:
        """Set the EKF origin (indoor flight without GPS)."""

    # ------------------------------------------------------------- setpoints

    @abstractmethod
    async def send_velocity_target(
        self,
        velocity: Vec3,
        frame: TargetFrame,
        *,
        yaw_rate: float | None = None,
        yaw: float | None = None,
    ) -> None:
        """Velocity setpoint: ``frame`` BODY (FLU m/s) or LOCAL (ENU m/s).

        ``yaw_rate`` in rad/s (ENU, counter-clockwise positive), ``yaw`` in ENU rad.
        """

    @abstractmethod
    async def send_local_target(self, target: LocalTarget) -> None:
        """Local position setpoint (ENU m, yaw ENU rad; None yaw = not controlled)."""

    @abstractmethod
    async def send_global_target(self, target: GlobalTarget) -> None:
        """Global position setpoint (WGS84 lat/lon, AMSL altitude, yaw ENU rad)."""

    @abstractmethod
    async def send_vision_pose(self, pose: LocalPose) -> None:
        """Forward an external vision pose (ENU) to the autopilot; also updates ``vision_pose``."""
