"""PymavlinkTransport against the built-in simulator over TCP, UDP and a serial pty.

Real MAVLink on real loopback sockets; ephemeral ports so the file runs under xdist.
Each test boots a fresh simulated vehicle with short boot/EKF times.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import AsyncIterator

import anyio
import pytest
from helpers import SIM_FAST, free_udp_port

from nectar_async.errors import CommandRejectedError, CommandTimeoutError, ParameterError
from nectar_async.transport.mavlink import PymavlinkTransport
from nectar_async.transport.mavlink.decode import geoid_height
from nectar_async.types import (
    Firmware,
    LandedState,
    LocalPose,
    LocalTarget,
    SensorOrientation,
    SystemStatus,
    TargetFrame,
    Vec3,
)

sim_mod = pytest.importorskip("nectar_async.sim.simulator")
Simulator = sim_mod.Simulator

pytestmark = pytest.mark.flight

FAST = {**SIM_FAST, "takeoff_spool_delay": 0.3}


@contextlib.asynccontextmanager
async def ardupilot(**opts: object) -> AsyncIterator[object]:
    async with Simulator(firmware="ardupilot", tcp_base_port=0, **{**FAST, **opts}) as sim:
        yield sim


@contextlib.asynccontextmanager
async def px4(**opts: object) -> AsyncIterator[tuple[object, int]]:
    port = free_udp_port()
    async with Simulator(
        firmware="px4", udp_local_base_port=0, udp_remote_base_port=port, **{**FAST, **opts}
    ) as sim:
        yield sim, port


async def ready(t: PymavlinkTransport) -> None:
    await t.wait_connected(5)
    await t.wait_streams_requested(10)
    await t.telemetry.local_pose.wait_value(10)


async def check_telemetry_enu(t: PymavlinkTransport) -> None:
    tel = t.telemetry
    for name in (
        "state",
        "attitude",
        "local_pose",
        "gps",
        "gps_info",
        "heading",
        "rel_alt",
        "rangefinder",
        "distance_sensors",
        "battery",
        "landed_state",
        "home",
        "origin",
    ):
        await getattr(tel, name).wait_value(10)
    state = tel.state.get()
    assert state.connected and state.system_id == t.system_id and state.firmware is t.firmware
    # yaw (ENU) and compass heading describe the same direction
    att = tel.attitude.get()
    assert (math.degrees(math.pi / 2 - att.yaw) - tel.heading.get() + 180) % 360 - 180 == (
        pytest.approx(0.0, abs=1.0)
    )
    gps = tel.gps.get()
    assert gps.amsl is not None and gps.relative_altitude is not None
    assert gps.altitude - gps.amsl == pytest.approx(geoid_height(gps.latitude, gps.longitude))
    home = tel.home.get()
    assert home.point.amsl is not None
    assert abs(gps.latitude - home.point.latitude) < 1e-4
    assert tel.landed_state.get() is LandedState.ON_GROUND
    down = [
        r for r in tel.distance_sensors.get().values() if r.orientation is SensorOrientation.DOWN
    ]
    assert down and tel.rangefinder.get() == down[0].distance
    assert tel.gps_info.get().fix >= 3
    assert tel.battery.get().voltage is not None and tel.battery.get().voltage > 5


# ------------------------------------------------------------------ ArduPilot over TCP


async def test_ardupilot_tcp_telemetry_commands_and_flight() -> None:
    async with ardupilot() as sim:
        v = sim.vehicles[0]
        async with PymavlinkTransport(v.connection_string) as t:
            await ready(t)
            assert t.firmware is Firmware.ARDUPILOT and t.system_id == 1
            assert t.capabilities is not None
            await check_telemetry_enu(t)
            with pytest.raises(ValueError, match="OFFBOARD"):
                await t.set_mode("OFFBOARD")
            with pytest.raises(CommandRejectedError) as rej:
                await t.send_command(31999)
            assert rej.value.result_name == "UNSUPPORTED"
            with pytest.raises(CommandRejectedError):  # takeoff while disarmed: FAILED
                await t.command_takeoff(2.0)
            await t.set_message_interval(30, 25.0)
            await t.set_mode("GUIDED")
            assert t.telemetry.state.get().mode == "GUIDED" and v.mode == "GUIDED"
            await t.arm()
            assert t.telemetry.state.get().armed and v.armed
            await t.command_takeoff(2.0)
            await t.telemetry.rel_alt.wait_for(lambda a: a > 1.8, 20)
            pose = t.telemetry.local_pose.get()
            assert pose.z == pytest.approx(t.telemetry.rel_alt.get(), abs=0.3)  # z up
            assert t.telemetry.rangefinder.get() > 1.5
            await t.telemetry.landed_state.wait_for(lambda s: s is LandedState.IN_AIR, 10)
            # fly east (ENU +x) with a LOCAL velocity, then north (+y) with a BODY one
            x0 = pose.x
            for _ in range(20):
                await t.send_velocity_target(Vec3(1.0, 0.0, 0.0), TargetFrame.LOCAL)
                await anyio.sleep(0.1)
            moved = t.telemetry.local_pose.get()
            assert moved.x - x0 > 0.8 and moved.velocity.x > 0.3
            e, n, _u = v.position
            assert moved.x == pytest.approx(e, abs=0.3) and moved.y == pytest.approx(n, abs=0.3)
            await t.send_local_target(LocalTarget(moved.x, moved.y + 2.0, 2.0, yaw=math.pi / 2))
            await t.telemetry.local_pose.wait_for(lambda p: p.y > moved.y + 1.5, 15)
            await t.command_rtl()
            await t.telemetry.state.wait_for(lambda s: s.mode == "RTL", 3)
            await t.command_land()
            await t.telemetry.state.wait_for(lambda s: s.mode == "LAND", 3)
            await t.telemetry.landed_state.wait_for(lambda s: s is LandedState.ON_GROUND, 30)
            assert t.link_stats().malformed == 0 and t.link_stats().received > 100


async def test_ardupilot_parameters() -> None:
    async with ardupilot() as sim:
        v = sim.vehicles[0]
        async with PymavlinkTransport(v.connection_string) as t:
            await t.wait_connected(5)
            assert await t.get_param("DISARM_DELAY") == 10.0  # INT8, C-cast
            assert await t.set_param("DISARM_DELAY", 5) == 5.0
            assert await t.get_param("DISARM_DELAY") == 5.0
            assert v.params.get("DISARM_DELAY") == 5  # the simulator really changed it
            assert await t.set_param("GUID_TIMEOUT", 2.5) == 2.5  # REAL32
            with pytest.raises(ParameterError, match="NO_SUCH_PARAM"):
                await t.get_param("NO_SUCH_PARAM", timeout=0.3)
            fractions: list[float] = []
            params = await t.get_all_params(progress=fractions.append)
            assert len(params) == t.protocol.param_count
            assert params["DISARM_DELAY"] == 5.0 and params["GUID_TIMEOUT"] == 2.5
            assert fractions[-1] == 1.0 and fractions == sorted(fractions)


async def test_ardupilot_rejections_retries_and_reboot() -> None:
    async with ardupilot() as sim:
        v = sim.vehicles[0]
        async with PymavlinkTransport(v.connection_string, command_timeout=0.3) as t:
            await ready(t)
            v.command_faults.refuse.append((400, 1))
            with pytest.raises(CommandRejectedError, match="TEMPORARILY_REJECTED"):
                await t.arm()
            v.set_packet_loss(uplink=1.0)
            with pytest.raises(CommandTimeoutError) as to:
                await t.send_command(31000)
            assert to.value.attempts == 5  # the default command_retries; the autopilot is heard
            v.set_packet_loss()
            # reboot: the TCP link drops, the client reconnects, notices the reboot
            # (boot time back to 0) and asks for its streams again
            await t.send_command(246, (1,))
            with anyio.fail_after(20):
                while t.reboot_count == 0:
                    await t.telemetry.attitude.next(5)
            link = t.connection.link
            assert getattr(link, "reconnects", 0) >= 1
            await t.telemetry.state.wait_for(lambda s: s.connected, 10)
            seq = t.telemetry.local_pose.sequence
            await t.telemetry.local_pose.wait_for(
                lambda _p: t.telemetry.local_pose.sequence > seq + 10, 10
            )


async def test_ardupilot_indoor_origin_and_vio() -> None:
    async with ardupilot(gps=False, vio=True) as sim:
        v = sim.vehicles[0]
        async with PymavlinkTransport(v.connection_string) as t:
            await t.wait_connected(5)
            await t.wait_streams_requested(10)
            await t.set_origin(-35.3632620, 149.1652373, 584.0)
            origin = t.telemetry.origin.get()
            assert origin.amsl == pytest.approx(584.0)
            assert origin.latitude == pytest.approx(-35.363262)
            vp = await t.telemetry.vision_pose.wait_value(10)  # ODOMETRY from compid 197
            e, n, _u = v.position
            assert vp.x == pytest.approx(e, abs=0.5) and vp.y == pytest.approx(n, abs=0.5)
            await t.send_vision_pose(LocalPose(Vec3(0.1, 0.2, 0.0), yaw=0.3))
            assert t.telemetry.vision_pose.get().position == Vec3(0.1, 0.2, 0.0)


# ------------------------------------------------------------------ PX4 over UDP


async def test_px4_udp_telemetry_commands_and_offboard() -> None:
    async with px4() as (sim, port):
        v = sim.vehicles[0]
        async with PymavlinkTransport(f"udpin://127.0.0.1:{port}") as t:
            await ready(t)
            assert t.firmware is Firmware.PX4
            await check_telemetry_enu(t)
            assert t.telemetry.state.get().mode == "AUTO.LOITER"
            with pytest.raises(ValueError, match="GUIDED"):
                await t.set_mode("GUIDED")
            await t.telemetry.state.wait_for(lambda s: s.system_status is SystemStatus.STANDBY, 10)
            await t.arm()
            await t.command_takeoff(2.5)
            await t.telemetry.state.wait_for(lambda s: s.mode == "AUTO.TAKEOFF", 3)
            await t.telemetry.rel_alt.wait_for(lambda a: a > 2.0, 30)
            # OFFBOARD needs a setpoint stream first
            hold = t.telemetry.local_pose.get()
            target = LocalTarget(hold.x + 2.0, hold.y, hold.z, yaw=hold.yaw)

            async def pump() -> None:
                while True:
                    await t.send_local_target(target)
                    await anyio.sleep(0.05)

            async with anyio.create_task_group() as tg:
                tg.start_soon(pump)
                await anyio.sleep(0.3)
                await t.set_mode("OFFBOARD")
                await t.telemetry.local_pose.wait_for(lambda p: p.x > hold.x + 1.5, 20)
                e, n, _u = v.position
                now = t.telemetry.local_pose.get()
                # the EKF's position against the truth: PX4 SIH's in flight is off by up to
                # 0.8 m horizontally (altitude-in-flight.md), which the simulator reproduces
                assert (now.x, now.y) == pytest.approx((e, n), abs=0.9)
                await t.command_land()
                tg.cancel_scope.cancel()
            await t.telemetry.state.wait_for(lambda s: s.mode == "AUTO.LAND", 3)
            await t.telemetry.landed_state.wait_for(lambda s: s is LandedState.ON_GROUND, 40)
            await t.command_rtl()  # accepted on the ground too (mode -> AUTO.RTL)


async def test_px4_parameters_bytewise() -> None:
    async with px4() as (_sim, port), PymavlinkTransport(f"udpin://127.0.0.1:{port}") as t:
        await t.wait_connected(5)
        await t.wait_streams_requested(10)
        assert t.protocol.param_encoding.value == "bytewise"
        assert await t.get_param("MAV_SYS_ID") == 1.0  # INT32, bytewise on the wire
        assert await t.set_param("COM_OBL_RC_ACT", 2) == 2.0
        assert await t.get_param("COM_OBL_RC_ACT") == 2.0
        assert await t.set_param("MPC_XY_CRUISE", 3.5) == 3.5
        params = await t.get_all_params()
        assert "_HASH_CHECK" not in params
        # the simulator's table also lists _HASH_CHECK as a real entry (see the report)
        assert len(params) in (t.protocol.param_count, t.protocol.param_count - 1)
        assert params["MAV_SYS_ID"] == 1.0 and params["COM_OBL_RC_ACT"] == 2.0


# ------------------------------------------------------------------ serial pty bridged to TCP


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pty")
async def test_serial_pty_to_ardupilot() -> None:
    async with ardupilot() as sim:
        v = sim.vehicles[0]
        master, slave = os.openpty()
        stream = await anyio.connect_tcp("127.0.0.1", v.tcp_port)

        async def pty_to_tcp() -> None:
            while True:
                await anyio.wait_readable(master)
                try:
                    data = os.read(master, 4096)
                except OSError:
                    return
                await stream.send(data)

        async def tcp_to_pty() -> None:
            async for data in stream:
                os.write(master, data)

        try:
            async with anyio.create_task_group() as tg:
                tg.start_soon(pty_to_tcp)
                tg.start_soon(tcp_to_pty)
                async with PymavlinkTransport(f"{os.ttyname(slave)},115200") as t:
                    await ready(t)
                    await check_telemetry_enu(t)
                    assert await t.get_param("DISARM_DELAY") == 10.0
                    await t.set_mode("GUIDED")
                    await t.arm()
                    await t.disarm()
                    assert not t.telemetry.state.get().armed
                tg.cancel_scope.cancel()
        finally:
            await stream.aclose()
            os.close(master)
            os.close(slave)
