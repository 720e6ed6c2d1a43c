"""The transport contract: one suite every transport must pass, on both personalities.

Each case opens a real transport (the built-in MAVLink one, MAVSDK's, MAVROS's, PX4's
uXRCE-DDS) on the built-in simulator over loopback sockets, or the in-memory fake
(tests/transport/fake.py, on a manual clock, whose own model is its truth), and checks
what the vehicle core relies on: the parts it has and the capability declaration (a
missing part or an undeclared feature raises before anything is sent), telemetry in ENU
against the truth, validation before the wire, parameters, stream rates, and a clean
stop. A new transport joins by adding itself to ``TRANSPORTS``.
"""

from __future__ import annotations

import math
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

import anyio
import pytest
from helpers import SIM_FAST, dds_domain, sim_ports

from nectar_async.clock import ManualClock
from nectar_async.errors import CapabilityNotSupportedError, ParameterError
from nectar_async.geo.gps import GPSUtils
from nectar_async.sim import Simulator
from nectar_async.transport.base import (
    ALL_FEATURES,
    PARTS,
    STREAM_TOPICS,
    Feature,
    Params,
    StreamRates,
    TransportCapabilities,
    VehicleTransport,
    part_features,
)
from nectar_async.transport.mavlink import PymavlinkTransport
from nectar_async.types import (
    Firmware,
    GlobalTarget,
    LocalPose,
    LocalTarget,
    TargetFrame,
    Vec3,
)

from .fake import HOME, HOME_AMSL, FakeTransport

pytestmark = [pytest.mark.flight]


def _mavlink(v: Any, fw: str) -> VehicleTransport:
    return PymavlinkTransport(v.connection_string)


def _mavsdk(v: Any, fw: str) -> VehicleTransport:
    mod = pytest.importorskip("nectar_async.transport.mavsdk")
    transport: VehicleTransport = mod.MavsdkTransport("mavsdk:" + v.mavsdk_address)
    return transport


def _dds(v: Any, fw: str) -> VehicleTransport:
    mod = pytest.importorskip("nectar_async.transport.px4dds")
    transport: VehicleTransport = mod.Px4DdsTransport(
        f"px4dds://?domain={dds_domain()}&instance={v.index}"
    )
    return transport


def _mavros(v: Any, fw: str) -> VehicleTransport:
    from mavros_support import transport_with_personality  # the simulator's MAVROS node

    transport: VehicleTransport = transport_with_personality(v)
    return transport


class FakeTruth:
    """The fake transport's own model, seen as the simulator's vehicle (its ground truth)."""

    sysid, ekf_ready, params = 1, True, None

    def __init__(self, t: FakeTransport) -> None:
        self.t = t
        self.home = (HOME[0], HOME[1], HOME_AMSL)

    @property
    def position(self) -> tuple[float, float, float]:
        return (self.t.pos.x, self.t.pos.y, self.t.pos.z)

    @property
    def yaw(self) -> float:
        return self.t.yaw

    @property
    def armed(self) -> bool:
        return self.t.armed

    @property
    def geodetic(self) -> tuple[float, float, float, float]:
        lat, lon = GPSUtils.destination(HOME[0], HOME[1], self.t.pos.x, self.t.pos.y)
        return (lat, lon, HOME[2] + self.t.pos.z, HOME_AMSL + self.t.pos.z)

    async def wait_for(self, pred: Callable[[FakeTruth], bool], timeout: float) -> None:
        with self.t.clock.fail_after(timeout):
            while not pred(self):
                await self.t.clock.sleep(0.05)


def _fake(v: Any, fw: str) -> VehicleTransport:
    return FakeTransport(Firmware.PX4 if fw == "px4" else Firmware.ARDUPILOT)


TRANSPORTS: dict[str, Callable[[Any, str], VehicleTransport]] = {
    "mavlink": _mavlink,
    "mavsdk": _mavsdk,
    "mavros": _mavros,
    "dds": _dds,
    "fake": _fake,
}
PX4_ONLY = frozenset({"dds"})
"""Transports of one firmware: PX4's uXRCE-DDS bridge has no ArduPilot counterpart."""
CASES = [
    (t, fw)
    for t in TRANSPORTS
    for fw in ("px4", "ardupilot")
    if not (t in PX4_ONLY and fw != "px4")
]


@asynccontextmanager
async def opened(kind: str, fw: str) -> AsyncIterator[tuple[Any, VehicleTransport]]:
    if kind == "fake":  # no simulator: the fake's model is the truth, its clock is driven here
        fake = _fake(None, fw)
        assert isinstance(fake, FakeTransport) and isinstance(fake.clock, ManualClock)
        async with fake, anyio.create_task_group() as tg:
            tg.start_soon(_drive, fake.clock)
            await fake.wait_connected(15.0)
            yield FakeTruth(fake), fake
            tg.cancel_scope.cancel()
        return
    ports = sim_ports(fw, kind, client_listens=True)  # PX4 sends to the port a client binds
    async with Simulator(firmware=fw, **ports, **SIM_FAST) as sim:
        v = sim.vehicles[0]
        transport = TRANSPORTS[kind](v, fw)
        async with transport:
            await transport.wait_connected(15.0)
            yield v, transport


async def _drive(clock: ManualClock) -> None:
    """Move the manual clock on in 20 ms steps (autojump) while the test waits."""
    while True:
        await clock.sleep(0.02)


@pytest.fixture(params=CASES, ids=[f"{t}-{fw}" for t, fw in CASES])
def case(request: pytest.FixtureRequest) -> tuple[str, str]:
    kind, fw = request.param
    return kind, fw


@pytest.mark.timeout(180)
async def test_the_contract(case: tuple[str, str]) -> None:
    kind, fw = case
    async with opened(kind, fw) as (v, t):
        # ---- identity and link
        assert t.is_running and t.is_connected
        assert t.firmware is (Firmware.PX4 if fw == "px4" else Firmware.ARDUPILOT)
        assert t.system_id == v.sysid
        assert t.silence() < 5.0
        assert t.url
        # ---- the capability declaration
        caps = t.capabilities
        assert isinstance(caps, TransportCapabilities)
        assert caps.features <= ALL_FEATURES
        assert t.excluded_methods == caps.excluded_methods
        for feature in ALL_FEATURES - caps.features:
            with pytest.raises(CapabilityNotSupportedError):
                caps.require(feature)
        # ---- the parts: a feature only with its part; a missing part raises at once
        assert caps.features <= part_features(t)
        for part in PARTS:
            if isinstance(t, part):
                assert part.of(t) is t
                continue
            assert not part.FEATURES & caps.features
            assert not any(hasattr(t, name) for name in part.__abstractmethods__)
            with pytest.raises(CapabilityNotSupportedError):
                part.of(t)
        # ---- telemetry in ENU, against the simulator's truth
        pose = await t.telemetry.local_pose.wait_value(15.0)
        assert isinstance(pose, LocalPose)
        await v.wait_for(lambda s: s.ekf_ready, timeout=15.0)
        pose = await t.telemetry.local_pose.next(5.0)
        tx, ty, tz = v.position
        assert math.hypot(pose.x - tx, pose.y - ty) < 1.5
        assert abs(pose.z - tz) < 1.5
        yaw_truth = v.yaw
        assert abs(math.remainder(pose.yaw - yaw_truth, math.tau)) < math.radians(10)
        state = await t.telemetry.state.wait_value(5.0)
        assert state.connected and not state.armed and state.mode
        gps = await t.telemetry.gps.wait_value(15.0)
        lat, lon, _alt, _ = v.geodetic
        assert abs(gps.latitude - lat) < 1e-4 and abs(gps.longitude - lon) < 1e-4
        # ---- validation before the wire
        with pytest.raises(ValueError):
            await t.send_velocity_target(Vec3(math.nan, 0.0, 0.0), TargetFrame.LOCAL)
        with pytest.raises(ValueError):
            await t.set_mode("NO_SUCH_MODE")
        with pytest.raises(ValueError):
            LocalTarget(math.inf, 0.0, 1.0)
        # ---- stream rates by topic
        if caps.supports(Feature.STREAM_RATES):
            rates = StreamRates.of(t, Feature.STREAM_RATES)
            with pytest.raises(ValueError):
                await rates.set_stream_rate("no_such_topic", 5.0)
            await rates.set_stream_rate("attitude", 10.0)
        else:
            with pytest.raises(CapabilityNotSupportedError):
                await StreamRates.of(t, Feature.STREAM_RATES).set_stream_rate(
                    sorted(STREAM_TOPICS)[0], 5.0
                )
        # ---- parameters
        name = "MPC_XY_VEL_MAX" if fw == "px4" else "WP_SPD"  # Copter 4.7 names
        if caps.supports(Feature.PARAMETERS):
            params = Params.of(t, Feature.PARAMETERS)
            before = await params.get_param(name)
            echoed = await params.set_param(name, before + 1.0)
            assert echoed == pytest.approx(before + 1.0, abs=1e-3)
            assert v.params.get(name) == pytest.approx(before + 1.0, abs=1e-3)
            await params.set_param(name, before)
            with pytest.raises(ParameterError):
                await params.get_param("NO_SUCH_PARAM")
        else:
            with pytest.raises(CapabilityNotSupportedError):
                await Params.of(t, Feature.PARAMETERS).get_param(name)
    # ---- a clean stop: topics closed, idempotent
    assert not t.is_running
    assert t.telemetry.state.closed
    await t.stop()


@pytest.mark.timeout(240)
async def test_arm_takeoff_land_through_the_contract(case: tuple[str, str]) -> None:
    """The intents the sequencer uses, straight on the transport."""
    kind, fw = case
    async with opened(kind, fw) as (v, t):
        await v.wait_for(lambda s: s.ekf_ready, timeout=20.0)
        mode = "OFFBOARD" if fw == "px4" else "GUIDED"
        if fw == "ardupilot":
            await t.set_mode(mode)
        with anyio.fail_after(60):
            while True:  # not armable until the autopilot says so (ArduPilot pre-arm)
                try:
                    await t.arm()
                    break
                except Exception:
                    await anyio.sleep(1.0)
        assert v.armed
        await t.command_takeoff(2.0)
        await v.wait_for(lambda s: s.position[2] > 1.5, timeout=60.0)
        up = await t.telemetry.local_pose.next(5.0)
        assert up.z > 1.0  # ENU: up is positive
        # the autopilot's own fly-to-a-point: 6 m north, 3 m above home
        home_lat, home_lon, home_amsl = v.home
        lat, lon = GPSUtils.destination(home_lat, home_lon, 0.0, 6.0)
        await t.reposition(GlobalTarget(lat, lon, home_amsl + 3.0), speed=3.0)
        await v.wait_for(
            lambda s: (
                math.hypot(s.position[0], s.position[1] - 6.0) < 1.0
                and abs(s.position[2] - 3.0) < 0.7
            ),
            timeout=40.0,
        )
        with pytest.raises(ValueError):
            await t.reposition(GlobalTarget(lat, lon, home_amsl + 3.0), speed=-1.0)
        await t.command_land()
        await v.wait_for(lambda s: not s.armed, timeout=90.0)
        assert v.position[2] < 0.3
