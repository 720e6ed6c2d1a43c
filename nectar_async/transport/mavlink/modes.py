"""Flight-mode codecs: mode names <-> HEARTBEAT custom_mode / DO_SET_MODE params.

A codec is the firmware knowledge a transport is injected with (so it stays firmware-neutral):
:class:`ArduCopterModes`, :class:`Px4Modes` (names ``MAIN`` or ``MAIN.SUB``); lookups are
case-insensitive, an unknown name a ``ValueError`` naming the valid.
"""

from __future__ import annotations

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


def _numbered(table: str) -> dict[str, int]:
    """``"0 STABILIZE 1 ACRO"`` -> ``{"STABILIZE": 0, "ACRO": 1}``."""
    words = table.split()
    return {name: int(number) for number, name in zip(words[::2], words[1::2], strict=True)}


# ArduCopter mode numbers (ArduCopter's mode.h).
_ARDUCOPTER = _numbered("""
    0 STABILIZE  1 ACRO  2 ALT_HOLD  3 AUTO  4 GUIDED  5 LOITER  6 RTL  7 CIRCLE  9 LAND
    11 DRIFT  13 SPORT  14 FLIP  15 AUTOTUNE  16 POSHOLD  17 BRAKE  18 THROW  19 AVOID_ADSB
    20 GUIDED_NOGPS  21 SMART_RTL  22 FLOWHOLD  23 FOLLOW  24 ZIGZAG  25 SYSTEMID
    26 AUTOROTATE  27 AUTO_RTL  28 TURTLE
""")

# PX4 main modes, AUTO and POSCTL sub modes (px4_custom_mode.h values).
_PX4_MAIN = _numbered("""
    1 MANUAL  2 ALTCTL  3 POSCTL  4 AUTO  5 ACRO  6 OFFBOARD  7 STABILIZED  8 RATTITUDE
""")
_PX4_SUB = {
    "AUTO": _numbered("""
        1 READY  2 TAKEOFF  3 LOITER  4 MISSION  5 RTL  6 LAND  8 FOLLOW_TARGET  9 PRECLAND
        10 VTOL_TAKEOFF
    """),
    "POSCTL": _numbered("1 ORBIT 2 SLOW"),
}


def _px4_table() -> dict[str, int]:
    """Every PX4 mode name -> its custom_mode (AUTO alone is no mode: a sub mode is)."""
    table = {name: main << 16 for name, main in _PX4_MAIN.items() if name != "AUTO"}
    for main_name, subs in _PX4_SUB.items():
        for sub_name, sub in subs.items():
            table[f"{main_name}.{sub_name}"] = (_PX4_MAIN[main_name] << 16) | (sub << 24)
    return table


class ModeCodec:
    """Mode names <-> custom_mode for one firmware family, from its table."""

    firmware: Firmware

    def __init__(self, table: Mapping[str, int]) -> None:
        self._by_name: Mapping[str, int] = MappingProxyType(table)
        self._by_number = {v: k for k, v in table.items()}

    def names(self) -> tuple[str, ...]:
        """Every mode name this codec knows."""
        return tuple(self._by_name)

    def custom_mode(self, name: str) -> int:
        """The HEARTBEAT custom_mode value of ``name`` (``ValueError`` if unknown)."""
        if not isinstance(name, str):
            raise self._unknown(name)
        try:
            return self._by_name[name.strip().upper()]
        except KeyError:
            raise self._unknown(name) from None

    def set_mode_params(self, name: str) -> tuple[float, float, float]:
        """DO_SET_MODE param1..3 for ``name``: (base_mode, custom main, custom sub)."""
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(self.custom_mode(name)), 0.0)

    def decode(self, custom_mode: int, base_mode: int = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) -> str:
        """Name of a heartbeat's mode (``"UNKNOWN(<n>)"`` for an unknown number)."""
        name = self._by_number.get(custom_mode)
        return name if name is not None else f"UNKNOWN({custom_mode})"

    def normalize(self, name: str) -> str:
        """Canonical spelling of ``name`` (``ValueError`` if unknown)."""
        self.custom_mode(name)
        return name.strip().upper()

    def _unknown(self, name: object) -> ValueError:
        return ValueError(
            f"unknown {self.firmware.value} flight mode {name!r}; valid modes: "
            + ", ".join(self.names())
        )


class ArduCopterModes(ModeCodec):
    """ArduCopter custom modes (custom_mode = mode number)."""

    firmware = Firmware.ARDUPILOT

    def __init__(self) -> None:
        super().__init__(_ARDUCOPTER)


class Px4Modes(ModeCodec):
    """PX4 main/sub modes (custom_mode = main << 16 | sub << 24)."""

    firmware = Firmware.PX4

    def __init__(self) -> None:
        super().__init__(_px4_table())

    def set_mode_params(self, name: str) -> tuple[float, float, float]:
        custom = self.custom_mode(name)
        main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub))

    def decode(self, custom_mode: int, base_mode: int = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) -> str:
        name = self._by_number.get(custom_mode & 0xFFFF0000)
        if name is None and (custom_mode >> 16) & 0xFF == _PX4_MAIN["POSCTL"]:
            name = "POSCTL"
        return name if name is not None else f"UNKNOWN({custom_mode:#010x})"


def codec_for_firmware(firmware: Firmware) -> ModeCodec:
    """The codec of a firmware family."""
    return Px4Modes() if firmware is Firmware.PX4 else ArduCopterModes()


def codec_for_autopilot(autopilot: int) -> ModeCodec | None:
    """The codec matching a HEARTBEAT ``autopilot`` field (None if not ArduPilot/PX4)."""
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduCopterModes()
    return Px4Modes() if autopilot == MAV_AUTOPILOT_PX4 else None
