"""PID controllers of the SDK's velocity navigation (docs/behaviour.md#pid-defaults).

A :class:`PID` turns a position (or yaw) error into a velocity command:

* the output is clamped to ``[output_min, output_max]``;
* integral anti-windup: the integral *contribution* (``ki * integral(e dt)``,
  in output units) is clamped to ``[integral_min, integral_max]`` (default:
  the output range), and with ``conditional_integration`` the integral does
  not grow while the output is saturated in the direction of the error;
* the derivative tolerates irregular ``dt``: a step whose ``dt`` is shorter
  than ``min_dt`` (or zero/negative, e.g. two updates with the same
  timestamp) neither integrates nor differentiates, a step longer than
  ``max_dt`` (a gap) integrates at most ``max_dt`` and restarts the
  derivative instead of differentiating across the gap; an optional
  first-order low-pass (``derivative_filter_tau`` seconds) smooths it;
* the derivative acts on the error (default) or, with
  ``derivative_on="measurement"`` and a measurement given, on minus the
  measurement's rate (no derivative kick when the target jumps);
* :meth:`PID.reset` forgets the integral and the derivative history.

Configuration lives in frozen dataclasses: :class:`PIDConfig` (one axis) and
:class:`PositionPIDConfig` (x, y, z, yaw). Both load from a YAML path, a dict
(partial dicts merge into the existing values: ``cfg.updated({"x": {"kp":
0.8}})``) or an object; an unknown key, a wrong type or an inverted clamp
raises :class:`~nectar_async.errors.ConfigError` naming the key and the file.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from math import isfinite
from pathlib import Path
from typing import Any, Literal, Self, cast

from nectar_async.clock import Clock, system_clock
from nectar_async.config_files import (
    config_number,
    preset_path,
    read_yaml_mapping,
    write_yaml_mapping,
)
from nectar_async.errors import ConfigError

__all__ = ["PID", "AxisName", "DerivativeMode", "PIDConfig", "PositionPIDConfig"]

_log = logging.getLogger(__name__)

DerivativeMode = Literal["error", "measurement"]
AxisName = Literal["x", "y", "z", "yaw"]
AXES: tuple[AxisName, ...] = ("x", "y", "z", "yaw")

_FLOAT_FIELDS = (
    "kp",
    "ki",
    "kd",
    "output_min",
    "output_max",
    "derivative_filter_tau",
    "min_dt",
    "max_dt",
)
_OPTIONAL_FLOAT_FIELDS = ("integral_min", "integral_max")
_BOOL_FIELDS = ("conditional_integration",)
_DERIVATIVE_MODES = ("error", "measurement")


def _where(source: str, key: str) -> str:
    return f"{source}: {key}" if source else key


@dataclass(frozen=True, slots=True)
class PIDConfig:
    """Gains and limits of one PID axis.

    Units: the output is a velocity (m/s, or rad/s for yaw); ``kp`` is
    1/s, ``ki`` 1/s², ``kd`` dimensionless. ``integral_min``/``integral_max``
    bound the integral contribution in output units (None: the output range).
    ``integral_limit`` in a dict or YAML file is a shortcut for a symmetric
    ``integral_min = -limit, integral_max = +limit``.
    """

    kp: float = 1.0
    ki: float = 0.0
    kd: float = 0.0
    output_min: float = -1.0
    output_max: float = 1.0
    integral_min: float | None = None
    integral_max: float | None = None
    conditional_integration: bool = True
    derivative_on: DerivativeMode = "error"
    derivative_filter_tau: float = 0.0
    """Time constant (s) of the derivative's first-order low-pass; 0 disables it."""
    min_dt: float = 1e-4
    """Steps shorter than this (s) skip integration and differentiation."""
    max_dt: float = 0.5
    """Steps longer than this (s) are a gap: integrate at most max_dt, restart the derivative."""

    def __post_init__(self) -> None:
        self._validate("")

    # ------------------------------------------------------------------ validation

    def _validate(self, source: str, prefix: str = "") -> None:
        for name in _FLOAT_FIELDS:
            object.__setattr__(
                self, name, config_number(getattr(self, name), prefix + name, source)
            )
        for name in _OPTIONAL_FLOAT_FIELDS:
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, config_number(v, prefix + name, source))
        for name in _BOOL_FIELDS:
            if not isinstance(getattr(self, name), bool):
                v = getattr(self, name)
                raise ConfigError(
                    f"{_where(source, prefix + name)}: expected true/false, got {v!r}"
                )
        if self.derivative_on not in _DERIVATIVE_MODES:
            raise ConfigError(
                f"{_where(source, prefix + 'derivative_on')}: expected one of "
                f"{', '.join(_DERIVATIVE_MODES)}, got {self.derivative_on!r}"
            )
        for name in ("kp", "ki", "kd", "derivative_filter_tau"):
            if getattr(self, name) < 0.0:
                raise ConfigError(
                    f"{_where(source, prefix + name)}: must be >= 0, got {getattr(self, name)}"
                )
        if self.output_min > self.output_max:
            raise ConfigError(
                f"{_where(source, prefix + 'output_min')}: inverted clamp, output_min "
                f"({self.output_min}) > output_max ({self.output_max})"
            )
        if (
            self.integral_min is not None
            and self.integral_max is not None
            and self.integral_min > self.integral_max
        ):
            raise ConfigError(
                f"{_where(source, prefix + 'integral_min')}: inverted clamp, integral_min "
                f"({self.integral_min}) > integral_max ({self.integral_max})"
            )
        if self.min_dt <= 0.0:
            raise ConfigError(f"{_where(source, prefix + 'min_dt')}: must be > 0")
        if self.max_dt < self.min_dt:
            raise ConfigError(
                f"{_where(source, prefix + 'max_dt')}: inverted bounds, max_dt "
                f"({self.max_dt}) < min_dt ({self.min_dt})"
            )

    # ------------------------------------------------------------------ derived

    @property
    def integral_bounds(self) -> tuple[float, float]:
        """The effective (min, max) of the integral contribution."""
        lo = self.output_min if self.integral_min is None else self.integral_min
        hi = self.output_max if self.integral_max is None else self.integral_max
        return lo, hi

    # ------------------------------------------------------------------ I/O

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (YAML-ready) of every field."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        *,
        source: str = "",
        base: PIDConfig | None = None,
        prefix: str = "",
    ) -> PIDConfig:
        """Build from a (possibly partial) mapping merged over ``base`` (default: defaults).

        ``source`` (a file name) and ``prefix`` (e.g. ``"x."``) only decorate
        error messages.
        """
        if not isinstance(data, Mapping):
            raise ConfigError(
                f"{_where(source, prefix.rstrip('.') or '<root>')}: expected a mapping of PID "
                f"settings, got {type(data).__name__}"
            )
        merged = (base or cls()).to_dict()
        known = set(merged)
        for key, value in data.items():
            if not isinstance(key, str):
                raise ConfigError(f"{_where(source, prefix + repr(key))}: keys must be strings")
            if key == "integral_limit":
                if value is None:
                    merged["integral_min"] = merged["integral_max"] = None
                    continue
                lim = config_number(value, prefix + key, source)
                if lim < 0.0:
                    raise ConfigError(f"{_where(source, prefix + key)}: must be >= 0, got {lim}")
                merged["integral_min"], merged["integral_max"] = -lim, lim
                continue
            if key not in known:
                raise ConfigError(
                    f"{_where(source, prefix + key)}: unknown PID setting; known settings: "
                    f"{', '.join(sorted([*known, 'integral_limit']))}"
                )
            merged[key] = value
        if "integral_limit" in data and ("integral_min" in data or "integral_max" in data):
            raise ConfigError(
                f"{_where(source, prefix + 'integral_limit')}: give either integral_limit or "
                "integral_min/integral_max, not both"
            )
        obj = object.__new__(cls)
        for k, v in merged.items():
            object.__setattr__(obj, k, v)
        obj._validate(source, prefix)
        return obj

    @classmethod
    def from_yaml(cls, path: str | Path, *, base: PIDConfig | None = None) -> PIDConfig:
        """Load one axis from a YAML file (a mapping of settings)."""
        data = read_yaml_mapping(path)
        return cls.from_dict(data, source=str(path), base=base)

    @classmethod
    def from_object(cls, obj: object, *, source: str = "", prefix: str = "") -> PIDConfig:
        """Build from any object with the PID attributes (kp, ki, ...); missing ones default."""
        if isinstance(obj, PIDConfig):
            return obj
        names = [f.name for f in dataclasses.fields(cls)] + ["integral_limit"]
        data = {n: getattr(obj, n) for n in names if hasattr(obj, n)}
        if not data:
            raise ConfigError(
                f"{_where(source, prefix.rstrip('.') or '<root>')}: {type(obj).__name__} has "
                "none of the PID attributes (kp, ki, kd, output_min, ...)"
            )
        return cls.from_dict(data, source=source, prefix=prefix)

    def updated(self, changes: Mapping[str, Any] | PIDConfig, *, source: str = "") -> PIDConfig:
        """A copy with ``changes`` merged in (a PIDConfig replaces it whole)."""
        if isinstance(changes, PIDConfig):
            return changes
        return PIDConfig.from_dict(changes, source=source, base=self)


def _default_axis(axis: AxisName) -> PIDConfig:
    if axis == "yaw":
        return PIDConfig(kp=1.5, ki=0.0, kd=0.0, output_min=-1.0, output_max=1.0)
    if axis == "z":
        return PIDConfig(kp=1.0, ki=0.0, kd=0.0, output_min=-0.5, output_max=0.5)
    return PIDConfig(kp=1.0, ki=0.0, kd=0.0, output_min=-1.0, output_max=1.0)


PIDSource = str | Path | Mapping[str, Any] | object


@dataclass(frozen=True, slots=True)
class PositionPIDConfig:
    """One :class:`PIDConfig` per axis: x, y (horizontal, m/s), z (m/s), yaw (rad/s)."""

    x: PIDConfig = field(default_factory=lambda: _default_axis("x"))
    y: PIDConfig = field(default_factory=lambda: _default_axis("y"))
    z: PIDConfig = field(default_factory=lambda: _default_axis("z"))
    yaw: PIDConfig = field(default_factory=lambda: _default_axis("yaw"))

    def __post_init__(self) -> None:
        for axis in AXES:
            if not isinstance(getattr(self, axis), PIDConfig):
                raise ConfigError(
                    f"{axis}: expected a PIDConfig, got {type(getattr(self, axis)).__name__}"
                )

    def axis(self, name: AxisName) -> PIDConfig:
        """The configuration of one axis by name."""
        if name not in AXES:
            raise ValueError(f"unknown axis {name!r}; expected one of {', '.join(AXES)}")
        return cast(PIDConfig, getattr(self, name))

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {axis: self.axis(axis).to_dict() for axis in AXES}

    def to_yaml(self, path: str | Path | None = None) -> str:
        """YAML text of the whole configuration; written to ``path`` when given."""
        return write_yaml_mapping(self.to_dict(), path)

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        *,
        source: str = "",
        base: PositionPIDConfig | None = None,
    ) -> PositionPIDConfig:
        """Build from a mapping ``{axis: {setting: value}}`` merged over ``base``.

        Axes (and settings) absent from ``data`` keep the value of ``base``
        (default: the built-in defaults). An axis may also be given as a
        :class:`PIDConfig` (replaces that axis).
        """
        if not isinstance(data, Mapping):
            raise ConfigError(
                f"{_where(source, '<root>')}: expected a mapping of axes (x, y, z, yaw), "
                f"got {type(data).__name__}"
            )
        start = base or cls()
        axes = {axis: start.axis(axis) for axis in AXES}
        for key, value in data.items():
            if key not in AXES:
                raise ConfigError(
                    f"{_where(source, str(key))}: unknown axis; expected one of {', '.join(AXES)}"
                )
            axis: AxisName = key
            if isinstance(value, PIDConfig):
                axes[axis] = value
            elif isinstance(value, Mapping):
                axes[axis] = PIDConfig.from_dict(
                    value, source=source, base=axes[axis], prefix=f"{axis}."
                )
            else:
                raise ConfigError(
                    f"{_where(source, axis)}: expected a mapping of PID settings, got "
                    f"{type(value).__name__} {value!r}"
                )
        return cls(**axes)

    @classmethod
    def from_yaml(
        cls, path: str | Path, *, base: PositionPIDConfig | None = None
    ) -> PositionPIDConfig:
        """Load from a YAML file ``{x: {...}, y: {...}, z: {...}, yaw: {...}}``."""
        data = read_yaml_mapping(path)
        return cls.from_dict(data, source=str(path), base=base)

    @classmethod
    def from_object(cls, obj: object, *, source: str = "") -> PositionPIDConfig:
        """Build from any object with ``x``/``y``/``z``/``yaw`` attributes (PID-like)."""
        if isinstance(obj, PositionPIDConfig):
            return obj
        present = [a for a in AXES if hasattr(obj, a)]
        if not present:
            raise ConfigError(
                f"{_where(source, '<root>')}: cannot use {type(obj).__name__} as a PID "
                "configuration: expected a YAML path, a dict, a PositionPIDConfig or an "
                "object with x/y/z/yaw attributes"
            )
        default = cls()
        axes = {
            a: (
                PIDConfig.from_object(getattr(obj, a), source=source, prefix=f"{a}.")
                if a in present
                else default.axis(a)
            )
            for a in AXES
        }
        return cls(**axes)

    @classmethod
    def from_preset(cls, firmware: object, name: str) -> PositionPIDConfig:
        """Load a shipped preset, e.g. ``("px4", "position_sim_outdoor")``."""
        return PositionPIDConfig.from_yaml(preset_path(firmware, name))

    @classmethod
    def load(cls, source: PIDSource, *, base: PositionPIDConfig | None = None) -> Self:
        """Resolve a path, a dict (merged over ``base``) or an object into a config."""
        return cast(Self, (base or cls()).updated(source))

    def updated(self, changes: PIDSource) -> PositionPIDConfig:
        """A copy with ``changes`` applied.

        * ``str``/``Path``: a YAML file, merged over this configuration;
        * a mapping: merged axis by axis, setting by setting;
        * a :class:`PositionPIDConfig`: replaces this one;
        * any other object with x/y/z/yaw attributes: converted and replaces.
        """
        if isinstance(changes, str | Path):
            return PositionPIDConfig.from_yaml(changes, base=self)
        if isinstance(changes, Mapping):
            return PositionPIDConfig.from_dict(changes, base=self)
        return PositionPIDConfig.from_object(changes)


class PID:
    """One PID loop: ``update(error, dt)`` -> clamped output.

    Not thread-safe; one instance per axis per navigation.
    """

    __slots__ = (
        "_bounds",
        "_clock",
        "_config",
        "_d_filtered",
        "_integral",
        "_last_d",
        "_last_error",
        "_last_i",
        "_last_measurement",
        "_last_now",
        "_last_output",
        "_last_p",
        "name",
    )

    def __init__(
        self, config: PIDConfig | None = None, *, name: str = "", clock: Clock = system_clock
    ) -> None:
        self._clock = clock
        self.name = name
        self._config = config or PIDConfig()
        self._bounds = self._config.integral_bounds
        self._integral = 0.0
        self._last_error: float | None = None
        self._last_measurement: float | None = None
        self._last_now: float | None = None
        self._d_filtered: float | None = None
        self._last_p = 0.0
        self._last_i = 0.0
        self._last_d = 0.0
        self._last_output = 0.0

    def __repr__(self) -> str:
        return (
            f"PID({self.name!r}, kp={self._config.kp}, ki={self._config.ki}, "
            f"kd={self._config.kd}, integral={self._integral:.4g})"
        )

    # ------------------------------------------------------------------ config / state

    @property
    def config(self) -> PIDConfig:
        return self._config

    @config.setter
    def config(self, config: PIDConfig) -> None:
        """Swap gains live; the integral is re-clamped to the new limits."""
        self._config = config
        self._bounds = lo, hi = config.integral_bounds
        self._integral = min(hi, max(lo, self._integral))

    @property
    def integral(self) -> float:
        """The integral contribution (output units)."""
        return self._integral

    @property
    def terms(self) -> tuple[float, float, float]:
        """(P, I, D) contributions of the last update."""
        return self._last_p, self._last_i, self._last_d

    @property
    def output(self) -> float:
        """The last (clamped) output."""
        return self._last_output

    def reset(self) -> None:
        """Forget the integral, the derivative history and the last timestamp."""
        self._integral = 0.0
        self._last_error = None
        self._last_measurement = None
        self._last_now = None
        self._d_filtered = None
        self._last_p = self._last_i = self._last_d = 0.0
        self._last_output = 0.0

    # ------------------------------------------------------------------ update

    def update(
        self,
        error: float,
        dt: float | None = None,
        *,
        now: float | None = None,
        measurement: float | None = None,
    ) -> float:
        """One step: returns the clamped output for ``error`` (target - current).

        ``dt`` (s) is the time since the previous update; when omitted it is
        derived from ``now`` (monotonic seconds; the PID's clock when both are
        omitted). The first update has no previous time, so it is
        proportional only. ``measurement`` is used by
        ``derivative_on="measurement"``.
        """
        cfg = self._config
        if isinstance(error, bool) or not isfinite(error):
            raise ValueError(f"PID {self.name or ''} error must be a finite number, got {error!r}")
        if measurement is not None and not isfinite(measurement):
            raise ValueError(f"PID {self.name or ''} measurement must be finite, got {measurement}")
        last_now = self._last_now
        if dt is None:
            t = self._clock.monotonic() if now is None else float(now)
            if not isfinite(t):
                raise ValueError(f"PID {self.name or ''} now must be finite, got {now!r}")
            step = None if last_now is None else t - last_now
            self._last_now = t
        else:
            if not isfinite(dt):
                raise ValueError(f"PID {self.name or ''} dt must be finite, got {dt!r}")
            step = float(dt)
            if now is not None:
                self._last_now = float(now)

        p = cfg.kp * error

        # ---------------------------------------------------------------- derivative
        d_filtered = self._d_filtered
        d = 0.0 if d_filtered is None else d_filtered
        usable = step is not None and step >= cfg.min_dt
        if usable:
            assert step is not None
            if step > cfg.max_dt:
                # A gap: do not differentiate across it, restart the history.
                _log.debug("PID %s: dt %.3f s > max_dt, derivative restarted", self.name, step)
                self._d_filtered = None
                d = 0.0
            else:
                raw: float | None = None
                if cfg.derivative_on == "measurement" and measurement is not None:
                    last_m = self._last_measurement
                    if last_m is not None:
                        raw = -(measurement - last_m) / step
                elif self._last_error is not None:
                    raw = (error - self._last_error) / step
                if raw is not None:
                    tau = cfg.derivative_filter_tau
                    if d_filtered is None or tau <= 0.0:
                        d_filtered = raw
                    else:
                        d_filtered += step / (tau + step) * (raw - d_filtered)
                    self._d_filtered = d = d_filtered
        if usable or step is None:
            self._last_error = error
            self._last_measurement = measurement
        d_term = cfg.kd * d

        # ---------------------------------------------------------------- integral
        ki = cfg.ki
        integral = self._integral
        if ki > 0.0:
            if usable:
                assert step is not None
                h = step if step < cfg.max_dt else cfg.max_dt
                candidate = integral + ki * error * h
                if cfg.conditional_integration:
                    unsat = p + integral + d_term
                    pushing_up = unsat >= cfg.output_max and error > 0.0
                    pushing_down = unsat <= cfg.output_min and error < 0.0
                    if not (pushing_up or pushing_down):
                        integral = candidate
                else:
                    integral = candidate
                lo, hi = self._bounds
                integral = self._integral = min(hi, max(lo, integral))
        elif ki == 0.0:
            integral = self._integral = 0.0

        out = p + integral + d_term
        out_max, out_min = cfg.output_max, cfg.output_min
        out = out_max if out > out_max else (out_min if out < out_min else out)
        self._last_p, self._last_i, self._last_d = p, integral, d_term
        self._last_output = out
        return out
