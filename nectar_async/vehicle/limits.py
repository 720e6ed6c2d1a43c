"""Input checks of the motion calls that are not about one number alone: the altitude
ceiling, and takeoff's arguments (docs/behaviour.md#input-checks).

Every check runs before anything is sent, and raises ``ValueError`` naming the argument.
The per-number rule (a finite real number; no strings, no bools) is
:func:`nectar_async.types.require_finite`.
"""

from __future__ import annotations

from nectar_async.types import MoveReference, require_finite

__all__ = [
    "DEFAULT_MAX_ALTITUDE",
    "check_ceiling",
    "check_max_altitude",
    "check_move_height",
    "check_retries",
]

DEFAULT_MAX_ALTITUDE = 120.0
"""Default altitude ceiling (m above home / the takeoff point): 120 m (400 ft) is the
limit of most drone regulations (EU open category, US Part 107, ...). Change it with
``connect(url, max_altitude=...)`` or ``drone.MAX_ALTITUDE``."""


def check_max_altitude(value: float) -> float:
    """``connect(max_altitude=...)``: a positive number of metres."""
    v = require_finite("max_altitude", value)
    if v <= 0.0:
        raise ValueError(f"max_altitude must be > 0 m, got {v}")
    return v


def check_ceiling(operation: str, name: str, height: float, ceiling: float) -> float:
    """``height`` (m, above home or the takeoff point) or ``ValueError`` when it is above
    ``ceiling``."""
    if height > ceiling:
        raise ValueError(
            f"{operation}: {name} would take the vehicle to {height:g} m, above the altitude "
            f"ceiling of {ceiling:g} m; raise it with connect(url, max_altitude=...) if the "
            "flight is allowed there"
        )
    return height


def check_move_height(
    z: float | None, reference: MoveReference, current_height: float | None, ceiling: float
) -> None:
    """The ceiling rule of ``move_to``: a TAKEOFF ``z`` is the target height itself; a
    BODY ``z`` is added to the current height above home (``current_height``; when it is
    unknown, ``z`` alone is checked)."""
    if z is None:
        return
    if reference is MoveReference.BODY and current_height is not None:
        check_ceiling("move_to", f"z={z:g} (BODY, from {current_height:.1f} m)",
                      current_height + z, ceiling)  # fmt: skip
    else:
        check_ceiling("move_to", f"z={z:g}", z, ceiling)


def check_retries(name: str, value: int) -> int:
    """A count of retries: an ``int`` (not a bool) >= 0."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return value
