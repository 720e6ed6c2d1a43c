"""PID controller and its configuration."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import pytest

from nectar_async.control import PID, PIDConfig, PositionPIDConfig
from nectar_async.errors import ConfigError

# ----------------------------------------------------------------------------- PID math


def test_proportional_and_output_clamp() -> None:
    pid = PID(PIDConfig(kp=2.0, output_min=-1.0, output_max=1.5))
    assert pid.update(0.25, dt=0.01) == pytest.approx(0.5)
    assert pid.update(10.0, dt=0.01) == pytest.approx(1.5)
    assert pid.update(-10.0, dt=0.01) == pytest.approx(-1.0)
    assert pid.output == pytest.approx(-1.0)


def test_integral_accumulates_and_is_clamped() -> None:
    cfg = PIDConfig(
        kp=0.0,
        ki=1.0,
        output_min=-5.0,
        output_max=5.0,
        integral_min=-0.5,
        integral_max=0.5,
        conditional_integration=False,
    )
    pid = PID(cfg)
    out = 0.0
    for _ in range(10):
        out = pid.update(1.0, dt=0.01)
    assert out == pytest.approx(0.1)
    for _ in range(1000):
        out = pid.update(1.0, dt=0.01)
    assert pid.integral == pytest.approx(0.5)
    assert out == pytest.approx(0.5)


def test_integral_limit_shortcut() -> None:
    cfg = PIDConfig.from_dict({"ki": 1.0, "integral_limit": 0.2})
    assert (cfg.integral_min, cfg.integral_max) == (-0.2, 0.2)
    assert cfg.integral_bounds == (-0.2, 0.2)
    assert PIDConfig(output_min=-2.0, output_max=3.0).integral_bounds == (-2.0, 3.0)


def test_conditional_integration_prevents_windup() -> None:
    """While saturated the integral does not grow, so recovery has no overshoot lag."""
    kwargs = {"kp": 1.0, "ki": 1.0, "output_min": -1.0, "output_max": 1.0}
    guarded = PID(PIDConfig(**kwargs, conditional_integration=True, **integral_limit_off()))
    naive = PID(PIDConfig(**kwargs, conditional_integration=False, **integral_limit_off()))
    for _ in range(500):  # 5 s of a large error: output saturated
        guarded.update(5.0, dt=0.01)
        naive.update(5.0, dt=0.01)
    assert guarded.integral < 0.05
    assert naive.integral > 4.0
    # once the error reverses, the guarded loop reverses at once, the naive one is still pushing
    assert guarded.update(-0.5, dt=0.01) < 0.0
    assert naive.update(-0.5, dt=0.01) == pytest.approx(1.0)


def integral_limit_off() -> dict[str, float]:
    return {"integral_min": -100.0, "integral_max": 100.0}


def test_integral_still_unwinds_when_saturated() -> None:
    pid = PID(PIDConfig(kp=0.0, ki=1.0, output_min=-1.0, output_max=1.0))
    for _ in range(200):
        pid.update(1.0, dt=0.01)
    assert pid.integral == pytest.approx(1.0)
    pid.update(-1.0, dt=0.01)  # error back: integration allowed even though saturated
    assert pid.integral < 1.0


def test_derivative_on_error() -> None:
    pid = PID(PIDConfig(kp=0.0, kd=0.5, output_min=-10.0, output_max=10.0))
    assert pid.update(0.0, dt=0.01) == 0.0  # first update: no history
    assert pid.update(0.1, dt=0.01) == pytest.approx(0.5 * 10.0)
    assert pid.terms[2] == pytest.approx(5.0)


def test_derivative_on_measurement_has_no_kick() -> None:
    cfg = PIDConfig(kp=0.0, kd=1.0, output_min=-10.0, output_max=10.0, derivative_on="measurement")
    pid = PID(cfg)
    pid.update(0.0, dt=0.01, measurement=2.0)
    # the target jumps (error jumps) but the measurement did not move: no derivative
    assert pid.update(5.0, dt=0.01, measurement=2.0) == pytest.approx(0.0)
    # measurement moving up by 0.01 in 0.01 s: derivative -1 m/s
    assert pid.update(5.0, dt=0.01, measurement=2.01) == pytest.approx(-1.0)


def test_irregular_dt_is_tolerated() -> None:
    pid = PID(PIDConfig(kp=1.0, ki=1.0, kd=0.1, output_min=-10.0, output_max=10.0))
    pid.update(1.0, dt=0.01)
    before = pid.integral
    # zero and negative dt: no integration, no derivative blow-up
    for dt in (0.0, -0.01, 1e-9):
        out = pid.update(2.0, dt=dt)
        assert math.isfinite(out)
        assert pid.integral == before
        assert abs(pid.terms[2]) < 1.0
    # a long gap: integrate at most max_dt, derivative restarts (no 1/dt spike, no stale slope)
    out = pid.update(2.0, dt=30.0)
    assert pid.integral == pytest.approx(before + 1.0 * 2.0 * pid.config.max_dt)
    assert pid.terms[2] == 0.0
    assert math.isfinite(out)


def test_timestamps_instead_of_dt() -> None:
    pid = PID(PIDConfig(kp=0.0, ki=1.0, output_min=-10.0, output_max=10.0))
    assert pid.update(1.0, now=100.0) == 0.0  # first: no previous time
    assert pid.update(1.0, now=100.5) == pytest.approx(0.5)
    assert pid.update(1.0, now=100.5) == pytest.approx(0.5)  # same timestamp: nothing
    assert pid.update(1.0, now=100.75) == pytest.approx(0.75)


def test_derivative_low_pass() -> None:
    raw = PID(PIDConfig(kp=0.0, kd=1.0, output_min=-100, output_max=100))
    filt = PID(
        PIDConfig(kp=0.0, kd=1.0, output_min=-100, output_max=100, derivative_filter_tau=0.1)
    )
    for pid in (raw, filt):
        pid.update(0.0, dt=0.01)
        pid.update(0.0, dt=0.01)
    # one noisy sample
    assert raw.update(0.05, dt=0.01) == pytest.approx(5.0)
    f = filt.update(0.05, dt=0.01)
    assert 0.0 < f < 1.0
    # then constant slope: the filtered derivative converges to it
    e = 0.05
    for _ in range(200):
        e += 0.001
        f = filt.update(e, dt=0.01)
    assert f == pytest.approx(0.1, abs=1e-3)


def test_reset_clears_state() -> None:
    pid = PID(PIDConfig(kp=1.0, ki=1.0, kd=1.0, output_min=-100.0, output_max=100.0))
    pid.update(1.0, now=0.0)
    pid.update(2.0, now=0.1)
    assert pid.integral != 0.0
    pid.reset()
    assert pid.integral == 0.0 and pid.output == 0.0 and pid.terms == (0.0, 0.0, 0.0)
    # after reset the next update is proportional only (no stale time, no stale error)
    assert pid.update(3.0, now=50.0) == pytest.approx(3.0)


def test_config_swap_reclamps_integral() -> None:
    pid = PID(PIDConfig(kp=0.0, ki=1.0, output_min=-2.0, output_max=2.0))
    for _ in range(300):
        pid.update(1.0, dt=0.01)
    assert pid.integral == pytest.approx(2.0)
    pid.config = PIDConfig(kp=0.0, ki=1.0, output_min=-0.5, output_max=0.5)
    assert pid.integral == pytest.approx(0.5)


def test_non_finite_input_rejected() -> None:
    pid = PID(PIDConfig())
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match="error"):
            pid.update(bad, dt=0.01)
        with pytest.raises(ValueError, match="dt"):
            pid.update(1.0, dt=bad)
        with pytest.raises(ValueError, match="measurement"):
            pid.update(1.0, dt=0.01, measurement=bad)


def test_ki_zero_keeps_integral_zero() -> None:
    pid = PID(PIDConfig(kp=1.0, ki=0.0))
    for _ in range(10):
        pid.update(1.0, dt=0.1)
    assert pid.integral == 0.0


def test_closes_loop_on_a_first_order_plant() -> None:
    """Position loop on a point mass whose velocity tracks the command with a lag."""
    cfg = PIDConfig(
        kp=1.0, ki=0.05, kd=0.05, output_min=-1.0, output_max=1.0, **integral_limit_off()
    )
    pid = PID(cfg)
    x, v, target, dt, tau = 0.0, 0.0, 3.0, 0.01, 0.35
    peak = 0.0
    for _ in range(int(15.0 / dt)):
        cmd = pid.update(target - x, dt=dt)
        v += (cmd - v) * dt / tau
        x += v * dt
        peak = max(peak, x)
    assert x == pytest.approx(target, abs=0.03)
    assert peak < target + 0.1  # no large overshoot


# ----------------------------------------------------------------------------- config


def test_pidconfig_validation_errors_name_the_key() -> None:
    with pytest.raises(ConfigError, match="kp"):
        PIDConfig.from_dict({"kp": "fast"})
    with pytest.raises(ConfigError, match="kp"):
        PIDConfig.from_dict({"kp": True})
    with pytest.raises(ConfigError, match="kp"):
        PIDConfig.from_dict({"kp": math.nan})
    with pytest.raises(ConfigError, match="kq"):
        PIDConfig.from_dict({"kq": 1.0})
    with pytest.raises(ConfigError, match=r"output_min.*inverted"):
        PIDConfig.from_dict({"output_min": 1.0, "output_max": -1.0})
    with pytest.raises(ConfigError, match=r"integral_min.*inverted"):
        PIDConfig.from_dict({"integral_min": 1.0, "integral_max": 0.0})
    with pytest.raises(ConfigError, match="ki"):
        PIDConfig(ki=-1.0)
    with pytest.raises(ConfigError, match="derivative_on"):
        PIDConfig.from_dict({"derivative_on": "setpoint"})
    with pytest.raises(ConfigError, match="conditional_integration"):
        PIDConfig.from_dict({"conditional_integration": "yes"})
    with pytest.raises(ConfigError, match="integral_limit"):
        PIDConfig.from_dict({"integral_limit": 1.0, "integral_max": 1.0})
    with pytest.raises(ConfigError, match="max_dt"):
        PIDConfig(min_dt=0.1, max_dt=0.01)


def test_pidconfig_partial_update_merges() -> None:
    base = PIDConfig(kp=1.0, ki=0.1, kd=0.2, output_min=-2.0, output_max=2.0)
    new = base.updated({"kp": 0.5})
    assert (new.kp, new.ki, new.kd, new.output_max) == (0.5, 0.1, 0.2, 2.0)
    assert base.kp == 1.0  # frozen original untouched
    with pytest.raises(AttributeError):
        base.kp = 3.0  # type: ignore[misc]


def test_position_config_dict_merge() -> None:
    cfg = PositionPIDConfig()
    new = cfg.updated({"x": {"kp": 0.8, "output_min": -1.0, "output_max": 1.0}})
    assert new.x.kp == 0.8 and new.x.output_max == 1.0
    assert new.x.ki == cfg.x.ki  # untouched settings kept
    assert new.y == cfg.y and new.z == cfg.z and new.yaw == cfg.yaw
    again = new.updated({"x": {"ki": 0.1}})
    assert again.x.kp == 0.8 and again.x.ki == 0.1


def test_position_config_errors_name_key_and_file(tmp_path: Path) -> None:
    path = tmp_path / "gains.yaml"
    path.write_text("x:\n  kp: 0.8\n  kpp: 1\n")
    with pytest.raises(ConfigError) as info:
        PositionPIDConfig.from_yaml(path)
    assert "gains.yaml" in str(info.value) and "x.kpp" in str(info.value)
    path.write_text("z:\n  output_min: 1.0\n  output_max: 0.5\n")
    with pytest.raises(ConfigError, match=r"gains\.yaml.*z\.output_min.*inverted"):
        PositionPIDConfig.from_yaml(path)
    path.write_text("roll:\n  kp: 1\n")
    with pytest.raises(ConfigError, match=r"gains\.yaml.*roll"):
        PositionPIDConfig.from_yaml(path)
    path.write_text("yaw:\n  kd: fast\n")
    with pytest.raises(ConfigError, match=r"gains\.yaml.*yaw\.kd"):
        PositionPIDConfig.from_yaml(path)
    path.write_text("x: 3\n")
    with pytest.raises(ConfigError, match=r"gains\.yaml.*x"):
        PositionPIDConfig.from_yaml(path)
    path.write_text("x: [kp: 1\n")
    with pytest.raises(ConfigError, match=r"gains\.yaml.*invalid YAML"):
        PositionPIDConfig.from_yaml(path)
    with pytest.raises(ConfigError, match="not found"):
        PositionPIDConfig.from_yaml(tmp_path / "missing.yaml")


def test_position_config_yaml_round_trip_and_path_update(tmp_path: Path) -> None:
    cfg = PositionPIDConfig().updated({"yaw": {"kp": 2.0}, "z": {"integral_limit": 0.1}})
    path = tmp_path / "out.yaml"
    cfg.to_yaml(path)
    assert PositionPIDConfig.from_yaml(path) == cfg
    partial = tmp_path / "partial.yaml"
    partial.write_text("y:\n  kd: 0.3\n")
    merged = cfg.updated(partial)
    assert merged.y.kd == 0.3 and merged.yaw.kp == 2.0
    assert cfg.updated(str(partial)) == merged
    assert PositionPIDConfig.load({"x": {"kp": 0.7}}).x.kp == 0.7


def test_position_config_from_object() -> None:
    obj = SimpleNamespace(
        x=SimpleNamespace(kp=0.6, output_min=-0.5, output_max=0.5),
        yaw=PIDConfig(kp=1.2),
    )
    cfg = PositionPIDConfig().updated(obj)
    assert cfg.x.kp == 0.6 and cfg.x.output_max == 0.5
    assert cfg.yaw.kp == 1.2
    assert cfg.y == PositionPIDConfig().y
    other = PositionPIDConfig().updated({"x": {"kp": 0.1}})
    assert PositionPIDConfig().updated(other) == other
    with pytest.raises(ConfigError, match="x/y/z/yaw"):
        PositionPIDConfig().updated(42)
    with pytest.raises(ConfigError, match=r"x\.kp"):
        PositionPIDConfig.from_object(SimpleNamespace(x=SimpleNamespace(kp="no")))


def test_axis_lookup() -> None:
    cfg = PositionPIDConfig()
    assert cfg.axis("yaw") is cfg.yaw
    with pytest.raises(ValueError, match="roll"):
        cfg.axis("roll")  # type: ignore[arg-type]
