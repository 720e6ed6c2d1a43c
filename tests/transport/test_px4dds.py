"""Px4DdsTransport pieces that need no flight: the connection string, the frame
conversions, the generated PX4 types of each message set against their recorded sizes and
checked-in layouts, the generator, the message set discovered from the vehicle's topics
(and the error when it is one without types here), and what the transport refuses before
anything reaches the DDS domain."""

from __future__ import annotations

import importlib.util
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from helpers import SIM_FAST, dds_domain

pytest.importorskip("cyclonedds")

from nectar_async.errors import CapabilityNotSupportedError, MessageSetError
from nectar_async.interfaces import px4_dds
from nectar_async.sim import Simulator
from nectar_async.tools import gen_px4_dds_types as gen
from nectar_async.transport.base import Feature, Params, StreamRates
from nectar_async.transport.px4dds import (
    DdsAddress,
    Px4DdsTransport,
    convert,
    parse_dds_url,
)
from nectar_async.types import (
    GlobalTarget,
    LandedState,
    LocalPose,
    LocalTarget,
    NavigationMethod,
    SystemStatus,
    TargetFrame,
    Vec3,
)

# ---------------------------------------------------------------- connection strings


@pytest.mark.parametrize(
    ("url", "domain", "instance"),
    [
        ("px4dds://", 0, 0),
        ("px4dds:///", 0, 0),
        ("px4dds://?domain=7", 7, 0),
        ("px4dds://?instance=2", 0, 2),
        ("px4dds://?domain=232&instance=1", 232, 1),
        ("px4dds://?instance=1&domain=3", 3, 1),
    ],
)
def test_connection_strings(url: str, domain: int, instance: int) -> None:
    a = parse_dds_url(url)
    assert (a.domain, a.instance) == (domain, instance)
    assert parse_dds_url(str(a)) == a
    assert a.namespace == ("rt/fmu" if instance == 0 else f"rt/px4_{instance}/fmu")


@pytest.mark.parametrize(
    ("url", "why"),
    [
        ("dds://?domain=0", "must start with"),
        ("px4dds:?domain=0", "px4dds://"),
        ("px4dds://127.0.0.1", "no host or path"),
        ("px4dds://?domain=233", "out of range"),
        ("px4dds://?domain=-1", "not an integer"),
        ("px4dds://?domain=x", "not an integer"),
        ("px4dds://?domain=", "not an integer"),
        ("px4dds://?domain=1&domain=2", "twice"),
        ("px4dds://?namespace=px4_1", "unknown option"),
        ("px4dds://?instance=1.5", "not an integer"),
        ("px4dds://#frag", "no host or path"),
    ],
)
def test_bad_connection_strings_raise_before_anything_opens(url: str, why: str) -> None:
    with pytest.raises(ValueError, match=why) as info:
        Px4DdsTransport(url)
    assert "px4dds://?domain=0&instance=1" in str(info.value)  # shows a valid example


def test_message_set_option() -> None:
    assert parse_dds_url("px4dds://").message_set is None  # discovered
    for text, name in (("1.15", "1.15"), ("v1.15.4", "1.15"), ("1.16", "1.16"),
                       ("v1.16.0", "1.16"), ("main", "main"), ("MAIN", "main")):  # fmt: skip
        a = parse_dds_url(f"px4dds://?domain=3&px4={text}")
        assert (a.domain, a.message_set) == (3, name)
        assert parse_dds_url(str(a)) == a and f"px4={name}" in str(a)
    for bad in ("1.14", "2.0", "", "v1.17"):
        with pytest.raises(ValueError, match=r"unknown PX4 message set.*1\.15, 1\.16, main"):
            Px4DdsTransport(f"px4dds://?px4={bad}")
    with pytest.raises(ValueError, match="twice"):
        parse_dds_url("px4dds://?px4=1.15&px4=main")


def test_topic_names_namespaces_and_versions() -> None:
    assert px4_dds.topic_name(0, "out", "vehicle_status", 1) == "rt/fmu/out/vehicle_status_v1"
    assert px4_dds.topic_name(1, "in", "vehicle_command") == "rt/px4_1/fmu/in/vehicle_command"
    assert px4_dds.split_version("home_position_v1") == ("home_position", 1)
    assert px4_dds.split_version("vehicle_status") == ("vehicle_status", 0)
    assert px4_dds.split_version("battery_status_v12") == ("battery_status", 12)
    main = px4_dds.message_set("main")
    assert main.MESSAGE_VERSIONS["VehicleStatus"] == 1
    assert main.TOPICS["vehicle_gps_position"] == ("out", "SensorGps")
    with pytest.raises(ValueError):
        px4_dds.topic_name(-1, "out", "vehicle_status")
    with pytest.raises(ValueError):
        px4_dds.topic_name(0, "sideways", "vehicle_status")
    with pytest.raises(ValueError):
        DdsAddress(domain=500)


def test_one_configuration_per_domain_and_process() -> None:
    d = dds_domain()  # configured process-local
    assert px4_dds.domain_for(d) == d  # None: whatever the process configured
    assert px4_dds.domain_for(d, px4_dds.PROCESS_LOCAL_CONFIG) == d
    with pytest.raises(ValueError, match="configured differently"):
        px4_dds.domain_for(d, px4_dds.LOOPBACK_CONFIG)


# ---------------------------------------------------------------- generated types


@pytest.mark.parametrize("set_name", list(px4_dds.MESSAGE_SETS))
def test_generated_types_serialize_to_the_recorded_sizes(set_name: str) -> None:
    """A type whose size differs from the one recorded from PX4's .msg files would decode
    garbage on the wire (nothing refuses a mismatched type): fail here instead."""
    msgs = px4_dds.message_set(set_name)
    assert set(msgs.TYPES) == set(msgs.SERIALIZED_SIZES) == set(msgs.MESSAGE_VERSIONS)
    assert "px4_msgs" in msgs.SOURCE and "commit" in msgs.SOURCE  # where it came from
    for name, cls in msgs.TYPES.items():
        data = cls().serialize()
        assert data[:2] == b"\x00\x01", name  # XCDR1 little endian, as the agent sends
        assert len(data) - 4 == msgs.SERIALIZED_SIZES[name], name
        assert cls.__idl_typename__ == f"px4_msgs::msg::dds_::{name}_"
        assert cls.deserialize(data) == cls()
    # spot checks worked out by hand from the .msg declarations (natural alignment):
    # VehicleCommand 8 + 4*4 + 8 + 8 + 4 + 4 + 1 + 1 + 1 + (pad 1) 2 + 1 + 1
    assert msgs.SERIALIZED_SIZES["VehicleCommand"] == 56
    # TrajectorySetpoint 8 + 4 * 3 * 4 + 4 + 4
    assert msgs.SERIALIZED_SIZES["TrajectorySetpoint"] == 64


LAYOUTS: dict[str, dict[str, tuple[int, str]]] = {
    # set -> type -> (MESSAGE_VERSION, px4_dds.layout_fingerprint): checked in from the
    # generated modules; a regenerated type whose fields, order or element types changed
    # fails here (and must then get its own set, or a version the vehicle names).
    "1.15": {
        "VehicleStatus": (0, "0d976ad373d7"), "VehicleCommand": (0, "51d6616ff9f4"),
        "VehicleCommandAck": (0, "446841c564c8"), "VehicleLocalPosition": (0, "eec802ad94dd"),
        "VehicleGlobalPosition": (0, "e8fa54b0840f"), "VehicleOdometry": (0, "91bb40429100"),
        "VehicleAttitude": (0, "b784dcdf04b0"), "SensorGps": (0, "91b31f49d889"),
        "VehicleLandDetected": (0, "c321ab41eb19"), "HomePosition": (0, "525495fb2c67"),
        "DistanceSensor": (0, "95dc7cf3fbb8"), "BatteryStatus": (0, "199b95c2f702"),
        "OffboardControlMode": (0, "e973216b932b"), "TrajectorySetpoint": (0, "c8f13b0cfe9b"),
        "LogMessage": (0, "879a005ec893"),
    },
    "1.16": {
        "VehicleStatus": (1, "841c705e2b76"), "VehicleCommand": (0, "51d6616ff9f4"),
        "VehicleCommandAck": (0, "446841c564c8"), "VehicleLocalPosition": (0, "15c6d75f97d7"),
        "VehicleGlobalPosition": (0, "eb9c5e3a0ea1"), "VehicleOdometry": (0, "91bb40429100"),
        "VehicleAttitude": (0, "b784dcdf04b0"), "SensorGps": (0, "91b31f49d889"),
        "VehicleLandDetected": (0, "c321ab41eb19"), "HomePosition": (0, "525495fb2c67"),
        "DistanceSensor": (0, "f96ea6999082"), "BatteryStatus": (0, "b69b86603979"),
        "OffboardControlMode": (0, "e973216b932b"), "TrajectorySetpoint": (0, "c8f13b0cfe9b"),
        "LogMessage": (0, "879a005ec893"),
    },
    "main": {
        "VehicleStatus": (1, "841c705e2b76"), "VehicleCommand": (0, "51d6616ff9f4"),
        "VehicleCommandAck": (0, "446841c564c8"), "VehicleLocalPosition": (0, "15c6d75f97d7"),
        "VehicleGlobalPosition": (0, "eb9c5e3a0ea1"), "VehicleOdometry": (0, "91bb40429100"),
        "VehicleAttitude": (0, "b784dcdf04b0"), "SensorGps": (0, "91b31f49d889"),
        "VehicleLandDetected": (0, "c321ab41eb19"), "HomePosition": (1, "7c85c4df3afd"),
        "DistanceSensor": (0, "f96ea6999082"), "BatteryStatus": (1, "b3ed42f9318b"),
        "OffboardControlMode": (0, "e973216b932b"), "TrajectorySetpoint": (0, "c8f13b0cfe9b"),
        "LogMessage": (0, "879a005ec893"),
    },
}  # fmt: skip


@pytest.mark.parametrize("set_name", list(px4_dds.MESSAGE_SETS))
def test_generated_layouts_are_the_checked_in_ones(set_name: str) -> None:
    msgs = px4_dds.message_set(set_name)
    got = {n: (msgs.MESSAGE_VERSIONS[n], px4_dds.layout_fingerprint(c))
           for n, c in msgs.TYPES.items()}  # fmt: skip
    assert got == LAYOUTS[set_name]
    # one version number, one layout: a version the vehicle names reads the same everywhere
    # (1.15 predates versions: its version-0 types differ from 1.16's, told apart by the set)
    by_version: dict[tuple[str, int], set[str]] = {}
    for name in ("1.16", "main"):
        for tname, (version, fp) in LAYOUTS[name].items():
            by_version.setdefault((tname, version), set()).add(fp)
    assert all(len(fps) == 1 for fps in by_version.values()), by_version
    # what the issue recorded on PX4 main (July 2025): three types at version 1
    main = px4_dds.message_set("main")
    assert {n for n, v in main.MESSAGE_VERSIONS.items() if v} == {
        "VehicleStatus", "HomePosition", "BatteryStatus",
    }  # fmt: skip
    assert "roll" in px4_dds.layout(main.HomePosition)  # main's home has its attitude


def test_message_set_names() -> None:
    assert list(px4_dds.MESSAGE_SETS) == ["1.15", "1.16", "main"]
    assert px4_dds.message_set_name("v1.16.2") == "1.16"
    with pytest.raises(ValueError, match="unknown PX4 message set"):
        px4_dds.message_set_name("1.17")


def test_a_round_trip_keeps_float64_coordinates() -> None:
    msgs = px4_dds.message_set("1.16")
    vc = msgs.VehicleCommand(param5=47.397742123456, param6=8.545594987654, command=192)
    back = msgs.VehicleCommand.deserialize(vc.serialize())
    assert back.param5 == 47.397742123456 and back.param6 == 8.545594987654


MSG = """# a test message
uint64 timestamp # time since system start (microseconds)
uint8 FLAG_A = 1
uint32 MESSAGE_VERSION = 2
bool ok
float32[3] position
Inner inner
float64 lat
Inner[2] pair
"""
INNER = "uint8 a\nfloat32 b\n"


def test_generator_parses_aligns_and_writes_a_module(tmp_path: Path) -> None:
    msgs = {"Outer": gen.parse_msg("Outer", MSG), "Inner": gen.parse_msg("Inner", INNER)}
    outer = msgs["Outer"]
    assert [f.name for f in outer.fields] == ["timestamp", "ok", "position", "inner", "lat", "pair"]
    assert outer.version == 2 and outer.constants["FLAG_A"] == "1"
    # 8 + 1 + pad 3 + 12 + (1 + pad 3 + 4) + pad 0 + 8 + 2 * (1 + pad 3 + 4) = 56
    assert gen.serialized_size("Outer", msgs) == 56
    topics = gen.topics_for(
        {"publications": [{"topic": "/fmu/out/outer", "type": "px4_msgs::msg::Outer"}]},
        {"Outer"},
    )
    assert topics == {"outer": ("out", "Outer")}
    text = gen.generate(msgs, ["Outer"], topics, "vTEST", "a test")
    assert text.index("class Inner(") < text.index("class Outer(")  # dependencies first
    path = tmp_path / "gen_test_msgs.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("gen_test_msgs", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["gen_test_msgs"] = module  # cyclonedds resolves the annotations by module
    try:
        spec.loader.exec_module(module)
        assert len(module.Outer().serialize()) - 4 == module.SERIALIZED_SIZES["Outer"] == 56
    finally:
        del sys.modules["gen_test_msgs"]
    with pytest.raises(ValueError, match="cannot parse"):
        gen.parse_msg("Bad", "float32 x y z\n")


# ---------------------------------------------------------------- conversions


def test_conversions_ned_to_enu_and_back() -> None:
    pose = convert.local_pose((1.0, 2.0, -3.0), (0.5, -0.5, 0.2), 0.0, 0.1, 0.2, 5.0)
    assert pose.position == Vec3(2.0, 1.0, 3.0)  # north 1, east 2, 3 m up
    assert pose.velocity == Vec3(-0.5, 0.5, -0.2)
    assert pose.yaw == pytest.approx(math.pi / 2)  # heading north = ENU yaw 90°
    # a quaternion of yaw 90° NED (facing east): ENU yaw 0, heading 90°
    half = math.radians(90) / 2
    att, heading = convert.attitude_from_q(
        [math.cos(half), 0.0, 0.0, math.sin(half)], (0.1, 0.2, 0.3), 1.0
    )
    assert att.yaw == pytest.approx(0.0, abs=1e-9) and heading == pytest.approx(90.0)
    assert (att.roll_rate, att.pitch_rate, att.yaw_rate) == (0.1, -0.2, -0.3)
    # LOCAL ENU velocity east with a yaw east -> NED (0, 1, 0), yaw 90° NED
    pos, vel, yaw, rate = convert.trajectory_for_velocity(
        Vec3(1.0, 0.0, 0.5), TargetFrame.LOCAL, 0.0, 0.0, None
    )
    assert all(math.isnan(p) for p in pos) and math.isnan(rate)
    assert vel == (0.0, 1.0, -0.5) and yaw == pytest.approx(math.pi / 2)
    # BODY forward while facing north (ENU yaw 90°) -> north; ccw rate -> cw
    _, vel, yaw, rate = convert.trajectory_for_velocity(
        Vec3(1.0, 0.0, 0.0), TargetFrame.BODY, math.pi / 2, None, 0.3
    )
    assert vel[0] == pytest.approx(1.0) and vel[1] == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(yaw) and rate == -0.3
    # a BODY position target 2 m forward of (1, 1, 2) facing east
    pos, vel, yaw, _ = convert.trajectory_for_position(
        LocalTarget(2.0, 0.0, 0.0, frame=TargetFrame.BODY), Vec3(1.0, 1.0, 2.0), 0.0
    )
    assert pos == pytest.approx((1.0, 3.0, -2.0)) and math.isnan(yaw)
    assert all(math.isnan(v) for v in vel)
    with pytest.raises(ValueError, match="local pose"):
        convert.trajectory_for_position(LocalTarget(1.0, 0.0, 0.0, frame=TargetFrame.BODY),
                                        None, None)  # fmt: skip
    p, q, _ = convert.vision_odometry(LocalPose(Vec3(1.0, 2.0, 3.0), math.pi / 2))
    assert p == [2.0, 1.0, -3.0] and q == pytest.approx([1.0, 0.0, 0.0, 0.0])
    assert convert.system_status(False, True, True) is SystemStatus.CRITICAL
    assert convert.system_status(True, False, True) is SystemStatus.ACTIVE
    assert convert.system_status(False, False, False) is SystemStatus.UNINIT
    assert convert.landed_state(True, False, "AUTO.LAND") is LandedState.ON_GROUND
    assert convert.landed_state(False, False, "AUTO.TAKEOFF") is LandedState.TAKEOFF
    assert convert.landed_state(False, True, "OFFBOARD") is LandedState.LANDING
    assert convert.landed_state(False, False, "OFFBOARD") is LandedState.IN_AIR


# ---------------------------------------------------------------- on the domain


@pytest.mark.flight
@pytest.mark.timeout(60)
async def test_declared_gaps_raise_before_anything_is_sent() -> None:
    d = dds_domain()
    async with (
        Simulator(firmware="px4", dds=True, dds_domain=d, udp_local_base_port=0,
                  udp_remote_base_port=None, **SIM_FAST) as sim,
        Px4DdsTransport(f"px4dds://?domain={d}") as t,
    ):  # fmt: skip
        await t.wait_connected(10.0)
        caps = t.capabilities
        assert t.excluded_methods == frozenset({NavigationMethod.POSITION_GLOBAL})
        missing = {Feature.PARAMETERS, Feature.STREAM_RATES, Feature.GLOBAL_SETPOINT}
        assert caps.features == frozenset(Feature) - missing
        bridge = sim.dds_bridges[0]
        sent, commands, setpoints = t.link_stats().sent, bridge.commands, bridge.setpoints
        assert not isinstance(t, Params | StreamRates)  # the parts are not there at all
        with pytest.raises(CapabilityNotSupportedError, match="MAVLink link alongside"):
            await Params.of(t, Feature.PARAMETERS).set_param("MPC_XY_VEL_MAX", 5.0)
        with pytest.raises(CapabilityNotSupportedError, match="parameter"):
            await Params.of(t).get_param("MPC_XY_VEL_MAX")
        with pytest.raises(CapabilityNotSupportedError, match=r"dds_topics\.yaml"):
            await StreamRates.of(t).set_stream_rate("attitude", 10.0)
        with pytest.raises(CapabilityNotSupportedError, match="local NED"):
            await t.send_global_target(GlobalTarget(47.0, 8.0, 500.0))
        with pytest.raises(ValueError):
            await t.send_velocity_target(Vec3(0.0, math.inf, 0.0), TargetFrame.LOCAL)
        with pytest.raises(ValueError):
            await t.reposition(GlobalTarget(47.0, 8.0, 500.0), speed=0.0)
        with pytest.raises(ValueError, match="mode"):
            await t.set_mode("GUIDED")
        assert (t.link_stats().sent, bridge.commands, bridge.setpoints) == (
            sent, commands, setpoints,
        )  # fmt: skip


@pytest.mark.flight
@pytest.mark.timeout(60)
async def test_commands_acks_retries_and_refusals() -> None:
    """A command is re-sent until its ack arrives (an ack lost on the way counts as no
    answer); a refusal is the ack's result; the vehicle and the MAVLink side agree."""
    from nectar_async.errors import CommandRejectedError, CommandTimeoutError

    d = dds_domain()
    async with (
        Simulator(firmware="px4", dds=True, dds_domain=d, udp_local_base_port=0,
                  udp_remote_base_port=None, **SIM_FAST) as sim,
        Px4DdsTransport(f"px4dds://?domain={d}", command_timeout=0.3) as t,
    ):  # fmt: skip
        v = sim.vehicles[0]
        await t.wait_connected(10.0)
        assert t.system_id == v.sysid and t.firmware is not None
        v.refuse_next_command(result=1, command=176)
        with pytest.raises(CommandRejectedError) as info:
            await t.set_mode("POSCTL")
        assert info.value.result == 1
        await t.set_mode("POSCTL")
        assert v.mode == "POSCTL" and t.telemetry.state.value.mode == "POSCTL"
        # every ack lost: the command is sent command_retries times, then times out
        bridge = sim.dds_bridges[0]
        v.set_packet_loss(downlink=1.0)
        before = bridge.commands
        with pytest.raises(CommandTimeoutError):
            await t.set_mode("AUTO.LOITER")
        assert bridge.commands - before == t.command_retries
        v.set_packet_loss()
        await t.set_mode("AUTO.LOITER")
        assert v.mode == "AUTO.LOITER"


@pytest.mark.flight
@pytest.mark.timeout(60)
async def test_ekf_origin_indoors() -> None:
    """Without GPS the EKF origin comes from the user (PX4 acks none of it): confirmed by
    vehicle_local_position's reference, published before the estimate is valid."""
    d = dds_domain()
    async with (
        Simulator(firmware="px4", dds=True, dds_domain=d, udp_local_base_port=0,
                  udp_remote_base_port=None, gps=False, **SIM_FAST) as sim,
        Px4DdsTransport(f"px4dds://?domain={d}") as t,
    ):  # fmt: skip
        v = sim.vehicles[0]
        await t.wait_connected(10.0)
        assert t.telemetry.origin.value is None and not v.ap.origin_set
        lat, lon, amsl = 47.0, 8.0, 400.0
        await t.set_origin(lat, lon, amsl)
        origin = t.telemetry.origin.value
        assert origin is not None and origin.latitude == pytest.approx(lat, abs=1e-7)
        assert origin.amsl == pytest.approx(amsl, abs=0.01)
        assert v.ap.origin_set and v.ap.plane.lat == pytest.approx(lat)
        with pytest.raises(ValueError):
            await t.set_origin(91.0, lon, amsl)


def test_the_sim_cli_serves_dds() -> None:
    from nectar_async.sim.cli import main, make_simulator, parse_args

    sim = make_simulator(parse_args(["--dds", "--dds-domain", "9", "--count", "2"]))
    assert [(b.domain, b.instance) for b in sim.dds_bridges] == [(9, 0), (9, 1)]
    assert "px4dds://?domain=9&instance=1" in sim.describe()[-1]
    assert main(["--firmware", "ardupilot", "--dds"]) == 2  # PX4 only, refused up front


@pytest.mark.flight
@pytest.mark.timeout(30)
async def test_nobody_on_the_domain_is_a_clear_timeout() -> None:
    from nectar_async import connect
    from nectar_async.errors import NotConnectedError

    d = dds_domain()
    async with Px4DdsTransport(f"px4dds://?domain={d}&instance=7") as t:
        with pytest.raises(NotConnectedError, match="rt/px4_7/fmu"):
            await t.wait_connected(0.5)
        assert not t.is_connected and t.system_id is None and t.silence() == math.inf
        with pytest.raises(NotConnectedError):  # nothing to address a command to
            await t.arm()
    with pytest.raises(NotConnectedError, match="no autopilot heartbeat"):
        async with connect(f"px4dds://?domain={d}&instance=7", timeout=0.5):
            pass
    with pytest.raises(ValueError, match="PX4's"):
        async with connect(f"px4dds://?domain={d}", firmware="ardupilot", timeout=0.5):
            pass


@pytest.mark.flight
@pytest.mark.timeout(60)
async def test_connect_timeout_names_what_dds_waited_for() -> None:
    """Nothing on the domain: connect() says which topic it waited for (not MAVLink)."""
    from nectar_async.errors import NotConnectedError
    from nectar_async.vehicle import connect

    d = dds_domain()
    with pytest.raises(NotConnectedError) as info:
        async with connect(f"px4dds://?domain={d}&instance=7", timeout=1.0):
            pass
    text = str(info.value)
    assert "vehicle_status" in text and "heard nothing" in text, text
    assert "MAVLink" not in text, text


# ---------------------------------------------------------------- message sets on the domain


def _dds_sim(d: int, **kwargs: Any) -> Simulator:
    return Simulator(firmware="px4", dds=True, dds_domain=d, udp_local_base_port=0,
                     udp_remote_base_port=None, **SIM_FAST, **kwargs)  # fmt: skip


@pytest.mark.flight
@pytest.mark.timeout(60)
@pytest.mark.parametrize("px4_version", ["1.15", "1.16", "main"])
async def test_the_message_set_is_discovered_from_the_vehicle_topics(px4_version: str) -> None:
    """The personality publishes one PX4 line's topic names and layouts; the transport
    reads the builtin topics, picks that set and gets every telemetry topic, including
    home and battery (version 1 on main, 0 before) and log_message as status texts."""
    d = dds_domain()
    async with (
        _dds_sim(d, px4_version=px4_version) as sim,
        Px4DdsTransport(f"px4dds://?domain={d}") as t,
    ):
        await t.wait_connected(10.0)
        assert t.message_set == px4_version
        suffix = {"1.15": "", "1.16": "_v1", "main": "_v1"}[px4_version]
        one = 1 if px4_version == "main" else 0
        assert t.vehicle_topics("out")["vehicle_status"] == {1 if suffix else 0}
        assert t.vehicle_topics("out")["home_position"] == {one}
        assert t.vehicle_topics("in")["vehicle_command"] == {0}
        assert t.topic_versions["out/home_position"] == one
        assert t.topic_versions["out/battery_status"] == one
        home = await t.telemetry.home.wait_value(5.0)
        assert home.point.latitude == pytest.approx(sim.vehicles[0].ap.home_geo[0], abs=1e-6)
        assert (await t.telemetry.battery.wait_value(5.0)).voltage is not None
        gps = await t.telemetry.gps.wait_for(lambda g: g.relative_altitude is not None, 5.0)
        assert gps.relative_altitude == pytest.approx(0.0, abs=1.0)  # needs the home
        await t.arm()
        text = await t.telemetry.status_text.wait_for(lambda s: "Armed" in s.text, 3.0)
        assert text.text == "Armed by external command" and text.severity == 6
        await t.disarm()
        assert t.silent_topics() == []


@pytest.mark.flight
@pytest.mark.timeout(60)
async def test_an_unsupported_message_set_fails_connect_naming_the_topic() -> None:
    """A vehicle publishing home_position in a version without a type here (a future
    PX4: _v9): connect() fails within its timeout, naming the topic, what the vehicle
    publishes and what this SDK supports (not a missing GPS pose later)."""
    from nectar_async.vehicle import connect

    d = dds_domain()
    sim = _dds_sim(d)
    sim.dds_bridges[0].topic_versions["home_position"] = 9
    async with sim:
        t0 = time.monotonic()
        with pytest.raises(MessageSetError) as info:
            async with connect(f"px4dds://?domain={d}", timeout=3.0):
                pass
        assert time.monotonic() - t0 < 3.0 + 1.5
    text = str(info.value)
    assert "fmu/out/home_position" in text and "home_position_v9" in text, text
    assert "v0, v1" in text and "1.15, 1.16, main" in text, text
    assert "gps" not in text.lower() and "no autopilot heartbeat" not in text, text
    assert info.value.published == {"home_position": (9,)}
    assert info.value.supported == {"home_position": (0, 1)}


@pytest.mark.flight
@pytest.mark.timeout(60)
async def test_a_command_topic_in_an_unknown_version_fails_too() -> None:
    d = dds_domain()
    sim = _dds_sim(d)
    sim.dds_bridges[0].topic_versions["vehicle_command"] = 3
    async with sim, Px4DdsTransport(f"px4dds://?domain={d}") as t:
        with pytest.raises(MessageSetError, match=r"fmu/in/vehicle_command: the vehicle reads "
                                                  r"vehicle_command_v3"):  # fmt: skip
            await t.wait_connected(2.0)


@pytest.mark.flight
@pytest.mark.timeout(60)
async def test_a_pinned_set_is_used_as_is_and_a_mismatch_is_named() -> None:
    d = dds_domain()
    async with _dds_sim(d, px4_version="main"):
        async with Px4DdsTransport(f"px4dds://?domain={d}&px4=main") as t:
            assert t.message_set == "main"  # before anything is discovered
            await t.wait_connected(10.0)
            assert (await t.telemetry.home.wait_value(5.0)) is not None
        async with Px4DdsTransport(f"px4dds://?domain={d}&px4=1.16") as t:
            with pytest.raises(MessageSetError) as info:
                await t.wait_connected(2.0)
        text = str(info.value)
        assert "publishes home_position_v1" in text, text
        assert "the pinned set 1.16 uses home_position." in text and "drop px4=" in text, text


@pytest.mark.flight
@pytest.mark.timeout(60)
async def test_a_topic_that_never_arrives_is_named(
    caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    """battery_status in a version without a type here: connect works (not core), and a
    warning names the topic and the versions instead of an empty battery forever."""
    from nectar_async.transport.px4dds import transport as mod

    monkeypatch.setattr(mod, "SILENT_TOPIC_WARNING", 0.5)
    d = dds_domain()
    sim = _dds_sim(d)
    sim.dds_bridges[0].topic_versions["battery_status"] = 9
    caplog.set_level(logging.WARNING, logger=mod.__name__)
    async with sim, Px4DdsTransport(f"px4dds://?domain={d}") as t:
        await t.wait_connected(10.0)
        deadline = time.monotonic() + 5.0
        while "battery_status_v9" not in caplog.text and time.monotonic() < deadline:
            await t.clock.sleep(0.1)
        assert t.silent_topics() == ["battery_status"]
        assert "no battery_status from PX4" in caplog.text
        assert "battery_status_v9" in caplog.text and "v0, v1" in caplog.text


@pytest.mark.flight
@pytest.mark.timeout(60)
async def test_arm_is_confirmed_by_a_status_newer_than_the_command(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """The latest vehicle_status may predate the command (it said "armed" from before):
    arm() waits for one that came after it, as the MAVLink transport does with heartbeats
    (before the fix it returned at once on the stale one, and warned of nothing)."""
    from nectar_async.transport.px4dds import transport as mod
    from nectar_async.types import VehicleState

    d = dds_domain()
    caplog.set_level(logging.WARNING, logger=mod.__name__)
    # the 1.16 set: this test runs unchanged against the transport before the fix
    sim = _dds_sim(d, px4_version="1.16")
    async with sim, Px4DdsTransport(f"px4dds://?domain={d}") as t:
        await t.wait_connected(10.0)
        await t.telemetry.home.wait_value(10.0)  # the EKF is ready: arming is accepted
        last = t.telemetry.state.value
        assert last is not None
        bridge = sim.dds_bridges[0]
        write = bridge._write

        def no_status(name: str, sample: Any) -> None:
            if name != "vehicle_status":
                write(name, sample)

        bridge._write = no_status  # type: ignore[method-assign]
        stale = VehicleState(True, True, last.mode, last.system_status, last.firmware,
                             last.system_id, t.clock.monotonic())  # fmt: skip
        t._publish_state(stale)  # an "armed" from before the command
        t0 = time.monotonic()
        await t.arm()
        assert time.monotonic() - t0 > 2.0  # it waited for a newer status: none came
        assert "no vehicle_status since the command shows it" in caplog.text
        bridge._write = write  # type: ignore[method-assign]
        caplog.clear()
        await t.disarm()
        assert "shows it" not in caplog.text  # a fresh status confirmed it
