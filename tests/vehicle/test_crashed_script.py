"""A mission script that crashes mid-flight takes its PX4 offboard pump with it, so
PX4's own offboard-loss failsafe acts (MAVSDK's C++ pump outlives a crashed script)."""

from __future__ import annotations

import sys
import textwrap
import time

import anyio
import pytest

from .flight_helpers import simulator

SCRIPT = textwrap.dedent(
    """
    import sys, anyio, nectar_async

    async def main(url):
        async with nectar_async.connect(url, simulator=True, timeout=10,
                                        sequencer_constants={"_SPIN_UP_DELAY": 0.3}) as drone:
            assert await drone.takeoff(1.5, adjust_altitude=False)
            await drone.move_velocity(vx=0.5)  # stays in force, re-sent by the pump
            print("airborne", flush=True)
            await anyio.sleep(0.5)
            raise RuntimeError("a bug in the mission")

    anyio.run(main, sys.argv[1])
    """
)


@pytest.mark.flight
async def test_px4_failsafe_after_the_script_crashes() -> None:
    async with simulator("px4") as sim:
        v = sim.vehicles[0]
        result = await anyio.run_process(
            [sys.executable, "-c", SCRIPT, v.connection_string], check=False
        )
        died = time.monotonic()
        out = result.stdout.decode()
        err = result.stderr.decode()
        assert result.returncode != 0, out + err
        assert "airborne" in out and "a bug in the mission" in err
        assert v.armed and not v.landed  # left in the air, in OFFBOARD, by the dead script
        await v.wait_for(lambda veh: veh.failsafe, 5.0)
        # COM_OF_LOSS_T is 1 s after the last setpoint (plus the simulator's tick)
        assert time.monotonic() - died < 3.0
        assert v.mode != "OFFBOARD"
        await v.wait_for(lambda veh: veh.landed, 30.0)  # the failsafe brings it down
