"""SetpointConfig: SI limits, YAML/dict I/O, clamping, FCU parameter names."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import pytest

from nectar_async.errors import ConfigError
from nectar_async.types import Firmware
from nectar_async.vehicle.setpoint_config import SANE_RANGES, SetpointConfig

CFG = SetpointConfig(
    horizontal_speed=3.0,
    climb_speed=1.5,
    descent_speed=0.8,
    horizontal_accel=2.0,
    vertical_accel=1.2,
    jerk=2.5,
    waypoint_radius=0.4,
)


def test_ardupilot_si_names() -> None:
    params = CFG.to_fcu_params(Firmware.ARDUPILOT, legacy_names=False)
    assert params == {
        "WP_SPD": 3.0,
        "WP_SPD_UP": 1.5,
        "WP_SPD_DN": 0.8,
        "WP_ACC": 2.0,
        "WP_ACC_Z": 1.2,
        "WP_JERK": 2.5,
        "WP_RADIUS_M": 0.4,
    }


def test_ardupilot_legacy_names_are_centimetres() -> None:
    params = CFG.to_fcu_params("ardupilot", legacy_names=True)
    assert params == {
        "WPNAV_SPEED": 300.0,
        "WPNAV_SPEED_UP": 150.0,
        "WPNAV_SPEED_DN": 80.0,
        "WPNAV_ACCEL": 200.0,
        "WPNAV_ACCEL_Z": 120.0,
        "WPNAV_JERK": 2.5,  # m/s^3 already in the legacy parameter
        "WPNAV_RADIUS": 40.0,
    }


def test_ardupilot_default_gives_both_sets() -> None:
    both = CFG.to_fcu_params("ardupilot")
    assert both == {
        **CFG.to_fcu_params("ardupilot", legacy_names=False),
        **CFG.to_fcu_params("ardupilot", legacy_names=True),
    }


def test_ardupilot_legacy_scaling_of_recorded_defaults() -> None:
    # ArduPilot 4.7-dev SITL defaults as recorded: WPNAV_SPEED 1000, _UP 250, _DN 150,
    # WPNAV_ACCEL 250, WPNAV_ACCEL_Z 100, WPNAV_RADIUS 200 (cm based).
    cfg = SetpointConfig(
        horizontal_speed=10.0,
        climb_speed=2.5,
        descent_speed=1.5,
        horizontal_accel=2.5,
        vertical_accel=1.0,
        waypoint_radius=2.0,
    )
    p = cfg.to_fcu_params("ardupilot", legacy_names=True)
    assert p["WPNAV_SPEED"] == 1000.0
    assert p["WPNAV_SPEED_UP"] == 250.0
    assert p["WPNAV_SPEED_DN"] == 150.0
    assert p["WPNAV_ACCEL"] == 250.0
    assert p["WPNAV_ACCEL_Z"] == 100.0
    assert p["WPNAV_RADIUS"] == 200.0


def test_px4_names() -> None:
    params = CFG.to_fcu_params(Firmware.PX4)
    assert params == {
        "MPC_XY_CRUISE": 3.0,
        "MPC_Z_VEL_MAX_UP": 1.5,
        "MPC_Z_V_AUTO_UP": 1.5,
        "MPC_Z_VEL_MAX_DN": 0.8,
        "MPC_Z_V_AUTO_DN": 0.8,
        "MPC_ACC_HOR": 2.0,
        "MPC_ACC_UP_MAX": 1.2,
        "MPC_ACC_DOWN_MAX": 1.2,
        "MPC_JERK_AUTO": 2.5,
        "NAV_ACC_RAD": 0.4,
    }
    assert CFG.to_fcu_params("px4", legacy_names=True) == params  # ignored on PX4


def test_px4_names_exist_in_recorded_px4_params() -> None:
    """Every PX4 name we write is a parameter of PX4 1.16 (the recorded parameter list)."""
    import json

    path = Path("/work/shared/data/px4-sih-1.16/params.json")
    if not path.is_file():
        pytest.skip("PX4 recording not available")
    names = {p["name"] for p in json.loads(path.read_text())["params"]}
    assert set(CFG.to_fcu_params("px4")) <= names


def test_legacy_ardupilot_names_exist_in_recorded_params() -> None:
    import json

    path = Path("/work/shared/data/ardupilot-copter-4.7-sitl/params.json")
    if not path.is_file():
        pytest.skip("ArduPilot recording not available")
    names = set(json.loads(path.read_text())["params"])
    assert set(CFG.to_fcu_params("ardupilot", legacy_names=True)) <= names


def test_unknown_firmware() -> None:
    with pytest.raises(ValueError, match="firmware"):
        CFG.to_fcu_params("betaflight")


def test_clamping_logs_warning(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="nectar_async.vehicle.setpoint_config"):
        cfg = SetpointConfig(horizontal_speed=50.0, descent_speed=-1.0)
    _lo, hi = SANE_RANGES["horizontal_speed"]
    assert cfg.horizontal_speed == hi
    assert cfg.descent_speed == SANE_RANGES["descent_speed"][0]
    text = caplog.text
    assert "horizontal_speed" in text and "descent_speed" in text and "clamped" in text


def test_in_range_values_untouched(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        cfg = SetpointConfig(horizontal_speed=5.0)
    assert cfg.horizontal_speed == 5.0
    assert caplog.records == []


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_is_config_error(bad: float) -> None:
    with pytest.raises(ConfigError, match="climb_speed"):
        SetpointConfig(climb_speed=bad)
    with pytest.raises(ConfigError, match="climb_speed"):
        SetpointConfig.from_dict({"climb_speed": bad})


def test_wrong_type_and_unknown_key() -> None:
    with pytest.raises(ConfigError, match="jerk"):
        SetpointConfig.from_dict({"jerk": "high"})
    with pytest.raises(ConfigError, match="jerk"):
        SetpointConfig.from_dict({"jerk": True})
    with pytest.raises(ConfigError, match="top_speed"):
        SetpointConfig.from_dict({"top_speed": 3.0})
    with pytest.raises(ConfigError, match="mapping"):
        SetpointConfig.from_dict([1, 2])  # type: ignore[arg-type]


def test_dict_round_trip_and_partial_update() -> None:
    assert SetpointConfig.from_dict(CFG.to_dict()) == CFG
    new = CFG.updated({"horizontal_speed": 1.0})
    assert new.horizontal_speed == 1.0
    assert new.climb_speed == CFG.climb_speed
    assert CFG.horizontal_speed == 3.0
    assert CFG.updated(new) is new


def test_yaml_round_trip_and_errors(tmp_path: Path) -> None:
    path = tmp_path / "limits.yaml"
    text = CFG.to_yaml(path)
    assert "horizontal_speed: 3.0" in text
    assert SetpointConfig.from_yaml(path) == CFG
    partial = tmp_path / "partial.yaml"
    partial.write_text("waypoint_radius: 1.0\n")
    merged = CFG.updated(partial)
    assert merged.waypoint_radius == 1.0 and merged.jerk == CFG.jerk
    partial.write_text("waypoint_radius: .nan\n")
    with pytest.raises(ConfigError, match=r"partial\.yaml.*waypoint_radius"):
        SetpointConfig.from_yaml(partial)
    partial.write_text("speed: 1\n")
    with pytest.raises(ConfigError, match=r"partial\.yaml.*speed"):
        SetpointConfig.from_yaml(partial)


def test_frozen() -> None:
    with pytest.raises(AttributeError):
        CFG.jerk = 3.0  # type: ignore[misc]
