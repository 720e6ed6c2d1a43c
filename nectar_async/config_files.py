"""Configuration files: where the shipped presets live, and the YAML reader every config
file goes through (the typed loaders are in :mod:`nectar_async.presets`).

Presets live in the repository's ``presets/<firmware>/<name>.yaml``; the wheel
ships them as ``nectar_async/preset_files/`` (pyproject force-include; not
``presets/``, which would share its name with this module). The resolver
tries the installed package data first
(``importlib.resources.files("nectar_async") / "preset_files"``) and falls back to
the ``presets/`` directory at the repository root next to the package (an
editable install, or running from a checkout).

Names: ``position_indoor``, ``position_outdoor``, ``position_sim_indoor``,
``position_sim_outdoor`` (PID gains, :class:`PositionPIDConfig`) and
``setpoint_limits`` (:class:`SetpointConfig`), per firmware ``ardupilot`` /
``px4``.
"""

from __future__ import annotations

import importlib.resources
import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from nectar_async.errors import ConfigError

__all__ = [
    "FIRMWARES",
    "PID_PRESETS",
    "SETPOINT_PRESET",
    "config_number",
    "firmware_name",
    "list_presets",
    "preset_path",
    "presets_dir",
    "read_yaml_mapping",
    "write_yaml_mapping",
]

_log = logging.getLogger(__name__)

FIRMWARES = ("ardupilot", "px4")
PID_PRESETS = (
    "position_indoor",
    "position_outdoor",
    "position_sim_indoor",
    "position_sim_outdoor",
)
SETPOINT_PRESET = "setpoint_limits"

_ALIASES = {"ardupilot": "ardupilot", "apm": "ardupilot", "arducopter": "ardupilot", "px4": "px4"}


def read_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping.

    Missing file, unreadable file, invalid YAML or a non-mapping top level
    raise :class:`ConfigError` naming the file. An empty file is an empty
    mapping.
    """
    import yaml

    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: configuration file not found") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read configuration file: {exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{p}: invalid YAML{where}: {problem}") from exc
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{p}: expected a mapping at the top level, got {type(data).__name__}")
    return dict(data)


def write_yaml_mapping(data: Mapping[str, Any], path: str | Path | None = None) -> str:
    """YAML text of ``data`` (keys in their order); also written to ``path`` when given."""
    import yaml

    text = yaml.safe_dump(dict(data), sort_keys=False)
    if path is not None:
        Path(path).write_text(text, encoding="utf-8")
    return text


def config_number(value: object, key: str, source: str = "") -> float:
    """``value`` as a finite float, or :class:`ConfigError` naming ``source: key``.

    ``bool`` is refused although it is an ``int``: ``True`` as a gain or a limit is
    almost certainly a typo.
    """
    where = f"{source}: {key}" if source else key
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{where}: must be a finite number, got {value!r}")
    return v


def firmware_name(firmware: object) -> str:
    """Normalise a firmware given as ``Firmware`` enum or string to ``ardupilot``/``px4``."""
    raw = getattr(firmware, "value", firmware)
    if not isinstance(raw, str):
        raise ValueError(f"firmware must be 'ardupilot' or 'px4', got {firmware!r}")
    name = _ALIASES.get(raw.strip().lower())
    if name is None:
        raise ValueError(f"unknown firmware {firmware!r}; expected one of {', '.join(FIRMWARES)}")
    return name


PACKAGE_DATA_DIR = "preset_files"
"""Where the wheel puts the preset YAML files, inside the ``nectar_async`` package."""


def _candidate_dirs() -> list[Path]:
    dirs: list[Path] = []
    try:
        res = importlib.resources.files("nectar_async") / PACKAGE_DATA_DIR
        if res.is_dir():
            dirs.append(Path(str(res)))
    except (ModuleNotFoundError, TypeError, NotImplementedError):  # pragma: no cover
        pass
    repo = Path(__file__).resolve().parent.parent / "presets"
    if repo.is_dir() and repo not in dirs:
        dirs.append(repo)
    return dirs


def presets_dir() -> Path:
    """The directory holding ``<firmware>/<name>.yaml``; ConfigError if none exists."""
    for d in _candidate_dirs():
        if any((d / fw).is_dir() for fw in FIRMWARES):
            return d
    raise ConfigError(
        "no presets directory found: neither the installed package data "
        "(nectar_async/presets) nor the repository's presets/ exists; reinstall nectar-async"
    )


def preset_path(firmware: object, name: str) -> Path:
    """Path of a shipped preset file; ConfigError naming the alternatives if unknown."""
    fw = firmware_name(firmware)
    stem = name[:-5] if name.endswith(".yaml") else name
    path = presets_dir() / fw / f"{stem}.yaml"
    if not path.is_file():
        raise ConfigError(
            f"{path}: no preset {stem!r} for {fw}; available: {', '.join(list_presets(fw))}"
        )
    return path


def list_presets(firmware: object) -> list[str]:
    """Names of the presets shipped for a firmware."""
    fw = firmware_name(firmware)
    d = presets_dir() / fw
    return sorted(p.stem for p in d.glob("*.yaml")) if d.is_dir() else []
