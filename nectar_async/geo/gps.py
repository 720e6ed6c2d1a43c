"""GPS utilities (docs/behaviour.md#gps): geoid correction, geodesic arrival, global targets.

Module functions and the :class:`GPSUtils` namespace (static methods, as in
the original) do the same thing. Every function validates its input:
latitude outside [-90, 90] or a non-finite value raises ``ValueError``; any
finite longitude is accepted and wrapped into [-180, 180) (0..360 data sets
are common).

Heights: ``GeoPoint.altitude`` and GPS receivers give the WGS84 *ellipsoid*
height h; global setpoints expect *AMSL* H. ``H = h - N`` with N the EGM96
geoid height (:func:`geoid_height`).
"""

from __future__ import annotations

import functools
import math

from geographiclib.geodesic import Geodesic

from nectar_async.frames import heading_to_yaw
from nectar_async.geo.geoid import GeoidModel
from nectar_async.geo.geoid import checked_latitude as _lat
from nectar_async.geo.geoid import checked_longitude as _lon
from nectar_async.types import GlobalTarget
from nectar_async.types import require_finite as _finite

__all__ = [
    "WGS84_A",
    "WGS84_F",
    "GPSUtils",
    "amsl_to_ellipsoid",
    "check_reached",
    "create_global_target",
    "default_geoid_model",
    "destination",
    "distance",
    "ellipsoid_to_amsl",
    "geoid_height",
    "local_offset",
    "offset_of_points",
]

WGS84_A = 6378137.0
"""WGS84 semi-major axis (m)."""
WGS84_F = 1.0 / 298.257223563
"""WGS84 flattening."""
_E2 = WGS84_F * (2.0 - WGS84_F)

_GEOD = Geodesic.WGS84


@functools.cache
def default_geoid_model() -> GeoidModel:
    """The process-wide geoid model (GeographicLib file if installed, else the egm96 package).

    Immutable data shared by every vehicle; raises GeoidUnavailableError if
    no source exists.
    """
    return GeoidModel()


def geoid_height(latitude: float, longitude: float, model: GeoidModel | None = None) -> float:
    """EGM96 geoid height N (m) at a point: how far the geoid lies above the ellipsoid."""
    lat = _lat("latitude", latitude)
    lon = _lon("longitude", longitude)
    return (model or default_geoid_model()).height(lat, lon)


def ellipsoid_to_amsl(
    altitude_ellipsoid: float,
    latitude: float,
    longitude: float,
    model: GeoidModel | None = None,
) -> float:
    """WGS84 ellipsoid height -> AMSL (m): ``h - N``."""
    h = _finite("altitude_ellipsoid", altitude_ellipsoid)
    return h - geoid_height(latitude, longitude, model)


def amsl_to_ellipsoid(
    altitude_amsl: float,
    latitude: float,
    longitude: float,
    model: GeoidModel | None = None,
) -> float:
    """AMSL -> WGS84 ellipsoid height (m): ``H + N``."""
    a = _finite("altitude_amsl", altitude_amsl)
    return a + geoid_height(latitude, longitude, model)


def create_global_target(
    latitude: float,
    longitude: float,
    altitude_rel: float,
    heading: float | None,
    initial_altitude: float,
    model: GeoidModel | None = None,
) -> GlobalTarget:
    """A GlobalTarget with AMSL altitude and ENU yaw.

    Semantics (those of the original): ``initial_altitude`` is the WGS84
    *ellipsoid* height (m) of the reference point, the GPS altitude recorded
    at home / takeoff (``GeoPoint.altitude``); ``altitude_rel`` is the
    wanted height (m) above that reference. The target's ellipsoid height is
    ``initial_altitude + altitude_rel``, converted to AMSL with the geoid
    height at the *target* position::

        altitude_amsl = initial_altitude + altitude_rel - N(latitude, longitude)

    ``heading`` is a compass heading (NED degrees, 0 = North, clockwise);
    the target's yaw is stored as ENU radians (0 = East, counter-clockwise).
    ``None`` means "do not control yaw".
    """
    lat = _lat("latitude", latitude)
    lon = _lon("longitude", longitude)
    rel = _finite("altitude_rel", altitude_rel)
    base = _finite("initial_altitude", initial_altitude)
    yaw = None if heading is None else heading_to_yaw(_finite("heading", heading))
    amsl = base + rel - geoid_height(lat, lon, model)
    return GlobalTarget(latitude=lat, longitude=lon, altitude_amsl=amsl, yaw=yaw)


def distance(cur_lat: float, cur_lon: float, tgt_lat: float, tgt_lon: float) -> float:
    """Geodesic (WGS84) distance in metres between two points."""
    la1 = _lat("cur_lat", cur_lat)
    lo1 = _lon("cur_lon", cur_lon)
    la2 = _lat("tgt_lat", tgt_lat)
    lo2 = _lon("tgt_lon", tgt_lon)
    return float(_GEOD.Inverse(la1, lo1, la2, lo2, Geodesic.DISTANCE)["s12"])


def check_reached(
    cur_lat: float,
    cur_lon: float,
    cur_alt: float,
    tgt_lat: float,
    tgt_lon: float,
    tgt_alt: float,
    precision_radius: float = 0.5,
    alt_threshold: float = 0.5,
) -> tuple[bool, float, float]:
    """Geodesic arrival check -> ``(reached, distance, alt_diff)``.

    ``distance`` is the horizontal geodesic distance (m), ``alt_diff`` the
    absolute altitude difference (m, both altitudes in the same kind,
    e.g. relative). Reached when ``distance <= precision_radius`` and
    ``alt_diff <= alt_threshold``.
    """
    ca = _finite("cur_alt", cur_alt)
    ta = _finite("tgt_alt", tgt_alt)
    radius = _finite("precision_radius", precision_radius)
    thr = _finite("alt_threshold", alt_threshold)
    if radius <= 0.0:
        raise ValueError(f"precision_radius must be > 0, got {radius}")
    if thr < 0.0:
        raise ValueError(f"alt_threshold must be >= 0, got {thr}")
    d = distance(cur_lat, cur_lon, tgt_lat, tgt_lon)
    alt_diff = abs(ta - ca)
    return (d <= radius and alt_diff <= thr), d, alt_diff


def local_offset(
    cur_lat: float, cur_lon: float, tgt_lat: float, tgt_lon: float
) -> tuple[float, float]:
    """Equirectangular (east, north) offset in metres from current to target.

    Uses the WGS84 radii of curvature at the mean latitude (meridional for
    north, prime vertical × cos(lat) for east) and takes the short way across
    the antimeridian. Good to well under 0.1 % over a few km; arrival is
    always decided by the geodesic distance of :func:`check_reached`.
    """
    return offset_of_points(
        _lat("cur_lat", cur_lat),
        _lon("cur_lon", cur_lon),
        _lat("tgt_lat", tgt_lat),
        _lon("tgt_lon", tgt_lon),
    )


def offset_of_points(la1: float, lo1: float, la2: float, lo2: float) -> tuple[float, float]:
    """:func:`local_offset` of coordinates already checked (two ``GeoPoint``'s, as the
    100 Hz GPS pose of a PID move reads them): the same formula, no validation."""
    phi = math.radians(0.5 * (la1 + la2))
    s = math.sin(phi)
    w = math.sqrt(1.0 - _E2 * s * s)
    r_meridian = WGS84_A * (1.0 - _E2) / (w * w * w)
    r_normal = WGS84_A / w
    dlon = (lo2 - lo1 + 180.0) % 360.0 - 180.0
    north = math.radians(la2 - la1) * r_meridian
    east = math.radians(dlon) * r_normal * math.cos(phi)
    return east, north


def destination(
    latitude: float, longitude: float, east: float, north: float
) -> tuple[float, float]:
    """The point ``east``/``north`` metres away (geodesic Direct) -> (lat, lon)."""
    lat = _lat("latitude", latitude)
    lon = _lon("longitude", longitude)
    e = _finite("east", east)
    n = _finite("north", north)
    dist = math.hypot(e, n)
    if dist == 0.0:
        return lat, lon
    azimuth = math.degrees(math.atan2(e, n))
    r = _GEOD.Direct(lat, lon, azimuth, dist, Geodesic.LATITUDE | Geodesic.LONGITUDE)
    lon2 = (float(r["lon2"]) + 180.0) % 360.0 - 180.0
    return float(r["lat2"]), lon2


class GPSUtils:
    """The original's static-method namespace over this module's functions."""

    geoid_height = staticmethod(geoid_height)
    ellipsoid_to_amsl = staticmethod(ellipsoid_to_amsl)
    amsl_to_ellipsoid = staticmethod(amsl_to_ellipsoid)
    create_global_target = staticmethod(create_global_target)
    check_reached = staticmethod(check_reached)
    local_offset = staticmethod(local_offset)
    destination = staticmethod(destination)
    distance = staticmethod(distance)
