"""Per-vehicle simulator options."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from .estimator import EstimatorModel

# CMAC, Canberra: the ArduPilot SITL default home (lat, lon, AMSL m)
DEFAULT_HOME_ARDUPILOT = (-35.3632620, 149.1652373, 584.0)
# Zurich: the PX4 SITL default home
DEFAULT_HOME_PX4 = (47.397742, 8.545594, 488.0)


@dataclass
class ProximitySensor:
    """A horizontal or up distance sensor (docs/simulator.md, "Sensors and obstacles")."""

    orientation: int = 0
    sensor_id: int = 1
    max_range: float = 10.0
    min_range: float = 0.2
    sensor_type: int = 0  # MAV_DISTANCE_SENSOR_LASER


@dataclass
class Obstacle:
    """A cylinder or a wall, ENU from home (docs/simulator.md, "Sensors and obstacles")."""

    x: float
    y: float
    radius: float = 0.0
    x2: float | None = None
    y2: float | None = None


@dataclass
class VehicleOptions:
    """Options of one simulated vehicle (docs/simulator.md, "Vehicle options")."""

    sysid: int = 1
    home: tuple[float, float, float] | None = None
    boot_time: float = 1.0
    ekf_time: float = 2.5
    takeoff_spool_delay: float = 1.0
    spool_time: float = 0.4
    land_detect_delay: float | None = None
    legacy_wpnav: bool = False
    rangefinder: bool = True
    proximity: list[ProximitySensor] = field(default_factory=list)
    obstacles: list[Obstacle] = field(default_factory=list)
    gps: bool = True  # False = indoor: no GPS, the client sets the EKF origin, vision feeds the EKF
    vio: bool = False  # publish ODOMETRY from a VIO component (compid 197)
    vio_drift: float = 0.01  # m/s random-walk drift scale of the VIO
    px4_frame6_quirk: bool = False  # reproduce PX4's sign error for GLOBAL_RELATIVE_ALT_INT
    terrain: Callable[[float, float], float] | None = None
    param_overrides: dict[str, float] = field(default_factory=dict)
    telemetry_scale: float = 1.0  # multiplies PX4's default stream rates (HEARTBEAT excluded)
    gps_alt_ellipsoid_is_amsl: bool = False  # True = SITL behaviour (no geoid separation)
    ideal: bool = False  # a perfect estimate and a noise-free GNSS
    signing_key: bytes | None = None  # MAVLink 2 signing (32 bytes)
    estimator: EstimatorModel | None = None  # None = the personality's recorded default
