"""MAVSDK (the ``mavsdk`` 4.x package, asyncio API) flies the PX4 personality.

mavsdk 4.x is the native binding (libcmavsdk through ctypes): no
mavsdk_server process. It connects with ``udpin://0.0.0.0:PORT``, the port
PX4 SITL sends its offboard/API link to (14540 + i; here a free port).
"""

from __future__ import annotations

import asyncio
import math

import pytest
from simhelpers import FAST, free_udp_port

from nectar_async.sim import Simulator

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

pytestmark = [pytest.mark.flight]


async def _until(coro_fn, pred, timeout: float, poll: float = 0.1):  # type: ignore[no-untyped-def]
    async with asyncio.timeout(timeout):
        while True:
            value = await coro_fn()
            if pred(value):
                return value
            await asyncio.sleep(poll)


async def test_mavsdk_arm_takeoff_offboard_velocity_land() -> None:
    port = free_udp_port()
    async with Simulator(
        firmware="px4", udp_local_base_port=0, udp_remote_base_port=port, **FAST
    ) as sim:
        v = sim.vehicles[0]
        assert v.mavsdk_address == f"udpin://0.0.0.0:{port}"
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as m:
            await m.add_any_connection(v.mavsdk_address)
            system = await m.first_autopilot(timeout_s=10.0)
            assert system is not None
            action = ActionAsync(system)
            offboard = OffboardAsync(system)
            telemetry = TelemetryAsync(system)

            await v.wait_for(lambda s: s.ekf_ready, timeout=10)
            # arming can be refused until MAVSDK has seen the vehicle ready: retry
            async with asyncio.timeout(15):
                while True:
                    try:
                        await action.arm()
                        break
                    except Exception:
                        await asyncio.sleep(0.5)
            assert v.armed
            await action.takeoff()
            await _until(telemetry.in_air, bool, timeout=20)
            await v.wait_for(lambda s: s.mode == "AUTO.LOITER", timeout=20)
            alt = v.altitude
            assert alt > 1.5

            # offboard velocity segment: 1 m/s north for 3 s
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await offboard.start()
            await v.wait_for(lambda s: s.mode == "OFFBOARD", timeout=5)
            x0, y0 = v.position[0], v.position[1]
            await offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
            await asyncio.sleep(3.0)
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await asyncio.sleep(1.0)
            moved = v.position[1] - y0
            # PX4 covers only part of a commanded velocity: 1 m/s for 3 s moved 0.57-0.82 m
            # (observations.md §4), 10 s at 0.5 m/s 7-73 % (altitude-in-flight.md runs 3-4)
            assert 0.3 < moved < 4.5, moved
            # a velocity setpoint is not a hold on PX4: the cross axis wanders with the
            # velocity-estimate error (recorded 0.65-2.0 m in 10 s), judged over the segment
            # (the truth's offset from home also carries the in-flight estimate error)
            assert abs(v.position[0] - x0) < 1.2, v.position[0] - x0
            await offboard.stop()
            await v.wait_for(lambda s: s.mode != "OFFBOARD", timeout=5)
            assert not v.failsafe

            await action.land()
            await v.wait_for(lambda s: s.landed, timeout=30)
            await _until(telemetry.in_air, lambda a: not a, timeout=10)
            await v.wait_for(lambda s: not s.armed, timeout=10)
            await _until(telemetry.armed, lambda a: not a, timeout=5)
            assert math.isclose(v.altitude, 0.0, abs_tol=0.05)
