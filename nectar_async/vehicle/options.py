"""The drone's options, written once: :class:`DroneOptions`.

``connect(url, ...)``, ``connect_all(url, ...)`` and ``VehicleDrone(transport, ...)`` take
the same options; each builds one frozen :class:`DroneOptions`, so a wrong name or type
is caught by the type checker (and at run time by the dataclass) wherever it is given.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

from nectar_async.clock import Clock, system_clock
from nectar_async.control.pid import PositionPIDConfig
from nectar_async.types import Firmware, PoseSource
from nectar_async.vehicle.setpoint_config import SetpointConfig

__all__ = [
    "EXIT_ACTIONS",
    "DroneOptions",
    "ExitAction",
    "PidAxes",
    "PidSource",
    "SetpointSource",
    "exit_action",
]

logger = logging.getLogger(__name__)

ExitAction = Literal["land", "hold", "rtl"]
"""What ``connect(url, on_exit=...)`` does with an armed vehicle when the block is left
(docs/behaviour.md#on-exit)."""
EXIT_ACTIONS: tuple[str, ...] = ("land", "hold", "rtl")


class PidAxes(Protocol):
    """Any object with one PID-like configuration per axis (``kp``, ``ki``, ... on each)."""

    @property
    def x(self) -> object: ...

    @property
    def y(self) -> object: ...

    @property
    def z(self) -> object: ...

    @property
    def yaw(self) -> object: ...


PidSource = str | Path | Mapping[str, Any] | PositionPIDConfig | PidAxes
"""A PID configuration: a YAML path, a dict merged over the preset, a
:class:`PositionPIDConfig` or an object with ``x``/``y``/``z``/``yaw`` attributes."""

SetpointSource = SetpointConfig | Mapping[str, Any] | str | Path
"""Setpoint limits: a :class:`SetpointConfig`, a dict or a YAML path."""


def exit_action(value: object) -> ExitAction | None:
    """``on_exit`` checked: None, "land", "hold" or "rtl" (ValueError otherwise)."""
    if value is None:
        return None
    if not isinstance(value, str) or value.lower() not in EXIT_ACTIONS:
        raise ValueError(f"on_exit must be None, 'land', 'hold' or 'rtl', got {value!r}")
    action: ExitAction = value.lower()  # type: ignore[assignment]
    return action


@dataclass(frozen=True, slots=True, kw_only=True)
class DroneOptions:
    """How one drone flies (the options of :func:`~nectar_async.connect`)."""

    is_indoor: bool = False
    """Vision pose source and the indoor PID preset."""
    pose_source: PoseSource | None = None
    """The pose moves navigate on; None: VISION indoors, GPS outdoors."""
    pid_config_file: str | Path | None = None
    """A YAML file replacing the PID preset."""
    pid_config: PidSource | None = None
    """Merged over the preset (or ``pid_config_file``)."""
    simulator: bool = False
    """Pick the ``position_sim_*`` PID presets."""
    setpoint_config: SetpointSource | None = None
    """FCU speed limits to apply when the drone starts."""
    clock: Clock = system_clock
    """The time base of every wait and loop."""
    sequencer_constants: Mapping[str, float] | None = None
    """Sequencer constants overridden for this drone (docs/behaviour.md#sequencer-constants)."""
    on_exit: ExitAction | None = None
    """What leaving the drone's context does with an armed vehicle."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "on_exit", exit_action(self.on_exit))

    @property
    def resolved_pose_source(self) -> PoseSource:
        """The pose source, defaulted from ``is_indoor``."""
        if self.pose_source is not None:
            return self.pose_source
        return PoseSource.VISION if self.is_indoor else PoseSource.GPS

    def pid_config_for(self, firmware: Firmware) -> PositionPIDConfig:
        """The PID configuration: the file or the firmware's preset, ``pid_config`` merged."""
        if self.pid_config_file is not None:
            base = PositionPIDConfig.from_yaml(self.pid_config_file)
        else:
            sim = "sim_" if self.simulator else ""
            name = f"position_{sim}{'indoor' if self.is_indoor else 'outdoor'}"
            base = PositionPIDConfig.from_preset(firmware.value, name)
            logger.debug("PID preset %s/%s", firmware.value, name)
        if self.pid_config is not None:
            base = base.updated(self.pid_config)
        return base

    def loaded_setpoint_config(self) -> SetpointConfig | None:
        """``setpoint_config`` as a :class:`SetpointConfig` (read from its file), or None."""
        return setpoint_config_of(self.setpoint_config)


def setpoint_config_of(src: SetpointSource | None) -> SetpointConfig | None:
    """A setpoint configuration from any of its sources (None stays None)."""
    if src is None or isinstance(src, SetpointConfig):
        return src
    if isinstance(src, str | Path):
        return SetpointConfig.from_yaml(src)
    return SetpointConfig.from_dict(src)
