"""The simulated PX4's uXRCE-DDS bridge (docs/simulator.md, "PX4 DDS personality")."""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from nectar_async.interfaces import px4_dds

from . import autopilot as core
from .autopilot import Command as ApCommand
from .px4 import MODES, Px4

if TYPE_CHECKING:  # pragma: no cover
    from .vehicle import SimVehicle

__all__ = ["Px4DdsBridge"]

log = logging.getLogger(__name__)

CMD_SET_GPS_GLOBAL_ORIGIN = 100000
TM_ACCEL = core.TM_AX | core.TM_AY | core.TM_AZ
# fmu/out: name -> (type, Hz; 0: per event); vehicle_status and vehicle_land_detected are
# also sent on change, each other periodic topic is built by the bridge's method _<name>
OUT_TOPICS: dict[str, tuple[str, float]] = {
    "vehicle_status": ("VehicleStatus", 2.0),
    "vehicle_local_position": ("VehicleLocalPosition", 50.0),
    "vehicle_attitude": ("VehicleAttitude", 50.0),
    "vehicle_global_position": ("VehicleGlobalPosition", 50.0),
    "vehicle_odometry": ("VehicleOdometry", 100.0),
    "vehicle_gps_position": ("SensorGps", 8.0),
    "vehicle_land_detected": ("VehicleLandDetected", 1.0),
    "home_position": ("HomePosition", 1.0),
    "battery_status": ("BatteryStatus", 1.0),
    "distance_sensor": ("DistanceSensor", 10.0),
    "vehicle_command_ack": ("VehicleCommandAck", 0.0),
    "log_message": ("LogMessage", 0.0),
}
_ON_CHANGE = ("vehicle_status", "vehicle_land_detected")
_BUILT = [name for name, (_, hz) in OUT_TOPICS.items() if hz > 0 and name not in _ON_CHANGE]
# fmu/in: name -> (type, reader depth), read in this order by the bridge's method _on_<name>
IN_TOPICS: dict[str, tuple[str, int]] = {
    "offboard_control_mode": ("OffboardControlMode", 1),
    "trajectory_setpoint": ("TrajectorySetpoint", 1),
    "vehicle_visual_odometry": ("VehicleOdometry", 1),
    "vehicle_command": ("VehicleCommand", 8),  # PX4's vehicle_command ORB queue
}
DEFAULT_PX4_VERSION = "main"
"""The message set of the recorded PX4 (main of July 2025)."""
LOG_QUEUE = 16
"""Status texts kept for log_message between two ticks (PX4's ORB queue is 4 deep)."""
STATUS_MIN_INTERVAL = 0.2
"""The bridge's rate limit of vehicle_status (5 Hz): the quickest a change shows."""


def _named(names: str, *values: Any) -> dict[str, Any]:
    """Sample fields: the space-separated ``names`` paired with ``values``."""
    return dict(zip(names.split(), values, strict=True))


def _pairs(table: str) -> dict[str, str]:
    """``"field=attribute ..."`` as a map."""
    pairs = (pair.partition("=") for pair in table.split())
    return {field: attribute for field, _, attribute in pairs}


_GPS_FIELDS = _pairs(  # vehicle_gps_position's fields copied from the GPS reading
    "latitude_deg=lat longitude_deg=lon altitude_msl_m=amsl altitude_ellipsoid_m=alt_ellipsoid "
    "fix_type=fix_type eph=h_acc epv=v_acc hdop=hdop vdop=vdop vel_m_s=ground_speed "
    "satellites_used=satellites"
)


class Px4DdsBridge:
    """One simulated PX4's uXRCE-DDS client and agent (docs/simulator.md, "PX4 DDS personality")."""

    def __init__(
        self,
        vehicle: SimVehicle,
        domain: int,
        instance: int,
        config: str | None = None,
        *,
        px4_version: str = DEFAULT_PX4_VERSION,
        topic_versions: Mapping[str, int] | None = None,
        log_messages: bool = True,
    ) -> None:
        px4_dds.check_domain(domain)
        px4_dds.namespace(instance)
        self.px4_version = px4_dds.message_set_name(px4_version)
        self.topic_versions: dict[str, int] = dict(topic_versions or {})
        """Per-topic version overrides (a fake future version: ``{"home_position": 9}``)."""
        for name, version in self.topic_versions.items():
            if name not in OUT_TOPICS and name not in IN_TOPICS:
                raise ValueError(f"topic_versions: {name!r} is not a topic of the personality")
            if isinstance(version, bool) or not isinstance(version, int) or version < 0:
                raise ValueError(f"topic_versions: a version is an integer >= 0, got {version!r}")
        self.log_messages = bool(log_messages)
        self._log: list[tuple[int, str]] = []
        self.vehicle = vehicle
        self.domain = domain
        self.instance = instance
        self.config = config
        self._participant: Any = None
        self._writers: dict[str, Any] = {}
        self._readers: dict[str, Any] = {}
        self._types: dict[str, type[Any]] = {}
        self._next: dict[str, float] = {}
        self._last_status_key: tuple[int, bool, bool] | None = None
        self._last_status_t = -math.inf
        self._last_landed: bool | None = None
        self._ocm_t = -math.inf
        """When the last offboard_control_mode (the offboard heartbeat) arrived."""
        self.commands = 0
        self.acks = 0
        self.setpoints = 0
        self.published = 0

    # ------------------------------------------------------------ lifecycle
    @property
    def namespace(self) -> str:
        return px4_dds.namespace(self.instance)

    def start(self) -> None:
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        msgs = px4_dds.message_set(self.px4_version)
        px4_dds.domain_for(self.domain, self.config)
        dp = DomainParticipant(self.domain)
        self._participant = dp

        def topic(name: str, direction: str, cls: type[Any]) -> Any:
            path = px4_dds.topic_name(self.instance, direction, name, self.version_of(name))
            return Topic(dp, path, cls)

        for name, (tname, _) in OUT_TOPICS.items():
            if name == "log_message" and not self.log_messages:
                continue
            cls = self._types[name] = msgs.TYPES[tname]
            self._writers[name] = DataWriter(dp, topic(name, "out", cls), qos=px4_dds.writer_qos())
        for name, (tname, depth) in IN_TOPICS.items():
            qos = px4_dds.reader_qos(depth)
            self._readers[name] = DataReader(dp, topic(name, "in", msgs.TYPES[tname]), qos=qos)
        ap = self.vehicle.ap
        if self.log_messages and self._on_text not in ap.text_listeners:
            ap.text_listeners.append(self._on_text)
        log.info(
            "vehicle %d: PX4 uXRCE-DDS personality (PX4 %s message set) on domain %d under %s",
            self.vehicle.sysid,
            self.px4_version,
            self.domain,
            self.namespace,
        )

    def version_of(self, name: str) -> int:
        """The ``_v<N>`` version the personality uses for a topic (0: no suffix)."""
        if name in self.topic_versions:
            return self.topic_versions[name]
        tname = (OUT_TOPICS.get(name) or IN_TOPICS[name])[0]
        return int(px4_dds.message_set(self.px4_version).MESSAGE_VERSIONS[tname])

    def _on_text(self, severity: int, text: str) -> None:
        if self._participant is not None:
            self._log = [*self._log[-(LOG_QUEUE - 1) :], (int(severity), str(text))]

    def stop(self) -> None:
        with contextlib.suppress(ValueError):
            self.vehicle.ap.text_listeners.remove(self._on_text)
        self._writers.clear()
        self._readers.clear()
        self._types.clear()
        self._participant = None  # deleting the participant deletes its entities

    # ---------------------------------------------------------------- tick
    def _offline(self, now: float) -> bool:
        v = self.vehicle
        return now < v.offline_until or v.link_faults.in_outage(now)

    def take_inputs(self, now: float) -> None:
        """What arrived since the last tick, handled before the physics step."""
        if self._participant is None:
            return
        if self._offline(now):
            for reader in self._readers.values():  # what arrives in an outage is lost
                reader.take(N=64)
            return
        v = self.vehicle
        v.ap.now = now
        loss = v.link_faults.uplink_loss
        for name in IN_TOPICS:
            handle = getattr(self, f"_on_{name}")
            for sample in px4_dds.take_all(self._readers[name]):
                if not (loss > 0 and v.rng.random() < loss):
                    handle(sample, now)

    def publish(self, now: float) -> None:
        """The topics due after the physics step."""
        if self._participant is None or self._offline(now):
            return
        ap = self.vehicle.ap
        key = (ap.mode, ap.armed, ap.failsafe)
        changed = key != self._last_status_key and now - self._last_status_t >= STATUS_MIN_INTERVAL
        if self._due("vehicle_status", now) or changed:
            self._last_status_key, self._last_status_t = key, now
            self._write("vehicle_status", self._status())
        if self._log:
            texts, self._log = self._log, []
            if "log_message" in self._writers:
                for severity, text in texts:
                    self._write("log_message", self._log_message(severity, text))
        landed = ap.landed_state == 1
        if self._due("vehicle_land_detected", now) or landed != self._last_landed:
            self._last_landed = landed
            self._write("vehicle_land_detected", self._land_detected())
        for name in _BUILT:
            if self._due(name, now):
                out = getattr(self, f"_{name}")()
                for sample in out if isinstance(out, list) else [out]:
                    if sample is not None:
                        self._write(name, sample)

    # --------------------------------------------------------------- inputs
    def _on_offboard_control_mode(self, ocm: Any, now: float) -> None:
        if not (ocm.position or ocm.velocity or ocm.acceleration or ocm.attitude):
            return  # no control loop asked for: not an offboard signal
        self._ocm_t = now
        # the heartbeat keeps the setpoint stream alive, as offboard_control_mode does in PX4
        self.vehicle.ap.setpoint_keepalive()

    def _on_trajectory_setpoint(self, sp: Any, now: float) -> None:
        if not now - self._ocm_t <= self.vehicle.ap.p("COM_OF_LOSS_T", 1.0):
            return  # without its heartbeat (offboard_control_mode) PX4 ignores the setpoint
        tm = TM_ACCEL
        fields: list[list[float]] = []
        for values, ignore in (
            (sp.position, core.TM_X | core.TM_Y | core.TM_Z),
            (sp.velocity, core.TM_VX | core.TM_VY | core.TM_VZ),
            ([sp.yaw], core.TM_YAW),
            ([sp.yawspeed], core.TM_YAW_RATE),
        ):  # a NaN part is one not given: ignored, sent as zeros
            floats = [float(v) for v in values]
            if not all(map(math.isfinite, floats)):
                tm |= ignore
                floats = [0.0] * len(floats)
            fields.append(floats)
        (x, y, z), (vx, vy, vz), (yaw,), (yaw_rate,) = fields
        self.setpoints += 1
        self.vehicle.ap.local_target(
            core.FRAME_LOCAL_NED, tm, (x, y, z), (vx, vy, vz), yaw, yaw_rate
        )

    def _on_vehicle_visual_odometry(self, odo: Any, now: float) -> None:
        if odo.pose_frame not in (px4_dds.POSE_FRAME_NED, 2):
            return
        x, y, z = (float(v) for v in odo.position)
        self.vehicle.ap.vision(x, y, z)

    def _on_vehicle_command(self, vc: Any, now: float) -> None:
        ap = self.vehicle.ap
        if vc.target_system not in (0, ap.sysid):
            return
        self.commands += 1
        if int(vc.command) == CMD_SET_GPS_GLOBAL_ORIGIN:
            # PX4's internal command (its MAVLink receiver makes it of SET_GPS_GLOBAL_ORIGIN):
            # the EKF takes it, nobody acks it
            lat, lon, alt = float(vc.param5), float(vc.param6), float(vc.param7)
            if all(map(math.isfinite, (lat, lon, alt))):
                ap.on_set_origin(lat, lon, alt)
            return
        params = (
            float(vc.param1), float(vc.param2), float(vc.param3), float(vc.param4),
            float(vc.param5), float(vc.param6), float(vc.param7),
        )  # fmt: skip
        src = (int(vc.source_system), int(vc.source_component))
        cmd = ApCommand(int(vc.command), params, *src, confirmation=int(vc.confirmation))
        # on this link the answer is the ack topic, addressed to the command's source
        ap.execute(cmd, lambda c, result: self._publish_ack(src, c.command, result))

    def _publish_ack(self, src: tuple[int, int], command: int, result: int) -> None:
        ack = self._make(
            "vehicle_command_ack",
            command=command,
            result=result,
            target_system=src[0] & 0xFF,
            target_component=src[1] & 0xFFFF,
        )
        self.acks += 1
        self._write("vehicle_command_ack", ack)

    # -------------------------------------------------------------- outputs
    def _write(self, name: str, sample: Any) -> None:
        v = self.vehicle
        loss = v.link_faults.downlink_loss
        if loss > 0 and v.rng.random() < loss:
            return
        self._writers[name].write(sample)
        self.published += 1

    def _due(self, name: str, now: float) -> bool:
        nxt = self._next.get(name, -math.inf)
        if now + 1e-6 < nxt:
            return False
        period = 1.0 / OUT_TOPICS[name][1]
        self._next[name] = max(nxt + period, now - period) if math.isfinite(nxt) else now + period
        return True

    # builders: one sample of the topic (None: nothing to publish now) --------
    def _make(self, name: str, **fields: Any) -> Any:
        """A sample of topic ``name`` in the set's layout (fields its type lacks left out)."""
        cls = self._types[name]
        known = cls.__dataclass_fields__
        us = self.vehicle.ap.boot_us()  # every topic's timestamp (and sample time, if it has one)
        fields = {"timestamp": us, "timestamp_sample": us, **fields}
        return cls(**{k: v for k, v in fields.items() if k in known})

    def _status(self) -> Any:
        ap = self.vehicle.ap
        main, sub = (ap.mode >> 16) & 0xFF, (ap.mode >> 24) & 0xFF
        nav = px4_dds.NAV_STATE_BY_MODE.get(MODES.get((main, sub), "AUTO.LOITER"), 4)
        return self._make(
            "vehicle_status",
            armed_time=int((ap.arm_t - ap.boot_t) * 1e6) if ap.armed else 0,
            arming_state=px4_dds.ARMING_STATE_ARMED if ap.armed else px4_dds.ARMING_STATE_DISARMED,
            nav_state=nav,
            nav_state_user_intention=nav,
            failsafe=bool(ap.failsafe),
            vehicle_type=1,  # rotary wing
            system_type=2,  # MAV_TYPE_QUADROTOR
            system_id=ap.sysid,
            component_id=1,
            pre_flight_checks_pass=isinstance(ap, Px4) and ap.ready(),
        )

    def _log_message(self, severity: int, text: str) -> Any:
        data = list(text.encode("utf-8", "replace")[:126])
        return self._make("log_message", severity=severity, text=data + [0] * (127 - len(data)))

    def _land_detected(self) -> Any:
        ap = self.vehicle.ap
        names = ("landed", "maybe_landed", "ground_contact", "at_rest")
        landed = dict.fromkeys(names, ap.landed_state == 1)
        return self._make("vehicle_land_detected", **landed, in_descend=ap.landed_state == 4)

    def _vehicle_local_position(self) -> Any:
        # published whether or not the estimate is valid (the flags say), as PX4 does
        ap = self.vehicle.ap
        ok = bool(ap.local_position_valid())
        x, y, z = ap.est_ned()
        ve, vn, vu = ap.body.est_vel
        b = ap.body
        plane = ap.plane
        glob = bool(ap.global_position_valid())
        return self._make(
            "vehicle_local_position",
            xy_valid=ok, z_valid=ok, v_xy_valid=ok, v_z_valid=ok,
            x=x, y=y, z=z, vx=vn, vy=ve, vz=-vu, z_deriv=-vu,
            heading=b.psi,
            heading_good_for_control=True,
            xy_global=glob, z_global=glob,
            ref_lat=plane.lat, ref_lon=plane.lon, ref_alt=plane.amsl,
            dist_bottom_valid=True, dist_bottom=b.agl(),
            eph=0.5, epv=0.8, evh=0.1, evv=0.1,
            vxy_max=math.inf, vz_max=math.inf, hagl_min=math.inf, hagl_max_z=math.inf,
            hagl_max_xy=math.inf, hagl_max=math.inf,
        )  # fmt: skip

    def _vehicle_attitude(self) -> Any:
        return self._make("vehicle_attitude", q=list(self.vehicle.ap.quaternion()))

    def _vehicle_odometry(self) -> Any:
        ap = self.vehicle.ap
        ned = ap.local_ned()
        if ned is None:
            return None
        return self._make(
            "vehicle_odometry",
            pose_frame=px4_dds.POSE_FRAME_NED,
            position=list(ned[:3]),
            q=list(ap.quaternion()),
            velocity_frame=px4_dds.VELOCITY_FRAME_NED,
            velocity=list(ned[3:]),
            angular_velocity=[0.0, 0.0, ap.body.yaw_rate_now],
            position_variance=[0.1, 0.1, 0.2],
            orientation_variance=[0.01, 0.01, 0.01],
            velocity_variance=[0.01, 0.01, 0.02],
            quality=100,
        )

    def _vehicle_global_position(self) -> Any:
        ap = self.vehicle.ap
        if not ap.global_position_valid():
            return None
        lat, lon = ap.lat_lon()
        amsl = ap.amsl()
        ell = ap.gps_alt_ellipsoid(lat, lon, amsl)
        fields = _named("lat lon alt alt_ellipsoid eph epv", lat, lon, amsl, ell, 0.5, 0.8)
        return self._make("vehicle_global_position", **fields, lat_lon_valid=True, alt_valid=True)

    def _vehicle_gps_position(self) -> Any:
        ap = self.vehicle.ap
        g = ap.gps_reading()
        if g is None or g.fix_type < 2:
            fix = (1 if ap.opts.gps else 0) if g is None else g.fix_type
            return self._make("vehicle_gps_position", fix_type=fix, eph=99.0, epv=99.0)
        copied = {field: getattr(g, attribute) for field, attribute in _GPS_FIELDS.items()}
        cog = 0.0 if g.course is None else math.radians(g.course)
        heading = dict.fromkeys(("heading", "heading_offset"), math.nan)
        return self._make("vehicle_gps_position", **copied, **heading, device_id=1, cog_rad=cog)

    def _home_position(self) -> Any:
        ap = self.vehicle.ap
        if not ap.home_set:
            return None
        where = _named("lat lon alt x y z", *ap.home_geo, *ap.home_ned())
        valid = dict.fromkeys(("valid_alt", "valid_hpos", "valid_lpos"), True)
        return self._make("home_position", **where, **valid, update_count=1)

    def _battery_status(self) -> Any:
        ap = self.vehicle.ap
        charge = (ap.battery_mv() * 1e-3, ap.current_ca() * 1e-2, ap.battery / 100.0)
        fields = _named("voltage_v current_a remaining", *charge)
        return self._make("battery_status", connected=True, cell_count=4, id=1, **fields)

    def _distance_sensor(self) -> list[Any]:
        return [
            self._make(
                "distance_sensor",
                device_id=r.sensor_id,
                min_distance=r.min_cm * 0.01,
                max_distance=r.max_cm * 0.01,
                current_distance=r.current_cm * 0.01,
                type=r.sensor_type,
                orientation=r.orientation,
            )
            for r in self.vehicle.ap.distance_readings()
        ]
