"""The transport contract in parts (docs/transports.md, "The contract, in parts")."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import AsyncIterator, Callable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, ClassVar, Literal, Self

from nectar_async.clock import Clock, system_clock
from nectar_async.errors import (
    CapabilityNotSupportedError,
    NotConnectedError,
    TransportClosedError,
)
from nectar_async.telemetry import Topic
from nectar_async.transport import checks
from nectar_async.transport.common import StreamReader, stream_from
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
    require_finite,
)

SpeedKind = Literal["horizontal", "up", "down"]
"""Which speed ``change_speed`` sets."""

__all__ = [
    "PARTS",
    "Actions",
    "Feature",
    "Link",
    "LinkStats",
    "Offboard",
    "Origin",
    "Params",
    "Part",
    "Payload",
    "ProgressCallback",
    "SpeedKind",
    "StreamRates",
    "TransportCapabilities",
    "TransportTelemetry",
    "VehicleTransport",
]

ProgressCallback = Callable[[float], None]
"""Called with a long operation's progress: a fraction 0..1 (NaN: the autopilot did not say)."""


class Feature(StrEnum):
    """What a transport can carry beyond telemetry, arm/disarm and modes (one part's each)."""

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
    """The autopilot's own fly-to-a-point."""
    VISION_POSE = "vision_pose"
    """Forward an external (vision / motion-capture) pose."""


ALL_FEATURES = frozenset(Feature)


@dataclass(frozen=True, slots=True)
class TransportCapabilities:
    """What a transport carries: ``features``, ``notes`` (why one is missing), excluded methods."""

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


_TOPIC_NAMES = (  # TransportTelemetry's topics, each annotated with its type there
    "attitude battery distance_sensors gps gps_info heading home landed_state local_pose origin "
    "rangefinder rel_alt state status_text vision_pose"
)
_NO_RATE = {"heading", "rel_alt", "rangefinder", "state", "status_text", "vision_pose"}
STREAM_TOPICS = frozenset(_TOPIC_NAMES.split()) - _NO_RATE
"""Topics whose rate :meth:`StreamRates.set_stream_rate` can change (``rel_alt`` and
``heading`` come with ``gps``; ``rangefinder`` with ``distance_sensors``)."""


def checked_stream_rates(
    defaults: Mapping[str, float], overrides: Mapping[str, float | None] | None
) -> dict[str, float]:
    """``defaults`` with ``overrides`` on top (topic -> Hz; None removes the topic)."""
    rates = dict(defaults)
    for topic, rate in (overrides or {}).items():
        if topic not in STREAM_TOPICS:
            raise ValueError(
                f"stream_rates: unknown topic {topic!r}; one of {sorted(STREAM_TOPICS)}"
            )
        if rate is None:
            rates.pop(topic, None)
        else:
            rates[topic] = require_finite(f"stream_rates[{topic!r}]", rate)
    return rates


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters of one link, as seen by the receiving side (0 where a link cannot count); a
    subclass adds a protocol's own (``MavlinkLinkStats``)."""

    received: int = 0
    """Well-formed messages received (all systems)."""
    sent: int = 0
    dropped: int = 0
    """Messages lost or discarded on the way in, as far as the link can tell."""
    malformed: int = 0
    """Messages refused as unreadable or impossible."""
    bytes_received: int = 0
    bytes_sent: int = 0


class TransportTelemetry:
    """Every telemetry topic of one vehicle (docs/transports.md, "The contract, in parts")."""

    __slots__ = ("_readers", *_TOPIC_NAMES.split())
    state: Topic[VehicleState]
    local_pose: Topic[LocalPose]
    vision_pose: Topic[LocalPose]
    gps: Topic[GeoPoint]
    gps_info: Topic[GpsInfo]
    heading: Topic[float]
    rel_alt: Topic[float]
    rangefinder: Topic[float]
    distance_sensors: Topic[Mapping[int, DistanceReading]]
    attitude: Topic[Attitude]
    home: Topic[HomePosition]
    battery: Topic[BatteryState]
    landed_state: Topic[LandedState]
    status_text: Topic[StatusText]
    origin: Topic[GeoPoint]
    """The EKF origin: where local (0, 0, 0) lies."""

    def __init__(self, clock: Clock = system_clock) -> None:
        self._readers: list[StreamReader] = []
        for name in self.__slots__[1:]:
            setattr(self, name, Topic(name, clock=clock))

    def topics(self) -> dict[str, Topic[Any]]:
        """Every topic by name."""
        return {name: getattr(self, name) for name in self.__slots__[1:]}

    def publish(self, name: str, value: object) -> None:
        """Publish ``value`` on topic ``name`` and to every :meth:`stream` reader."""
        getattr(self, name).publish(value)
        for reader in self._readers:
            reader.push(name, value)

    def stream(self, maxlen: int = 512) -> AsyncIterator[tuple[str, object]]:
        """Every ``(topic name, value)`` published from now until :meth:`close` (bounded)."""
        return stream_from(self._readers, maxlen, lambda: not self.state.closed)

    def close(self) -> None:
        """Close every topic (ends every reader, of the topics and of :meth:`stream`)."""
        for topic in self.topics().values():
            topic.close()
        for reader in self._readers:
            reader.event.set()


class Link(ABC):
    """The link to one autopilot and its telemetry: the part every transport has.
    ``async with transport:`` starts it and its tasks; leaving stops them, closes every topic."""

    telemetry: TransportTelemetry
    clock: Clock = system_clock
    """The clock every timeout, retry and topic age of this transport runs on."""

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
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
    def is_connected(self) -> bool:
        """True while the autopilot is heard (by default: the latest ``state`` says so)."""
        state = self.telemetry.state.value
        return self.is_running and state is not None and state.connected

    @property
    def capabilities(self) -> TransportCapabilities:
        """What this transport can carry (default: every feature of the parts it has)."""
        return TransportCapabilities(type(self).__name__, part_features(self))

    @property
    def excluded_methods(self) -> frozenset[NavigationMethod]:
        """Navigation methods this transport cannot carry (from :attr:`capabilities`)."""
        return self.capabilities.excluded_methods

    @property
    def reboots(self) -> int:
        """Autopilot reboots noticed since the transport started (0 if it cannot tell)."""
        return 0

    def silence(self) -> float:
        """Seconds since the autopilot was last heard (by default 0 connected, else inf)."""
        return 0.0 if self.is_connected else math.inf

    @property
    def firmware(self) -> Firmware | None:
        """Firmware family of the autopilot; None until known (by default: the ``state``'s)."""
        state = self.telemetry.state.value
        return None if state is None else state.firmware

    @property
    def system_id(self) -> int | None:
        """System id of the bound autopilot; None until known (by default: the ``state``'s)."""
        state = self.telemetry.state.value
        return None if state is None or not state.system_id else state.system_id

    async def wait_connected(self, timeout: float) -> VehicleState:
        """Wait until the autopilot is heard (by default: a connected ``state``), else raises."""
        if not self.is_running:
            raise TransportClosedError(f"transport {self.url} is not running; use `async with`")
        try:
            return await self.telemetry.state.wait_for(lambda s: s.connected, timeout)
        except TimeoutError:
            raise NotConnectedError(
                f"no autopilot heard on {self.url} within {timeout:.1f} s"
            ) from None

    @abstractmethod
    def link_stats(self) -> LinkStats:
        """Counters of the underlying link."""

    @abstractmethod
    def stream(self) -> AsyncIterator[tuple[str, object]]:
        """Every ``(topic name, value)`` as published (bounded: a slow reader loses the oldest)."""


class Part(ABC):  # noqa: B024 (a marker base: each part declares its members)
    """One optional piece of the contract a transport inherits when it carries it."""

    FEATURES: ClassVar[frozenset[Feature]] = frozenset()
    """The features that belong to this part (a transport without it has none of them)."""

    @classmethod
    def of(cls, transport: Link, feature: Feature | None = None) -> Self:
        """``transport`` as this part, to use ``feature`` of it (when given); else
        ``CapabilityNotSupportedError`` saying why (call it before anything is sent)."""
        caps = transport.capabilities
        if feature is not None:
            caps.require(feature)
        if isinstance(transport, cls):
            return transport
        for missing in sorted(cls.FEATURES):
            caps.require(missing)  # raises with the transport's note
        raise CapabilityNotSupportedError(
            f"the {caps.transport} transport has no {cls.__name__.lower()} part"
        )


class Actions(Part):
    """What the autopilot does on its own when asked; each returns once it accepted it."""

    FEATURES = frozenset(
        {
            Feature.FCU_TAKEOFF,
            Feature.FCU_LAND,
            Feature.FCU_RTL,
            Feature.REPOSITION,
            Feature.SPEED_CHANGE,
        }
    )

    @abstractmethod
    async def arm(self, *, force: bool = False) -> None:
        """Arm the motors (accepted by the autopilot)."""

    @abstractmethod
    async def disarm(self, *, force: bool = False) -> None:
        """Disarm the motors."""

    @abstractmethod
    async def set_mode(self, mode: str, *, timeout: float = 5.0) -> None:
        """Switch mode by name, until accepted *and* shown in the state (docs/transports.md)."""

    @abstractmethod
    async def command_takeoff(self, altitude: float) -> None:
        """The autopilot's own takeoff to ``altitude`` metres above home."""

    @abstractmethod
    async def command_land(self) -> None:
        """The autopilot's own landing at the current position."""

    @abstractmethod
    async def command_rtl(self) -> None:
        """The autopilot's own return to launch."""

    @abstractmethod
    async def reposition(self, target: GlobalTarget, *, speed: float | None = None) -> None:
        """The autopilot's own flight to ``target`` (AMSL; yaw ENU or None) at ``speed`` m/s
        (None: its default); PX4 in AUTO.LOITER, ArduPilot in GUIDED (switching to it)."""

    @abstractmethod
    async def change_speed(self, speed: float, kind: SpeedKind) -> None:
        """Ask the autopilot for ``speed`` m/s: ``"horizontal"``, ``"up"`` or ``"down"``."""


class Offboard(Part):
    """Setpoints streamed from the SDK (fire-and-forget, validated before the wire)."""

    FEATURES = frozenset(
        {
            Feature.VELOCITY_SETPOINT,
            Feature.LOCAL_SETPOINT,
            Feature.GLOBAL_SETPOINT,
            Feature.VISION_POSE,
        }
    )

    async def send_velocity_target(
        self,
        velocity: Vec3,
        frame: TargetFrame,
        *,
        yaw_rate: float | None = None,
        yaw: float | None = None,
    ) -> None:
        """Velocity setpoint: BODY (FLU) or LOCAL (ENU) m/s; yaw, yaw rate ENU (rad, rad/s)."""
        checks.velocity_target(velocity, frame, yaw, yaw_rate)
        await self._send_velocity(velocity, frame, yaw_rate, yaw)

    @abstractmethod
    async def _send_velocity(
        self, velocity: Vec3, frame: TargetFrame, yaw_rate: float | None, yaw: float | None
    ) -> None:
        """Send a velocity setpoint :meth:`send_velocity_target` has checked."""

    @abstractmethod
    async def send_local_target(self, target: LocalTarget) -> None:
        """Local position setpoint (ENU m, yaw ENU rad; None yaw = not controlled)."""

    @abstractmethod
    async def send_global_target(self, target: GlobalTarget) -> None:
        """Global position setpoint (WGS84 lat/lon, AMSL altitude, yaw ENU rad)."""

    @abstractmethod
    async def send_vision_pose(self, pose: LocalPose) -> None:
        """Forward an external vision pose (ENU) to the autopilot; also updates ``vision_pose``."""


class Params(Part):
    """The autopilot's parameters, by name."""

    FEATURES = frozenset({Feature.PARAMETERS})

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
        """Download the whole parameter list (asking again for what went missing)."""


class Payload(Part):
    """Actuators and grippers."""

    FEATURES = frozenset({Feature.ACTUATORS, Feature.GRIPPER})

    @abstractmethod
    async def set_actuator(self, index: int, value: float) -> None:
        """Set actuator ``index`` (1-6) to ``value`` in [-1, 1] (the caller validated both)."""

    @abstractmethod
    async def set_gripper(self, grab: bool, *, instance: int = 1) -> None:
        """Grab (True) or release (False) with gripper ``instance`` (>= 1)."""


class StreamRates(Part):
    """Vehicle setup: how often the autopilot sends each telemetry topic."""

    FEATURES = frozenset({Feature.STREAM_RATES})

    @abstractmethod
    async def set_stream_rate(self, topic: str, rate_hz: float) -> None:
        """Rate of a :data:`STREAM_TOPICS` topic in Hz (0: the default, negative: stop)."""


class Origin(Part):
    """Vehicle setup: the EKF origin (indoor flight without GPS)."""

    FEATURES = frozenset({Feature.EKF_ORIGIN})

    @abstractmethod
    async def set_origin(self, latitude: float, longitude: float, altitude_amsl: float) -> None:
        """Set the EKF origin: where local (0, 0, 0) lies (WGS84, AMSL altitude)."""


PARTS: tuple[type[Part], ...] = (Actions, Offboard, Params, Payload, StreamRates, Origin)
"""Every optional part; each feature belongs to exactly one."""


def part_features(transport: object) -> frozenset[Feature]:
    """Every feature of the parts ``transport`` has (the most it can declare)."""
    return frozenset().union(*(p.FEATURES for p in PARTS if isinstance(transport, p)))


class VehicleTransport(Link, Actions, Offboard):
    """What the core flies: link, actions and offboard; the optional parts beside it."""
