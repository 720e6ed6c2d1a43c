"""The MAVROS personality, a ROS 2 node; the simulator never imports it (docs/simulator.md)."""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import logging
import math
import time
import types
from collections.abc import Callable, Coroutine, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Self

from pymavlink.dialects.v20 import ardupilotmega as mav

from nectar_async.interfaces.threads import run_on_loop

from . import ardupilot, px4
from .geodesy import geoid_height
from .physics import euler_quaternion
from .vehicle import SimVehicle

if TYPE_CHECKING:
    from nectar_async.interfaces.ros_node import RosNode

log = logging.getLogger(__name__)

MAVROS_SYSID = 1
MAVROS_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER, as MAVROS's default

# MAV_MODE_FLAG
_ARMED = 0x80
_MANUAL = 0x40
_GUIDED = 0x08
_CUSTOM = 0x01

_ACCEPTED = 0
_PARAM_FIELDS = {1: "bool_value", 2: "integer_value", 3: "double_value"}  # ParameterType


@dataclass(frozen=True)
class DistanceSensorConfig:
    """One entry of MAVROS's distance_sensor plugin configuration (docs/simulator.md)."""

    sensor_id: int = 0
    orientation: int = 25  # MAV_SENSOR_ROTATION_PITCH_270: facing down
    field_of_view: float = 0.0


DEFAULT_DISTANCE_SENSORS: Mapping[str, DistanceSensorConfig] = {
    "rangefinder_pub": DistanceSensorConfig(0, 25)
}
"""MAVROS's example configuration (apm_config.yaml / px4_config.yaml)."""


# ------------------------------------------------------------------ frame math
# MAVROS's ftf conversions, on plain tuples (quaternions are (w, x, y, z)).


def _q_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


_S = math.sqrt(0.5)
_Q_NED_ENU = (0.0, _S, _S, 0.0)  # rotation between the NED and ENU world frames
_Q_FRD_FLU = (0.0, 1.0, 0.0, 0.0)  # pi about x: aircraft (FRD) <-> base_link (FLU)


def ned_frd_to_enu_flu(q_ned: tuple[float, ...]) -> tuple[float, ...]:
    """An attitude quaternion aircraft->NED as MAVROS publishes it: base_link->ENU (the
    same product turns base_link->ENU back into aircraft->NED)."""
    return _q_mul(_q_mul(_Q_NED_ENU, q_ned), _Q_FRD_FLU)


def _yaw_of(q: tuple[float, ...]) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _q_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def enu_yaw_to_ned(yaw: float) -> float:
    """setpoint_raw's yaw in a world frame: ENU (base_link) -> NED (aircraft)."""
    return _yaw_of(ned_frd_to_enu_flu(_q_yaw(yaw)))


def flu_yaw_to_frd(yaw: float) -> float:
    """setpoint_raw's yaw in a body frame: FLU -> FRD (a rotation by pi about x)."""
    return _yaw_of(_q_mul(_q_mul(_Q_FRD_FLU, _q_yaw(yaw)), _Q_FRD_FLU))


def _ned(v: Any) -> tuple[float, float, float]:
    """A ROS vector in ENU as a NED tuple (or NED as ENU: the same swap)."""
    return v.y, v.x, -v.z


def _frd(v: Any) -> tuple[float, float, float]:
    """A ROS vector in FLU as an FRD tuple."""
    return v.x, -v.y, -v.z


def _geo(point: Any, lat_e7: int, lon_e7: int, alt_mm: int) -> None:
    """A ROS geo point (latitude, longitude, altitude) from MAVLink's AMSL: MAVROS
    publishes the WGS84 ellipsoid height (AMSL plus the geoid height)."""
    point.latitude, point.longitude = lat_e7 / 1e7, lon_e7 / 1e7
    point.altitude = alt_mm / 1e3 + geoid_height(point.latitude, point.longitude)


_ROS_TYPE_MODULES = (
    "geographic_msgs.msg", "geometry_msgs.msg", "mavros_msgs.msg", "mavros_msgs.srv",
    "rcl_interfaces.msg", "rcl_interfaces.srv", "sensor_msgs.msg", "std_msgs.msg",
)  # fmt: skip


type _Service = Callable[[Any, Any], Coroutine[Any, Any, None]]
"""A service handler: fills the response (its second argument) on the loop."""


def _ros_types() -> Any:
    """The ROS types by name (``r.State``), imported when the personality starts."""
    found: dict[str, Any] = {}
    for name in reversed(_ROS_TYPE_MODULES):  # the first module that has a name wins
        found.update(vars(importlib.import_module(name)))
    return types.SimpleNamespace(**found)


class MavrosPersonality:
    """A MAVROS node over one :class:`SimVehicle` (docs/simulator.md, "MAVROS personality")."""

    COMMAND_TIMEOUT: float = 5.0
    """Seconds to wait for a COMMAND_ACK (MAVROS's ``command_ack_timeout`` is 5 s)."""
    PARAM_TIMEOUT: float = 1.0
    """Seconds per PARAM_SET / missing-index retry (MAVROS: 1 s, 3 retries)."""
    PARAM_RETRIES: int = 3
    LIST_TIMEOUT: float = 30.0
    HEARTBEAT_PERIOD: float = 1.0
    CALL_TIMEOUT: float = 40.0
    """Outer bound of one service callback's wait for the simulator's loop."""

    def __init__(
        self,
        vehicle: SimVehicle,
        *,
        namespace: str = "/mavros",
        domain_id: int = 0,
        distance_sensors: Mapping[str, DistanceSensorConfig] | None = None,
    ) -> None:
        ns = "/" + namespace.strip("/")
        if ns == "/" or any(not part.isidentifier() for part in ns[1:].split("/")):
            raise ValueError(f"namespace must look like /mavros or /uas1/mavros, got {namespace!r}")
        if not (isinstance(domain_id, int) and 0 <= domain_id <= 232):
            raise ValueError(f"domain_id must be an int in 0..232, got {domain_id!r}")
        self.vehicle = vehicle
        self.namespace = ns
        self.domain_id = domain_id
        self.distance_sensors = dict(DEFAULT_DISTANCE_SENSORS if distance_sensors is None
                                     else distance_sensors)  # fmt: skip
        self._enc = mav.MAVLink(None, srcSystem=MAVROS_SYSID, srcComponent=MAVROS_COMPID)
        self._r: Any = None
        self._node: RosNode | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._hb_task: asyncio.Task[None] | None = None
        self._pubs: dict[str, Any] = {}
        self._keep: list[Any] = []
        # MAVROS's view of the vehicle (loop thread)
        self._heartbeat: Any = None
        self._armed = False
        self._att_q: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)
        self._have_quaternion = False
        self._gps_fix: int = -1
        self._cov: list[float] = [0.0] * 9
        self._acks: dict[int, asyncio.Future[int]] = {}
        self._params: dict[str, tuple[float, int]] = {}
        self._param_count = -1
        self._param_seen: set[int] = set()
        self._param_list_done: asyncio.Event | None = None
        self._param_waiters: dict[str, asyncio.Future[tuple[float, int]]] = {}
        self._lock = asyncio.Lock()

    # ------------------------------------------------------------- lifecycle
    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.stop()

    @property
    def r(self) -> Any:
        """The ROS types (set while the node runs)."""
        assert self._r is not None
        return self._r

    async def start(self) -> None:
        if self._node is not None:
            return
        from nectar_async.interfaces import ros_node  # rclpy: only when the node starts

        self._loop = asyncio.get_running_loop()
        r = self._r = _ros_types()
        node_name = f"mavros_sim_{self.vehicle.sysid}_{id(self) & 0xFFFFFF:x}"
        node = self._node = ros_node.RosNode(node_name, self.domain_id, self._loop)
        sq, lq = ros_node.SENSOR_QOS, ros_node.LATCHED_QOS
        pubs = {
            "state": (r.State, lq),
            "extended_state": (r.ExtendedState, lq),
            "battery": (r.BatteryState, sq),
            "local_position/pose": (r.PoseStamped, sq),
            "local_position/velocity_local": (r.TwistStamped, sq),
            "imu/data": (r.Imu, sq),
            "global_position/global": (r.NavSatFix, sq),
            "global_position/raw/fix": (r.NavSatFix, sq),
            "global_position/raw/satellites": (r.UInt32, sq),
            "global_position/rel_alt": (r.Float64, sq),
            "global_position/compass_hdg": (r.Float64, sq),
            "global_position/gp_origin": (r.GeoPointStamped, lq),
            "home_position/home": (r.HomePosition, lq),
        }
        for name in self.distance_sensors:
            pubs[f"distance_sensor/{name}"] = (r.Range, sq)
        for rel, (typ, qos) in pubs.items():
            self._pubs[rel] = node.publisher(typ, f"{self.namespace}/{rel}", qos)
        services: list[tuple[Any, str, _Service]] = [
            (r.SetMode, "set_mode", self._srv_set_mode),
            (r.VehicleInfoGet, "vehicle_info_get", self._srv_vehicle_info),
            (r.CommandBool, "cmd/arming", self._srv_arming),
            (r.CommandTOL, "cmd/takeoff", self._srv_takeoff),
            (r.CommandTOL, "cmd/land", self._srv_land),
            (r.CommandLong, "cmd/command", self._srv_command_long),
            (r.CommandInt, "cmd/command_int", self._srv_command_int),
            (r.ParamPull, "param/pull", self._srv_param_pull),
            (r.ParamSetV2, "param/set", self._srv_param_set),
            (r.GetParameters, "param/get_parameters", self._srv_get_parameters),
            (r.ListParameters, "param/list_parameters", self._srv_list_parameters),
        ]
        for typ, rel, srv in services:
            self._keep.append(node.service(typ, f"{self.namespace}/{rel}", self._on_loop(srv)))
        subs: list[tuple[Any, str, Callable[[Any], None]]] = [
            (r.PositionTarget, "setpoint_raw/local", self._on_local_target),
            (r.GlobalPositionTarget, "setpoint_raw/global", self._on_global_target),
            (r.TwistStamped, "setpoint_velocity/cmd_vel", self._on_cmd_vel),
            (r.PoseStamped, "vision_pose/pose", self._on_vision_pose),
            (r.GeoPointStamped, "global_position/set_gp_origin", self._on_set_origin),
        ]
        for typ, rel, handler in subs:
            self._keep.append(node.subscribe(typ, f"{self.namespace}/{rel}", sq, handler))
        self.vehicle.add_listener(self._on_mavlink)
        self._hb_task = asyncio.create_task(self._heartbeat_task(), name="mavros-sim-heartbeat")
        log.info("MAVROS personality of vehicle %d on %s (ROS domain %d)",
                 self.vehicle.sysid, self.namespace, self.domain_id)  # fmt: skip

    async def stop(self) -> None:
        if self._node is None:
            return
        self.vehicle.remove_listener(self._on_mavlink)
        if self._hb_task is not None:
            self._hb_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._hb_task
            self._hb_task = None
        for fut in self._acks.values():
            if not fut.done():
                fut.cancel()
        node, self._node = self._node, None
        await asyncio.to_thread(node.close)
        self._pubs.clear()
        self._keep.clear()

    async def _heartbeat_task(self) -> None:
        while True:
            # MAV_TYPE_ONBOARD_CONTROLLER (18), MAV_AUTOPILOT_INVALID (8)
            self._send(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
            await asyncio.sleep(self.HEARTBEAT_PERIOD)

    # ------------------------------------------------------------- plumbing
    def _send(self, msg: Any) -> None:
        msg.pack(self._enc)
        self._enc.seq = (self._enc.seq + 1) & 0xFF
        self.vehicle.deliver([msg])

    def _on_loop(self, srv: _Service) -> Callable[[Any, Any], Any]:
        """A service callback (executor thread): ``srv(request, response)`` fills the
        response on the simulator's loop; its defaults stay if that fails or times out."""

        def callback(request: Any, response: Any) -> Any:
            if self._node is not None:
                run_on_loop(self._loop, lambda: srv(request, response), self.CALL_TIMEOUT,
                            None, what="MAVROS personality: a service call")  # fmt: skip
            return response

        return callback

    def _new(self, typ: str, frame_id: str = "map", **fields: Any) -> Any:
        """A ROS message of type ``typ`` (``"State"``...) with ``fields``, stamped now."""
        msg = getattr(self.r, typ)(**fields)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), 10**9)
        msg.header.frame_id = frame_id
        return msg

    def _pub(self, rel: str, msg: Any) -> None:
        self._pubs[rel].publish(msg)

    # ------------------------------------------------------- MAVLink -> ROS
    def _on_mavlink(self, m: Any, src_system: int, src_component: int) -> None:
        if self._node is None or self._r is None:
            return
        if src_system != self.vehicle.sysid or src_component != 1:
            return  # MAVROS binds to the autopilot's component (the VIO's is another)
        handler = getattr(self, f"_h_{m.get_type().lower()}", None)
        if handler is not None:
            try:
                handler(m)
            except Exception:
                log.exception("MAVROS personality: %s failed", m.get_type())

    def _mode_name(self, base: int, custom: int) -> str:
        if not base & _CUSTOM:
            return "MANUAL"
        if self.vehicle.firmware == "px4":
            key = ((custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
            return px4.MODES.get(key, f"CMODE({custom})")
        return ardupilot.MODES.get(custom, f"CMODE({custom})")

    def _mode_number(self, name: str) -> int | None:
        if self.vehicle.firmware == "px4":
            pair = px4.MODE_BY_NAME.get(name)
            return None if pair is None else (pair[0] << 16) | (pair[1] << 24)
        return ardupilot.MODE_NUMBERS.get(name)

    # _h_<message type>: one MAVLink message (MAVROS's plugins)
    def _h_heartbeat(self, m: Any) -> None:
        self._heartbeat = m
        self._armed = bool(m.base_mode & _ARMED)
        st = self._new("State", "", connected=True, armed=self._armed)
        st.guided = bool(m.base_mode & _GUIDED)
        st.manual_input = bool(m.base_mode & _MANUAL)
        st.mode = self._mode_name(m.base_mode, m.custom_mode)
        st.system_status = m.system_status
        self._pub("state", st)

    def _h_extended_sys_state(self, m: Any) -> None:
        es = self._new("ExtendedState", "", vtol_state=m.vtol_state, landed_state=m.landed_state)
        self._pub("extended_state", es)

    def _h_sys_status(self, m: Any) -> None:
        if self.vehicle.firmware == "px4":
            return  # PX4 sends BATTERY_STATUS; MAVROS then uses it
        self._publish_battery(m.voltage_battery / 1000.0, m.current_battery, m.battery_remaining)

    def _h_battery_status(self, m: Any) -> None:
        cells = [v for v in m.voltages if v != 0xFFFF]
        volts = sum(cells) / 1000.0 if cells else math.nan
        self._publish_battery(volts, m.current_battery, m.battery_remaining)

    def _publish_battery(self, volts: float, current_ca: int, remaining: int) -> None:
        b = self._new("BatteryState", "", voltage=float(volts), present=True)
        b.current = -(current_ca / 100.0) if current_ca != -1 else math.nan
        b.percentage = remaining / 100.0 if remaining != -1 else math.nan
        self._pub("battery", b)

    def _h_attitude_quaternion(self, m: Any) -> None:
        self._have_quaternion = True
        q = ned_frd_to_enu_flu((m.q1, m.q2, m.q3, m.q4))
        self._attitude(q, m.rollspeed, m.pitchspeed, m.yawspeed)

    def _h_attitude(self, m: Any) -> None:
        if self._have_quaternion:
            return
        q_ned = euler_quaternion(m.roll, m.pitch, m.yaw)
        self._attitude(ned_frd_to_enu_flu(q_ned), m.rollspeed, m.pitchspeed, m.yawspeed)

    def _attitude(self, q: tuple[float, ...], p: float, qr: float, rr: float) -> None:
        self._att_q = q
        imu = self._new("Imu", "base_link")
        imu.orientation.w, imu.orientation.x, imu.orientation.y, imu.orientation.z = q
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = p, -qr, -rr
        self._pub("imu/data", imu)

    def _h_local_position_ned(self, m: Any) -> None:
        pose = self._new("PoseStamped", "map")
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = _ned(m)
        o = pose.pose.orientation
        o.w, o.x, o.y, o.z = self._att_q
        self._pub("local_position/pose", pose)
        tw = self._new("TwistStamped", "map")
        tw.twist.linear.x, tw.twist.linear.y, tw.twist.linear.z = m.vy, m.vx, -m.vz
        self._pub("local_position/velocity_local", tw)

    def _navsat(self, lat_e7: int, lon_e7: int, alt_mm: int) -> Any:
        r = self.r
        fix = self._new("NavSatFix", "base_link", position_covariance=self._cov)
        _geo(fix, lat_e7, lon_e7, alt_mm)
        fix.status.service = r.NavSatStatus.SERVICE_GPS
        fix.status.status = self._gps_fix
        fix.position_covariance_type = r.NavSatFix.COVARIANCE_TYPE_APPROXIMATED
        return fix

    def _h_gps_raw_int(self, m: Any) -> None:
        r = self.r
        ok = m.fix_type > 2
        self._gps_fix = r.NavSatStatus.STATUS_FIX if ok else r.NavSatStatus.STATUS_NO_FIX
        eph = m.eph / 100.0 if m.eph != 0xFFFF else 1.0
        epv = m.epv / 100.0 if m.epv != 0xFFFF else 1.0
        self._cov = [eph * eph, 0.0, 0.0, 0.0, eph * eph, 0.0, 0.0, 0.0, epv * epv]
        self._pub("global_position/raw/fix", self._navsat(m.lat, m.lon, m.alt))
        sats = int(m.satellites_visible) if m.satellites_visible != 255 else 0
        self._pub("global_position/raw/satellites", r.UInt32(data=sats))

    def _h_global_position_int(self, m: Any) -> None:
        r = self.r
        self._pub("global_position/global", self._navsat(m.lat, m.lon, m.alt))
        self._pub("global_position/rel_alt", r.Float64(data=m.relative_alt / 1e3))
        hdg = m.hdg / 100.0 if m.hdg != 0xFFFF else math.nan
        self._pub("global_position/compass_hdg", r.Float64(data=hdg))

    def _h_gps_global_origin(self, m: Any) -> None:
        g = self._new("GeoPointStamped", "earth")
        _geo(g.position, m.latitude, m.longitude, m.altitude)
        self._pub("global_position/gp_origin", g)

    def _h_home_position(self, m: Any) -> None:
        h = self._new("HomePosition", "map")
        _geo(h.geo, m.latitude, m.longitude, m.altitude)
        h.position.x, h.position.y, h.position.z = _ned(m)
        q = ned_frd_to_enu_flu(tuple(m.q))
        h.orientation.w, h.orientation.x, h.orientation.y, h.orientation.z = q
        h.approach.x, h.approach.y, h.approach.z = m.approach_y, m.approach_x, -m.approach_z
        self._pub("home_position/home", h)

    def _h_distance_sensor(self, m: Any) -> None:
        r = self.r
        for name, cfg in self.distance_sensors.items():
            if cfg.sensor_id != m.id:
                continue
            if cfg.orientation != m.orientation:
                log.debug("distance_sensor %s: orientation %d does not match", name, m.orientation)
                continue
            rng = self._new("Range", name, field_of_view=cfg.field_of_view)
            # MAVROS: ultrasound stays ultrasound, every other kind reads as infrared
            rng.radiation_type = r.Range.ULTRASOUND if m.type == 1 else r.Range.INFRARED
            rng.min_range = m.min_distance / 100.0
            rng.max_range = m.max_distance / 100.0
            rng.range = m.current_distance / 100.0
            self._pub(f"distance_sensor/{name}", rng)

    def _h_command_ack(self, m: Any) -> None:
        if m.target_system not in (0, MAVROS_SYSID):
            return
        fut = self._acks.get(m.command)
        if fut is not None and not fut.done():
            fut.set_result(int(m.result))

    def _h_param_value(self, m: Any) -> None:
        pid = m.param_id
        name = (pid.decode(errors="replace") if isinstance(pid, bytes) else str(pid)).rstrip("\x00")
        value = float(m.param_value)
        self._params[name] = (value, int(m.param_type))
        if m.param_count > 0:
            self._param_count = int(m.param_count)
        if 0 <= m.param_index < 0xFFFF:
            self._param_seen.add(int(m.param_index))
        ev = self._param_list_done
        if ev is not None and self._param_count > 0 and len(self._param_seen) >= self._param_count:
            ev.set()
        fut = self._param_waiters.get(name)
        if fut is not None and not fut.done():
            fut.set_result((value, int(m.param_type)))

    # ------------------------------------------------------- ROS -> MAVLink
    # services: _srv_<name>(request, response) fills the response on the loop (_on_loop)
    async def _command(
        self, resp: Any, command: int, params: tuple[float, ...], *, as_int: bool = False,
        frame: int = 0, confirmation: int = 0,
    ) -> None:  # fmt: skip
        """A cmd/* service: one command, then its ACK's result (``success`` = ACCEPTED,
        ``result`` where the type has it; no ACK in COMMAND_TIMEOUT: not a success)."""
        loop = asyncio.get_running_loop()
        async with self._lock:  # MAVROS waits for one ACK per command id at a time
            fut: asyncio.Future[int] = loop.create_future()
            self._acks[command] = fut
            sysid = self.vehicle.sysid
            p = [float(x) for x in params] + [0.0] * (7 - len(params))
            if as_int:
                msg = mav.MAVLink_command_int_message(
                    sysid, 1, frame, command, 0, 1, *p[:4], int(p[4]), int(p[5]), p[6]
                )
            else:
                msg = mav.MAVLink_command_long_message(sysid, 1, command, confirmation, *p)
            self._send(msg)
            try:
                result: int | None = await asyncio.wait_for(fut, self.COMMAND_TIMEOUT)
            except TimeoutError:
                result = None
            finally:
                self._acks.pop(command, None)
        resp.success = result == _ACCEPTED
        if not as_int:  # CommandInt has no result field
            resp.result = 0 if result is None else result

    async def _srv_arming(self, q: Any, resp: Any) -> None:
        await self._command(resp, 400, (1.0 if q.value else 0.0,))

    async def _srv_takeoff(self, q: Any, resp: Any) -> None:
        params = (q.min_pitch, 0.0, 0.0, q.yaw, q.latitude, q.longitude, q.altitude)
        await self._command(resp, 22, params)

    async def _srv_land(self, q: Any, resp: Any) -> None:
        await self._command(resp, 21, (0.0, 0.0, 0.0, q.yaw, q.latitude, q.longitude, q.altitude))

    async def _srv_command_long(self, q: Any, resp: Any) -> None:
        params = (q.param1, q.param2, q.param3, q.param4, q.param5, q.param6, q.param7)
        await self._command(resp, q.command, params, confirmation=q.confirmation)

    async def _srv_command_int(self, q: Any, resp: Any) -> None:
        params = (q.param1, q.param2, q.param3, q.param4, float(q.x), float(q.y), q.z)
        await self._command(resp, q.command, params, as_int=True, frame=q.frame)

    async def _srv_set_mode(self, q: Any, resp: Any) -> None:
        if q.custom_mode:
            number = self._mode_number(q.custom_mode)
            if number is None:
                log.error("SM: unknown mode %r", q.custom_mode)
                return
            base = _CUSTOM | (_ARMED if self._armed else 0)
        else:
            number, base = 0, int(q.base_mode)
        self._send(mav.MAVLink_set_mode_message(self.vehicle.sysid, base, number))
        resp.mode_sent = True

    async def _srv_vehicle_info(self, q: Any, resp: Any) -> None:
        hb = self._heartbeat
        if hb is None:
            return
        v = self._new("VehicleInfo", "", sysid=self.vehicle.sysid, compid=1, mode_id=hb.custom_mode)
        v.available_info = self.r.VehicleInfo.HAVE_INFO_HEARTBEAT
        for field in ("autopilot", "type", "system_status", "base_mode", "custom_mode"):
            setattr(v, field, getattr(hb, field))  # what the heartbeat told
        v.mode = self._mode_name(hb.base_mode, hb.custom_mode)
        resp.success = True
        resp.vehicles = [v]

    # parameters
    async def _srv_param_pull(self, q: Any, resp: Any) -> None:
        resp.success = await self._pull(q.force_pull)
        resp.param_received = len(self._params)

    async def _pull(self, force: bool) -> bool:
        if not force and 0 < self._param_count <= len(self._param_seen):
            return True  # the cache is complete (MAVROS answers a pull from it)
        self._params.clear()
        self._param_seen.clear()
        self._param_count = -1
        done = self._param_list_done = asyncio.Event()
        sysid = self.vehicle.sysid
        self._send(mav.MAVLink_param_request_list_message(sysid, 1))
        deadline = time.monotonic() + self.LIST_TIMEOUT
        retries = self.PARAM_RETRIES
        try:
            while True:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(done.wait(), self.PARAM_TIMEOUT)
                    return True
                if time.monotonic() > deadline:
                    return False
                if self._param_count < 0:
                    if retries <= 0:
                        return False
                    retries -= 1
                    self._send(mav.MAVLink_param_request_list_message(sysid, 1))
                    continue
                missing = [i for i in range(self._param_count) if i not in self._param_seen]
                for idx in missing[:64]:
                    self._send(mav.MAVLink_param_request_read_message(sysid, 1, b"", idx))
        finally:
            self._param_list_done = None

    def _to_value(self, value: float, mav_type: int) -> Any:
        kind = self.r.ParameterType
        if mav_type in (9, 10):  # REAL32 / REAL64
            return self.r.ParameterValue(type=kind.PARAMETER_DOUBLE, double_value=float(value))
        return self.r.ParameterValue(type=kind.PARAMETER_INTEGER, integer_value=int(value))

    async def _srv_param_set(self, q: Any, resp: Any) -> None:
        name, pv = q.param_id, q.value
        known = self._params.get(name)
        if known is None:
            log.error("PR: Unknown parameter to set: %s", name)
            return
        field = _PARAM_FIELDS.get(pv.type)
        if field is None:
            return
        value = float(getattr(pv, field))
        loop = asyncio.get_running_loop()
        for _ in range(self.PARAM_RETRIES):
            fut: asyncio.Future[tuple[float, int]] = loop.create_future()
            self._param_waiters[name] = fut
            self._send(mav.MAVLink_param_set_message(
                self.vehicle.sysid, 1, name.encode(), value, known[1]))  # fmt: skip
            try:
                got = await asyncio.wait_for(fut, self.PARAM_TIMEOUT)
            except TimeoutError:
                continue
            finally:
                self._param_waiters.pop(name, None)
            resp.success = True
            resp.value = self._to_value(*got)
            return

    async def _srv_get_parameters(self, q: Any, resp: Any) -> None:
        known = [self._params.get(n) for n in q.names]
        resp.values = [self.r.ParameterValue() if k is None else self._to_value(*k) for k in known]

    async def _srv_list_parameters(self, q: Any, resp: Any) -> None:
        prefixes = tuple(q.prefixes)
        resp.result.names = [
            n for n in sorted(self._params) if not prefixes or n.startswith(prefixes)
        ]

    # setpoints (on the loop: RosNode.subscribe)
    def _setpoint(self, make: Callable[..., Any], *fields: Any) -> None:
        """A SET_POSITION_TARGET_* message: time, target, then ``fields``."""
        self._send(make(self.vehicle.ap.boot_ms(), self.vehicle.sysid, 1, *fields))

    def _on_local_target(self, req: Any) -> None:
        frame = int(req.coordinate_frame)
        if frame in (8, 9):  # FRAME_BODY_NED / FRAME_BODY_OFFSET_NED: FLU -> FRD
            turn, yaw = _frd, flu_yaw_to_frd(req.yaw)
        else:  # ENU -> NED
            turn, yaw = _ned, enu_yaw_to_ned(req.yaw)
        self._setpoint(mav.MAVLink_set_position_target_local_ned_message, frame,
                       int(req.type_mask), *turn(req.position), *turn(req.velocity),
                       *turn(req.acceleration_or_force), yaw, -req.yaw_rate)  # fmt: skip

    def _on_global_target(self, req: Any) -> None:
        self._setpoint(mav.MAVLink_set_position_target_global_int_message,
                       int(req.coordinate_frame), int(req.type_mask), int(req.latitude * 1e7),
                       int(req.longitude * 1e7), req.altitude, *_ned(req.velocity),
                       *_ned(req.acceleration_or_force), enu_yaw_to_ned(req.yaw),
                       -req.yaw_rate)  # fmt: skip

    def _on_cmd_vel(self, req: Any) -> None:
        # setpoint_velocity (mav_frame LOCAL_NED): velocity and yaw rate only
        mask = 1 | 2 | 4 | 64 | 128 | 256 | 1024
        self._setpoint(mav.MAVLink_set_position_target_local_ned_message, 1, mask,
                       0.0, 0.0, 0.0, *_ned(req.twist.linear), 0.0, 0.0, 0.0, 0.0,
                       -req.twist.angular.z)  # fmt: skip

    def _on_vision_pose(self, req: Any) -> None:
        o = req.pose.orientation
        # base_link->ENU back to aircraft->NED
        w, x, y, z = q_ned = ned_frd_to_enu_flu((o.w, o.x, o.y, o.z))
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        self._send(mav.MAVLink_vision_position_estimate_message(
            int(self.vehicle.ap.boot_us()), *_ned(req.pose.position), roll, pitch,
            _yaw_of(q_ned)))  # fmt: skip

    def _on_set_origin(self, req: Any) -> None:
        g = req.position
        amsl = g.altitude - geoid_height(g.latitude, g.longitude)
        self._send(mav.MAVLink_set_gps_global_origin_message(
            self.vehicle.sysid, int(g.latitude * 1e7), int(g.longitude * 1e7),
            int(amsl * 1e3), int(self.vehicle.ap.boot_us())))  # fmt: skip
