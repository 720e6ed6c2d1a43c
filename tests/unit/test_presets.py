"""Shipped presets: every file loads, errors name the file, the wheel ships them."""

from __future__ import annotations

import itertools
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from nectar_async.control import PID, PIDConfig, PositionPIDConfig
from nectar_async.errors import ConfigError
from nectar_async.presets import (
    FIRMWARES,
    PID_PRESETS,
    SETPOINT_PRESET,
    config_number,
    list_presets,
    load_pid_preset,
    load_preset,
    load_setpoint_preset,
    preset_path,
    presets_dir,
    read_yaml_mapping,
    write_yaml_mapping,
)
from nectar_async.types import Firmware
from nectar_async.vehicle.setpoint_config import SANE_RANGES, SetpointConfig

REPO = Path(__file__).resolve().parents[2]
ALL = [(fw, name) for fw in FIRMWARES for name in PID_PRESETS]


def test_every_firmware_has_every_preset() -> None:
    for fw in FIRMWARES:
        assert set(list_presets(fw)) == {*PID_PRESETS, SETPOINT_PRESET}


@pytest.mark.parametrize(("fw", "name"), ALL)
def test_pid_presets_load(fw: str, name: str) -> None:
    cfg = load_pid_preset(fw, name)
    assert isinstance(cfg, PositionPIDConfig)
    assert load_preset(fw, name) == cfg
    assert PositionPIDConfig.from_preset(fw, name) == cfg
    # every axis is stated explicitly in the file (no silent defaults)
    import yaml

    data = yaml.safe_load(preset_path(fw, name).read_text())
    assert set(data) == {"x", "y", "z", "yaw"}
    for axis in ("x", "y", "z", "yaw"):
        assert {"kp", "ki", "kd", "output_min", "output_max"} <= set(data[axis])
    # sensible ranges (m/s, rad/s)
    for horizontal in (cfg.x, cfg.y):
        assert 0.5 <= horizontal.kp <= 1.5
        assert horizontal.output_min == -horizontal.output_max
    indoor = "indoor" in name
    assert cfg.x.output_max <= (1.0 if indoor else 2.0)
    assert cfg.x.output_max >= (0.5 if indoor else 1.0)
    assert 1.0 <= cfg.yaw.kp <= 2.0 and cfg.yaw.output_max <= 1.2
    assert cfg.z.output_max <= 1.0


@pytest.mark.parametrize("fw", [*FIRMWARES, Firmware.PX4, Firmware.ARDUPILOT])
def test_setpoint_presets_load(fw: str | Firmware) -> None:
    cfg = load_setpoint_preset(fw)
    assert isinstance(cfg, SetpointConfig)
    assert SetpointConfig.from_preset(fw) == cfg
    assert load_preset(fw, SETPOINT_PRESET) == cfg
    import yaml

    data = yaml.safe_load(preset_path(fw, SETPOINT_PRESET).read_text())
    assert set(data) == set(SANE_RANGES)  # complete, and nothing needed clamping
    assert cfg.to_dict() == {k: float(v) for k, v in data.items()}


def test_unknown_preset_and_firmware() -> None:
    with pytest.raises(ConfigError, match="position_space"):
        load_pid_preset("px4", "position_space")
    with pytest.raises(ValueError, match="firmware"):
        load_pid_preset("inav", "position_indoor")


def test_presets_dir_is_the_repo_dir_in_a_checkout() -> None:
    assert presets_dir().resolve() == (REPO / "presets").resolve()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("x: [kp: 1\n", "invalid YAML"),
        ("x:\n  kp: 1\n  kpx: 2\n", r"x\.kpx"),
        ("- 1\n- 2\n", "mapping"),
        ("x:\n  output_min: 2\n  output_max: 1\n", r"x\.output_min"),
    ],
)
def test_broken_preset_yaml_names_the_file(tmp_path: Path, text: str, match: str) -> None:
    bad = tmp_path / "position_indoor.yaml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        PositionPIDConfig.from_yaml(bad)
    assert str(bad) in str(info.value)


def test_broken_setpoint_yaml_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "setpoint_limits.yaml"
    bad.write_text("horizontal_speed: : 2\n")
    with pytest.raises(ConfigError, match="invalid YAML") as info:
        SetpointConfig.from_yaml(bad)
    assert str(bad) in str(info.value)


# ----------------------------------------------------------------------------- sim gains


def _fly_axis(cfg: PIDConfig, target: float, *, tau: float, accel: float) -> list[float]:
    """A point mass whose velocity tracks the command (first order, accel-limited),
    commanded at 100 Hz with one cycle of latency: the built-in simulator's model."""
    dt = 0.01
    x = v = 0.0
    pending = 0.0
    pid = PID(cfg)
    xs: list[float] = []
    for _ in range(int(20.0 / dt)):
        cmd, pending = pending, pid.update(target - x, dt=dt)
        a = max(-accel, min(accel, (cmd - v) / tau))
        v += a * dt
        x += v * dt
        xs.append(x)
    return xs


@pytest.mark.parametrize(
    ("value", "match"),
    [
        (True, r"^f\.yaml: kp: expected a number, got bool"),
        ("1", r"^f\.yaml: kp: expected a number, got str"),
        (None, r"^f\.yaml: kp: expected a number, got NoneType"),
        (float("nan"), r"^f\.yaml: kp: must be a finite number"),
        (float("-inf"), r"^f\.yaml: kp: must be a finite number"),
    ],
)
def test_config_number_refuses_non_numbers(value: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        config_number(value, "kp", "f.yaml")


def test_config_number_accepts_ints_and_floats() -> None:
    assert config_number(3, "kp") == 3.0 and isinstance(config_number(3, "kp"), float)
    assert config_number(-0.25, "kp") == -0.25
    with pytest.raises(ConfigError, match=r"^kp: must be a finite number"):
        config_number(float("inf"), "kp")  # no source: the key alone


def test_yaml_mapping_round_trip_keeps_key_order(tmp_path: Path) -> None:
    data = {"z": 1.5, "a": {"kp": 2.0, "derivative_on": "error"}, "m": None}
    path = tmp_path / "out.yaml"
    text = write_yaml_mapping(data, path)
    assert path.read_text(encoding="utf-8") == text
    assert text.index("z:") < text.index("a:") < text.index("m:")
    assert read_yaml_mapping(path) == data
    assert write_yaml_mapping(data) == text  # no path: text only


@pytest.mark.parametrize("fw", FIRMWARES)
@pytest.mark.parametrize("name", ["position_sim_indoor", "position_sim_outdoor"])
def test_sim_presets_converge_without_oscillation(fw: str, name: str) -> None:
    cfg = load_pid_preset(fw, name)
    # (axis, step, velocity lag, accel limit): translation tracks velocity with a 0.35 s
    # lag; yaw tracks the commanded rate almost at once.
    cases = ((cfg.x, 4.0, 0.35, 2.5), (cfg.y, -3.0, 0.35, 2.5), (cfg.z, 2.0, 0.35, 3.0))
    for axis, target, tau, accel in (*cases, (cfg.yaw, 1.5, 0.05, 20.0)):
        xs = _fly_axis(axis, target, tau=tau, accel=accel)
        overshoot = max(xs) - target if target > 0 else target - min(xs)
        assert overshoot < 0.05 * abs(target), (name, axis, overshoot)
        # settled well inside the navigator's default precision (0.12 m)
        assert abs(xs[-1] - target) < 0.05, (name, axis)
        # no oscillation: the error changes sign at most once
        err = [target - x for x in xs if abs(target - x) > 1e-3]
        crossings = sum(1 for a, b in itertools.pairwise(err) if (a > 0) != (b > 0))
        assert crossings <= 1, (name, axis, crossings)


# ----------------------------------------------------------------------------- wheel


@pytest.mark.flight
def test_wheel_ships_presets(tmp_path: Path) -> None:
    hatch_wheel = pytest.importorskip("hatchling.builders.wheel")
    src = tmp_path / "src"
    # build from a minimal copy of the project (fast, unaffected by unrelated files)
    src.mkdir()
    for item in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / item, src / item)
    shutil.copytree(
        REPO / "nectar_async", src / "nectar_async", ignore=shutil.ignore_patterns("__pycache__")
    )
    shutil.copytree(REPO / "presets", src / "presets")
    out = tmp_path / "dist"
    wheels = list(hatch_wheel.WheelBuilder(str(src)).build(directory=str(out)))
    assert len(wheels) == 1
    with zipfile.ZipFile(wheels[0]) as zf:
        names = set(zf.namelist())
        for fw in FIRMWARES:
            for name in (*PID_PRESETS, SETPOINT_PRESET):
                assert f"nectar_async/preset_files/{fw}/{name}.yaml" in names
        assert "nectar_async/presets.py" in names  # the module, no longer sharing the name
        assert not [n for n in names if n.startswith("nectar_async/presets/")]
        site = tmp_path / "site"
        zf.extractall(site)
    # the installed layout resolves presets from the package data, not the repo
    code = (
        "import nectar_async, nectar_async.presets as p;"
        "print(nectar_async.__file__);print(p.presets_dir());"
        "print(p.load_pid_preset('px4','position_sim_outdoor').x.kp)"
    )
    res = subprocess.run(
        [sys.executable, "-c", code],
        env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    pkg_file, pdir, kp = res.stdout.split()
    assert pkg_file.startswith(str(site))
    assert Path(pdir) == site / "nectar_async" / "preset_files"
    assert float(kp) == load_pid_preset("px4", "position_sim_outdoor").x.kp
