"""Flight-mode codecs: mode names <-> HEARTBEAT custom_mode / DO_SET_MODE params.

A codec is the firmware knowledge a transport is injected with (so it stays firmware-neutral):
:class:`ArduCopterModes` (``custom_mode`` is the mode number, ``GUIDED`` = 4) and
:class:`Px4Modes` (``custom_mode = (main << 16) | (sub << 24)``, names ``MAIN`` or
``MAIN.SUB``). Both give DO_SET_MODE's ``(base_mode 1, custom main, custom sub)`` and decode
a heartbeat; lookups are case-insensitive, an unknown name a ``ValueError`` naming the valid.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from types import MappingProxyType

from nectar_async.types import Firmware

__all__ = [
    "ArduCopterModes",
    "ModeCodec",
    "Px4Modes",
    "codec_for_autopilot",
    "codec_for_firmware",
]

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12


class ModeCodec(ABC):
    """Mode names <-> custom_mode for one firmware family."""

    firmware: Firmware
    _by_name: Mapping[str, object]

    def names(self) -> tuple[str, ...]:
        """Every mode name this codec knows."""
        return tuple(self._by_name)

    def _lookup[T](self, table: Mapping[str, T], name: str) -> T:
        if not isinstance(name, str):
            raise self._unknown(name)
        try:
            return table[name.strip().upper()]
        except KeyError:
            raise self._unknown(name) from None

    @abstractmethod
    def custom_mode(self, name: str) -> int:
        """The HEARTBEAT custom_mode value of ``name`` (``ValueError`` if unknown)."""

    @abstractmethod
    def set_mode_params(self, name: str) -> tuple[float, float, float]:
        """DO_SET_MODE param1..3 for ``name``: (base_mode, custom main, custom sub)."""

    @abstractmethod
    def decode(self, custom_mode: int, base_mode: int = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) -> str:
        """Name of a heartbeat's mode (``"UNKNOWN(<n>)"`` for an unknown number)."""

    def normalize(self, name: str) -> str:
        """Canonical spelling of ``name`` (``ValueError`` if unknown)."""
        self.custom_mode(name)
        return name.strip().upper()

    def _unknown(self, name: object) -> ValueError:
        return ValueError(
            f"unknown {self.firmware.value} flight mode {name!r}; valid modes: "
            + ", ".join(self.names())
        )


_ARDUCOPTER: Mapping[str, int] = MappingProxyType(
    {
        "STABILIZE": 0,
        "ACRO": 1,
        "ALT_HOLD": 2,
        "AUTO": 3,
        "GUIDED": 4,
        "LOITER": 5,
        "RTL": 6,
        "CIRCLE": 7,
        "LAND": 9,
        "DRIFT": 11,
        "SPORT": 13,
        "FLIP": 14,
        "AUTOTUNE": 15,
        "POSHOLD": 16,
        "BRAKE": 17,
        "THROW": 18,
        "AVOID_ADSB": 19,
        "GUIDED_NOGPS": 20,
        "SMART_RTL": 21,
        "FLOWHOLD": 22,
        "FOLLOW": 23,
        "ZIGZAG": 24,
        "SYSTEMID": 25,
        "AUTOROTATE": 26,
        "AUTO_RTL": 27,
        "TURTLE": 28,
    }
)


class ArduCopterModes(ModeCodec):
    """ArduCopter custom modes (custom_mode = mode number)."""

    firmware = Firmware.ARDUPILOT

    def __init__(self) -> None:
        self._by_name = _ARDUCOPTER
        self._by_number = {v: k for k, v in _ARDUCOPTER.items()}

    def custom_mode(self, name: str) -> int:
        return self._lookup(_ARDUCOPTER, name)

    def set_mode_params(self, name: str) -> tuple[float, float, float]:
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(self.custom_mode(name)), 0.0)

    def decode(self, custom_mode: int, base_mode: int = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) -> str:
        name = self._by_number.get(custom_mode)
        return name if name is not None else f"UNKNOWN({custom_mode})"


# PX4 main modes and AUTO sub modes (px4_custom_mode.h values).
_PX4_MAIN: Mapping[str, int] = MappingProxyType(
    {
        "MANUAL": 1,
        "ALTCTL": 2,
        "POSCTL": 3,
        "AUTO": 4,
        "ACRO": 5,
        "OFFBOARD": 6,
        "STABILIZED": 7,
        "RATTITUDE": 8,
    }
)
_PX4_AUTO_SUB: Mapping[str, int] = MappingProxyType(
    {
        "READY": 1,
        "TAKEOFF": 2,
        "LOITER": 3,
        "MISSION": 4,
        "RTL": 5,
        "LAND": 6,
        "FOLLOW_TARGET": 8,
        "PRECLAND": 9,
        "VTOL_TAKEOFF": 10,
    }
)
_PX4_POSCTL_SUB: Mapping[str, int] = MappingProxyType({"ORBIT": 1, "SLOW": 2})


def _px4_table() -> dict[str, tuple[int, int]]:
    table: dict[str, tuple[int, int]] = {}
    for main_name, main in _PX4_MAIN.items():
        if main_name != "AUTO":
            table[main_name] = (main, 0)
    for sub_name, sub in _PX4_AUTO_SUB.items():
        table[f"AUTO.{sub_name}"] = (_PX4_MAIN["AUTO"], sub)
    for sub_name, sub in _PX4_POSCTL_SUB.items():
        table[f"POSCTL.{sub_name}"] = (_PX4_MAIN["POSCTL"], sub)
    return table


class Px4Modes(ModeCodec):
    """PX4 main/sub modes (custom_mode = main << 16 | sub << 24)."""

    firmware = Firmware.PX4

    def __init__(self) -> None:
        self._by_name: Mapping[str, tuple[int, int]] = MappingProxyType(_px4_table())
        self._by_pair = {v: k for k, v in self._by_name.items()}

    def _pair(self, name: str) -> tuple[int, int]:
        return self._lookup(self._by_name, name)

    def custom_mode(self, name: str) -> int:
        main, sub = self._pair(name)
        return (main << 16) | (sub << 24)

    def set_mode_params(self, name: str) -> tuple[float, float, float]:
        main, sub = self._pair(name)
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub))

    def decode(self, custom_mode: int, base_mode: int = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) -> str:
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        name = self._by_pair.get((main, sub))
        if name is None and main == _PX4_MAIN["POSCTL"]:
            name = "POSCTL"
        return name if name is not None else f"UNKNOWN({custom_mode:#010x})"


def codec_for_firmware(firmware: Firmware) -> ModeCodec:
    """The codec of a firmware family."""
    if firmware is Firmware.PX4:
        return Px4Modes()
    return ArduCopterModes()


def codec_for_autopilot(autopilot: int) -> ModeCodec | None:
    """The codec matching a HEARTBEAT ``autopilot`` field (None if not ArduPilot/PX4)."""
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduCopterModes()
    if autopilot == MAV_AUTOPILOT_PX4:
        return Px4Modes()
    return None
