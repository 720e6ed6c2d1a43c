"""Every example and the demo, run against an in-process simulator over real sockets."""

from __future__ import annotations

import importlib.util
import io
import sys
from pathlib import Path
from types import ModuleType

import pytest

from .flight_helpers import simulator

pytestmark = [pytest.mark.flight, pytest.mark.timeout(150)]

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def load(name: str) -> ModuleType:
    path = EXAMPLES / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"nectar_example_{name}", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize(
    ("name", "firmware"),
    [
        ("takeoff_land", "ardupilot"),
        ("square", "px4"),
        ("gps_waypoints", "px4"),
        ("velocity", "ardupilot"),
    ],
)
async def test_example(name: str, firmware: str, capsys: pytest.CaptureFixture[str]) -> None:
    mod = load(name)
    assert mod.DEFAULT_URL == "udpin:127.0.0.1:14540"  # what `nectar-async sim` serves
    async with simulator(firmware) as sim:
        v = sim.vehicles[0]
        await mod.main(v.connection_string)
        assert not v.armed or v.landed
        assert v.landed
    out = capsys.readouterr().out
    assert out.strip()


async def test_indoor_vision_example() -> None:
    mod = load("indoor_vision")
    async with simulator("px4", vio=True, vio_drift=0.0) as sim:
        v = sim.vehicles[0]
        await mod.main(v.connection_string)
        assert v.landed


async def test_multi_vehicle_example() -> None:
    mod = load("multi_vehicle")
    assert mod.DEFAULT_URLS[2] == "udpin:127.0.0.1:14542"
    async with simulator("px4", count=3, spacing=5.0) as sim:
        await mod.main([v.connection_string for v in sim.vehicles])
        assert all(v.landed for v in sim.vehicles)


async def test_demo_px4() -> None:
    from nectar_async.demo import run_demo

    out = io.StringIO()
    assert await run_demo("px4", out=out) == 0
    text = out.getvalue()
    for step in ("takeoff", "square side 4", "POSITION_GLOBAL", "RTL and land", "demo complete"):
        assert step in text


def test_demo_cli_help(capsys: pytest.CaptureFixture[str]) -> None:
    from nectar_async.demo import main

    with pytest.raises(SystemExit) as ei:
        main(["--help"])
    assert ei.value.code == 0
    assert "--firmware" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--firmware", "inav"])
    assert sys.modules["nectar_async.demo"] is not None
