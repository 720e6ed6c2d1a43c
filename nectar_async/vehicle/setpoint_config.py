"""Limits the FCU applies to position setpoints, in SI units (docs/behaviour.md#setpoint-limits).

:class:`SetpointConfig` holds horizontal/climb/descent speed (m/s),
horizontal/vertical acceleration (m/s²), jerk (m/s³) and the waypoint
acceptance radius (m). It reads and writes YAML/dicts, clamps values outside
sane ranges (with a logged warning) and converts itself to the parameters of
each firmware with :meth:`SetpointConfig.to_fcu_params`:

* ArduPilot Copter 4.7+ (SI names, ArduPilot PR 32147): ``WP_SPD``,
  ``WP_SPD_UP``, ``WP_SPD_DN``, ``WP_ACC``, ``WP_ACC_Z``, ``WP_JERK``,
  ``WP_RADIUS_M``; older firmware (and the 4.7-dev SITL recorded for this
  project) has the legacy cm-based names ``WPNAV_SPEED``, ``WPNAV_SPEED_UP``,
  ``WPNAV_SPEED_DN``, ``WPNAV_ACCEL``, ``WPNAV_ACCEL_Z``, ``WPNAV_RADIUS``
  (values × 100) and ``WPNAV_JERK`` (m/s³ already).
* PX4: ``MPC_XY_CRUISE``, ``MPC_Z_VEL_MAX_UP``/``MPC_Z_V_AUTO_UP``,
  ``MPC_Z_VEL_MAX_DN``/``MPC_Z_V_AUTO_DN``, ``MPC_ACC_HOR``,
  ``MPC_ACC_UP_MAX``/``MPC_ACC_DOWN_MAX``, ``MPC_JERK_AUTO``, ``NAV_ACC_RAD``
  (all SI). ``MPC_XY_CRUISE`` is bounded on the vehicle by
  ``MPC_XY_VEL_MAX`` (default 12 m/s), which is left untouched.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

from nectar_async.config_files import (
    SETPOINT_PRESET,
    config_number,
    firmware_name,
    preset_path,
    read_yaml_mapping,
    write_yaml_mapping,
)
from nectar_async.errors import ConfigError

__all__ = [
    "ARDUPILOT_LEGACY_PARAMS",
    "ARDUPILOT_SI_PARAMS",
    "PX4_PARAMS",
    "SANE_RANGES",
    "SetpointConfig",
]

_log = logging.getLogger(__name__)

SANE_RANGES: dict[str, tuple[float, float]] = {
    "horizontal_speed": (0.1, 20.0),
    "climb_speed": (0.1, 10.0),
    "descent_speed": (0.1, 5.0),
    "horizontal_accel": (0.5, 10.0),
    "vertical_accel": (0.5, 5.0),
    "jerk": (0.5, 20.0),
    "waypoint_radius": (0.05, 10.0),
}
"""Inclusive (min, max) per field; values outside are clamped with a warning."""

ARDUPILOT_SI_PARAMS: dict[str, str] = {
    "horizontal_speed": "WP_SPD",
    "climb_speed": "WP_SPD_UP",
    "descent_speed": "WP_SPD_DN",
    "horizontal_accel": "WP_ACC",
    "vertical_accel": "WP_ACC_Z",
    "jerk": "WP_JERK",
    "waypoint_radius": "WP_RADIUS_M",
}
"""ArduPilot 4.7+ names (SI units)."""

ARDUPILOT_LEGACY_PARAMS: dict[str, tuple[str, float]] = {
    "horizontal_speed": ("WPNAV_SPEED", 100.0),
    "climb_speed": ("WPNAV_SPEED_UP", 100.0),
    "descent_speed": ("WPNAV_SPEED_DN", 100.0),
    "horizontal_accel": ("WPNAV_ACCEL", 100.0),
    "vertical_accel": ("WPNAV_ACCEL_Z", 100.0),
    "jerk": ("WPNAV_JERK", 1.0),
    "waypoint_radius": ("WPNAV_RADIUS", 100.0),
}
"""ArduPilot before 4.7: name and scale from SI (cm/s, cm/s², cm; jerk already m/s³)."""

PX4_PARAMS: dict[str, tuple[str, ...]] = {
    "horizontal_speed": ("MPC_XY_CRUISE",),
    "climb_speed": ("MPC_Z_VEL_MAX_UP", "MPC_Z_V_AUTO_UP"),
    "descent_speed": ("MPC_Z_VEL_MAX_DN", "MPC_Z_V_AUTO_DN"),
    "horizontal_accel": ("MPC_ACC_HOR",),
    "vertical_accel": ("MPC_ACC_UP_MAX", "MPC_ACC_DOWN_MAX"),
    "jerk": ("MPC_JERK_AUTO",),
    "waypoint_radius": ("NAV_ACC_RAD",),
}
"""PX4 names (SI units); one limit may map to several parameters."""

_PX4_XY_VEL_MAX_DEFAULT = 12.0


@dataclass(frozen=True, slots=True)
class SetpointConfig:
    """SI limits of the FCU's position-setpoint controller.

    Construction validates: a non-number or non-finite value raises
    :class:`ConfigError`; a value outside :data:`SANE_RANGES` is clamped into
    it and a warning is logged.
    """

    horizontal_speed: float = 2.0
    """m/s, horizontal cruise speed towards a position setpoint."""
    climb_speed: float = 1.0
    """m/s, climb speed."""
    descent_speed: float = 0.7
    """m/s, descent speed (positive)."""
    horizontal_accel: float = 1.0
    """m/s², horizontal acceleration."""
    vertical_accel: float = 1.0
    """m/s², vertical acceleration."""
    jerk: float = 1.0
    """m/s³, jerk limit of the trajectory."""
    waypoint_radius: float = 0.5
    """m, acceptance radius of a waypoint."""

    def __post_init__(self) -> None:
        self._normalise("")

    def _normalise(self, source: str) -> None:
        for name, (lo, hi) in SANE_RANGES.items():
            v = config_number(getattr(self, name), name, source)
            if v < lo or v > hi:
                c = min(hi, max(lo, v))
                _log.warning(
                    "%s%s=%g outside the sane range [%g, %g]; clamped to %g",
                    f"{source}: " if source else "",
                    name,
                    v,
                    lo,
                    hi,
                    c,
                )
                v = c
            object.__setattr__(self, name, v)

    # ------------------------------------------------------------------ I/O

    def to_dict(self) -> dict[str, float]:
        """Field name -> value (SI)."""
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], *, source: str = "", base: SetpointConfig | None = None
    ) -> Self:
        """Build from a (possibly partial) mapping merged over ``base`` (default: defaults)."""
        if not isinstance(data, Mapping):
            raise ConfigError(
                f"{source or '<root>'}: expected a mapping of setpoint limits, "
                f"got {type(data).__name__}"
            )
        merged: dict[str, Any] = (base or cls()).to_dict()
        for key, value in data.items():
            if key not in merged:
                where = f"{source}: {key}" if source else str(key)
                raise ConfigError(f"{where}: unknown setpoint limit; known: {', '.join(merged)}")
            merged[key] = config_number(value, str(key), source)
        obj = object.__new__(cls)
        for k, v in merged.items():
            object.__setattr__(obj, k, v)
        obj._normalise(source)
        return obj

    @classmethod
    def from_yaml(cls, path: str | Path, *, base: SetpointConfig | None = None) -> Self:
        """Load from a YAML mapping of field -> value (partial files merge over ``base``)."""
        return cls.from_dict(read_yaml_mapping(path), source=str(path), base=base)

    @classmethod
    def from_preset(cls, firmware: object) -> SetpointConfig:
        """The shipped ``setpoint_limits`` preset of a firmware."""
        return SetpointConfig.from_yaml(preset_path(firmware, SETPOINT_PRESET))

    def to_yaml(self, path: str | Path | None = None) -> str:
        """YAML text; also written to ``path`` when given."""
        return write_yaml_mapping(self.to_dict(), path)

    def updated(self, changes: Mapping[str, Any] | SetpointConfig | str | Path) -> SetpointConfig:
        """A copy with ``changes`` merged in (dict or YAML path; a SetpointConfig replaces)."""
        if isinstance(changes, SetpointConfig):
            return changes
        if isinstance(changes, str | Path):
            return SetpointConfig.from_yaml(changes, base=self)
        return SetpointConfig.from_dict(changes, base=self)

    # ------------------------------------------------------------------ FCU parameters

    def to_fcu_params(
        self, firmware: object, *, legacy_names: bool | None = None
    ) -> dict[str, float]:
        """Parameter name -> value for ``firmware`` (``Firmware`` enum or ``"ardupilot"/"px4"``).

        ArduPilot: ``legacy_names=False`` gives the 4.7+ SI names (WP_*),
        ``True`` the legacy cm-based WPNAV_* names (values × 100, jerk
        unscaled), ``None`` (default) both sets, so the caller can set the
        ones the vehicle reports and skip the others. PX4 ignores
        ``legacy_names``.
        """
        fw = firmware_name(firmware)
        values = self.to_dict()
        out: dict[str, float] = {}
        if fw == "px4":
            if self.horizontal_speed > _PX4_XY_VEL_MAX_DEFAULT:
                _log.warning(
                    "horizontal_speed %.1f m/s exceeds PX4's default MPC_XY_VEL_MAX (%.0f m/s); "
                    "MPC_XY_CRUISE is capped by it unless MPC_XY_VEL_MAX is raised",
                    self.horizontal_speed,
                    _PX4_XY_VEL_MAX_DEFAULT,
                )
            for key, names in PX4_PARAMS.items():
                for name in names:
                    out[name] = values[key]
            return out
        if legacy_names is not True:
            for key, name in ARDUPILOT_SI_PARAMS.items():
                out[name] = values[key]
        if legacy_names is not False:
            for key, (name, scale) in ARDUPILOT_LEGACY_PARAMS.items():
                out[name] = round(values[key] * scale, 6)
        return out
