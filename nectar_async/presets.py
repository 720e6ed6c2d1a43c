"""The shipped configuration presets as typed objects.

The files and the YAML reader are in :mod:`nectar_async.config_files` (re-exported here);
this module turns a preset into a :class:`PositionPIDConfig` or a :class:`SetpointConfig`.
"""

from __future__ import annotations

from nectar_async.config_files import (
    FIRMWARES,
    PID_PRESETS,
    SETPOINT_PRESET,
    config_number,
    firmware_name,
    list_presets,
    preset_path,
    presets_dir,
    read_yaml_mapping,
    write_yaml_mapping,
)
from nectar_async.control.pid import PositionPIDConfig
from nectar_async.vehicle.setpoint_config import SetpointConfig

__all__ = [
    "FIRMWARES",
    "PID_PRESETS",
    "SETPOINT_PRESET",
    "config_number",
    "firmware_name",
    "list_presets",
    "load_pid_preset",
    "load_preset",
    "load_setpoint_preset",
    "preset_path",
    "presets_dir",
    "read_yaml_mapping",
    "write_yaml_mapping",
]


def load_pid_preset(firmware: object, name: str) -> PositionPIDConfig:
    """Load a PID preset, e.g. ``load_pid_preset("px4", "position_sim_outdoor")``."""
    return PositionPIDConfig.from_yaml(preset_path(firmware, name))


def load_setpoint_preset(firmware: object, name: str = SETPOINT_PRESET) -> SetpointConfig:
    """Load the firmware's setpoint-limits preset as a :class:`SetpointConfig`."""
    return SetpointConfig.from_yaml(preset_path(firmware, name))


def load_preset(firmware: object, name: str) -> PositionPIDConfig | SetpointConfig:
    """Load any preset by name: ``setpoint_limits*`` -> SetpointConfig, else PositionPIDConfig."""
    stem = name[:-5] if name.endswith(".yaml") else name
    if stem.startswith(SETPOINT_PRESET):
        return load_setpoint_preset(firmware, stem)
    return load_pid_preset(firmware, stem)
