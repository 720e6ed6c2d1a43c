"""Pure geodesy: EGM96 geoid heights, geodesic arrival checks, global targets."""

from __future__ import annotations

from nectar_async.errors import GeoidUnavailableError
from nectar_async.geo.geoid import GeoidGrid, GeoidModel, read_pgm_geoid
from nectar_async.geo.gps import (
    GPSUtils,
    amsl_to_ellipsoid,
    check_reached,
    create_global_target,
    default_geoid_model,
    destination,
    distance,
    ellipsoid_to_amsl,
    geoid_height,
    local_offset,
)

__all__ = [
    "GPSUtils",
    "GeoidGrid",
    "GeoidModel",
    "GeoidUnavailableError",
    "amsl_to_ellipsoid",
    "check_reached",
    "create_global_target",
    "default_geoid_model",
    "destination",
    "distance",
    "ellipsoid_to_amsl",
    "geoid_height",
    "local_offset",
    "read_pgm_geoid",
]
