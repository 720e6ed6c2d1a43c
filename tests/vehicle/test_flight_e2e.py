"""End-to-end flights: the vehicle core against the built-in simulator, both personalities.

Real sockets (ephemeral loopback ports), the real PymavlinkTransport, the
simulator's physics. Several checks are grouped per flight to keep the suite
short; one flight per firmware runs with the SPEC 6 default constants.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import anyio
import pytest

from nectar_async.errors import CapabilityNotSupportedError
from nectar_async.frames import rotate_xy
from nectar_async.geo.gps import GPSUtils
from nectar_async.types import (
    AltitudeSource,
    LocalPose,
    MoveReference,
    NavigationMethod,
    PoseSource,
    RTLMethod,
    Vec3,
)
from nectar_async.vehicle import VehicleDrone

from .flight_helpers import FIRMWARES, TRANSPORTS, enu, flight

pytestmark = [pytest.mark.flight, pytest.mark.timeout(150)]

BODY, TAKEOFF, WORLD = MoveReference.BODY, MoveReference.TAKEOFF, MoveReference.WORLD
PID, EKF = NavigationMethod.PID, NavigationMethod.PID_EKF
POS, GLOB = NavigationMethod.POSITION, NavigationMethod.POSITION_GLOBAL


# PX4 SIH's estimate is off the truth by up to 0.8 m horizontally and 0.9 m vertically in
# flight, wandering over tens of seconds (data/px4-sih-1.16/altitude-in-flight.md; the
# simulator reproduces it), and PX4 holds its estimate, not the truth. Arrivals are judged
# on the estimate, as a real user can; the truth within the tolerance plus that error.
EST_ERR = {"px4": (0.8, 0.9), "ardupilot": (0.0, 0.0)}  # (horizontal, vertical) m


def horizontal(v: Any) -> tuple[float, float]:
    """Where the autopilot believes the vehicle is (ENU): what the arrivals are judged on."""
    x, y, _ = v.estimate
    return float(x), float(y)


def heading_yaw(v: Any) -> float:
    return float(v.yaw)


async def at_rest(v: Any, speed: float = 0.1, timeout: float = 10.0) -> None:
    """Wait until the vehicle's true horizontal speed is below ``speed`` m/s."""
    with anyio.fail_after(timeout):
        while math.hypot(*v.velocity[:2]) >= speed:  # noqa: ASYNC110 - simulator truth
            await anyio.sleep(0.05)


async def velocity_flight(
    sim: Any, v: Any, drone: VehicleDrone, reference: MoveReference, duration: float = 1.5
) -> tuple[tuple[float, float], float]:
    """``move_velocity(vx=0.8)`` for ``duration`` s from rest: the true horizontal
    displacement and the share of ``duration`` the simulator flew.

    From rest: a ``move_to`` returns within its precision while still flying towards its
    target (0.5 m/s against BODY's forward after the GLOB rows), which would take half the
    distance away. The share: the simulator runs on the test's event loop and skips,
    rather than replays, the ticks of a loop stalled more than 0.25 s (a loaded machine),
    so a wall-clock ``duration`` can hold less flight than it says."""
    await at_rest(v)
    x0, y0, _ = enu(v)
    ticks0 = sim.stats.ticks
    await drone.move_velocity(vx=0.8, reference=reference, duration=duration)
    x1, y1, _ = enu(v)
    flown = (sim.stats.ticks - ticks0) * sim.dt
    return (x1 - x0, y1 - y0), min(1.0, flown / duration)


async def raises_before_sending(drone: VehicleDrone, coro: Any, match: str) -> None:
    before = drone.transport.link_stats().sent
    with pytest.raises(CapabilityNotSupportedError, match=match):
        await coro
    assert drone.transport.link_stats().sent == before


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_default_constants_flight(firmware: str) -> None:
    """SPEC examples with the default SPEC 6 constants (real 2.7 s spin-up)."""
    async with flight(firmware, fast=False) as (_sim, v, drone):
        assert drone.sequencer.constants()["_SPIN_UP_DELAY"] == 2.7
        assert await drone.takeoff(1.5)
        assert v.estimate[2] == pytest.approx(1.5, abs=0.2)
        assert enu(v)[2] == pytest.approx(1.5, abs=0.2 + EST_ERR[firmware][1])
        assert drone.is_airborne and drone.is_armed
        assert await drone.takeoff(1.5)  # already airborne: returns at once
        yaw0 = heading_yaw(v)
        # BODY chaining: 1 m forward, twice, lands 2 m along the initial heading
        assert await drone.move_to(x=1.0)
        assert await drone.move_to(x=1.0)
        x, y = horizontal(v)
        assert x * math.cos(yaw0) + y * math.sin(yaw0) == pytest.approx(2.0, abs=0.3)
        # TAKEOFF absolute with None: x=0 in the takeoff frame, the other axis kept
        lateral_before = -x * math.sin(yaw0) + y * math.cos(yaw0)
        assert await drone.move_to(x=0.0, reference=TAKEOFF)
        x, y = horizontal(v)
        assert x * math.cos(yaw0) + y * math.sin(yaw0) == pytest.approx(0.0, abs=0.2)
        assert -x * math.sin(yaw0) + y * math.cos(yaw0) == pytest.approx(lateral_before, abs=0.2)
        # yaw first: rotate 90° left, then 1.5 m along the *original* heading
        x0, y0 = horizontal(v)
        assert await drone.move_to(x=1.5, yaw=90.0)
        r = drone.navigator.last_result
        assert r is not None and r.reached and r.distance <= 0.15
        dyaw = math.degrees(math.remainder(heading_yaw(v) - (yaw0 + math.pi / 2), 2 * math.pi))
        assert abs(dyaw) <= 4.0
        x, y = horizontal(v)
        assert (x - x0) * math.cos(yaw0) + (y - y0) * math.sin(yaw0) == pytest.approx(1.5, abs=0.25)
        # cancellation: the vehicle holds, a later call works
        with anyio.move_on_after(1.0):
            await drone.move_to(x=20.0)
        await anyio.sleep(2.0)
        speed = math.hypot(*v.velocity[:2])
        assert speed < 0.3
        assert await drone.move_to(x=-1.0)
        assert await drone.land()
        assert not drone.is_airborne
        # land() may return while still armed; is_armed tells the rest
        await drone.state.wait_for(lambda s: not s.armed, 20.0)


@pytest.mark.parametrize("transport", TRANSPORTS)
@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_matrix_move_to_gps_pose_source(firmware: str, transport: str) -> None:
    """Every supported move_to / move_velocity row with the GPS pose source, plus the
    unsupported rows, which raise before anything is sent; over every transport."""
    async with flight(firmware, transport=transport) as (sim, v, drone):
        assert drone.pose_source is PoseSource.GPS
        await raises_before_sending(drone, drone.move_to(x=1.0, reference=WORLD), "WORLD")
        assert await drone.takeoff(2.0)
        await raises_before_sending(drone, drone.move_to(x=1.0, reference=WORLD), "WORLD")
        await raises_before_sending(
            drone, drone.move_to_gps(0.0, 0.0, 5.0, method=POS), "POSITION_GLOBAL"
        )
        await raises_before_sending(
            drone, drone.move_to(x=1.0, method=POS, altitude_source=AltitudeSource.LIDAR), "n"
        )
        await raises_before_sending(
            drone, drone.move_to(z=1.0, altitude_source=AltitudeSource.VISION), "altitude_source"
        )
        rows = [
            (PID, AltitudeSource.AUTO, BODY),
            (PID, AltitudeSource.LIDAR, TAKEOFF),
            (PID, AltitudeSource.REL_ALT, BODY),
            (EKF, AltitudeSource.AUTO, TAKEOFF),
            (EKF, AltitudeSource.LIDAR, BODY),
            (EKF, AltitudeSource.REL_ALT, TAKEOFF),
            (POS, AltitudeSource.AUTO, BODY),
            (POS, AltitudeSource.AUTO, TAKEOFF),
            (GLOB, AltitudeSource.AUTO, BODY),
            (GLOB, AltitudeSource.AUTO, TAKEOFF),
        ]
        excluded = drone.transport.excluded_methods  # uXRCE-DDS: no POSITION_GLOBAL
        for i, (method, alt, ref) in enumerate(rows):
            sign = 1.0 if i % 2 == 0 else -1.0
            precision = 0.5 if method is GLOB else 0.2
            if method in excluded:
                await raises_before_sending(drone, drone.move_to(x=sign, method=method), "except")
                continue
            if ref is BODY:
                ok = await drone.move_to(
                    x=sign * 1.0, z=0.3 * sign, method=method, altitude_source=alt,
                    precision=precision,
                )  # fmt: skip
            else:
                ok = await drone.move_to(
                    x=1.0 * sign, y=0.5, z=2.0, reference=ref, method=method,
                    altitude_source=alt, precision=precision,
                )  # fmt: skip
            assert ok, (method, alt, ref)
            r = drone.navigator.last_result
            # global arrival: horizontal <= precision and |dalt| <= precision (reported as hypot)
            limit = precision * (math.sqrt(2.0) if method is GLOB else 1.0)
            assert r is not None and r.reached and r.distance <= limit, (method, alt, ref)
            if ref is TAKEOFF:
                # arrival is judged on the sensor (LIDAR/REL_ALT/EKF); truth may differ by its noise
                assert enu(v)[2] == pytest.approx(
                    2.0, abs=precision + 0.3 + EST_ERR[firmware][1]
                ), (method, alt)
        # move_velocity: BODY, WORLD, TAKEOFF, each for a duration then holding; judged on
        # the flight the simulator ran (see velocity_flight)
        for ref in (BODY, WORLD, TAKEOFF):
            (dx, dy), expected = await velocity_flight(sim, v, drone, ref)
            assert math.hypot(dx, dy) > 0.4 * expected, ref
        (dx, _), expected = await velocity_flight(sim, v, drone, WORLD)
        assert dx > 0.4 * expected  # WORLD vx is east
        assert await drone.land()


@pytest.mark.parametrize("transport", TRANSPORTS)
@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_move_to_gps_rows_and_rtl_navigate(firmware: str, transport: str) -> None:
    async with flight(firmware, transport=transport) as (_sim, v, drone):
        assert await drone.takeoff(2.0)
        home_lat, home_lon, _home_amsl = v.home
        excluded = drone.transport.excluded_methods  # uXRCE-DDS: no POSITION_GLOBAL
        for i, method in enumerate((PID, EKF, GLOB)):
            lat, lon = GPSUtils.destination(home_lat, home_lon, 4.0 * (i % 2 * 2 - 1), 3.0)
            alt = 3.0 + i
            if method in excluded:
                coro = drone.move_to_gps(lat, lon, alt, method=method)
                await raises_before_sending(drone, coro, "except")
                continue
            assert await drone.move_to_gps(lat, lon, alt, method=method, precision=0.6), method
            x, y, z = v.estimate
            assert math.hypot(x - 4.0 * (i % 2 * 2 - 1), y - 3.0) <= 0.8, method
            assert z == pytest.approx(alt, abs=0.6), method
            err_h, err_v = EST_ERR[firmware]
            x, y, z = enu(v)
            assert math.hypot(x - 4.0 * (i % 2 * 2 - 1), y - 3.0) <= 0.8 + err_h, method
            assert z == pytest.approx(alt, abs=0.6 + err_v), method
        # POSITION_GLOBAL arrived at the AMSL-corrected altitude: truth AMSL = home + 5 m
        if GLOB not in excluded:
            amsl = v.geodetic[2]
            assert amsl == pytest.approx(v.home[2] + 5.0, abs=0.6)
        # RTL NAVIGATE (PID_EKF to the takeoff position, then land)
        assert await drone.rtl(altitude=3.0)
        x, y, _ = enu(v)
        # PID_EKF flies to the takeoff point as the estimate sees it, then lands: PX4's
        # walking estimate (the recording) adds its in-flight error and the landing's drift
        # to the arrival precision; ArduPilot's estimate holds
        assert math.hypot(x, y) < 0.5 + EST_ERR[firmware][0]
        assert not drone.is_airborne


async def _forward_truth_as_vision(v: Any, drone: VehicleDrone) -> None:
    """A vision system of the test's own: the simulator's truth, sent at 30 Hz with
    ``drone.send_vision_pose`` (what a user's VIO / motion capture does)."""
    while True:
        x, y, z = enu(v)
        await drone.send_vision_pose(LocalPose(Vec3(x, y, z), float(v.yaw)))
        await anyio.sleep(1 / 30)


@pytest.mark.parametrize("transport", TRANSPORTS)
@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_vision_pose_source_rows(firmware: str, transport: str) -> None:
    """VISION pose source: over MAVLink the raw VIO pose of the simulator's VIO component
    (its ODOMETRY); MAVSDK does not read another component's ODOMETRY, so there the pose
    is forwarded with ``send_vision_pose``, as a user's own vision system would."""
    vio = transport == "mavlink"
    sim_kwargs = {"vio": True, "vio_drift": 0.0} if vio else {}
    async with (
        flight(firmware, transport=transport, sim_kwargs=sim_kwargs,
               pose_source=PoseSource.VISION) as (_sim, v, drone),
        anyio.create_task_group() as tg,
    ):  # fmt: skip
        if not vio:
            tg.start_soon(_forward_truth_as_vision, v, drone)
        await drone.vision_pose.wait_value(5.0)
        # (a transport without POSITION_GLOBAL, uXRCE-DDS, refuses it first, naming it)
        await raises_before_sending(
            drone, drone.move_to(x=1.0, method=GLOB), "needs GPS|except POSITION_GLOBAL"
        )
        await raises_before_sending(drone, drone.move_to_gps(0.0, 0.0, 2.0), "needs GPS")
        assert await drone.takeoff(1.5)
        rows = [
            (PID, AltitudeSource.AUTO, BODY),
            (PID, AltitudeSource.VISION, TAKEOFF),
            (PID, AltitudeSource.LIDAR, BODY),
            (EKF, AltitudeSource.VISION, TAKEOFF),
            (EKF, AltitudeSource.LIDAR, BODY),
            (POS, AltitudeSource.AUTO, TAKEOFF),
        ]
        for i, (method, alt, ref) in enumerate(rows):
            sign = 1.0 if i % 2 == 0 else -1.0
            ok = await drone.move_to(
                x=sign, z=1.5 if ref is TAKEOFF else 0.2 * sign, reference=ref, method=method,
                altitude_source=alt, precision=0.2,
            )  # fmt: skip
            assert ok, (method, alt, ref)
        assert await drone.land()
        tg.cancel_scope.cancel()


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_takeoff_faults_terrain_and_native_rtl(
    firmware: str, caplog: pytest.LogCaptureFixture
) -> None:
    """Takeoff survives rangefinder spikes and retries after a failed liftoff; LIDAR
    terrain following over a ramp; native RTL ends landed at home."""
    async with flight(firmware) as (_sim, v, drone):
        v.rangefinder_spikes(probability=0.15, amplitude=(0.2, 0.3))
        v.fail_next_liftoff(1)
        with caplog.at_level(logging.INFO, logger="nectar_async.vehicle.sequencer"):
            assert await drone.takeoff(1.5, timeout=6.0)
        if firmware == "ardupilot":
            # the simulator's failed-liftoff fault acts on NAV_TAKEOFF, which only the
            # ArduPilot takeoff uses (PX4 climbs with an offboard setpoint)
            assert "no liftoff detected; disarming and retrying" in caplog.text
            assert "takeoff attempt 2/3" in caplog.text
        assert v.estimate[2] == pytest.approx(1.5, abs=0.3)
        v.rangefinder_spikes(probability=0.0)
        # a 1 m high plateau 2-6 m east of home: hold 1.5 m above the ground
        v.set_terrain(lambda x, _y: 1.0 if 2.0 <= x <= 6.0 else 0.0)
        # world (4, 0), east of home, expressed in the takeoff frame
        assert drone.takeoff_pose is not None
        tx, ty = rotate_xy(4.0, 0.0, -drone.takeoff_pose.yaw)
        assert await drone.move_to(
            x=tx, y=ty, z=1.5, reference=TAKEOFF, altitude_source=AltitudeSource.LIDAR,
            precision=0.2,
        )  # fmt: skip
        assert v.agl == pytest.approx(1.5, abs=0.3)
        assert enu(v)[2] == pytest.approx(2.5, abs=0.3)
        v.set_terrain(None)
        assert await drone.rtl(altitude=4.0, method=RTLMethod.NATIVE, timeout=90.0)
        x, y, _ = enu(v)
        assert math.hypot(x, y) < 1.5
        assert not drone.is_airborne


async def test_px4_offboard_loss_after_context_exit() -> None:
    async with flight("px4") as (_sim, v, drone):
        assert await drone.takeoff(2.0, adjust_altitude=False)
        # while the pump runs, no failsafe
        await anyio.sleep(1.5)
        assert not v.failsafe and v.mode == "OFFBOARD"
        # leave only the drone context: the transport and the simulator keep running
        await drone.__aexit__(None, None, None)
        await v.wait_for(lambda veh: veh.failsafe, 5.0)
        assert v.mode != "OFFBOARD"


async def test_three_vehicles_concurrently() -> None:
    from nectar_async.vehicle import connect

    from .flight_helpers import SEQ_FAST, simulator

    async with simulator("ardupilot", count=3, spacing=5.0) as sim:
        results: dict[int, tuple[float, float, float]] = {}

        async def fly(i: int) -> None:
            v = sim.vehicles[i]
            async with connect(v.connection_string, simulator=True, timeout=10.0,
                               sequencer_constants=SEQ_FAST) as drone:  # fmt: skip
                assert await drone.takeoff(1.0 + 0.5 * i)
                assert await drone.move_to(x=1.0)
                results[i] = enu(v)
                assert await drone.land()

        async with anyio.create_task_group() as tg:
            for i in range(3):
                tg.start_soon(fly, i)
        assert sorted(results) == [0, 1, 2]
        for i, (_x, _y, z) in results.items():
            assert z == pytest.approx(1.0 + 0.5 * i, abs=0.25)
