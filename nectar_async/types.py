"""Plain data types and enums of the vehicle core (docs/behaviour.md#conventions).

Everything here is frozen and slotted. Conventions, everywhere in the core:

* world frame ENU (x = East, y = North, z = Up), metres, origin = EKF origin;
* body frame FLU (x = Forward, y = Left, z = Up);
* yaw in radians, ENU (0 = East, positive counter-clockwise);
* compass heading (degrees, NED: 0 = North, clockwise) only where named so;
* ``GeoPoint.altitude`` is the WGS84 ellipsoid height (section 4).

No MAVLink, ROS or transport type appears in this module.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import Enum, IntEnum
from math import isfinite
from numbers import Real
from typing import Any, Self

__all__ = [
    "AltitudeSource",
    "Attitude",
    "BatteryState",
    "DistanceReading",
    "Firmware",
    "GeoPoint",
    "GlobalTarget",
    "GpsFix",
    "GpsInfo",
    "HomePosition",
    "LandedState",
    "LocalPose",
    "LocalTarget",
    "MoveReference",
    "NavigationMethod",
    "PoseSource",
    "RTLMethod",
    "SensorOrientation",
    "StatusText",
    "SystemStatus",
    "TargetFrame",
    "Vec3",
    "VehicleState",
    "require_finite",
]


def require_finite(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise ``ValueError`` naming the field.

    Used by every target constructor and motion call so that NaN/inf never reaches the
    wire. Only real numbers are accepted (``int``, ``float``, numpy scalars, ...): a string
    (``"3"``) or a bool (``True`` is not 1 m) is refused rather than converted.
    """
    if type(value) is not float and (
        isinstance(value, (str, bytes, bool)) or not isinstance(value, Real)
    ):
        raise ValueError(f"{name} must be a finite number, got {type(value).__name__} {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be a finite number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return v


def _optional_finite(name: str, value: float | None) -> float | None:
    return None if value is None else require_finite(name, value)


# --------------------------------------------------------------------------- enums


class MoveReference(Enum):
    """Origin and heading of a relative move (docs/behaviour.md#navigation)."""

    BODY = "body"
    """Offsets from the current position, in the current heading (FLU)."""
    WORLD = "world"
    """World ENU axes (supported by ``move_velocity`` only)."""
    TAKEOFF = "takeoff"
    """Absolute offsets from the takeoff position, in the takeoff heading."""


class NavigationMethod(Enum):
    """How ``move_to``/``move_to_gps`` reach their target."""

    PID = "pid"
    """SDK velocity PID on the raw pose (vision indoors, GPS outdoors)."""
    PID_EKF = "pid_ekf"
    """SDK velocity PID on the EKF local pose."""
    POSITION = "position"
    """Local position setpoint; the FCU controls every axis."""
    POSITION_GLOBAL = "position_global"
    """Global (AMSL) position setpoint; the FCU controls every axis."""


class AltitudeSource(Enum):
    """Which sensor drives the altitude axis of a PID move (docs/behaviour.md#navigation)."""

    AUTO = "auto"
    LIDAR = "lidar"
    VISION = "vision"
    REL_ALT = "rel_alt"


class PoseSource(Enum):
    """Where the drone's position comes from: vision indoors, GPS outdoors."""

    VISION = "vision"
    GPS = "gps"


class RTLMethod(Enum):
    """How ``rtl`` returns: the SDK's navigation or the FCU's own return mode."""

    NAVIGATE = "navigate"
    NATIVE = "native"


class TargetFrame(Enum):
    """Frame of a setpoint on the way to the transport."""

    LOCAL = "local"
    """World ENU, relative to the EKF origin (MAVLink FRAME_LOCAL_NED on the wire)."""
    BODY = "body"
    """Body FLU, heading-relative (MAVLink FRAME_BODY_NED on the wire)."""
    GLOBAL = "global"
    """WGS84 latitude/longitude with AMSL altitude."""


class Firmware(Enum):
    """Autopilot firmware family."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


class LandedState(IntEnum):
    """Landed state as the FCU reports it (values of MAV_LANDED_STATE)."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class SystemStatus(IntEnum):
    """Autopilot system status (values of MAV_STATE)."""

    UNINIT = 0
    BOOT = 1
    CALIBRATING = 2
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6
    POWEROFF = 7
    FLIGHT_TERMINATION = 8


class SensorOrientation(IntEnum):
    """Facing of a distance sensor; values mirror MAV_SENSOR_ORIENTATION."""

    FORWARD = 0
    FORWARD_RIGHT = 1
    RIGHT = 2
    BACK_RIGHT = 3
    BACK = 4
    BACK_LEFT = 5
    LEFT = 6
    FORWARD_LEFT = 7
    UP = 24
    DOWN = 25
    OTHER = 100

    @classmethod
    def from_raw(cls, raw: int) -> SensorOrientation:
        """Map a raw MAV_SENSOR_ORIENTATION value; unknown facings become OTHER."""
        try:
            return cls(raw)
        except ValueError:
            return cls.OTHER


class GpsFix(IntEnum):
    """GNSS fix type (values of GPS_FIX_TYPE)."""

    NO_GPS = 0
    NO_FIX = 1
    FIX_2D = 2
    FIX_3D = 3
    DGPS = 4
    RTK_FLOAT = 5
    RTK_FIXED = 6
    STATIC = 7
    PPP = 8


# --------------------------------------------------------------------------- values


class _Factory:
    def __repr__(self) -> str:
        return "<factory>"  # as the dataclass signature shows it


_FACTORY: Any = _Factory()


def _slot_init[T](cls: type[T]) -> type[T]:
    """Give a frozen, slotted dataclass an ``__init__`` that stores each field through its
    slot's descriptor.

    The generated ``__init__`` of a frozen dataclass goes through
    ``object.__setattr__`` for every field (around its frozen guard), about twice the
    time; the values with the most instances (a pose per telemetry message and per PID
    tick) use this one. Same parameters, order, defaults and default factories; the
    class stays frozen (``__setattr__`` still raises). Only for classes without
    ``__post_init__`` or keyword-only fields.
    """
    assert "__post_init__" not in cls.__dict__, cls
    ns: dict[str, Any] = {"_FACTORY": _FACTORY}
    params: list[str] = []
    body: list[str] = []
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        assert f.init and not f.kw_only, (cls, f.name)
        ns[f"_set_{f.name}"] = cls.__dict__[f.name].__set__
        if f.default is not dataclasses.MISSING:
            ns[f"_default_{f.name}"] = f.default
            params.append(f"{f.name}=_default_{f.name}")
        elif f.default_factory is not dataclasses.MISSING:
            ns[f"_factory_{f.name}"] = f.default_factory
            params.append(f"{f.name}=_FACTORY")
            body.append(f"    if {f.name} is _FACTORY:\n        {f.name} = _factory_{f.name}()")
        else:
            params.append(f.name)
        body.append(f"    _set_{f.name}(self, {f.name})")
    src = f"def __init__(self, {', '.join(params)}):\n" + "\n".join(body) + "\n"
    exec(src, ns)  # the fields' own names, from the dataclass definition
    init = ns["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = cls.__init__.__doc__
    init.__annotations__ = {f.name: f.type for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    init.__annotations__["return"] = None
    cls.__init__ = init  # type: ignore[method-assign]
    return cls


@_slot_init
@dataclass(frozen=True, slots=True)
class Vec3:
    """A 3-vector in metres (or m/s); frame given by context (ENU or FLU)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0

    def __add__(self, other: Vec3) -> Vec3:
        return Vec3(self.x + other.x, self.y + other.y, self.z + other.z)

    def __sub__(self, other: Vec3) -> Vec3:
        return Vec3(self.x - other.x, self.y - other.y, self.z - other.z)

    def __mul__(self, k: float) -> Vec3:
        return Vec3(self.x * k, self.y * k, self.z * k)

    __rmul__ = __mul__

    def norm(self) -> float:
        """Euclidean length."""
        return math.sqrt(self.x * self.x + self.y * self.y + self.z * self.z)

    def is_finite(self) -> bool:
        return math.isfinite(self.x) and math.isfinite(self.y) and math.isfinite(self.z)

    def checked(self, name: str) -> Self:
        """Return self, or raise ``ValueError`` naming ``name.x/y/z`` if non-finite."""
        try:
            if isfinite(self.x) and isfinite(self.y) and isfinite(self.z):
                return self
        except TypeError:
            pass
        require_finite(f"{name}.x", self.x)
        require_finite(f"{name}.y", self.y)
        require_finite(f"{name}.z", self.z)
        return self


@_slot_init
@dataclass(frozen=True, slots=True)
class Attitude:
    """Roll, pitch (FLU, radians) and yaw (ENU, radians) with body rates (rad/s)."""

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    roll_rate: float = 0.0
    pitch_rate: float = 0.0
    yaw_rate: float = 0.0
    timestamp: float = 0.0


@_slot_init
@dataclass(frozen=True, slots=True)
class LocalPose:
    """A pose in the world ENU frame (EKF local, or an external vision pose)."""

    position: Vec3 = field(default_factory=Vec3)
    yaw: float = 0.0
    velocity: Vec3 = field(default_factory=Vec3)
    roll: float = 0.0
    pitch: float = 0.0
    timestamp: float = 0.0
    """Monotonic time (seconds) at which the pose was received."""

    @property
    def x(self) -> float:
        return self.position.x

    @property
    def y(self) -> float:
        return self.position.y

    @property
    def z(self) -> float:
        return self.position.z


@dataclass(frozen=True, slots=True)
class GeoPoint:
    """A WGS84 position; ``altitude`` is the ellipsoid height (m).

    ``amsl`` carries the altitude above mean sea level when the source knows it
    (MAVLink does); ``relative_altitude`` the height above home when known.
    """

    latitude: float
    longitude: float
    altitude: float
    amsl: float | None = None
    relative_altitude: float | None = None
    timestamp: float = 0.0

    def __post_init__(self) -> None:
        require_finite("latitude", self.latitude)
        require_finite("longitude", self.longitude)
        require_finite("altitude", self.altitude)
        if not -90.0 <= self.latitude <= 90.0:
            raise ValueError(f"latitude must be within [-90, 90] degrees, got {self.latitude}")
        if not -180.0 <= self.longitude <= 180.0:
            raise ValueError(f"longitude must be within [-180, 180] degrees, got {self.longitude}")


@dataclass(frozen=True, slots=True)
class GpsInfo:
    """Raw receiver state: fix, satellites, accuracy."""

    fix: GpsFix = GpsFix.NO_GPS
    satellites: int = 0
    eph: float | None = None
    """Horizontal dilution/accuracy as reported (m), None when unknown."""
    epv: float | None = None
    timestamp: float = 0.0


@dataclass(frozen=True, slots=True)
class HomePosition:
    """Home as the FCU reports it: WGS84 point plus its local ENU coordinates."""

    point: GeoPoint
    local: Vec3 = field(default_factory=Vec3)
    timestamp: float = 0.0


@dataclass(frozen=True, slots=True)
class BatteryState:
    """Battery as the FCU reports it. Fields are None when not measured."""

    voltage: float | None = None
    current: float | None = None
    remaining: float | None = None
    """Remaining charge as a fraction 0..1."""
    timestamp: float = 0.0


@dataclass(frozen=True, slots=True)
class StatusText:
    """A text message from the vehicle (MAVLink STATUSTEXT), severity as MAV_SEVERITY."""

    text: str
    severity: int = 6
    timestamp: float = 0.0


@dataclass(frozen=True, slots=True)
class VehicleState:
    """The vehicle's heartbeat view: link, arming, mode, status."""

    connected: bool = False
    armed: bool = False
    mode: str = "UNKNOWN"
    system_status: SystemStatus = SystemStatus.UNINIT
    firmware: Firmware | None = None
    system_id: int = 0
    timestamp: float = 0.0


@dataclass(frozen=True, slots=True)
class LocalTarget:
    """A local position target in world ENU (m) with yaw (ENU rad).

    ``None`` for yaw means "do not control yaw". ``velocity`` (ENU m/s, LOCAL frame
    only) is a feed-forward: a target that moves at that velocity (how the SDK flies a
    velocity on PX4, where velocity setpoints are tracked only loosely; see
    docs/behaviour.md#holding). Constructing a target with a non-finite value raises
    ``ValueError`` naming the field.
    """

    x: float
    y: float
    z: float
    yaw: float | None = None
    frame: TargetFrame = TargetFrame.LOCAL
    velocity: Vec3 | None = None

    def __post_init__(self) -> None:
        for name in ("x", "y", "z"):
            object.__setattr__(self, name, require_finite(name, getattr(self, name)))
        object.__setattr__(self, "yaw", _optional_finite("yaw", self.yaw))
        if self.frame is TargetFrame.GLOBAL:
            raise ValueError("LocalTarget.frame cannot be GLOBAL; use GlobalTarget")
        if self.velocity is not None:
            if self.frame is not TargetFrame.LOCAL:
                raise ValueError("LocalTarget.velocity (feed-forward) needs the LOCAL frame")
            self.velocity.checked("velocity")

    @property
    def position(self) -> Vec3:
        return Vec3(self.x, self.y, self.z)


@dataclass(frozen=True, slots=True)
class GlobalTarget:
    """A global target: WGS84 lat/lon (deg), AMSL altitude (m), yaw (ENU rad)."""

    latitude: float
    longitude: float
    altitude_amsl: float
    yaw: float | None = None

    def __post_init__(self) -> None:
        lat = require_finite("latitude", self.latitude)
        lon = require_finite("longitude", self.longitude)
        require_finite("altitude_amsl", self.altitude_amsl)
        object.__setattr__(self, "yaw", _optional_finite("yaw", self.yaw))
        if not -90.0 <= lat <= 90.0:
            raise ValueError(f"latitude must be within [-90, 90] degrees, got {lat}")
        if not -180.0 <= lon <= 180.0:
            raise ValueError(f"longitude must be within [-180, 180] degrees, got {lon}")

    @property
    def frame(self) -> TargetFrame:
        return TargetFrame.GLOBAL


@dataclass(frozen=True, slots=True)
class DistanceReading:
    """One distance sensor's latest reading (docs/behaviour.md#distance-sensors), metres."""

    distance: float
    orientation: SensorOrientation
    min_distance: float
    max_distance: float
    sensor_id: int
    sensor_type: int = 0
    """MAV_DISTANCE_SENSOR value (0 laser, 1 ultrasound, 2 infrared, 3 radar, 4 unknown)."""
    signal_quality: int | None = None
    """0..100 when reported, None when the sensor does not report it."""
    raw_orientation: int = 25
    timestamp: float = 0.0

    @property
    def in_range(self) -> bool:
        """True when the distance lies within the sensor's own min/max."""
        return self.min_distance <= self.distance <= self.max_distance


# --------------------------------------------------------------------------- repr

REPR_DECIMALS = 3
"""Decimals a value shows in ``repr`` (a millimetre, a milliradian): telemetry prints as
``Vec3(x=1.235, y=0.0, z=-3.0)``, not with 16 digits of float noise. Only the text is
rounded: fields and equality keep the exact values."""

_REPR_DECIMALS_BY_FIELD = {"latitude": 7, "longitude": 7}
"""Degrees of latitude and longitude keep 7 decimals (about 1 cm), as MAVLink's 1e-7."""


def _rounded_repr(self: Any) -> str:
    parts = []
    for f in dataclasses.fields(self):
        if not f.repr:
            continue
        v = getattr(self, f.name)
        if type(v) is float and math.isfinite(v):
            v = round(v, _REPR_DECIMALS_BY_FIELD.get(f.name, REPR_DECIMALS)) + 0.0  # no -0.0
        parts.append(f"{f.name}={v!r}")
    return f"{type(self).__name__}({', '.join(parts)})"


for _cls in (
    Vec3,
    Attitude,
    LocalPose,
    GeoPoint,
    GpsInfo,
    HomePosition,
    BatteryState,
    StatusText,
    VehicleState,
    LocalTarget,
    GlobalTarget,
    DistanceReading,
):
    _cls.__repr__ = _rounded_repr  # type: ignore[method-assign]
