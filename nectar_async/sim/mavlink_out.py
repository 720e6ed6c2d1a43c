"""The simulated autopilot's MAVLink output (docs/simulator.md, "MAVLink layer")."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from .autopilot import FRAME_GLOBAL_INT, TM_X, TM_Y, TM_Z, Command, turn

if TYPE_CHECKING:
    from .autopilot import Autopilot

Msg = Any  # a pymavlink MAVLink_message
Fields = tuple[Any, ...]  # a message's constructor arguments, in declaration order
FieldsFn = Callable[[], Fields | list[Fields] | None]
Emitted = tuple[type[Msg], Fields]  # one message: its class and constructor arguments
EmitFields = Callable[[Emitted], None]

_NO_COVARIANCE = (math.nan,) + (0.0,) * 20  # a covariance whose first element says "unknown"
_ZERO_Q = (0.0, 0.0, 0.0, 0.0)  # an unset quaternion field (repr_offset_q, a sensor's)
CMD_SET_MODE_MESSAGE = 11  # the ACK of a SET_MODE message carries the message's id
_UNKNOWN: tuple[Any, FieldsFn] = (None, lambda: None)  # a message id with no fields


def _s(text: str) -> bytes:
    return text.encode("ascii", "replace")


class MavlinkOut:
    """The autopilot's outbox over ``emit_fields`` (docs/simulator.md, "MAVLink layer")."""

    def __init__(self, ap: Autopilot, emit_fields: EmitFields) -> None:
        self.ap = ap
        self.emit_fields = emit_fields
        self.table: dict[int, tuple[type[Msg], FieldsFn]] = {
            0: (mav.MAVLink_heartbeat_message, self.fields_heartbeat),
            1: (mav.MAVLink_sys_status_message, self.fields_sys_status),
            2: (mav.MAVLink_system_time_message, self.fields_system_time),
            24: (mav.MAVLink_gps_raw_int_message, self.fields_gps_raw_int),
            30: (mav.MAVLink_attitude_message, self.fields_attitude),
            31: (mav.MAVLink_attitude_quaternion_message, self.fields_attitude_quaternion),
            32: (mav.MAVLink_local_position_ned_message, self.fields_local_position_ned),
            33: (mav.MAVLink_global_position_int_message, self.fields_global_position_int),
            36: (mav.MAVLink_servo_output_raw_message, self.fields_servo_output_raw),
            49: (mav.MAVLink_gps_global_origin_message, self.fields_gps_global_origin),
            74: (mav.MAVLink_vfr_hud_message, self.fields_vfr_hud),
            85: (mav.MAVLink_position_target_local_ned_message, self.fields_target_local),
            87: (mav.MAVLink_position_target_global_int_message, self.fields_target_global),
            105: (mav.MAVLink_highres_imu_message, self.fields_highres_imu),
            132: (mav.MAVLink_distance_sensor_message, self.fields_distance_sensor),
            141: (mav.MAVLink_altitude_message, self.fields_altitude),
            147: (mav.MAVLink_battery_status_message, self.fields_battery_status),
            148: (mav.MAVLink_autopilot_version_message, self.fields_autopilot_version),
            230: (mav.MAVLink_estimator_status_message, self.fields_estimator_status),
            242: (mav.MAVLink_home_position_message, self.fields_home_position),
            245: (mav.MAVLink_extended_sys_state_message, self.fields_extended_sys_state),
            331: (mav.MAVLink_odometry_message, self.fields_odometry),
        }
        self._statustext_id = 0

    # -------------------------------------------------------------- the outbox
    def knows(self, mid: int) -> bool:
        return mid in self.table

    def build(self, mid: int) -> list[Msg]:
        """Message ``mid`` as it would be sent now, as objects (none when it has nothing
        to say; one per sensor for DISTANCE_SENSOR)."""
        cls, fields = self.table[mid]
        args = fields()
        if args is None:
            return []
        return [cls(*a) for a in args] if isinstance(args, list) else [cls(*args)]

    def send_now(self, mid: int) -> None:
        cls, fields = self.table.get(mid, _UNKNOWN)
        args = fields()
        if isinstance(args, list):  # several messages (one per sensor)
            for a in args:
                self.emit_fields((cls, a))
        elif args is not None:
            self.emit_fields((cls, args))

    def run_streams(self) -> None:
        """Send what is due (at most 4 of a stream per tick when the loop fell behind)."""
        now = self.ap.now
        due = now + 1e-6
        table, emit = self.table, self.emit_fields
        for mid, st in self.ap.streams.items():
            if due < st.next_due:
                continue
            cls, fields = table.get(mid, _UNKNOWN)
            next_due, interval = st.next_due, st.interval
            for _ in range(4):  # due now, and again while the loop is behind
                args = fields()  # (send_now, inline: the busiest loop of the simulator)
                if isinstance(args, list):
                    for a in args:
                        emit((cls, a))
                elif args is not None:
                    emit((cls, args))
                next_due += interval
                if next_due > due:
                    break
            st.next_due = next_due if next_due >= now else now + interval

    def ack(self, cmd: Command, result: int) -> None:
        fields = (cmd.command, result, 0, 0, cmd.src_system, cmd.src_component)
        self.emit_fields((mav.MAVLink_command_ack_message, fields))

    def text(self, severity: int, text: str) -> None:
        data = _s(text)
        cls = mav.MAVLink_statustext_message
        if len(data) <= 50:
            self.emit_fields((cls, (severity, data, 0, 0)))
            return
        self._statustext_id = (self._statustext_id % 0xFFFF) + 1
        chunks = [data[i : i + 50] for i in range(0, len(data), 50)]
        if len(data) % 50 == 0:
            chunks.append(b"")  # a full last chunk: an empty one ends the text (MAVLink rule)
        for seq, chunk in enumerate(chunks):
            self.emit_fields((cls, (severity, chunk, self._statustext_id, seq)))

    def param_value(self, name: str, wire: float, ptype: int, count: int, index: int) -> None:
        fields = (_s(name), wire, ptype, count, index)
        self.emit_fields((mav.MAVLink_param_value_message, fields))

    def message_interval(self, mid: int, interval_us: int) -> None:
        self.emit_fields((mav.MAVLink_message_interval_message, (mid, interval_us)))

    def timesync(self, ts1: int) -> None:
        self.emit_fields((mav.MAVLink_timesync_message, (int(self.ap.boot_us() * 1000), ts1)))

    # ---------------------------------------------------------------- messages
    def fields_heartbeat(self) -> Fields:
        ap = self.ap
        base_mode, custom_mode = ap.heartbeat_modes()
        return 2, ap.autopilot_type, base_mode, custom_mode, ap.system_status(), 3

    def fields_sys_status(self) -> Fields:
        ap = self.ap
        pr, en, he = ap.sensors()
        mv, ca = ap.battery_mv(), ap.current_ca()
        return pr, en, he, 200, mv, ca, int(ap.battery), 0, 0, 0, 0, 0, 0, 0, 0, 0

    def fields_battery_status(self) -> Fields:
        ap = self.ap
        volts = [ap.battery_mv()] + [65535] * 9
        used = int((100.0 - ap.battery) * 50)
        pct, ext = int(ap.battery), (0, 0, 0, 0)
        return 0, 0, 0, 32767, volts, ap.current_ca(), used, used // 2, pct, 0, 1, ext, 0, 0

    def fields_attitude(self) -> Fields:
        b = self.ap.body
        return self.ap.boot_ms(), b.roll, b.pitch, b.psi, 0.0, 0.0, b.yaw_rate_now

    def fields_attitude_quaternion(self) -> Fields:
        ap = self.ap
        q = ap.quaternion()
        return ap.boot_ms(), q[0], q[1], q[2], q[3], 0.0, 0.0, ap.body.yaw_rate_now, _ZERO_Q

    def fields_local_position_ned(self) -> Fields | None:
        ned = self.ap.local_ned()
        return None if ned is None else (self.ap.boot_ms(), *ned)

    def fields_global_position_int(self) -> Fields | None:
        ap = self.ap
        if not ap.global_position_valid():
            return None
        b = ap.body
        e, n, u = b.est  # (once: lat_lon(), amsl() and rel_alt() of one estimate)
        lat, lon = ap.geo.lat_lon(e, n)
        ve, vn, vu = b.est_vel
        hdg = int(math.degrees(b.psi) % 360.0 * 100) % 36000
        return (
            ap.boot_ms(), round(lat * 1e7), round(lon * 1e7), round((ap.plane.amsl + u) * 1000),
            round((u - ap.home_local[2]) * 1000), round(vn * 100), round(ve * 100),
            round(-vu * 100), hdg,
        )  # fmt: skip

    def fields_gps_raw_int(self) -> Fields:
        ap = self.ap
        g = ap.gps_reading()
        if g is None:
            fix = 1 if ap.opts.gps else 0
            return ap.boot_us(), fix, 0, 0, 0, 65535, 65535, 0, 65535, 0, 0, 0, 0, 0, 0, 0
        cog = 0 if g.course is None else int(g.course * 100)
        return (
            ap.boot_us(), g.fix_type, round(g.lat * 1e7), round(g.lon * 1e7),
            round(g.amsl * 1000), round(g.hdop * 100), round(g.vdop * 100),
            int(g.ground_speed * 100), cog, g.satellites, round(g.alt_ellipsoid * 1000),
            round(g.h_acc * 1000), round(g.v_acc * 1000), 0, 0, 0,
        )  # fmt: skip

    def fields_gps_global_origin(self) -> Fields | None:
        ap = self.ap
        if not ap.origin_set:
            return None
        p = ap.plane
        return round(p.lat * 1e7), round(p.lon * 1e7), round(p.amsl * 1000), ap.boot_us()

    def fields_home_position(self) -> Fields | None:
        ap = self.ap
        if not ap.home_set:
            return None
        lat, lon, alt = ap.home_geo
        x, y, z = ap.home_ned()
        return (
            round(lat * 1e7), round(lon * 1e7), round(alt * 1000), x, y, z, ap.home_q(),
            0.0, 0.0, 0.0, ap.boot_us(),
        )  # fmt: skip

    def fields_vfr_hud(self) -> Fields:
        ap = self.ap
        b = ap.body
        hdg = int(math.degrees(b.psi) % 360.0)
        return ap.airspeed(), math.hypot(b.vx, b.vy), hdg, ap.throttle_pct(), ap.amsl(), b.vz

    def fields_extended_sys_state(self) -> Fields:
        return self.ap.vtol_state(), self.ap.landed_state

    def fields_distance_sensor(self) -> list[Fields] | None:
        ap = self.ap
        ms = ap.boot_ms()
        out = [
            (ms, r.min_cm, r.max_cm, r.current_cm, r.sensor_type, r.sensor_id, r.orientation,
             0, 0, 0, _ZERO_Q, 0)
            for r in ap.distance_readings()
        ]  # fmt: skip
        return out or None

    def fields_target_local(self) -> Fields | None:
        ap = self.ap
        if not ap.reports_position_target():
            return None
        g = ap.guid
        x, y, z = g.pos[1], g.pos[0], -g.pos[2]
        tm = 0 if g.kind == "pos" else (TM_X | TM_Y | TM_Z)
        if g.kind == "vel" and g.z_pos is not None:  # mixed: the height is a position
            z, tm = -g.z_pos, TM_X | TM_Y
        yaw = g.yaw if g.yaw_kind == "angle" else ap.body.psi
        vn, ve, vd = g.vel[1], g.vel[0], -g.vel[2]
        return ap.boot_ms(), 1, tm, x, y, z, vn, ve, vd, 0, 0, 0, yaw, g.yaw_rate

    def fields_target_global(self) -> Fields | None:
        ap = self.ap
        if not ap.armed or ap.guid.kind != "pos":
            return None
        g = ap.guid
        lat, lon = ap.geo.lat_lon(g.pos[0], g.pos[1])
        alt = ap.plane.amsl + g.pos[2]
        return (
            ap.boot_ms(), FRAME_GLOBAL_INT, 0xDF8, round(lat * 1e7), round(lon * 1e7), alt,
            0, 0, 0, 0, 0, 0, g.yaw, 0,
        )  # fmt: skip

    def fields_altitude(self) -> Fields:
        ap = self.ap
        amsl, agl = ap.amsl(), ap.body.agl()
        return ap.boot_us(), amsl, amsl, ap.body.est[2], ap.rel_alt(), agl, agl

    def fields_highres_imu(self) -> Fields:
        ap = self.ap
        return (
            ap.boot_us(), 0.0, 0.0, -9.81, 0.0, 0.0, ap.body.yaw_rate_now, 0.2, 0.0, 0.4,
            1013.0, 0.0, ap.amsl(), 25.0, 0x1FFF, 0,
        )  # fmt: skip

    def fields_estimator_status(self) -> Fields:
        flags = 0x1 | 0x2 | 0x4 | 0x8 | 0x10 | 0x20 if self.ap.ekf_ready() else 0x1
        return self.ap.boot_us(), flags, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0, 0.5, 0.5

    def fields_system_time(self) -> Fields:
        return int(time.time() * 1e6), self.ap.boot_ms()

    def fields_odometry(self) -> Fields | None:
        ap = self.ap
        ned = ap.local_ned()
        if ned is None:
            return None
        x, y, z, vn, ve, vd = ned
        b = ap.body
        fwd, right = turn(vn, ve, -b.psi)
        return (
            ap.boot_us(), 1, 12, x, y, z, ap.quaternion(), fwd, right, vd, 0.0, 0.0,
            b.yaw_rate_now, _NO_COVARIANCE, _NO_COVARIANCE, 0, 1, 100,
        )  # fmt: skip

    def fields_servo_output_raw(self) -> Fields | None:
        ap = self.ap
        if not ap.reports_servo_output():
            return None
        pwm = 1500 if ap.armed and not ap.body.on_ground else (1100 if ap.armed else 1000)
        extra = [ap.servos.get(i, 0) for i in range(5, 17)]
        return (ap.boot_us() & 0xFFFFFFFF, 0, pwm, pwm, pwm, pwm, *extra)

    def fields_autopilot_version(self) -> Fields:
        ap = self.ap
        fsw, msw, osw, fcv, uid, uid2 = ap.autopilot_version_fields()
        mcv = fcv if ap.version_custom_in_middleware else [0] * 8
        return ap.capabilities, fsw, msw, osw, ap.board_version, fcv, mcv, [0] * 8, 0, 0, uid, uid2
