"""nectar-async: an asyncio-native SDK that flies ArduPilot and PX4 multirotors."""

from __future__ import annotations

import logging as _logging

from nectar_async.errors import (
    AutopilotRebootedError,
    CapabilityNotSupportedError,
    CommandRejectedError,
    CommandTimeoutError,
    ConfigError,
    ConnectionLostError,
    ControlLostError,
    GeoidUnavailableError,
    NectarError,
    NotArmedError,
    NotConnectedError,
    ParameterError,
    TakeoffError,
    TransportClosedError,
)
from nectar_async.types import (
    AltitudeSource,
    Attitude,
    BatteryState,
    DistanceReading,
    Firmware,
    GeoPoint,
    GlobalTarget,
    GpsFix,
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
    SystemStatus,
    TargetFrame,
    Vec3,
    VehicleState,
)
from nectar_async.vehicle import ArduPilotDrone, Px4Drone, VehicleDrone, connect

__version__ = "0.1.0"

# A library logs, it does not print: without the application's own logging setup,
# nothing reaches stderr (the standard NullHandler idiom).
_logging.getLogger(__name__).addHandler(_logging.NullHandler())

__all__ = [
    "AltitudeSource",
    "ArduPilotDrone",
    "Attitude",
    "AutopilotRebootedError",
    "BatteryState",
    "CapabilityNotSupportedError",
    "CommandRejectedError",
    "CommandTimeoutError",
    "ConfigError",
    "ConnectionLostError",
    "ControlLostError",
    "DistanceReading",
    "Firmware",
    "GeoPoint",
    "GeoidUnavailableError",
    "GlobalTarget",
    "GpsFix",
    "GpsInfo",
    "HomePosition",
    "LandedState",
    "LocalPose",
    "LocalTarget",
    "MoveReference",
    "NavigationMethod",
    "NectarError",
    "NotArmedError",
    "NotConnectedError",
    "ParameterError",
    "PoseSource",
    "Px4Drone",
    "RTLMethod",
    "SensorOrientation",
    "StatusText",
    "SystemStatus",
    "TakeoffError",
    "TargetFrame",
    "TransportClosedError",
    "Vec3",
    "VehicleDrone",
    "VehicleState",
    "__version__",
    "connect",
]
