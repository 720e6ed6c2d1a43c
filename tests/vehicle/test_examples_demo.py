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
    assert mod.DEFAULT_URL == "udpin://0.0.0.0:14540"  # what `nectar-async sim` prints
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
    assert mod.DEFAULT_URLS[2] == "udpin://0.0.0.0:14542"
    async with simulator("px4", count=3, spacing=5.0) as sim:
        await mod.main([v.connection_string for v in sim.vehicles])
        assert all(v.landed for v in sim.vehicles)


async def test_demo_px4(tmp_path: Path) -> None:
    """The demo flies, and with --record its flight opens in pymavlink's tlog reader."""
    from pymavlink import mavutil

    from nectar_async.demo import run_demo
    from nectar_async.tools import plot

    out = io.StringIO()
    assert await run_demo("px4", out=out, record=str(tmp_path / "rec")) == 0
    text = out.getvalue()
    for step in ("takeoff", "square side 4", "POSITION_GLOBAL", "RTL and land", "demo complete"):
        assert step in text
    log = mavutil.mavlink_connection(str(tmp_path / "rec" / "flight.tlog"))
    kinds: dict[str, int] = {}
    while (msg := log.recv_match()) is not None:
        kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
    log.close()
    assert "BAD_DATA" not in kinds
    for kind in ("HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"):
        assert kinds.get(kind, 0) > 10, kind
    assert kinds.get("SET_POSITION_TARGET_GLOBAL_INT", 0) > 0  # the POSITION_GLOBAL waypoint
    view = plot.load_flight(tmp_path / "rec" / "flight.jsonl")
    assert len(view.targets) >= 9  # climb, 4 sides, 4 turns, waypoint, home


def test_demo_cli_help(capsys: pytest.CaptureFixture[str]) -> None:
    from nectar_async.demo import main

    with pytest.raises(SystemExit) as ei:
        main(["--help"])
    assert ei.value.code == 0
    assert "--firmware" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--firmware", "inav"])
    assert sys.modules["nectar_async.demo"] is not None


async def test_demo_draws_progress_bars_on_a_terminal() -> None:
    """On a TTY the demo turns the drone's progress events into bars (climb, distance)."""
    import anyio

    from nectar_async.demo import show_progress
    from nectar_async.events import EventStream, FlightEvent

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    class FakeDrone:
        events = EventStream()

    drone, out = FakeDrone(), Tty()
    async with anyio.create_task_group() as tg:
        tg.start_soon(show_progress, drone, out)
        await anyio.sleep(0.05)  # the reader subscribes
        for ev in (
            FlightEvent("progress", {"task": "climb", "climb": 0.5, "goal": 2.0}),
            FlightEvent("progress", {"task": "climb", "climb": 2.0, "goal": 2.0}),
            FlightEvent("phase", {"name": "settled"}),
            FlightEvent("progress", {"task": "navigate", "distance": 4.0}),
            FlightEvent("progress", {"task": "navigate", "distance": 1.0}),
            FlightEvent("target", {"x": 1.0}),
        ):
            drone.events.publish(ev)
            await anyio.sleep(0.05)
        drone.events.close()
    text = out.getvalue()
    assert "takeoff climb [" in text and "100%" in text
    assert "distance to go [" in text and "75%" in text  # 3 of 4 m done
    assert text.count("\n") == 2  # each bar ends with a newline when its step ends
