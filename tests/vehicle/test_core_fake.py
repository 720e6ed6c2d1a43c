"""Fast logic tests of the sequencer, navigator and drone over an in-memory kinematic model,
on a manual clock (tests/vehicle/kinematic.py): seconds of flight in milliseconds.

The end-to-end proof against the built-in simulator is in test_flight_*.py.
"""

from __future__ import annotations

import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import pytest

from nectar_async.errors import (
    CapabilityNotSupportedError,
    MotionError,
    MotionTimeoutError,
    NotArmedError,
    ParameterError,
    TakeoffError,
)
from nectar_async.transport.base import ALL_FEATURES, Feature, TransportCapabilities
from nectar_async.types import (
    AltitudeSource,
    Firmware,
    LandedState,
    MoveReference,
    NavigationMethod,
    SystemStatus,
    TargetFrame,
    Vec3,
    VehicleState,
)
from nectar_async.vehicle import ArduPilotDrone, Px4Drone, VehicleDrone
from nectar_async.vehicle.sequencer import AltitudeSample, mean_vertical_speed

from .kinematic import HOME, KinematicFake, driven

FAST = {"_SPIN_UP_DELAY": 0.1, "_SETTLE_WINDOW": 0.5, "_LAND_SETTLE_WINDOW": 0.5}


def drone_on(t: KinematicFake) -> VehicleDrone:
    cls = ArduPilotDrone if t.fw is Firmware.ARDUPILOT else Px4Drone
    return cls(t, simulator=True, sequencer_constants=FAST, clock=t.clock)


@asynccontextmanager
async def flying(
    fw: Firmware = Firmware.ARDUPILOT, **fake_kwargs: object
) -> AsyncIterator[tuple[VehicleDrone, KinematicFake]]:
    t = KinematicFake(fw, **fake_kwargs)  # type: ignore[arg-type]
    async with driven(t.clock), t, drone_on(t) as drone:
        yield drone, t


def test_mean_vertical_speed_is_robust_to_one_spike() -> None:
    flat = [AltitudeSample(i * 0.1, 2.0) for i in range(9)]
    assert mean_vertical_speed(flat) == pytest.approx(0.0)
    spiked = list(flat)
    spiked[-1] = AltitudeSample(0.8, 2.3)  # +0.3 m spike at the newest sample
    v = mean_vertical_speed(spiked)
    assert v is not None and abs(v) < 0.25  # does not restart detection
    # while endpoint differencing would have said 0.375 m/s
    assert (2.3 - 2.0) / 0.8 > 0.25
    climbing = [AltitudeSample(i * 0.1, 0.5 * i * 0.1) for i in range(9)]
    assert mean_vertical_speed(climbing) == pytest.approx(0.5)
    assert mean_vertical_speed(flat[:2]) is None


def test_sequencer_constants_have_spec_defaults_and_override() -> None:
    t = KinematicFake()
    d = ArduPilotDrone(t, sequencer_constants={"SPIN_UP_DELAY": 1.0})
    c = d.sequencer.constants()
    assert c["_SPIN_UP_DELAY"] == 1.0
    assert c["_LIFTOFF_DELTA"] == 0.08 and c["_SETTLE_WINDOW"] == 0.8
    assert c["_SETTLE_VELOCITY"] == 0.25 and c["_SETTLE_POLL"] == 0.1
    assert c["_SETTLE_LOG_INTERVAL"] == 1.0 and c["_SETTLE_ALT_TOLERANCE"] == 0.5
    assert c["_SETTLE_ALT_FRACTION"] == 0.3 and c["_AIRBORNE_THRESHOLD"] == 0.9
    assert c["_LANDED_THRESHOLD"] == 0.3 and c["_LAND_SETTLE_WINDOW"] == 1.2
    assert c["_LAND_STOP_VELOCITY"] == 0.05
    other = ArduPilotDrone(KinematicFake())
    assert other.sequencer.constants()["_SPIN_UP_DELAY"] == 2.7  # per drone
    with pytest.raises(ValueError, match="unknown sequencer constant"):
        d.configure_sequencer(_NOPE=1.0)
    with pytest.raises(ValueError, match="must be > 0"):
        d.configure_sequencer(_SETTLE_WINDOW=-1.0)


@pytest.mark.parametrize(
    ("armed", "landed", "status", "rng", "expected"),
    [
        (False, LandedState.IN_AIR, SystemStatus.ACTIVE, 5.0, False),
        (True, LandedState.ON_GROUND, SystemStatus.ACTIVE, 5.0, False),
        (True, LandedState.IN_AIR, SystemStatus.STANDBY, 0.0, True),
        (True, LandedState.TAKEOFF, SystemStatus.STANDBY, 0.0, True),
        (True, LandedState.LANDING, SystemStatus.STANDBY, 0.0, True),
        (True, None, SystemStatus.STANDBY, 5.0, False),
        (True, None, SystemStatus.ACTIVE, 0.5, False),
        (True, None, SystemStatus.ACTIVE, 2.0, True),
        (True, None, SystemStatus.ACTIVE, None, True),
        (True, None, SystemStatus.CRITICAL, 2.0, True),
        (True, None, SystemStatus.CRITICAL, 0.5, False),
        (True, None, SystemStatus.CRITICAL, None, False),
        (True, LandedState.UNDEFINED, SystemStatus.ACTIVE, None, True),
    ],
)
def test_is_airborne_decision_tree(
    armed: bool,
    landed: LandedState | None,
    status: SystemStatus,
    rng: float | None,
    expected: bool,
) -> None:
    t = KinematicFake()
    d = ArduPilotDrone(t)
    t.telemetry.state.publish(VehicleState(True, armed, "GUIDED", status))
    if landed is not None:
        t.telemetry.landed_state.publish(landed)
    if rng is not None:
        t.telemetry.rangefinder.publish(rng)
    assert d.is_airborne is expected


async def test_takeoff_move_land_ardupilot() -> None:
    async with flying() as (drone, t):
        assert await drone.takeoff(1.5)
        assert t.kinds()[:2] == ["arm", "takeoff"]  # already in GUIDED: no mode change
        assert abs(t.pos.z - 1.5) < 0.2
        assert drone.is_airborne
        # BODY chaining: 1 m forward twice
        assert await drone.move_to(x=1.0)
        assert await drone.move_to(x=1.0)
        assert t.pos.x == pytest.approx(2.0, abs=0.3)  # two moves, each within 0.15
        # TAKEOFF absolute with None keeping current
        x_before = t.pos.x
        assert await drone.move_to(y=1.0, reference=MoveReference.TAKEOFF)
        assert t.pos.x == pytest.approx(x_before, abs=0.15)  # x disabled, kept
        assert t.pos.y == pytest.approx(1.0, abs=0.2)
        assert await drone.land()
        assert not drone.is_airborne


async def test_yaw_first_then_translate() -> None:
    async with flying() as (drone, t):
        await drone.takeoff(1.5, adjust_altitude=False)
        t.sent.clear()
        assert await drone.move_to(x=2.0, yaw=90.0)
        assert math.degrees(t.yaw) == pytest.approx(90.0, abs=3.5)
        # target computed in the original heading: 2 m east
        assert t.pos.x == pytest.approx(2.0, abs=0.2)
        assert abs(t.pos.y) < 0.2
        vels = t.values("vel")
        # phase 1: the first commands rotate only
        first = vels[:20]
        assert len(first) == 20
        assert all(v[0].x == 0.0 and v[0].y == 0.0 for v in first)  # type: ignore[index]
        assert any((v[2] or 0.0) > 0.0 for v in first)  # type: ignore[index]


async def test_ground_guard_disables_z_but_moves_xy(caplog: pytest.LogCaptureFixture) -> None:
    async with flying() as (drone, t):
        await drone.takeoff(1.5, adjust_altitude=False)
        z0 = t.pos.z
        assert await drone.move_to(x=1.0, z=-5.0)
        assert "ground-collision guard" in caplog.text
        assert t.pos.z == pytest.approx(z0, abs=0.15)
        assert t.pos.x == pytest.approx(1.0, abs=0.2)


async def test_lidar_terrain_following() -> None:
    async with flying(terrain=0.6) as (drone, t):
        await drone.takeoff(1.5, adjust_altitude=False)
        # over the step at x>2 the ground rises 0.6 m; hold 1.5 m AGL
        assert await drone.move_to(
            x=3.0, z=1.5, reference=MoveReference.TAKEOFF, altitude_source=AltitudeSource.LIDAR
        )
        assert t.pos.z - 0.6 == pytest.approx(1.5, abs=0.2)


async def test_takeoff_survives_rangefinder_spikes() -> None:
    async with flying(rangefinder_spikes=0.3) as (drone, t):
        assert await drone.takeoff(1.5, adjust_altitude=False)
        assert abs(t.pos.z - 1.5) < 0.5


async def test_takeoff_retries_after_failed_liftoff() -> None:
    async with flying(fail_liftoffs=1) as (drone, t):
        assert await drone.takeoff(1.0, timeout=3.0, adjust_altitude=False)
        assert t.kinds().count("arm") == 2 and "disarm" in t.kinds()


async def test_takeoff_climbs_while_no_heartbeat_since_the_arm() -> None:
    """Over a lossy link the heartbeats after an accepted arm can be lost for seconds: the
    latest state is still the disarmed one from before the arm. The climb goes on; it is
    not taken for a disarm (which retried a takeoff on a flying vehicle: refused)."""
    async with flying(state_lag_after_arm=1.5) as (drone, t):
        assert await drone.takeoff(1.0, timeout=10.0, adjust_altitude=False)
        assert t.kinds().count("arm") == 1
        assert "disarm" not in t.kinds()
        assert t.pos.z == pytest.approx(1.0, abs=0.2)


async def test_takeoff_gives_up() -> None:
    async with flying(fail_liftoffs=5) as (drone, _t):
        with pytest.raises(TakeoffError, match="2 attempt"):
            await drone.takeoff(1.0, timeout=1.5, max_retries=1)


async def test_cancel_move_holds_and_later_call_works() -> None:
    async with flying() as (drone, t):
        await drone.takeoff(1.5, adjust_altitude=False)
        with t.clock.move_on_after(0.5) as scope:
            await drone.move_to(x=10.0)
        assert scope.cancelled_caught
        kind, value = t.sent[-1]
        assert kind == "vel" and value[0] == Vec3()
        assert 0.1 < t.pos.x < 5.0
        assert await drone.move_to(x=-1.0)


async def test_move_velocity_duration_then_hold() -> None:
    async with flying() as (drone, t):
        await drone.takeoff(1.5, adjust_altitude=False)
        started = t.clock.monotonic()
        await drone.move_velocity(vx=1.0, reference=MoveReference.WORLD, duration=1.0)
        assert t.clock.monotonic() - started == pytest.approx(1.0, abs=0.1)
        assert t.sent[-1][1][0] == Vec3()
        assert t.pos.x > 0.5
        await drone.move_velocity(vy=0.5)
        assert t.sent[-1][1][1] is TargetFrame.BODY
        await drone.hold()


async def test_position_methods_and_global() -> None:
    async with flying() as (drone, t):
        await drone.takeoff(2.0, adjust_altitude=False)
        assert await drone.move_to(x=2.0, y=1.0, method=NavigationMethod.POSITION)
        assert (t.pos.x, t.pos.y) == pytest.approx((2.0, 1.0), abs=0.2)
        assert await drone.move_to(x=-2.0, method=NavigationMethod.POSITION_GLOBAL, precision=0.3)
        assert t.pos.x == pytest.approx(0.0, abs=0.35)
        g = t.telemetry.gps.get()
        from nectar_async.geo.gps import GPSUtils

        lat, lon = GPSUtils.destination(g.latitude, g.longitude, 3.0, 0.0)
        assert await drone.move_to_gps(lat, lon, 3.0, method=NavigationMethod.POSITION_GLOBAL)
        assert t.pos.z == pytest.approx(3.0, abs=0.5)
        assert await drone.move_to_gps(HOME[0], HOME[1], 2.0, precision=0.3)
        assert t.pos.x == pytest.approx(0.0, abs=0.35)


async def test_unsupported_rows_raise_before_sending() -> None:
    async with flying() as (drone, t):
        await drone.takeoff(1.5, adjust_altitude=False)
        n = len(t.sent)
        with pytest.raises(CapabilityNotSupportedError, match="WORLD"):
            await drone.move_to(x=1.0, reference=MoveReference.WORLD)
        with pytest.raises(CapabilityNotSupportedError, match="POSITION"):
            await drone.move_to_gps(-35.0, 149.0, 2.0, method=NavigationMethod.POSITION)
        with pytest.raises(CapabilityNotSupportedError):
            await drone.move_to(x=1.0, method=NavigationMethod.POSITION,
                                altitude_source=AltitudeSource.LIDAR)  # fmt: skip
        with pytest.raises(ValueError, match="x"):
            await drone.move_to(x=math.nan)
        # the pump may have re-sent a setpoint meanwhile, but nothing new was commanded
        assert all(kind in ("vel", "pos") for kind in t.kinds()[n:])


async def test_not_armed_raises() -> None:
    async with flying() as (drone, _t):
        with pytest.raises(NotArmedError):
            await drone.move_to(x=1.0)


async def test_rtl_navigate_and_native() -> None:
    async with flying() as (drone, t):
        await drone.takeoff(1.5, adjust_altitude=False)
        await drone.move_to(x=2.0, y=1.0)
        assert await drone.rtl(altitude=2.0)
        assert math.hypot(t.pos.x, t.pos.y) < 0.35 and not drone.is_airborne
    async with flying() as (drone, t):
        await drone.takeoff(1.5, adjust_altitude=False)
        t.sent.clear()
        await drone._rtl_native(5.0, True)
        assert ("RTL_ALT", 500) in t.values("param")
        assert ("mode", "RTL") in t.sent


async def test_px4_pump_streams_and_stops_with_context() -> None:
    t = KinematicFake(Firmware.PX4)
    async with driven(t.clock), t:
        async with drone_on(t) as drone:
            assert await drone.takeoff(1.5, adjust_altitude=False)
            assert drone.mode == "OFFBOARD"
            await t.clock.sleep(0.5)
            n = len(t.sent)
            await t.clock.sleep(0.5)
            assert 8 <= len(t.sent) - n <= 12  # 20 Hz while idle (hold), within 0.5 s
            assert t.sent[-1][0] == "pos"
            assert await drone.move_to(x=1.0)
            assert t.sent[-1][0] == "pos"  # hold after the PID move
        n = len(t.sent)
        await t.clock.sleep(0.3)
        assert len(t.sent) == n  # the pump died with the drone's context


async def test_set_speed_actuator_gripper_config() -> None:
    async with flying() as (drone, t):
        await drone.set_speed(2.0)
        assert t.values("horizontal")[-1] == 2.0
        await drone.set_actuator(2, 0.5)
        assert t.values("actuator")[-1] == (2, 0.5)
        await drone.set_gripper(True)
        assert t.values("gripper")[-1] == (1, True)
        assert "command" not in t.kinds()  # no raw MAV_CMD from the core
        with pytest.raises(ValueError):
            await drone.set_actuator(7, 0.0)
        with pytest.raises(ValueError):
            await drone.set_actuator(1, 2.0)
        cfg = await drone.set_setpoint_config({"horizontal_speed": 3.0})
        assert cfg.horizontal_speed == 3.0 and t.param_values["WP_SPD"] == 3.0
        new = drone.set_pid_config({"x": {"kp": 0.5}})
        assert new.x.kp == 0.5 and drone.pid_config.x.kp == 0.5
    async with flying(Firmware.PX4) as (drone, t):
        await drone.set_speed(1.5, "up")
        assert t.param_values["MPC_Z_VEL_MAX_UP"] == 1.5


class _NoGlobalSetpoints(KinematicFake):
    """A transport that declares it cannot carry global setpoints nor parameters (as
    uXRCE-DDS)."""

    @property
    def capabilities(self) -> TransportCapabilities:
        return TransportCapabilities(
            "fake-dds",
            features=ALL_FEATURES - {Feature.GLOBAL_SETPOINT, Feature.PARAMETERS},
            notes={Feature.PARAMETERS: "no parameter service over this bridge"},
            excluded_methods=frozenset({NavigationMethod.POSITION_GLOBAL}),
        )


@pytest.mark.parametrize("fw", [Firmware.ARDUPILOT, Firmware.PX4])
async def test_the_capability_matrix_reads_the_transport_declaration(fw: Firmware) -> None:
    t = _NoGlobalSetpoints(fw)
    async with driven(t.clock), t, drone_on(t) as drone:
        assert await drone.takeoff(1.0)
        n = len(t.sent)
        with pytest.raises(CapabilityNotSupportedError, match="POSITION_GLOBAL"):
            await drone.move_to(x=1.0, method=NavigationMethod.POSITION_GLOBAL)
        assert not {"global", "command"} & set(t.kinds()[n:])
        assert await drone.move_to(x=0.5, method=NavigationMethod.POSITION)

        with pytest.raises(CapabilityNotSupportedError, match="no parameter service"):
            await drone.params.get("WP_SPD")
        n = len(t.sent)
        with pytest.raises(CapabilityNotSupportedError):
            await drone.params.set("WP_SPD", 3.0)
        assert "param" not in t.kinds()[n:]


async def test_motion_calls_return_true_or_raise_never_false() -> None:
    async with flying() as (drone, _t):
        assert await drone.takeoff(1.5) is True
        assert await drone.move_to(x=0.5) is True
        assert await drone.move_velocity(vx=0.2, duration=0.2) is True
        with pytest.raises(MotionTimeoutError) as info:
            await drone.move_to(x=30.0, timeout=0.5)
        err = info.value
        assert isinstance(err, MotionError) and isinstance(err, TimeoutError)
        assert err.operation == "move_to" and err.elapsed == pytest.approx(0.5, abs=0.2)
        assert err.distance is not None and 20.0 < err.distance < 30.0
        assert "m to go" in str(err)
        with pytest.raises(MotionTimeoutError, match="land: not done within"):
            await drone.land(timeout=0.3)
        assert await drone.land() is True


async def test_params_are_checked_before_the_wire() -> None:
    async with flying() as (drone, t):
        assert await drone.params.get("WP_SPD") == 5.0
        assert await drone.params.set("WP_SPD", 3) == 3.0
        assert (await drone.params.all())["WP_SPD"] == 3.0
        with pytest.raises(ParameterError):
            await drone.params.get("NOPE")
        n = len(t.sent)
        for name, value in [("X" * 17, 1.0), ("", 1.0), ("WP_SPD", math.nan), ("WP_SPD", True)]:
            with pytest.raises(ValueError):
                await drone.params.set(name, value)  # type: ignore[arg-type]
        with pytest.raises(ValueError):
            await drone.params.get("caf\u00e9")
        assert len(t.sent) == n
