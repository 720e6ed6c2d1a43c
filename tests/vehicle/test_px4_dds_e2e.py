"""PX4 over its uXRCE-DDS bridge, end to end against the simulator's DDS personality: a
mission through each PX4 message set the personality speaks (1.16 and main: topic names,
versions and layouts differ), two vehicles on one domain (namespaces rt/fmu and
rt/px4_1/fmu) flying at once from one event loop, the offboard heartbeat rule, and the
offboard-loss failsafe."""

from __future__ import annotations

import math
from typing import Any

import anyio
import pytest

from nectar_async.types import LocalTarget
from nectar_async.vehicle import connect

from .flight_helpers import SEQ_FAST, dds_domain, enu, flight, simulator

pytest.importorskip("cyclonedds")

pytestmark = [pytest.mark.flight, pytest.mark.timeout(120)]


@pytest.mark.parametrize("px4_version", ["1.16", "main"])
async def test_mission_through_each_message_set(px4_version: str) -> None:
    """takeoff, three move_to, move_velocity, land through px4dds:// against the message
    set of one PX4 line. Against main (home_position_v1, battery_status_v1), a transport
    built for 1.16 alone subscribed to home_position and never had a home: the first
    move_to failed with "no fresh gps pose" (issue 23)."""
    async with flight("px4", transport="dds", sim_kwargs={"px4_version": px4_version}) as (
        _sim, v, drone,
    ):  # fmt: skip
        t: Any = drone.transport
        assert t.message_set == px4_version
        home_v = 1 if px4_version == "main" else 0
        assert t.topic_versions["out/home_position"] == home_v
        assert t.topic_versions["out/battery_status"] == home_v
        assert await drone.takeoff(2.0)
        assert t.telemetry.home.value is not None and t.telemetry.rel_alt.value is not None
        assert t.telemetry.battery.value is not None
        start = enu(v)
        assert await drone.move_to(x=2.0)
        assert await drone.move_to(y=1.5)
        assert await drone.move_to(x=-1.0, z=0.5)
        # the truth, against PX4's wandering estimate (the recording): generous margins, the
        # point is that every call flew (1 m forward, 1.5 m left of the start, 0.5 m up)
        x, y, z = enu(v)
        assert math.hypot(x - start[0], y - start[1]) > 1.0
        assert z == pytest.approx(start[2] + 0.5, abs=0.6)
        assert await drone.move_velocity(vx=0.6, duration=1.5)
        moved = enu(v)
        assert math.hypot(moved[0] - x, moved[1] - y) > 0.4
        assert await drone.land()
        assert not v.armed or v.position[2] < 0.3
        assert t.silent_topics() == []


async def test_two_vehicles_on_one_domain_fly_concurrently() -> None:
    d = dds_domain()
    async with simulator("px4", count=2, spacing=5.0, transport="dds") as sim:
        results: dict[int, tuple[float, float, float]] = {}

        async def fly(i: int) -> None:
            v = sim.vehicles[i]
            url = f"px4dds://?domain={d}&instance={i}"
            async with connect(url, simulator=True, timeout=10.0,
                               sequencer_constants=SEQ_FAST) as drone:  # fmt: skip
                assert drone.transport.system_id == v.sysid  # its own namespace, not the other
                assert await drone.takeoff(1.5 + 0.7 * i)
                assert await drone.move_to(x=1.0)
                # judged by the estimate: in flight PX4's is off the truth by up to 0.9 m
                # vertically (px4-sih-1.16/altitude-in-flight.md)
                p, tk = drone.local_pose.value, drone.takeoff_pose
                assert p is not None and tk is not None
                results[i] = (p.x, p.y, p.z - tk.local.z)
                assert await drone.land()

        async with anyio.create_task_group() as tg:
            for i in range(2):
                tg.start_soon(fly, i)
        assert sorted(results) == [0, 1]
        for i, (_x, _y, z) in results.items():
            assert z == pytest.approx(1.5 + 0.7 * i, abs=0.25)
        # each drone flew its own vehicle (5 m apart): one took off lower than the other
        assert abs(results[1][2] - results[0][2]) > 0.4
        assert sim.dds_bridges[1].namespace == "rt/px4_1/fmu"


async def test_offboard_heartbeat_and_loss_failsafe() -> None:
    """A trajectory_setpoint without offboard_control_mode does not count (PX4 refuses
    OFFBOARD armed without the heartbeat); the drone's pump sends both; when the drone's
    context ends, the heartbeat stops and the offboard-loss failsafe fires."""
    async with flight("px4", transport="dds") as (sim, v, drone):
        t: Any = drone.transport
        bridge = sim.dds_bridges[0]
        assert await drone.takeoff(2.0, adjust_altitude=False)
        await anyio.sleep(1.5)  # the pump runs: no failsafe
        assert not v.failsafe and v.mode == "OFFBOARD"
        await drone.__aexit__(None, None, None)
        # setpoints alone, without their heartbeat: they do not keep OFFBOARD alive
        pose = t.telemetry.local_pose.value
        ts = t._types["trajectory_setpoint"]
        nan = math.nan

        def setpoint_only() -> None:
            sp = ts(timestamp=0, position=[pose.y, pose.x, -pose.z], velocity=[nan] * 3,
                    acceleration=[nan] * 3, jerk=[nan] * 3, yaw=nan, yawspeed=nan)  # fmt: skip
            t._writers["trajectory_setpoint"].write(sp)

        with anyio.fail_after(5.0):  # COM_OF_LOSS_T (1 s) after the last heartbeat
            while not v.failsafe:
                setpoint_only()
                await anyio.sleep(0.05)
        before = bridge.setpoints
        for _ in range(10):
            setpoint_only()
            await anyio.sleep(0.05)
        assert bridge.setpoints == before  # the heartbeat is stale: none is taken
        assert v.mode != "OFFBOARD"
        state = await t.telemetry.state.wait_for(lambda s: s.mode != "OFFBOARD", 3.0)
        assert state.mode == v.mode
        # the local setpoint intent sends both: the vehicle takes it again
        await t.send_local_target(LocalTarget(pose.x, pose.y, pose.z))
        await anyio.sleep(0.1)
        assert bridge.setpoints == before + 1


async def test_link_loss_is_seen_and_recovered() -> None:
    async with flight("px4", transport="dds") as (_sim, v, drone):
        t = drone.transport
        assert t.is_connected
        v.outage(4.5)
        state = await t.telemetry.state.wait_for(lambda s: not s.connected, 6.0)
        assert not state.connected and not t.is_connected and t.silence() > 2.5
        await t.telemetry.state.wait_for(lambda s: s.connected, 6.0)
        assert t.is_connected


async def test_another_process_on_the_loopback_domain() -> None:
    """PX4 and its agent are another process: the in-process loopback-only configuration
    discovers it over unicast on 127.0.0.1 (no multicast, no other interface)."""
    from nectar_async.interfaces import px4_dds
    from nectar_async.sim.process import SimProcess
    from nectar_async.transport.px4dds import Px4DdsTransport

    # its own domain, configured loopback (the workers' domains look for no other process)
    d = px4_dds.domain_for(96, px4_dds.LOOPBACK_CONFIG)
    extra = ["--dds", "--dds-domain", str(d), "--ekf-time", "1", "--boot-time", "0.3"]
    with SimProcess("px4", extra=extra):
        async with Px4DdsTransport(f"px4dds://?domain={d}") as t:
            state = await t.wait_connected(15.0)
            assert state.system_id == 1 and state.mode == "AUTO.LOITER"
            await t.set_mode("POSCTL")
            assert t.telemetry.state.value is not None
            assert t.telemetry.state.value.mode == "POSCTL"
            pose = await t.telemetry.local_pose.wait_value(10.0)
            assert abs(pose.z) < 1.0
