"""The MAVROS transport's own rules: its connection string, the frame math on both sides
of MAVROS (the transport's and the simulator personality's), MAVROS's names on the wire,
the interface build's caching, and a clear error without mavros_msgs.

The flights and the contract run in tests/transport/test_contract.py and tests/vehicle/.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest
from mavros_support import fresh_endpoint, mavros_url, require_mavros, ros_available

from nectar_async.tools import build_ros_interfaces as build
from nectar_async.transport.mavros import parse_mavros_url
from nectar_async.transport.mavros.convert import (
    euler_from_quaternion,
    fix_from_navsat_status,
    quaternion_from_euler,
    sensor_type_from_radiation,
)
from nectar_async.types import Firmware, GpsFix, SensorOrientation, TargetFrame, Vec3

# ------------------------------------------------------------------ the URL


def test_url_defaults_and_options(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    u = parse_mavros_url("mavros://")
    assert (u.namespace, u.domain, u.firmware) == ("/mavros", 0, None)
    assert [(s.name, s.sensor_id, s.orientation) for s in u.sensors] == [
        ("rangefinder_pub", 0, SensorOrientation.DOWN)
    ]
    u = parse_mavros_url(
        "mavros:///uas1/mavros?domain=42&firmware=PX4&sensor=lidar_down:3:down&sensor=front:4:forward"
    )
    assert (u.namespace, u.domain, u.firmware) == ("/uas1/mavros", 42, Firmware.PX4)
    assert [(s.name, s.sensor_id, s.orientation) for s in u.sensors] == [
        ("lidar_down", 3, SensorOrientation.DOWN),
        ("front", 4, SensorOrientation.FORWARD),
    ]
    monkeypatch.setenv("ROS_DOMAIN_ID", "17")
    assert parse_mavros_url("mavros:///mavros").domain == 17


@pytest.mark.parametrize(
    ("url", "match"),
    [
        ("udp://:14540", "not a mavros"),
        ("mavros:/mavros", "three slashes"),
        ("mavros://localhost/mavros", "not by host"),
        ("mavros://:5760/mavros", "not by host"),
        ("mavros:///1mavros", "ROS name segment"),
        ("mavros:///mav-ros", "ROS name segment"),
        ("mavros:///mavros/", "empty segment"),
        ("mavros:///a//b", "empty segment"),
        ("mavros:///mavros?domain=233", "0..232"),
        ("mavros:///mavros?domain=-1", "0..232"),
        ("mavros:///mavros?domain=x", "0..232"),
        ("mavros:///mavros?domain=1&domain=2", "twice"),
        ("mavros:///mavros?firmware=inav", "px4"),
        ("mavros:///mavros?sysid=1", "unknown option"),
        ("mavros:///mavros?sensor=a:1", "NAME:ID:FACING"),
        ("mavros:///mavros?sensor=a:x:down", "0..255"),
        ("mavros:///mavros?sensor=a:1:sideways", "facing"),
        ("mavros:///mavros?sensor=a:1:down&sensor=a:2:up", "twice"),
        ("mavros:///mavros#frag", "fragment"),
    ],
)
def test_url_is_validated_strictly(url: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_mavros_url(url)


async def test_connect_routes_mavros_urls() -> None:
    from nectar_async.vehicle.connect import connect, connect_all

    if ros_available():
        from nectar_async.transport.mavros import MavrosTransport

        require_mavros()
        t = connect("mavros:///uas2/mavros?domain=150", system_id=2)._make_transport()
        assert isinstance(t, MavrosTransport)
        assert (t.namespace, t.domain_id, t.is_running) == ("/uas2/mavros", 150, False)
    with pytest.raises(ValueError, match="once per node"):
        async with connect_all("mavros:///mavros", count=2):
            pass


# ------------------------------------------------------------------ frame math


def _wrap(a: float) -> float:
    return math.remainder(a, math.tau)


@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.0), (0.1, -0.2, 0.3), (-0.3, 0.25, 2.9)])
def test_quaternion_euler_round_trip(rpy: tuple[float, float, float]) -> None:
    q = quaternion_from_euler(*rpy)
    got = euler_from_quaternion(*q)
    for a, b in zip(got, rpy, strict=True):
        assert _wrap(a - b) == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError):
        euler_from_quaternion(0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("rpy_ned", [(0.0, 0.0, 0.0), (0.1, 0.2, 0.3), (-0.2, -0.1, -2.5)])
def test_personality_attitude_reads_back_as_enu_flu(rpy_ned: tuple[float, float, float]) -> None:
    """An FRD/NED attitude through the personality's MAVROS conversion reads back, in the
    transport, as FLU roll, FLU pitch (negated) and ENU yaw (pi/2 - NED yaw)."""
    from nectar_async.sim.mavros import ned_frd_to_enu_flu

    roll, pitch, yaw = rpy_ned
    q_ned = quaternion_from_euler(roll, pitch, yaw)  # same ZYX formula, NED/FRD axes
    q_enu = ned_frd_to_enu_flu(q_ned)  # type: ignore[arg-type]
    r, p, y = euler_from_quaternion(*q_enu)
    assert _wrap(r - roll) == pytest.approx(0.0, abs=1e-9)
    assert _wrap(p + pitch) == pytest.approx(0.0, abs=1e-9)
    assert _wrap(y - (math.pi / 2 - yaw)) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 0.4, -1.2, 3.0])
def test_personality_setpoint_yaw_as_mavros_turns_it(yaw: float) -> None:
    from nectar_async.sim.mavros import enu_yaw_to_ned, flu_yaw_to_frd

    assert _wrap(enu_yaw_to_ned(yaw) - (math.pi / 2 - yaw)) == pytest.approx(0.0, abs=1e-9)
    assert _wrap(flu_yaw_to_frd(yaw) + yaw) == pytest.approx(0.0, abs=1e-9)


def test_ros_enumerations() -> None:
    assert fix_from_navsat_status(0) is GpsFix.FIX_3D
    assert fix_from_navsat_status(2) is GpsFix.FIX_3D
    assert fix_from_navsat_status(-1) is GpsFix.NO_FIX
    assert sensor_type_from_radiation(0) == 1  # ULTRASOUND
    assert sensor_type_from_radiation(1) == 0  # INFRARED reads as the common laser


# ------------------------------------------------------------------ the interface build


def _copy_sources(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    src = tmp_path / "ros_interfaces"
    shutil.copytree(build.SOURCE_DIR, src)
    monkeypatch.setattr(build, "SOURCE_DIR", src)
    return src


def test_the_subset_is_what_the_transport_and_personality_use() -> None:
    mavros = {f for p in build.PACKAGES if p.name == "mavros_msgs" for f in p.files()}
    assert {
        "msg/State.msg",
        "msg/ExtendedState.msg",
        "msg/HomePosition.msg",
        "msg/PositionTarget.msg",
        "msg/GlobalPositionTarget.msg",
        "srv/CommandBool.srv",
        "srv/SetMode.srv",
        "srv/CommandTOL.srv",
        "srv/CommandLong.srv",
        "srv/CommandInt.srv",
        "srv/ParamPull.srv",
        "srv/ParamSetV2.srv",
        "srv/VehicleInfoGet.srv",
    } <= mavros
    text = build._cmakelists(build.PACKAGES[1])
    assert "rosidl_generate_interfaces" in text and '"srv/SetMode.srv"' in text
    assert "geographic_msgs" in text and "rcl_interfaces" in text


def test_inputs_hash_follows_the_interface_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    src = _copy_sources(tmp_path, monkeypatch)
    before = build.inputs_hash()
    assert build.inputs_hash() == before
    state = src / "mavros_msgs" / "msg" / "State.msg"
    state.write_text(state.read_text() + "uint8 extra\n")
    assert build.inputs_hash() != before


def test_stale_stamp_is_not_up_to_date(tmp_path: Path) -> None:
    (tmp_path / "share").mkdir()
    assert not build.installed_ok(tmp_path)
    (tmp_path / "share" / build.STAMP_NAME).write_text("0" * 64 + "\n")
    assert not build.installed_ok(tmp_path)


def test_wheel_build_paths_are_rewritten(tmp_path: Path) -> None:
    pytest.importorskip("numpy")
    import sysconfig

    import numpy

    cmake = tmp_path / "share" / "std_msgs" / "cmake"
    cmake.mkdir(parents=True)
    f = cmake / "export_std_msgs__rosidl_generator_pyExport.cmake"
    f.write_text(
        'INTERFACE_INCLUDE_DIRECTORIES "/opt/python/cp312-cp312/include/python3.12;'
        '/opt/python/cp312-cp312/lib/python3.12/site-packages/numpy/_core/include"\n'
    )
    assert build.fix_wheel_cmake_paths(tmp_path) == 1
    text = f.read_text()
    assert "/opt/python" not in text
    assert sysconfig.get_paths()["include"] in text and numpy.get_include() in text
    assert build.fix_wheel_cmake_paths(tmp_path) == 0  # idempotent
    f.write_text('set(X "/opt/python/cp312-cp312/lib/libpython3.12.so")\n')
    with pytest.raises(build.BuildError, match="does not know how to replace"):
        build.fix_wheel_cmake_paths(tmp_path)


def test_build_refuses_a_prefix_without_ros(tmp_path: Path) -> None:
    with pytest.raises(build.BuildError, match="install the ROS wheels"):
        build.ensure_built(tmp_path)


# ------------------------------------------------------------------ run time needs


def test_clear_error_without_mavros_msgs(monkeypatch: pytest.MonkeyPatch) -> None:
    if not ros_available():
        pytest.skip("rclpy is not installed")
    from nectar_async.transport.mavros import MavrosTransport

    monkeypatch.setitem(sys.modules, "mavros_msgs", None)
    monkeypatch.setitem(sys.modules, "mavros_msgs.msg", None)
    with pytest.raises(ImportError, match="build_ros_interfaces"):
        MavrosTransport("mavros:///mavros?domain=150")


@pytest.mark.flight
def test_the_package_imports_no_ros_module() -> None:
    import subprocess

    code = (
        "import sys, nectar_async.transport.mavros, nectar_async.vehicle.connect;"
        "bad = [m for m in sys.modules if m.split('.')[0] in "
        "('rclpy', 'mavros_msgs', 'geographic_msgs', 'std_msgs')];"
        "sys.exit(bool(bad) and print(bad) is None)"
    )
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0


# ------------------------------------------------------------------ MAVROS's names on the wire


async def _names(node: Any, want_topics: set[str], want_srvs: set[str]) -> tuple[dict, dict]:
    deadline = asyncio.get_running_loop().time() + 10.0
    while True:
        topics = dict(node.get_topic_names_and_types())
        srvs = dict(node.get_service_names_and_types())
        if want_topics <= set(topics) and want_srvs <= set(srvs):
            return topics, srvs
        if asyncio.get_running_loop().time() > deadline:
            return topics, srvs
        await asyncio.sleep(0.1)


@pytest.mark.flight
@pytest.mark.timeout(90)
async def test_personality_and_transport_speak_mavros_names() -> None:
    """A plain rclpy node sees MAVROS's topic and service names and types; what the
    transport publishes on setpoint_raw/local is ENU as MAVROS expects; what the
    personality makes of it on MAVLink is NED, as MAVROS's setpoint_raw plugin does."""
    require_mavros()
    from mavros_msgs.msg import PositionTarget
    from rclpy.qos import qos_profile_sensor_data

    from nectar_async.interfaces.ros_node import RosNode
    from nectar_async.sim import Simulator
    from nectar_async.sim.mavros import MavrosPersonality
    from nectar_async.transport.mavros import MavrosTransport

    ns, domain = fresh_endpoint()
    loop = asyncio.get_running_loop()
    async with Simulator(firmware="px4", udp_local_base_port=0, udp_remote_base_port=None,
                         boot_time=0.3, ekf_time=1.0) as sim:  # fmt: skip
        v = sim.vehicles[0]
        delivered: list[Any] = []
        real_deliver = v.deliver

        def spy(msgs: list[Any]) -> None:
            delivered.extend(msgs)
            real_deliver(msgs)

        v.deliver = spy  # type: ignore[method-assign]
        async with MavrosPersonality(v, namespace=ns, domain_id=domain):
            probe = RosNode("probe", domain, loop)
            try:
                want_topics = {
                    f"{ns}/{t}": ty
                    for t, ty in {
                        "state": "mavros_msgs/msg/State",
                        "extended_state": "mavros_msgs/msg/ExtendedState",
                        "local_position/pose": "geometry_msgs/msg/PoseStamped",
                        "local_position/velocity_local": "geometry_msgs/msg/TwistStamped",
                        "global_position/global": "sensor_msgs/msg/NavSatFix",
                        "global_position/rel_alt": "std_msgs/msg/Float64",
                        "global_position/compass_hdg": "std_msgs/msg/Float64",
                        "home_position/home": "mavros_msgs/msg/HomePosition",
                        "imu/data": "sensor_msgs/msg/Imu",
                        "distance_sensor/rangefinder_pub": "sensor_msgs/msg/Range",
                        "setpoint_raw/local": "mavros_msgs/msg/PositionTarget",
                        "setpoint_raw/global": "mavros_msgs/msg/GlobalPositionTarget",
                        "setpoint_velocity/cmd_vel": "geometry_msgs/msg/TwistStamped",
                        "vision_pose/pose": "geometry_msgs/msg/PoseStamped",
                    }.items()
                }
                want_srvs = {
                    f"{ns}/{s}": ty
                    for s, ty in {
                        "cmd/arming": "mavros_msgs/srv/CommandBool",
                        "set_mode": "mavros_msgs/srv/SetMode",
                        "cmd/takeoff": "mavros_msgs/srv/CommandTOL",
                        "cmd/land": "mavros_msgs/srv/CommandTOL",
                        "cmd/command": "mavros_msgs/srv/CommandLong",
                        "cmd/command_int": "mavros_msgs/srv/CommandInt",
                        "param/pull": "mavros_msgs/srv/ParamPull",
                        "param/set": "mavros_msgs/srv/ParamSetV2",
                        "param/get_parameters": "rcl_interfaces/srv/GetParameters",
                        "vehicle_info_get": "mavros_msgs/srv/VehicleInfoGet",
                    }.items()
                }
                topics, srvs = await _names(probe.node, set(want_topics), set(want_srvs))
                for name, ty in want_topics.items():
                    assert ty in topics.get(name, []), name
                for name, ty in want_srvs.items():
                    assert ty in srvs.get(name, []), name
                seen: asyncio.Queue[Any] = asyncio.Queue()
                probe.subscribe(PositionTarget, f"{ns}/setpoint_raw/local",
                                qos_profile_sensor_data, seen.put_nowait)  # fmt: skip
                async with MavrosTransport(mavros_url(ns, domain)) as t:
                    await t.wait_connected(15.0)
                    with pytest.raises(ValueError):
                        await t.send_velocity_target(Vec3(math.inf, 0, 0), TargetFrame.LOCAL)

                    def forwarded() -> bool:
                        return any(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
                                   for m in delivered)  # fmt: skip

                    # until both subscriptions are matched: the probe's and the personality's
                    # (discovery matches them one at a time; the first sample may reach one)
                    for _ in range(50):
                        await t.send_velocity_target(Vec3(1.0, 2.0, 0.5), TargetFrame.LOCAL,
                                                     yaw=0.3)  # fmt: skip
                        if not seen.empty() and forwarded():
                            break
                        await asyncio.sleep(0.1)
                    msg = await asyncio.wait_for(seen.get(), 5.0)
                assert msg.coordinate_frame == PositionTarget.FRAME_LOCAL_NED
                assert (msg.velocity.x, msg.velocity.y, msg.velocity.z) == (1.0, 2.0, 0.5)
                assert msg.yaw == pytest.approx(0.3)
                assert msg.type_mask & PositionTarget.IGNORE_PX
                assert not msg.type_mask & PositionTarget.IGNORE_YAW
                assert msg.type_mask & PositionTarget.IGNORE_YAW_RATE
            finally:
                probe.close()
        sp = [m for m in delivered if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
        assert sp, "the personality forwarded no setpoint"
        m = sp[-1]
        assert (m.vx, m.vy, m.vz) == pytest.approx((2.0, 1.0, -0.5))  # NED
        assert m.yaw == pytest.approx(math.pi / 2 - 0.3)
        assert m.get_srcComponent() == 191


@pytest.mark.flight
@pytest.mark.timeout(60)
async def test_sim_cli_serves_a_mavros_node() -> None:
    """``nectar-async sim --mavros``: the simulator answers as a MAVROS node."""
    require_mavros()
    from nectar_async.sim import cli

    _, domain = fresh_endpoint()
    assert cli.main(["--mavros", "--mavros-domain", "233"]) == 2
    args = cli.parse_args(["--firmware", "px4", "--udp-local", "0", "--udp-remote", "0",
                           "--mavros", "--mavros-domain", str(domain)])  # fmt: skip
    sim = cli.make_simulator(args)
    serve = asyncio.create_task(cli._serve(sim, 30.0, domain))
    try:
        from nectar_async.transport.mavros import MavrosTransport

        async with MavrosTransport(f"mavros:///mavros?domain={domain}") as t:
            state = await t.wait_connected(15.0)
        assert state.connected and state.firmware is Firmware.PX4
    finally:
        serve.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await serve


def test_a_cached_build_moves_to_another_prefix(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A finished build is kept per user and installs into a new venv: text files naming
    the old prefix are rewritten, binaries are copied as they are."""
    monkeypatch.setenv("NECTAR_ROS_INTERFACE_CACHE", str(tmp_path / "cache"))
    old, new = tmp_path / "old-venv", tmp_path / "new-venv"
    cfg = old / "share" / "mavros_msgs" / "cmake" / "x.cmake"
    lib = old / "lib" / "libx.so"
    for f in (cfg, lib):
        f.parent.mkdir(parents=True)
    cfg.write_text(f'set(_prefix "{old}/include")\n')
    lib.write_bytes(b"\x7fELF\x00" + str(old).encode())
    lib.chmod(0o755)
    assert build.save_to_cache(old, [cfg, lib], "k1") is not None
    assert not build.restore_from_cache(new, "k2")  # another key: nothing
    assert build.restore_from_cache(new, "k1")
    assert (
        new / "share/mavros_msgs/cmake/x.cmake"
    ).read_text() == f'set(_prefix "{new}/include")\n'
    assert (new / "lib/libx.so").read_bytes() == lib.read_bytes()
    assert (new / "lib/libx.so").stat().st_mode & 0o777 == 0o755
    monkeypatch.setenv("NECTAR_ROS_INTERFACE_CACHE", "0")
    assert build.cache_dir() is None and not build.restore_from_cache(new, "k1")
    assert build.cache_key("a") != build.cache_key("b")


def test_telemetry_semantics_of_mavros_messages() -> None:
    """What each MAVROS message means, as the transport reads it: ENU as given, the
    ellipsoid altitude turned into AMSL with the geoid, MAVROS's negative discharge
    current, the configured facing of a Range."""
    require_mavros()
    from types import SimpleNamespace as NS

    from nectar_async.transport.mavlink.decode import geoid_height
    from nectar_async.transport.mavros import MavrosTransport

    t = MavrosTransport("mavros:///m?domain=150&sensor=down:0:down&sensor=front:7:forward")
    tel = t.telemetry
    q = quaternion_from_euler(0.0, 0.0, 0.5)
    t._on_velocity(NS(twist=NS(linear=NS(x=1.0, y=2.0, z=-0.5))), 1.0)
    t._on_pose(NS(pose=NS(position=NS(x=3.0, y=4.0, z=5.0),
                          orientation=NS(w=q[0], x=q[1], y=q[2], z=q[3]))), 1.0)  # fmt: skip
    pose = tel.local_pose.value
    assert pose is not None
    assert (pose.position.x, pose.position.y, pose.position.z) == (3.0, 4.0, 5.0)
    assert pose.yaw == pytest.approx(0.5) and pose.velocity == Vec3(1.0, 2.0, -0.5)
    t._on_rel_alt(NS(data=2.5), 1.0)
    lat, lon, ellipsoid = 47.4, 8.5, 540.0
    t._on_global(NS(latitude=lat, longitude=lon, altitude=ellipsoid), 1.0)
    gps = tel.gps.value
    assert gps is not None and gps.altitude == ellipsoid and gps.relative_altitude == 2.5
    assert gps.amsl == pytest.approx(ellipsoid - geoid_height(lat, lon))
    t._on_global(NS(latitude=0.0, longitude=0.0, altitude=0.0), 2.0)  # no fix yet: ignored
    assert tel.gps.value is gps
    t._on_battery(NS(voltage=12.1, current=-3.5, percentage=0.8), 1.0)
    bat = tel.battery.value
    assert bat is not None and bat.current == 3.5 and bat.remaining == pytest.approx(0.8)
    t._on_heading(NS(data=370.0), 1.0)
    assert tel.heading.value == pytest.approx(10.0)
    t._on_extended_state(NS(landed_state=2), 1.0)
    assert tel.landed_state.value is not None and tel.landed_state.value.name == "IN_AIR"
    front, down = t._parsed.sensors[1], t._parsed.sensors[0]
    t._sensor_handler(front)(NS(range=4.0, min_range=0.2, max_range=10.0, radiation_type=1), 1.0)
    assert tel.rangefinder.value is None  # a forward sensor is not the rangefinder
    t._sensor_handler(down)(NS(range=1.2, min_range=0.1, max_range=8.0, radiation_type=0), 1.0)
    sensors = tel.distance_sensors.value
    assert sensors is not None and sorted(sensors) == [0, 7]
    assert sensors[7].orientation is SensorOrientation.FORWARD and sensors[7].sensor_type == 0
    assert sensors[0].sensor_type == 1 and tel.rangefinder.value == 1.2
