"""PymavlinkTransport against tiny pymavlink autopilots on real UDP sockets.

Covers what the simulator does not exercise: setpoint encoding on the wire,
signing, raw listeners, malformed input, a swarm behind one port, link loss.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
from collections.abc import AsyncIterator

import anyio
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.errors import NotConnectedError
from nectar_async.transport.mavlink import MavlinkConnection, PymavlinkTransport, discover_vehicles
from nectar_async.types import GlobalTarget, LocalPose, LocalTarget, TargetFrame, Vec3

from .mavwire import UdpAutopilot

pytestmark = [pytest.mark.flight]

KEY = hashlib.sha256(b"nectar test key").digest()
QUIET = {name: None for name in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
         "GPS_RAW_INT", "SYS_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION",
         "DISTANCE_SENSOR", "BATTERY_STATUS", "VFR_HUD")}  # fmt: skip


async def _start(ap: UdpAutopilot, tg: anyio.abc.TaskGroup, t: PymavlinkTransport) -> None:
    addr = t.connection.link.local_address
    assert addr is not None
    tg.start_soon(ap.run, addr[1])


async def wait_until(pred: object, timeout: float = 5.0) -> None:
    with anyio.fail_after(timeout):
        while not pred():  # type: ignore[operator]  # noqa: ASYNC110
            await anyio.sleep(0.01)


@contextlib.asynccontextmanager
async def running_pair() -> AsyncIterator[tuple[PymavlinkTransport, UdpAutopilot]]:
    ap = UdpAutopilot(1)
    async with anyio.create_task_group() as tg:
        async with PymavlinkTransport("udpin://127.0.0.1:0", stream_rates=QUIET) as t:
            await _start(ap, tg, t)
            await t.wait_connected(5)
            yield t, ap
        tg.cancel_scope.cancel()


async def test_commands_and_arm_confirmation() -> None:
    async with running_pair() as (t, ap):
        await t.arm()
        assert t.telemetry.state.get().armed
        res = await t.send_command(31000, (1, 2, 3))
        assert res.result == 0
        await t.disarm(force=True)
        arm_cmds = [m for m in ap.of_type("COMMAND_LONG") if m.command == 400]
        assert [(m.param1, m.param2) for m in arm_cmds][-1] == (0.0, 21196.0)
        # the GCS heartbeat reached the autopilot
        await wait_until(lambda: ap.of_type("HEARTBEAT"), 3)
        gcs = ap.of_type("HEARTBEAT")
        assert gcs[0].type == mavlink.MAV_TYPE_GCS and gcs[0]._header.srcSystem == 255


async def test_setpoints_on_the_wire() -> None:
    async with running_pair() as (t, ap):
        await t.send_velocity_target(Vec3(1.0, 0.5, 0.25), TargetFrame.BODY, yaw_rate=0.2)
        await t.send_velocity_target(Vec3(1.0, 2.0, -0.5), TargetFrame.LOCAL, yaw=0.0)
        await t.send_local_target(LocalTarget(3.0, 4.0, 5.0, yaw=math.pi / 2))
        await t.send_local_target(LocalTarget(1.0, 0.0, 0.0))
        await t.send_global_target(GlobalTarget(-35.3632620, 149.1652373, 600.5, yaw=math.pi))
        await t.send_vision_pose(LocalPose(Vec3(1.0, 2.0, 3.0), yaw=0.0, pitch=0.1))
        await wait_until(lambda: len(ap.of_type("SET_POSITION_TARGET_LOCAL_NED")) == 4)
        await wait_until(lambda: ap.of_type("SET_POSITION_TARGET_GLOBAL_INT"))
        await wait_until(lambda: ap.of_type("VISION_POSITION_ESTIMATE"))
        body, local, pos, pos_noyaw = ap.of_type("SET_POSITION_TARGET_LOCAL_NED")
        assert body.coordinate_frame == mavlink.MAV_FRAME_BODY_NED and body.type_mask == 0x5C7
        assert (body.vx, body.vy, body.vz) == pytest.approx((1.0, -0.5, -0.25))  # FLU -> FRD
        assert body.yaw_rate == pytest.approx(-0.2)  # ENU ccw -> NED cw
        assert local.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED and local.type_mask == 0x9C7
        assert (local.vx, local.vy, local.vz) == pytest.approx((2.0, 1.0, 0.5))  # ENU -> NED
        assert local.yaw == pytest.approx(math.pi / 2)  # ENU East = NED +pi/2
        assert pos.type_mask == 0x9F8 and (pos.x, pos.y, pos.z) == pytest.approx((4.0, 3.0, -5.0))
        assert pos.yaw == pytest.approx(0.0, abs=1e-6)  # ENU North = NED 0
        assert pos_noyaw.type_mask == 0xDF8
        (glob,) = ap.of_type("SET_POSITION_TARGET_GLOBAL_INT")
        assert glob.coordinate_frame == mavlink.MAV_FRAME_GLOBAL_INT and glob.type_mask == 0x9F8
        assert (glob.lat_int, glob.lon_int, glob.alt) == (
            -353632620,
            1491652373,
            pytest.approx(600.5),
        )
        assert glob.yaw == pytest.approx(-math.pi / 2)  # ENU West = NED -pi/2
        (vis,) = ap.of_type("VISION_POSITION_ESTIMATE")
        assert (vis.x, vis.y, vis.z) == pytest.approx((2.0, 1.0, -3.0))
        assert (vis.pitch, vis.yaw) == pytest.approx((-0.1, math.pi / 2))
        assert t.telemetry.vision_pose.get().position == Vec3(1.0, 2.0, 3.0)


async def test_non_finite_never_reaches_the_wire() -> None:
    async with running_pair() as (t, ap):
        with pytest.raises(ValueError, match=r"velocity\.y"):
            await t.send_velocity_target(Vec3(0.0, math.nan, 0.0), TargetFrame.BODY)
        with pytest.raises(ValueError, match="yaw_rate"):
            await t.send_velocity_target(Vec3(), TargetFrame.LOCAL, yaw_rate=math.inf)
        with pytest.raises(ValueError, match=r"pose\.yaw"):
            await t.send_vision_pose(LocalPose(Vec3(), yaw=math.nan))
        with pytest.raises(ValueError, match="altitude"):
            await t.command_takeoff(math.nan)
        with pytest.raises(ValueError, match=r"BODY or TargetFrame\.LOCAL"):
            await t.send_velocity_target(Vec3(), TargetFrame.GLOBAL)
        with pytest.raises(ValueError, match="unknown ardupilot flight mode"):
            await t.set_mode("OFFBOARD")
        await anyio.sleep(0.05)
        assert not ap.of_type("SET_POSITION_TARGET_LOCAL_NED")
        assert not ap.of_type("VISION_POSITION_ESTIMATE") and t.telemetry.vision_pose.value is None
        assert not [m for m in ap.of_type("COMMAND_LONG") if m.command in (22, 176)]


async def test_raw_listener_and_malformed_bytes() -> None:
    async with running_pair() as (t, ap):
        seen: list[tuple[bytes, float, bool]] = []
        t.add_raw_listener(lambda b, ts, incoming: seen.append((b, ts, incoming)))
        await t.send_command(31000)
        await wait_until(lambda: any(i for _, _, i in seen) and any(not i for _, _, i in seen))
        assert all(b[0] == 0xFD for b, _, _ in seen)  # whole MAVLink 2 packets
        assert all(ts > 1.6e9 for _, ts, _ in seen)  # unix time
        t.remove_raw_listener(seen.append)  # not registered: harmless
        before = t.link_stats().malformed
        async with ap.send_lock:  # the peer's own tasks send on this socket too
            await ap.sock.sendto(b"\xfd\x09garbage-garbage-garbage", "127.0.0.1", ap.port)
            await ap.sock.sendto(b"\x00\x01\x02", "127.0.0.1", ap.port)
        await wait_until(lambda: t.link_stats().malformed > before)
        res = await t.send_command(31000)  # the link still works
        assert res.result == 0


async def test_link_lost_and_back() -> None:
    ap = UdpAutopilot(3)
    async with anyio.create_task_group() as tg:
        async with PymavlinkTransport(
            "udpin://127.0.0.1:0", stream_rates=QUIET, link_timeout=0.5
        ) as t:
            await _start(ap, tg, t)
            await t.wait_connected(5)
            assert t.system_id == 3 and t.is_connected
            ap.beating = False
            s = await t.telemetry.state.wait_for(lambda s: not s.connected, 5)
            assert s.system_id == 3 and not t.is_connected
            ap.beating = True
            await t.wait_connected(5)
            assert t.is_connected
        tg.cancel_scope.cancel()


async def test_signing_required() -> None:
    signed = UdpAutopilot(1, signing_key=KEY, require_signing=True)
    async with anyio.create_task_group() as tg:
        async with PymavlinkTransport(
            "udpin://127.0.0.1:0", stream_rates=QUIET, signing_key=KEY, require_signing=True
        ) as t:
            await _start(signed, tg, t)
            await t.wait_connected(5)
            await t.arm()  # our COMMAND_LONG passed the autopilot's signature check
            assert signed.rejected == 0 and all(m._signed for m in signed.received)
        tg.cancel_scope.cancel()
    unsigned = UdpAutopilot(1)
    async with anyio.create_task_group() as tg:
        async with PymavlinkTransport(
            "udpin://127.0.0.1:0", stream_rates=QUIET, signing_key=KEY, require_signing=True
        ) as t:
            await _start(unsigned, tg, t)
            with pytest.raises(NotConnectedError):
                await t.wait_connected(0.5)
            assert t.link_stats().signature_rejected >= 3
        tg.cancel_scope.cancel()
    wrong = UdpAutopilot(1, signing_key=hashlib.sha256(b"other").digest())
    async with anyio.create_task_group() as tg:
        async with PymavlinkTransport(
            "udpin://127.0.0.1:0", stream_rates=QUIET, signing_key=KEY, require_signing=True
        ) as t:
            await _start(wrong, tg, t)
            with pytest.raises(NotConnectedError):
                await t.wait_connected(0.5)
            assert t.link_stats().signature_rejected >= 3
        tg.cancel_scope.cancel()


def test_signing_options_validated() -> None:
    with pytest.raises(ValueError, match="32 bytes"):
        PymavlinkTransport("udp://:0", signing_key=b"short")
    with pytest.raises(ValueError, match="needs a signing_key"):
        PymavlinkTransport("udp://:0", require_signing=True)
    with pytest.raises(ValueError, match="port"):
        PymavlinkTransport("udp://:x")


async def test_swarm_behind_one_port() -> None:
    aps = [UdpAutopilot(sid, heartbeat_period=0.05) for sid in (7, 3, 5)]
    async with MavlinkConnection("udpin://127.0.0.1:0") as probe:
        port = (probe.link.local_address or ("", 0))[1]
    # the helper opens its own connection: give the autopilots that port
    async with anyio.create_task_group() as tg:
        for ap in aps:
            tg.start_soon(ap.run, port)
        async with discover_vehicles(
            f"udpin://127.0.0.1:{port}", count=3, timeout=5, stream_rates=QUIET
        ) as vehicles:
            assert [v.system_id for v in vehicles] == [3, 5, 7]
            async with anyio.create_task_group() as arms:
                for v in vehicles:
                    arms.start_soon(v.arm)
            by_id = {ap.system_id: ap for ap in aps}
            for v in vehicles:
                assert v.telemetry.state.get().armed
                cmds = by_id[v.system_id].of_type("COMMAND_LONG")
                assert {m.target_system for m in cmds} == {v.system_id}
        tg.cancel_scope.cancel()


async def test_discover_times_out_naming_what_it_found() -> None:
    ap = UdpAutopilot(4)
    async with MavlinkConnection("udpin://127.0.0.1:0") as probe:
        port = (probe.link.local_address or ("", 0))[1]
    async with anyio.create_task_group() as tg:
        tg.start_soon(ap.run, port)
        with pytest.raises(NotConnectedError, match=r"found 1 autopilot\(s\) \[4\]"):
            async with discover_vehicles(f"udpin://127.0.0.1:{port}", count=2, timeout=0.7):
                pass
        tg.cancel_scope.cancel()
