"""MavsdkTransport (the transport contract on MAVSDK 4.x) against the built-in simulator.

Both personalities: PX4 over UDP (MAVSDK ``udpout://`` to the vehicle's port, which
answers whoever talks to it), ArduPilot over TCP (``tcpout://``). Real sockets,
ephemeral ports (xdist-safe), every wait bounded. The simulator's ground truth
(``v.position`` ENU, ``v.yaw`` ENU, ``v.heading_deg``, ``v.geodetic``) is the
reference for the signs of what arrives through MAVSDK.
"""

from __future__ import annotations

import contextlib
import math
import socket
import threading
from collections.abc import AsyncIterator
from typing import Any

import anyio
import pytest
from helpers import SIM_FAST, free_udp_port, sim_ports

from nectar_async.errors import (
    CapabilityNotSupportedError,
    CommandRejectedError,
    NotConnectedError,
    ParameterError,
    TransportClosedError,
)
from nectar_async.frames import wrap_pi
from nectar_async.transport.base import Feature
from nectar_async.transport.mavsdk import convert, parse_mavsdk_url
from nectar_async.types import (
    Firmware,
    GlobalTarget,
    LandedState,
    LocalPose,
    LocalTarget,
    SensorOrientation,
    SystemStatus,
    TargetFrame,
    Vec3,
)

sim_mod = pytest.importorskip("nectar_async.sim.simulator")
pytest.importorskip("mavsdk")
from nectar_async.transport.mavsdk import MavsdkTransport  # noqa: E402

Simulator = sim_mod.Simulator

pytestmark = [pytest.mark.flight, pytest.mark.timeout(60)]

FAST: dict[str, Any] = {**SIM_FAST, "takeoff_spool_delay": 0.3, "land_detect_delay": 0.5}
FIRMWARES = ["ardupilot", "px4"]


@contextlib.asynccontextmanager
async def session(
    firmware: str, transport_kwargs: dict[str, Any] | None = None, **opts: Any
) -> AsyncIterator[tuple[Any, MavsdkTransport]]:
    """(sim vehicle 0, running transport with a heartbeat and a ready EKF)."""
    async with Simulator(firmware=firmware, **sim_ports(firmware), **{**FAST, **opts}) as sim:
        v = sim.vehicles[0]
        async with MavsdkTransport("mavsdk:" + v.mavsdk_address, **(transport_kwargs or {})) as t:
            await t.wait_connected(10)
            if opts.get("gps", True):
                await v.wait_for(lambda s: s.ekf_ready, timeout=10)
            yield v, t


async def _arm_when_ready(t: MavsdkTransport, timeout: float = 10.0) -> None:
    """Arming is refused until the autopilot's pre-arm checks pass: retry."""
    with anyio.fail_after(timeout):
        while True:
            try:
                await t.arm()
                return
            except CommandRejectedError:
                await anyio.sleep(0.3)


def _angle_close(a: float, b: float, tol: float) -> bool:
    return abs(wrap_pi(a - b)) < tol


# ----------------------------------------------------------------------- no simulator


def test_connection_urls() -> None:
    assert parse_mavsdk_url("mavsdk:udpin://0.0.0.0:14540") == "udpin://0.0.0.0:14540"
    assert parse_mavsdk_url("mavsdk:tcpout://127.0.0.1:5760") == "tcpout://127.0.0.1:5760"
    assert parse_mavsdk_url("udpout://127.0.0.1:14580") == "udpout://127.0.0.1:14580"
    assert parse_mavsdk_url("udp://:14540") == "udp://:14540"
    assert parse_mavsdk_url("serial:///dev/ttyACM0:57600") == "serial:///dev/ttyACM0:57600"
    for bad in (
        "",
        "mavsdk:",
        "tcp:127.0.0.1:5760",  # pymavlink style
        "mavsdk:udpin://0.0.0.0",  # no port
        "udpin://0.0.0.0:99999",
        "tcpout://:5760",  # no remote host
        "mavsdk:http://example.com:80",
        "serial://",
    ):
        with pytest.raises(ValueError, match=r"MAVSDK|port|host|expected"):
            parse_mavsdk_url(bad)
    # malformed: refused by the constructor, before anything is opened
    with pytest.raises(ValueError, match="not a MAVSDK URL"):
        MavsdkTransport("tcp:127.0.0.1:5760")
    with pytest.raises(ValueError, match="system_id"):
        MavsdkTransport("udpin://0.0.0.0:14540", system_id=0)


def test_frame_conversions() -> None:
    # LOCAL_POSITION_NED north 1, east 2, down -3 -> ENU (2, 1, 3)
    pose = convert.pose_from_ned((1.0, 2.0, -3.0), (0.5, -0.5, 1.0), 0.1, -0.2, 0.3, 5.0)
    assert pose.position == Vec3(2.0, 1.0, 3.0)
    assert pose.velocity == Vec3(-0.5, 0.5, -1.0)
    # NED yaw 0 (north) -> ENU pi/2; pitch and the pitch/yaw rates negated (FRD -> FLU), as
    # the MAVLink decoder does with ATTITUDE
    att, heading = convert.attitude_from_frd(10.0, 5.0, 0.0, 0.1, 0.2, 0.3, 1.0)
    assert att.yaw == pytest.approx(math.pi / 2)
    assert att.roll == pytest.approx(math.radians(10.0))
    assert att.pitch == pytest.approx(-math.radians(5.0))
    assert (att.roll_rate, att.pitch_rate, att.yaw_rate) == (0.1, -0.2, -0.3)
    assert heading == 0.0
    _, heading_east = convert.attitude_from_frd(0.0, 0.0, 90.0, 0, 0, 0, 1.0)
    assert heading_east == pytest.approx(90.0)
    # LOCAL velocity east, heading held: NED (0, 1, 0) with the current yaw in NED degrees
    kind, n, e, d, yaw_deg = convert.velocity_setpoint(
        Vec3(1.0, 0.0, 0.5), body=False, current_yaw=0.0, yaw=None, yaw_rate=0.0
    )
    assert (kind, n, e, d) == ("ned", 0.0, 1.0, -0.5)
    assert yaw_deg == pytest.approx(90.0)  # ENU yaw 0 (east) = NED 90
    # a yaw rate: body velocity (FRD), counter-clockwise -> negative yawspeed
    kind, f, r, d, rate = convert.velocity_setpoint(
        Vec3(1.0, 0.0, 0.0), body=False, current_yaw=math.pi / 2, yaw=None, yaw_rate=0.5
    )
    assert kind == "body"
    assert (f, r, d) == pytest.approx((0.0, 1.0, 0.0), abs=1e-9)  # east seen facing north
    assert rate == pytest.approx(-math.degrees(0.5))
    # BODY left (FLU +y) -> FRD right negative
    kind, f, r, d, rate = convert.velocity_setpoint(
        Vec3(0.0, 1.0, 1.0), body=True, current_yaw=1.0, yaw=None, yaw_rate=None
    )
    assert (kind, f, r, d, rate) == ("body", 0.0, -1.0, -1.0, -0.0)
    # BODY offsets facing north: 1 m forward is 1 m north
    world, yaw = convert.body_offset_to_world(
        Vec3(1.0, 0.0, 0.5), Vec3(3.0, 4.0, 2.0), math.pi / 2, 0.5
    )
    assert (world.x, world.y, world.z) == pytest.approx((3.0, 5.0, 2.5))
    assert yaw == pytest.approx(math.pi / 2 + 0.5)
    assert convert.position_setpoint(Vec3(1.0, 2.0, 3.0), 0.0) == pytest.approx(
        (2.0, 1.0, -3.0, 90.0)
    )
    ned, angles = convert.pose_to_ned(
        LocalPose(Vec3(1.0, 2.0, 3.0), math.pi / 2, roll=0.1, pitch=0.2)
    )
    assert ned == (2.0, 1.0, -3.0)
    assert angles == pytest.approx((0.1, -0.2, 0.0))


async def test_not_started_and_stopped() -> None:
    t = MavsdkTransport("mavsdk:udpin://127.0.0.1:1")
    with pytest.raises(TransportClosedError):
        await t.wait_connected(0.1)
    with pytest.raises(TransportClosedError):
        await t.arm()
    await t.stop()  # idempotent, also before start
    with pytest.raises(TransportClosedError):
        await t.start()


async def test_stop_in_a_cancelled_scope_releases_mavsdk() -> None:
    """A transport stopped while its caller is being cancelled (a sibling task failed)
    still destroys its native MAVSDK instance. Left to the garbage collector, that
    instance's destructor ran mid-way through a later test and aborted the process."""
    t = MavsdkTransport(f"mavsdk:udpin://127.0.0.1:{free_udp_port()}")
    await t.start()
    native = t._mavsdk
    assert native is not None and native._handle
    release = threading.Event()
    async with anyio.create_task_group() as tg:  # a MAVSDK call still in its worker thread
        tg.start_soon(t._calls.run, release.wait, 5.0)
        await anyio.sleep(0.05)
        assert t._calls.in_flight == 1
        threading.Timer(0.3, release.set).start()
        with anyio.CancelScope() as scope:
            scope.cancel()
            await t.stop()  # waits for the call, then destroys
    assert native._handle is None  # destroyed, not left for __del__
    assert t._mavsdk is None


async def test_a_port_in_use_fails_start_and_releases_mavsdk() -> None:
    """udpin on a port another socket holds: NotConnectedError naming the address, and
    the native instance of the failed start is destroyed on the spot."""
    import mavsdk.mavsdk as native_mod

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", 0))
        port = held.getsockname()[1]
        before = set(native_mod._live_instances)
        t = MavsdkTransport(f"mavsdk:udpin://127.0.0.1:{port}")
        with pytest.raises(NotConnectedError, match=str(port)):
            await t.start()
    assert set(native_mod._live_instances) <= before
    with pytest.raises(TransportClosedError):
        await t.start()


# ----------------------------------------------------------------------- on the ground


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_telemetry_params_and_refusals_on_the_ground(firmware: str) -> None:
    px4 = firmware == "px4"
    async with session(firmware) as (v, t):
        tel = t.telemetry
        fw = Firmware.PX4 if px4 else Firmware.ARDUPILOT
        assert t.firmware is fw
        assert t.system_id == 1
        state = await tel.state.wait_for(lambda s: s.connected, 5)
        # the mode *names* of the MAVLink codecs, from the heartbeat
        assert state.mode == ("AUTO.LOITER" if px4 else "STABILIZE")
        assert state.mode == v.mode
        assert state.firmware is fw and not state.armed
        assert state.system_status is SystemStatus.STANDBY
        assert t.is_connected and t.silence() < 1.0

        # every topic arrives, in ENU, matching the truth
        pose = await tel.local_pose.wait_value(5)
        assert pose.z == pytest.approx(v.estimate[2], abs=0.3)
        att = await tel.attitude.wait_value(5)
        assert _angle_close(att.yaw, v.yaw, 0.05)
        assert _angle_close(pose.yaw, v.yaw, 0.05)
        heading = await tel.heading.wait_value(5)
        assert abs((heading - v.heading_deg + 180.0) % 360.0 - 180.0) < 3.0
        gps = await tel.gps.wait_value(5)
        lat, lon, amsl, ellipsoid = v.geodetic
        assert (gps.latitude, gps.longitude) == pytest.approx((lat, lon), abs=2e-6)
        assert gps.amsl == pytest.approx(amsl, abs=0.5)
        assert gps.altitude == pytest.approx(ellipsoid, abs=0.5)  # ellipsoid = AMSL + geoid
        assert (await tel.rel_alt.wait_value(5)) == pytest.approx(0.0, abs=0.3)
        info = await tel.gps_info.wait_value(5)
        assert info.fix >= 3 and info.satellites > 0
        home = await tel.home.wait_value(5)
        assert home.point.latitude == pytest.approx(lat, abs=2e-6)
        origin = await tel.origin.wait_value(5)
        assert origin.amsl is not None
        assert (await tel.landed_state.wait_value(5)) is LandedState.ON_GROUND
        battery = await tel.battery.wait_value(5)
        assert battery.voltage and battery.voltage > 10 and battery.remaining == 1.0
        sensors = await tel.distance_sensors.wait_value(5)
        down = [r for r in sensors.values() if r.orientation is SensorOrientation.DOWN]
        assert down and down[0].max_distance > 1.0
        assert (await tel.rangefinder.wait_value(5)) == pytest.approx(v.agl, abs=0.2)

        # stream(): every typed value as (topic, value)
        seen: set[str] = set()
        with anyio.fail_after(5):
            async for name, _value in t.stream():
                seen.add(name)
                if {"attitude", "local_pose", "gps", "state"} <= seen:
                    break
        stats = t.link_stats()
        assert stats.received > 50 and stats.sent > 0

        # parameters: float and int, list, unknown name, non-integral int
        fname, iname, ivalue = (
            ("MPC_XY_CRUISE", "COM_OBL_RC_ACT", 1) if px4 else ("WP_SPD", "RTL_ALT", 1600)
        )
        assert await t.get_param(fname) == pytest.approx(v.params[fname])
        assert await t.set_param(fname, 4.5) == 4.5
        assert v.params[fname] == pytest.approx(4.5)
        assert await t.set_param(iname, ivalue) == ivalue
        assert v.params[iname] == ivalue
        assert await t.get_param(iname) == ivalue
        with pytest.raises(ParameterError, match="integer"):
            await t.set_param(iname, ivalue + 0.5)
        with pytest.raises(ParameterError):
            await t.get_param("NO_SUCH_PARAM", timeout=1.0)
        every = await t.get_all_params(timeout=20)
        assert len(every) > 500 and every[fname] == pytest.approx(4.5)

        # stream rates through Telemetry set_rate_*
        await t.set_stream_rate("attitude", 10.0)
        with pytest.raises(ValueError, match="no stream rate"):
            await t.set_stream_rate("bogus", 1.0)

        # what MAVSDK cannot carry raises before anything is sent
        with pytest.raises(CapabilityNotSupportedError, match="origin"):
            await t.set_stream_rate("origin", 1.0)
        with pytest.raises(CapabilityNotSupportedError, match="horizontal"):
            await t.change_speed(1.0, "up")
        if px4:
            assert t.capabilities.supports(Feature.ACTUATORS)
            await t.set_actuator(2, 0.5)
            assert v.actuators.get(2) == pytest.approx(0.5)
        else:
            assert not t.capabilities.supports(Feature.ACTUATORS)
            with pytest.raises(CapabilityNotSupportedError, match="DO_SET_SERVO"):
                await t.set_actuator(2, 0.5)
            assert v.servos == {}  # nothing was sent
        await t.set_gripper(True, instance=1)
        assert v.grippers.get(1) == 1
        await t.change_speed(3.0, "horizontal")
        assert v.ap.speed_override == pytest.approx(3.0)

        # non-finite setpoints never reach MAVSDK
        sent = t.link_stats().sent
        with pytest.raises(ValueError):
            await t.send_velocity_target(Vec3(math.nan, 0.0, 0.0), TargetFrame.LOCAL)
        with pytest.raises(ValueError):
            await t.send_velocity_target(Vec3(), TargetFrame.BODY, yaw_rate=math.inf)
        with pytest.raises(ValueError):
            await t.send_vision_pose(LocalPose(Vec3(0.0, 0.0, math.inf)))
        assert t.link_stats().sent == sent

        # vision pose: ENU in, the autopilot sees the same ENU point
        await t.send_vision_pose(LocalPose(Vec3(1.0, 2.0, 3.0), yaw=0.3))
        await v.wait_for(lambda s: s.ap.vision_pos is not None, timeout=2)
        assert v.ap.vision_pos == pytest.approx((1.0, 2.0, 3.0))
        assert tel.vision_pose.value is not None

        # the EKF already has a GPS origin: a different one is refused (kept origin)
        with pytest.raises(CommandRejectedError, match="kept origin"):
            await t.set_origin(lat + 0.01, lon, amsl)

        # a refused command raises (the autopilot answers FAILED)
        v.refuse_next_command(4, command=400)
        with pytest.raises(CommandRejectedError, match="arm"):
            await t.arm()
        assert not v.armed
        # an unknown mode name
        with pytest.raises(ValueError, match="unknown"):
            await t.set_mode("NOT_A_MODE")

        if not px4:
            # ArduPilot reboots: the TCP link drops, MAVSDK reconnects, the autopilot has
            # forgotten every stream rate; the stalled ATTITUDE makes the transport ask again
            v.reboot(0.5)
            await v.wait_for(lambda _s: tel.attitude.age() > 1.0, timeout=3)
            await tel.attitude.next(8)


async def test_ekf_origin_indoor() -> None:
    """Without GPS the client sets the EKF origin; it comes back on the origin topic."""
    async with session("ardupilot", gps=False) as (_v, t):
        assert t.telemetry.origin.value is None
        await t.set_origin(47.1, 8.2, 410.0)
        origin = t.telemetry.origin.value
        assert origin is not None
        assert (origin.latitude, origin.longitude, origin.amsl) == pytest.approx(
            (47.1, 8.2, 410.0), abs=1e-6
        )


async def test_link_loss_reboot_and_return() -> None:
    """An outage: ``connected=False`` on the state topic after ``link_timeout``, back with the
    next heartbeat; ``silence`` counts the quiet time. A reboot is counted (the boot time
    went back) and the telemetry comes back."""
    async with session("px4", transport_kwargs={"link_timeout": 1.0}) as (v, t):
        state = t.telemetry.state
        v.outage(2.0)
        lost = await state.wait_for(lambda s: not s.connected, 3)
        assert lost.mode == "AUTO.LOITER"  # the last known state, marked disconnected
        assert not t.is_connected and t.silence() >= 1.0
        await state.wait_for(lambda s: s.connected, 4)
        assert t.is_connected and t.silence() < 1.0
        assert t.reboots == 0
        v.reboot(0.5)
        await state.wait_for(lambda _s: t.reboots == 1, 5)
        await t.telemetry.attitude.next(2)


# ----------------------------------------------------------------------- flights


async def _velocity_leg(
    t: MavsdkTransport, v: Any, velocity: Vec3, frame: TargetFrame, seconds: float
) -> tuple[float, float]:
    """Fly ``velocity`` for ``seconds``, stop; the true (dx, dy) it moved."""
    x0, y0, _ = v.position
    await t.send_velocity_target(velocity, frame, yaw_rate=0.0)
    await anyio.sleep(seconds)
    moving = t.telemetry.local_pose.value
    assert moving is not None
    await t.send_velocity_target(Vec3(), TargetFrame.LOCAL, yaw_rate=0.0)
    await anyio.sleep(0.5)
    x1, y1, _ = v.position
    # the EKF velocity has the signs of the truth
    dx, dy = x1 - x0, y1 - y0
    if abs(dx) > 1.0:
        assert math.copysign(1.0, moving.velocity.x) == math.copysign(1.0, dx)
    if abs(dy) > 1.0:
        assert math.copysign(1.0, moving.velocity.y) == math.copysign(1.0, dy)
    return dx, dy


async def test_px4_flight() -> None:
    async with session("px4") as (v, t):
        tel = t.telemetry
        await t.set_param("COM_DISARM_LAND", 0.5)  # disarm soon after landing
        await _arm_when_ready(t)
        assert v.armed
        await t.command_takeoff(1.5)  # Action.takeoff: AUTO.TAKEOFF to MIS_TAKEOFF_ALT
        assert v.params["MIS_TAKEOFF_ALT"] == pytest.approx(1.5)
        await tel.landed_state.wait_for(lambda s: s is LandedState.IN_AIR, 10)
        await tel.local_pose.wait_for(lambda p: p.z > 1.3, 10)
        assert tel.local_pose.get().z == pytest.approx(v.estimate[2], abs=0.3)  # z up

        # the autopilot refuses to disarm in the air: raised, not swallowed
        with pytest.raises(CommandRejectedError, match="disarm"):
            await t.disarm()
        assert v.armed

        # OFFBOARD needs a setpoint first (MAVSDK's Offboard.start)
        await t.send_velocity_target(Vec3(), TargetFrame.LOCAL, yaw_rate=0.0)
        await t.set_mode("OFFBOARD")
        assert v.mode == "OFFBOARD"
        dx, dy = await _velocity_leg(t, v, Vec3(1.5, 0.0, 0.0), TargetFrame.LOCAL, 1.5)
        # east; PX4 covers only part of a local-frame velocity (recorded 19-73 % of the
        # commanded distance, docs/simulator.md): 2.25 m commanded, at least 0.5 m flown
        assert 0.5 < dx < 3.0 and abs(dy) < 0.8
        # facing north (yaw +90°): body forward is north
        assert _angle_close(v.yaw, math.pi / 2, 0.2)
        dx, dy = await _velocity_leg(t, v, Vec3(1.5, 0.0, 0.0), TargetFrame.BODY, 1.5)
        assert 1.0 < dy < 3.0 and abs(dx) < 0.8

        # a position setpoint with a yaw: turn to face east (ENU yaw 0)
        p = tel.local_pose.get()
        await t.send_local_target(LocalTarget(p.x, p.y, p.z, yaw=0.0))
        await tel.attitude.wait_for(lambda a: _angle_close(a.yaw, 0.0, 0.1), 8)
        assert _angle_close(v.yaw, 0.0, 0.15)
        assert abs((tel.heading.get() - 90.0 + 180.0) % 360.0 - 180.0) < 8.0

        await t.set_mode("AUTO.LOITER")  # Action.hold
        assert tel.state.get().mode == "AUTO.LOITER"
        await t.set_mode("AUTO.LAND")  # Action.land
        await tel.landed_state.wait_for(lambda s: s is LandedState.ON_GROUND, 20)
        await tel.state.wait_for(lambda s: not s.armed, 10)  # PX4 disarms after landing
        assert v.altitude == pytest.approx(0.0, abs=0.05)


async def test_ardupilot_flight() -> None:
    async with session("ardupilot") as (v, t):
        tel = t.telemetry
        await t.set_mode("GUIDED")  # DO_SET_MODE through MavlinkDirect
        await _arm_when_ready(t)
        await t.command_takeoff(1.5)  # Action.set_takeoff_altitude + Action.takeoff
        await tel.local_pose.wait_for(lambda p: p.z > 1.35, 12)
        assert tel.rel_alt.get() == pytest.approx(v.altitude, abs=0.3)

        dx, dy = await _velocity_leg(t, v, Vec3(0.0, 1.5, 0.0), TargetFrame.LOCAL, 1.5)
        assert 1.0 < dy < 3.0 and abs(dx) < 0.8  # north
        # facing north: body left is west
        dx, dy = await _velocity_leg(t, v, Vec3(0.0, 1.5, 0.0), TargetFrame.BODY, 1.5)
        assert -3.0 < dx < -1.0 and abs(dy) < 0.8

        # a global position setpoint (AMSL): 2 m east of here
        gps = tel.gps.get()
        x0 = v.position[0]
        east = 2.0 / (111_320.0 * math.cos(math.radians(gps.latitude)))
        assert gps.amsl is not None
        await t.send_global_target(GlobalTarget(gps.latitude, gps.longitude + east, gps.amsl))
        await v.wait_for(lambda s: s.position[0] - x0 > 1.8, timeout=8)

        # leaving GUIDED stops MAVSDK's setpoint stream: back in GUIDED the vehicle holds
        await t.set_mode("LOITER")
        assert v.mode == "LOITER"
        await t.set_mode("GUIDED")
        x1, y1, _ = v.position
        await anyio.sleep(1.0)
        assert math.dist(v.position[:2], (x1, y1)) < 0.4

        await t.command_land()  # Action.land
        await tel.state.wait_for(lambda s: s.mode == "LAND", 3)
        await tel.landed_state.wait_for(lambda s: s is LandedState.ON_GROUND, 20)
        await tel.state.wait_for(lambda s: not s.armed, 10)


# ----------------------------------------------------------------------- the vehicle core


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_vehicle_core_flies_through_mavsdk(firmware: str) -> None:
    from nectar_async import connect

    async with Simulator(firmware=firmware, **sim_ports(firmware), **FAST) as sim:
        v = sim.vehicles[0]
        async with connect(
            "mavsdk:" + v.mavsdk_address,
            transport_factory=lambda u: MavsdkTransport(u),
            simulator=True,
            timeout=10.0,
            sequencer_constants={"_SPIN_UP_DELAY": 0.3},
        ) as drone:
            assert isinstance(drone.transport, MavsdkTransport)
            await v.wait_for(lambda s: s.ekf_ready, timeout=10)
            heading = v.yaw
            assert await drone.takeoff(1.5)
            assert v.altitude == pytest.approx(1.5, abs=0.3)
            x0, y0, _ = v.position
            await drone.move_to(x=1.0)  # 1 m forward in the takeoff heading
            dx, dy = v.position[0] - x0, v.position[1] - y0
            assert dx * math.cos(heading) + dy * math.sin(heading) == pytest.approx(1.0, abs=0.35)
            await drone.land()
            assert v.altitude == pytest.approx(0.0, abs=0.05)
