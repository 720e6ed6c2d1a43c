"""Mode codecs: names <-> custom_mode both ways, DO_SET_MODE params, errors."""

from __future__ import annotations

import pytest

from nectar_async.transport.mavlink.modes import (
    ArduCopterModes,
    Px4Modes,
    codec_for_autopilot,
    codec_for_firmware,
)
from nectar_async.types import Firmware


@pytest.mark.parametrize(
    ("name", "number"),
    [("STABILIZE", 0), ("ALT_HOLD", 2), ("AUTO", 3), ("GUIDED", 4), ("LOITER", 5), ("RTL", 6),
     ("LAND", 9), ("POSHOLD", 16), ("BRAKE", 17), ("SMART_RTL", 21)],
)  # fmt: skip
def test_arducopter_numbers(name: str, number: int) -> None:
    c = ArduCopterModes()
    assert c.custom_mode(name) == number
    assert c.custom_mode(name.lower()) == number
    assert c.decode(number) == name
    assert c.set_mode_params(name) == (1.0, float(number), 0.0)


# custom_mode values recorded from PX4 1.16 heartbeats (observations section 2)
@pytest.mark.parametrize(
    ("name", "custom"),
    [("AUTO.LOITER", 0x03040000), ("AUTO.TAKEOFF", 0x02040000), ("AUTO.LAND", 0x06040000),
     ("AUTO.RTL", 0x05040000), ("OFFBOARD", 0x00060000), ("POSCTL", 0x00030000),
     ("ALTCTL", 0x00020000), ("MANUAL", 0x00010000), ("AUTO.MISSION", 0x04040000),
     ("AUTO.READY", 0x01040000), ("STABILIZED", 0x00070000), ("ACRO", 0x00050000)],
)  # fmt: skip
def test_px4_recorded_custom_modes(name: str, custom: int) -> None:
    c = Px4Modes()
    assert c.custom_mode(name) == custom
    assert c.decode(custom) == name
    main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
    assert c.set_mode_params(name) == (1.0, float(main), float(sub))


def test_every_name_round_trips() -> None:
    for codec in (ArduCopterModes(), Px4Modes()):
        for name in codec.names():
            assert codec.decode(codec.custom_mode(name)) == name
            assert codec.normalize(f" {name.lower()} ") == name


def test_unknown_names_and_numbers() -> None:
    with pytest.raises(ValueError, match=r"unknown ardupilot flight mode 'OFFBOARD'.*GUIDED"):
        ArduCopterModes().custom_mode("OFFBOARD")
    with pytest.raises(ValueError, match=r"unknown px4 flight mode 'GUIDED'.*AUTO.LAND"):
        Px4Modes().set_mode_params("GUIDED")
    assert ArduCopterModes().decode(99) == "UNKNOWN(99)"
    assert Px4Modes().decode(0x00630000) == "UNKNOWN(0x00630000)"
    assert Px4Modes().decode(0x05030000) == "POSCTL"  # an unknown POSCTL sub mode


def test_codec_selection() -> None:
    assert isinstance(codec_for_autopilot(3), ArduCopterModes)
    assert isinstance(codec_for_autopilot(12), Px4Modes)
    assert codec_for_autopilot(0) is None
    assert codec_for_firmware(Firmware.PX4).firmware is Firmware.PX4
    assert codec_for_firmware(Firmware.ARDUPILOT).firmware is Firmware.ARDUPILOT
