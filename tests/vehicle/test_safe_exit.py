"""Issue #24 (5): a mission has a one-line way to leave the vehicle safe on exit.

``connect(url, on_exit="land" | "hold" | "rtl")`` acts when the block is left with the
vehicle armed, however it is left; here a task cancelled mid-move (what Ctrl-C does to
``asyncio.run`` / ``anyio.run`` / ``nectar_async.run``), judged on the simulator's
truth. ``test_ctrl_c_*`` sends SIGINT to a script flying the simulator in a subprocess:
the vehicle lands and the program ends with one line, not a double traceback.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import textwrap
import time
from typing import Any

import anyio
import pytest

from nectar_async.console import INTERRUPTED
from nectar_async.vehicle import VehicleDrone, connect

from .flight_helpers import FIRMWARES, SEQ_FAST, enu, simulator

pytestmark = [pytest.mark.flight, pytest.mark.timeout(180)]


async def _cancelled_mission(v: Any, on_exit: str, before: Any = None) -> VehicleDrone:
    """Take off, start a long move, cancel the task 1 s into it; return the (closed) drone."""
    airborne = anyio.Event()
    box: list[VehicleDrone] = []

    async def mission() -> None:
        async with connect(
            v.connection_string,
            simulator=True,
            timeout=10.0,
            sequencer_constants=SEQ_FAST,
            on_exit=on_exit,  # type: ignore[arg-type]
        ) as drone:
            box.append(drone)
            assert await drone.takeoff(1.5)
            if before is not None:
                await before(drone)
            airborne.set()
            await drone.move_to(x=30.0, timeout=120.0)  # never finishes: cancelled

    async with anyio.create_task_group() as tg:
        tg.start_soon(mission)
        with anyio.fail_after(60):
            await airborne.wait()
        await anyio.sleep(1.0)
        assert v.armed and not v.landed
        tg.cancel_scope.cancel()
    return box[0]


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_cancelled_mission_lands_with_on_exit_land(firmware: str) -> None:
    async with simulator(firmware) as sim:
        v = sim.vehicles[0]
        await _cancelled_mission(v, "land")
        # the block returned only once the vehicle was down and disarmed
        assert v.landed and not v.armed, (v.mode, enu(v))


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_cancelled_mission_holds_with_on_exit_hold(firmware: str) -> None:
    async with simulator(firmware) as sim:
        v = sim.vehicles[0]
        await _cancelled_mission(v, "hold")
        left = enu(v)
        await anyio.sleep(4.0)  # the script is gone: the autopilot holds by itself
        now = enu(v)
        assert v.armed and not v.landed
        assert v.mode == ("GUIDED" if firmware == "ardupilot" else "AUTO.LOITER")
        assert not v.failsafe
        assert now[2] > 1.0
        assert math.dist(left[:2], now[:2]) < 1.0, (left, now)


async def test_cancelled_mission_returns_with_on_exit_rtl() -> None:
    async def low_return(drone: VehicleDrone) -> None:
        await drone.params.set("RTL_ALT", 200)  # cm: a short return in the test

    async with simulator("ardupilot") as sim:
        v = sim.vehicles[0]
        await _cancelled_mission(v, "rtl", before=low_return)
        assert v.landed and not v.armed
        assert math.hypot(*enu(v)[:2]) < 1.0  # back home


def test_on_exit_is_checked_before_any_io() -> None:
    with pytest.raises(ValueError, match="on_exit"):
        connect("tcp:127.0.0.1:9", on_exit="crash")  # type: ignore[arg-type]


SCRIPT = textwrap.dedent(
    """
    import sys

    import nectar_async


    async def main(url: str) -> None:
        async with nectar_async.connect(
            url, simulator=True, timeout=10, sequencer_constants={"_SPIN_UP_DELAY": 0.3},
            on_exit="land",
        ) as drone:
            await drone.takeoff(1.5)
            print("airborne", flush=True)
            await drone.move_to(x=30.0, timeout=120)


    nectar_async.run(main, sys.argv[1])
    """
)


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_ctrl_c_lands_and_ends_with_one_line(firmware: str) -> None:
    async with simulator(firmware) as sim:
        v = sim.vehicles[0]
        proc = await anyio.open_process(
            [sys.executable, "-c", SCRIPT, v.connection_string],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        async with proc:
            assert proc.stdout is not None and proc.stderr is not None
            with anyio.fail_after(60):
                line = b""
                while b"airborne" not in line:
                    chunk = await proc.stdout.receive()
                    line += chunk
            await anyio.sleep(1.0)
            assert v.armed and not v.landed
            proc.send_signal(signal.SIGINT)
            sent = time.monotonic()
            err = b""
            with anyio.fail_after(90):
                async for chunk in proc.stderr:
                    err += chunk
                code = await proc.wait()
        text = err.decode()
        assert code == 1, text
        assert "Traceback" not in text, text
        assert text.strip().splitlines() == [INTERRUPTED], text
        assert v.landed and not v.armed, (v.mode, enu(v))
        assert time.monotonic() - sent < 60
