"""Sans-I/O autopilot core of both personalities (docs/simulator.md, "Common rules")."""

from __future__ import annotations

import logging
import math
import random
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, NamedTuple, Protocol

from .config import VehicleOptions
from .estimator import IDEAL, EstimatorError, EstimatorModel
from .faults import CommandFaults, SensorFaults
from .geodesy import FastGeodetic, LocalTangentPlane, geoid_height
from .guidance import GuidanceMixin
from .guidance import Setpoint as Setpoint  # re-exported: the personalities take it from here
from .params import ParamStore, decode_value
from .physics import Body, Guidance, Limits, euler_quaternion, ray_circle, ray_segment, wrap_pi

log = logging.getLogger(__name__)

_ZERO_V = (0.0, 0.0, 0.0)

# MAV_RESULT
ACCEPTED = 0
TEMPORARILY_REJECTED = 1
DENIED = 2
UNSUPPORTED = 3
FAILED = 4

# MAV_STATE
STATE_UNINIT = 0
STATE_BOOT = 1
STATE_STANDBY = 3
STATE_ACTIVE = 4
STATE_CRITICAL = 5

# MAV_LANDED_STATE
LANDED_ON_GROUND = 1
LANDED_IN_AIR = 2
LANDED_TAKEOFF = 3
LANDED_LANDING = 4

# MAV_SEVERITY
SEV_CRITICAL = 2
SEV_WARNING = 4
SEV_INFO = 6

# POSITION_TARGET_TYPEMASK
TM_X, TM_Y, TM_Z = 1, 2, 4
TM_VX, TM_VY, TM_VZ = 8, 16, 32
TM_AX, TM_AY, TM_AZ = 64, 128, 256
TM_YAW = 1024
TM_YAW_RATE = 2048
TM_POSITION_ONLY = TM_VX | TM_VY | TM_VZ | TM_AX | TM_AY | TM_AZ | TM_YAW | TM_YAW_RATE

# MAV_FRAME
FRAME_GLOBAL = 0
FRAME_LOCAL_NED = 1
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAME_LOCAL_OFFSET_NED = 7
FRAME_BODY_NED = 8
FRAME_BODY_OFFSET_NED = 9
_BODY_FRAMES = (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
RELATIVE_ALT_FRAMES = (FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_RELATIVE_ALT)
FRAME_GLOBAL_TERRAIN_ALT = 10
FRAME_GLOBAL_TERRAIN_ALT_INT = 11

# MAV_CMD
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_CONDITION_YAW = 115
CMD_DO_SET_MODE = 176
CMD_DO_CHANGE_SPEED = 178
CMD_DO_SET_HOME = 179
CMD_DO_SET_SERVO = 183
CMD_DO_SET_ACTUATOR = 187
CMD_DO_REPOSITION = 192
CMD_DO_GRIPPER = 211
CMD_PREFLIGHT_REBOOT_SHUTDOWN = 246
CMD_COMPONENT_ARM_DISARM = 400
CMD_GET_HOME_POSITION = 410
CMD_GET_MESSAGE_INTERVAL = 510
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

MSG_AUTOPILOT_VERSION = 148
MSG_HOME_POSITION = 242
MSG_GPS_GLOBAL_ORIGIN = 49

# SYS_STATUS sensor bits
SENSORS_BASE = (
    0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x400 | 0x800 | 0x1000 | 0x2000 | 0x4000 | 0x8000 | 0x200000
)
SENSOR_GPS = 0x20
SENSOR_LASER = 0x100
SENSOR_PREARM = 0x10000000


@dataclass
class Command:
    command: int
    params: tuple[float, float, float, float, float, float, float]
    src_system: int
    src_component: int
    is_int: bool = False
    frame: int = 0
    confirmation: int = 0

    def lat_lon(self) -> tuple[float, float]:
        """Latitude, longitude (degrees) of params 5/6: degE7 integers in a COMMAND_INT."""
        if self.is_int:
            return self.params[4] * 1e-7, self.params[5] * 1e-7
        return self.params[4], self.params[5]


class Stream:
    __slots__ = ("interval", "next_due")

    def __init__(self, interval: float, next_due: float) -> None:
        self.interval = interval
        self.next_due = next_due


def turn(x: float, y: float, angle: float) -> tuple[float, float]:
    """(x, y) turned by ``angle`` (rad, x towards y): body (forward, right) to (north, east)."""
    c, s = math.cos(angle), math.sin(angle)
    return x * c - y * s, x * s + y * c


def ival(x: float, default: int = 0) -> int:
    """int() of a command parameter; NaN/inf (MAVSDK sends NaN for unused) -> default."""
    if not math.isfinite(x):
        return default
    return int(x)


class GpsReading(NamedTuple):
    """What the GNSS receiver reports (noise included); no position when ``fix_type < 2``."""

    fix_type: int
    lat: float = 0.0
    lon: float = 0.0
    amsl: float = 0.0
    alt_ellipsoid: float = 0.0
    ground_speed: float = 0.0
    course: float | None = None  # degrees from north; None below 0.2 m/s
    hdop: float = 1.21
    vdop: float = 2.0
    h_acc: float = 0.3  # m
    v_acc: float = 0.3
    satellites: int = 10


class RangeReading(NamedTuple):
    """One distance sensor's reading (MAVLink's DISTANCE_SENSOR units: cm)."""

    min_cm: int
    max_cm: int
    current_cm: int
    sensor_type: int
    sensor_id: int
    orientation: int


class Outbox(Protocol):
    """Where the core's answers go (:class:`.mavlink_out.MavlinkOut` on MAVLink)."""

    def knows(self, mid: int) -> bool: ...
    def send_now(self, mid: int) -> None: ...
    def run_streams(self) -> None: ...
    def ack(self, cmd: Command, result: int) -> None: ...
    def text(self, severity: int, text: str) -> None: ...
    def param_value(self, name: str, wire: float, ptype: int, count: int, index: int) -> None: ...
    def message_interval(self, mid: int, interval_us: int) -> None: ...


class Autopilot(GuidanceMixin, ABC):
    """The state, protocol and flight flow both firmwares share (docs/simulator.md)."""

    autopilot_type = 0
    firmware = "generic"
    capabilities = 0
    named_param_reply_index: int | None = None  # a read-by-name/set reply's (None: own)
    statustext_suffix = ""  # on the link only (not in :attr:`text_listeners`' copy)
    board_version = 0
    version_custom_in_middleware = False  # AUTOPILOT_VERSION: flight custom as middleware's
    default_land_detect_delay = 1.0
    estimator_model: EstimatorModel = IDEAL  # the estimator/GNSS imperfections (estimator.py)
    unknown_message_result = FAILED  # asked for a message the outbox does not know
    param_types_must_match = False  # a PARAM_SET of another type is ignored
    indoor_needs_origin = False  # without GPS the EKF needs SET_GPS_GLOBAL_ORIGIN
    default_rates: ClassVar[dict[int, float]] = {}  # Hz a SET_MESSAGE_INTERVAL of 0 restores
    gps_fix_type = 3
    refused = FAILED  # a refused arm or disarm's result
    disarm_land_param: str | None = None  # when not positive, no disarm after landing
    texts: ClassVar[dict[str, str]] = {}  # status texts: a disarm's (by why), "gps", "not_landed"

    def __init__(
        self,
        opts: VehicleOptions,
        params: ParamStore,
        now: float,
        out: Callable[[Autopilot], Outbox],
        rng: random.Random,
        sensor_faults: SensorFaults,
        command_faults: CommandFaults,
    ) -> None:
        self.opts = opts
        self.sysid = opts.sysid
        self.params = params
        self.text_listeners: list[Callable[[int, str], None]] = []
        """Called with every status text (severity, text) besides the outbox."""
        self.rng = rng
        self.sf = sensor_faults
        self.cf = command_faults
        self.boot_t = now
        self.now = now
        home = opts.home or (0.0, 0.0, 0.0)
        self.world = LocalTangentPlane(home[0], home[1], home[2])
        self.plane = self.world  # EKF origin plane
        self.geo = FastGeodetic(self.plane)
        self.world_geo = self.geo
        self.origin_set = False
        self.home_set = False
        self.home_local = (0.0, 0.0, 0.0)
        self.home_geo = (home[0], home[1], home[2])
        self.body = Body(spool_time=opts.spool_time)
        if opts.terrain is not None:
            self.body.terrain = opts.terrain
        self.body.z = self.body.ground_height()
        model = IDEAL if opts.ideal else (opts.estimator or self.estimator_model)
        self.est_err = EstimatorError(model, rng)
        self.est_err.mark_boot_ground()
        self._sync_estimate()
        self.guid = Guidance(kind="idle")
        self.armed = False
        self.arm_t = 0.0
        self.mode = 0
        self.landed_state = LANDED_ON_GROUND
        self.touchdown_t: float | None = now
        self.landed_detected = True
        """The land detector's verdict (set the land-detect delay after touchdown)."""
        self.landed_t = now
        self.disarm_at: float | None = None
        self.failsafe = False
        self.failsafe_action = ""
        self.rtl_phase = ""
        self.rtl_alt = 0.0
        self.rtl_t = 0.0
        self.setpoint: Setpoint | None = None
        self.last_setpoint_t = -1e9
        self.speed_override: float | None = None
        self.climb_override: float | None = None
        self.descent_override: float | None = None
        self.servos: dict[int, int] = {}
        self.actuators: dict[int, float] = {}
        self.grippers: dict[int, int] = {}
        self.vision_t = -1e9
        self.vision_pos: tuple[float, float, float] | None = None
        self.battery = 100.0
        self.streams: dict[int, Stream] = {}
        """The telemetry streams: message id -> interval and next send (the outbox sends)."""
        self.out = out(self)
        self._param_queue: list[int] = []
        self._param_hash_pending = False
        self.hold_pos: tuple[float, float, float] | None = None
        self.hold_yaw: float | None = None
        self.cmd_yaw: tuple[float, float] | None = None  # (target, rate) from CONDITION_YAW
        self.gps_fs_since: float | None = None

    # ------------------------------------------------------------------ time
    def boot_ms(self) -> int:
        return int((self.now - self.boot_t) * 1000.0) & 0xFFFFFFFF

    def boot_us(self) -> int:
        return int((self.now - self.boot_t) * 1e6)

    def uptime(self) -> float:
        return self.now - self.boot_t

    # ------------------------------------------------------------- readiness
    @property
    def indoor(self) -> bool:
        return not self.opts.gps

    def vision_ok(self) -> bool:
        return self.now - self.vision_t < 1.0

    def gps_ok(self) -> bool:
        return (
            self.opts.gps and not self.sf.gps_lost and self.uptime() >= min(self.opts.ekf_time, 1.0)
        )

    def ekf_ready(self) -> bool:
        """The EKF has a position estimate (local position flows, arming allowed)."""
        if self.uptime() < self.opts.ekf_time:
            return False
        if self.indoor:
            return self.vision_ok() and (self.origin_set or not self.indoor_needs_origin)
        return not self.sf.gps_lost or self.vision_ok()

    def gps_lost_for(self) -> float | None:
        """Seconds the GPS has been lost with no vision to replace it; None while it is fine."""
        if not (self.opts.gps and self.sf.gps_lost and not self.vision_ok()):
            self.gps_fs_since = None
            return None
        if self.gps_fs_since is None:
            self.gps_fs_since = self.now
        return self.now - self.gps_fs_since

    def touchdown_settled(self) -> bool:
        """On the ground for the land-detector delay since the last touchdown."""
        delay = self.opts.land_detect_delay
        if delay is None:
            delay = self.default_land_detect_delay
        return (
            self.body.on_ground
            and self.touchdown_t is not None
            and self.now - self.touchdown_t >= delay
        )

    # ------------------------------------------------------------ state view
    def est_ned(self) -> tuple[float, float, float]:
        e, n, u = self.body.est
        return n, e, -u

    def rel_alt(self) -> float:
        return self.body.est[2] - self.home_local[2]

    def amsl(self) -> float:
        return self.plane.amsl + self.body.est[2]

    def lat_lon(self) -> tuple[float, float]:
        e, n, _ = self.body.est
        return self.geo.lat_lon(e, n)

    # ---------------------------------------------------------------- output
    def statustext(self, severity: int, text: str) -> None:
        for listener in self.text_listeners:
            listener(severity, text)
        self.out.text(severity, text + self.statustext_suffix)

    def send_message_now(self, mid: int) -> None:
        self.out.send_now(mid)

    # -------------------------------------------------------------- commands
    def execute(
        self, cmd: Command, answer: Callable[[Command, int], None] | None = None
    ) -> int | None:
        """Run one command: its MAV_RESULT (None: no answer), answered through ``answer``
        (default: the outbox's ACK) before what follows it (:meth:`after_command`)."""
        refused = self.cf.take_refusal(cmd.command)
        if refused is not None:
            result: int | None = refused
        else:
            try:
                result = self.command(cmd)
            except Exception:  # a malformed command must still be answered
                log.exception("command %d failed", cmd.command)
                result = FAILED
        if result is not None:
            (answer or self.out.ack)(cmd, result)
        if refused is None:
            self.after_command(cmd, result)
        return result

    def after_command(self, cmd: Command, result: int | None) -> None:
        """Messages that follow the ACK (AUTOPILOT_VERSION, MESSAGE_INTERVAL...)."""
        if result != ACCEPTED:
            return
        if cmd.command == CMD_REQUEST_MESSAGE:
            self.send_message_now(ival(cmd.params[0]))
        elif cmd.command == CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send_message_now(MSG_AUTOPILOT_VERSION)
        elif cmd.command == CMD_GET_HOME_POSITION:
            self.send_message_now(MSG_HOME_POSITION)
        elif cmd.command == CMD_GET_MESSAGE_INTERVAL:
            mid = ival(cmd.params[0])
            s = self.streams.get(mid)
            # MESSAGE_INTERVAL: -1 = not being sent (MAVLink), else the period in µs
            us = round(s.interval * 1e6) if s is not None and s.interval > 0 else -1
            self.out.message_interval(mid, us)
        elif cmd.command == CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            self.reboot_requested = True

    reboot_requested = False

    def command(self, cmd: Command) -> int | None:
        """Run a command (the personality's hooks for the firmware's own)."""
        c = cmd.command
        p = cmd.params
        if c == CMD_COMPONENT_ARM_DISARM:
            return self.arm_disarm(p[0] > 0.5, ival(p[1]) == 21196)
        if c == CMD_DO_SET_MODE:
            return self.request_mode(ival(p[1]), ival(p[2])) if ival(p[0]) & 1 else UNSUPPORTED
        if c == CMD_NAV_TAKEOFF:
            return self.cmd_takeoff(p[6])
        if c == CMD_NAV_LAND:
            return self.cmd_land()
        if c == CMD_NAV_RETURN_TO_LAUNCH:
            return self.cmd_rtl()
        if c == CMD_DO_REPOSITION:
            return self.cmd_reposition(cmd)
        if c == CMD_CONDITION_YAW:
            return self.condition_yaw(p[0], p[1], p[2], p[3])
        if c == CMD_SET_MESSAGE_INTERVAL:
            return self.set_message_interval(ival(p[0]), p[1])
        if c == CMD_GET_MESSAGE_INTERVAL:
            return ACCEPTED if self.out.knows(ival(p[0])) else self.unknown_message_result
        if c == CMD_REQUEST_MESSAGE:
            mid = ival(p[0])
            if mid == MSG_HOME_POSITION and not self.home_set:
                return FAILED
            return ACCEPTED if self.out.knows(mid) else self.unknown_message_result
        if c == CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return ACCEPTED
        if c == CMD_GET_HOME_POSITION:
            return ACCEPTED if self.home_set else FAILED
        if c == CMD_DO_SET_SERVO:
            self.servos[ival(p[0])] = ival(p[1])
            return ACCEPTED
        if c == CMD_DO_GRIPPER:
            self.grippers[ival(p[0])] = ival(p[1])
            return ACCEPTED
        if c == CMD_DO_SET_ACTUATOR:
            base = ival(p[6]) * 6 if not cmd.is_int and math.isfinite(p[6]) else 0
            for k in range(6):
                v = p[k]
                if math.isfinite(v):
                    self.actuators[base + k + 1] = float(v)
            return ACCEPTED
        if c == CMD_DO_SET_HOME:
            return self.do_set_home(cmd)
        if c == CMD_DO_CHANGE_SPEED:
            return self.do_change_speed(p[0], p[1])
        if c == CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if ival(p[0]) in (1, 3):
                return DENIED if self.armed else ACCEPTED
            return UNSUPPORTED if ival(p[0]) not in (0,) else ACCEPTED
        return UNSUPPORTED

    def set_message_interval(self, mid: int, interval_us: float) -> int:
        if not self.out.knows(mid):
            return self.unknown_message_result
        if interval_us < 0:
            self.streams.pop(mid, None)
            self.streams[mid] = Stream(0.0, math.inf)
            return ACCEPTED
        if interval_us == 0:
            default = self.default_rates.get(mid)
            if default:
                self.streams[mid] = Stream(1.0 / default, self.now)
            else:
                self.streams.pop(mid, None)
            return ACCEPTED
        interval = max(interval_us * 1e-6, 0.001)
        old = self.streams.get(mid)
        nxt = self.now if old is None or not math.isfinite(old.next_due) else old.next_due
        self.streams[mid] = Stream(interval, min(nxt, self.now + interval))
        return ACCEPTED

    def do_set_home(self, cmd: Command) -> int:
        p = cmd.params
        if ival(p[0]) == 1:
            self.set_home_here()
        else:
            lat, lon = cmd.lat_lon()
            alt = p[6]
            if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
                return FAILED
            e, n, u = self.plane.from_geodetic_amsl(lat, lon, alt)
            self.home_local = (e, n, u)
            self.home_geo = (lat, lon, alt)
            self.home_set = True
        self.send_message_now(MSG_HOME_POSITION)
        return ACCEPTED

    def do_change_speed(self, speed_type: float, speed: float) -> int:
        st = int(speed_type)
        if speed == -2:
            val: float | None = None
        elif speed < 0 or not math.isfinite(speed):
            return ACCEPTED
        else:
            val = speed
        if st in (0, 1):
            self.speed_override = val
        elif st == 2:
            self.climb_override = val
        elif st == 3:
            self.descent_override = val
        return ACCEPTED

    def set_home_here(self) -> None:
        e, n, u = self.body.est
        self.home_local = (e, n, u)
        lat, lon = self.geo.lat_lon(e, n)
        self.home_geo = (lat, lon, self.plane.amsl + u)
        self.home_set = True

    def ensure_home(self) -> None:
        """Home here (HOME_POSITION sent at once) unless it is set."""
        if not self.home_set:
            self.set_home_here()
            self.send_message_now(MSG_HOME_POSITION)

    @abstractmethod
    def request_mode(self, main: int, sub: int) -> int:
        """DO_SET_MODE's custom mode (params 2 and 3)."""

    @abstractmethod
    def cmd_takeoff(self, alt: float) -> int:
        """NAV_TAKEOFF to ``alt`` (param 7)."""

    def cmd_land(self) -> int:
        """NAV_LAND: the land mode (with the firmware's "landing" text, if any)."""
        if "landing" in self.texts:
            self.statustext(SEV_INFO, self.texts["landing"])
        self.land_now()
        return ACCEPTED

    @abstractmethod
    def cmd_rtl(self) -> int:
        """NAV_RETURN_TO_LAUNCH."""

    @abstractmethod
    def cmd_reposition(self, cmd: Command) -> int:
        """DO_REPOSITION."""

    def condition_yaw(self, angle: float, rate: float, direction: float, relative: float) -> int:
        return UNSUPPORTED

    # ---------------------------------------------------------------- flight
    def arm_disarm(self, arm: bool, force: bool) -> int:
        """COMPONENT_ARM_DISARM (``force``: param 2 is 21196)."""
        if arm == self.armed:
            return ACCEPTED
        refusal = None if force else (self.arm_refusal() if arm else self.disarm_refusal())
        if refusal is not None:
            if refusal:
                self.statustext(SEV_CRITICAL, refusal)
            return self.refused
        if not arm:
            self.disarm("gcs")
            return ACCEPTED
        self.armed = True
        self.arm_t = self.now
        self.set_home_here()
        self.on_armed()
        return ACCEPTED

    @abstractmethod
    def arm_refusal(self) -> str | None:
        """Why arming is refused now (the status text), None when it is not."""

    def disarm_refusal(self) -> str | None:
        return self.texts.get("not_landed", "") if self.flying() else None

    @abstractmethod
    def on_armed(self) -> None:
        """After arming (home already set here)."""

    def disarm(self, why: str) -> None:
        """Stop the motors; ``why`` ("gcs", "land", "idle") picks the status text."""
        if not self.armed:
            return
        self.armed = False
        self.disarm_at = None
        self.body.lift_blocked = False
        self.statustext(SEV_INFO, self.texts[why])
        self.on_disarmed()

    @abstractmethod
    def on_disarmed(self) -> None:
        """After a disarm."""

    def flying(self) -> bool:
        """In flight as the firmware sees it (no disarm without force, GPS failsafe lands)."""
        return not self.body.on_ground

    @abstractmethod
    def land_now(self) -> None:
        """Switch to the firmware's land mode."""

    @abstractmethod
    def land_rate(self, lim: Limits) -> float:
        """The landing descent speed now (m/s)."""

    def run_land(self, lim: Limits, over_home: bool = False) -> None:
        """Descend (over home: RTL's last leg) at :meth:`land_rate` until landed."""
        if not self.flying():
            self.idle()
            return
        if over_home and self.hold_pos is None:
            self.hold_pos = (self.home_local[0], self.home_local[1], self.body.est[2])
        self.descend_in_place(self.land_rate(lim), lim)

    def check_gps_failsafe(self) -> None:
        """The GPS lost for over a second (no vision to replace it) in flight: land."""
        lost_for = self.gps_lost_for() or 0.0
        if lost_for > 1.0 and not self.failsafe and self.flying():
            self.statustext(SEV_CRITICAL, self.texts["gps"])
            self.land_now()
            self.failsafe = True
            self.failsafe_action = "land"

    # ------------------------------------------------------------- setpoints
    def local_target(
        self,
        frame: int,
        tm: int,
        xyz: tuple[float, float, float],
        vxyz: tuple[float, float, float],
        yaw_in: float,
        yaw_rate_in: float,
    ) -> None:
        """A SET_POSITION_TARGET_LOCAL_NED (NED/FRD values in ``frame``, ``tm`` its mask)."""
        psi = self.body.psi
        pos: tuple[float, float, float] | None = None
        vel: tuple[float, float, float] | None = None
        z_pos: float | None = None
        mixed = (
            self.accepts_mixed_z_position
            and tm & TM_X
            and tm & TM_Y
            and not tm & (TM_Z | TM_VX | TM_VY)
        )
        if mixed or not tm & (TM_X | TM_Y | TM_Z):
            x, y, z = (0.0, 0.0, xyz[2]) if mixed else xyz
            if frame == FRAME_LOCAL_NED:
                pos = (y, x, -z)
            elif frame == FRAME_LOCAL_OFFSET_NED or frame in _BODY_FRAMES:
                ex, ey, ez = self.body.est
                n, e = turn(x, y, psi) if frame in _BODY_FRAMES else (x, y)
                pos = (ex + e, ey + n, ez - z)
            else:
                return
            if mixed:
                z_pos, pos = pos[2], None
        if mixed or not tm & (TM_VX | TM_VY | TM_VZ):
            vx, vy, vz = vxyz[0], vxyz[1], (0.0 if tm & TM_VZ else vxyz[2])
            if frame in _BODY_FRAMES:
                n, e = turn(vx, vy, psi)
                vel = (e, n, -vz)
            elif frame in (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED):
                vel = (vy, vx, -vz)
            else:
                return
        yaw = None if tm & TM_YAW else float(yaw_in)
        if yaw is not None and frame == FRAME_BODY_OFFSET_NED:
            yaw = wrap_pi(psi + yaw)
        yaw_rate = None if tm & TM_YAW_RATE else float(yaw_rate_in)
        sp = Setpoint(pos, vel, yaw, yaw_rate, frame, tm, self.now, z_pos=z_pos)
        self._accept_setpoint(sp)

    accepts_mixed_z_position = False  # a height position with north/east velocities (PX4)

    def global_to_local(self, frame: int, lat: float, lon: float, alt: float) -> tuple[float, ...]:
        e, n = self.plane.horizontal_from_geodetic(lat, lon)
        if frame in (FRAME_GLOBAL_INT, FRAME_GLOBAL):
            _, _, u = self.plane.from_geodetic_amsl(lat, lon, alt)
        elif frame in RELATIVE_ALT_FRAMES:
            u = self.home_local[2] + alt
        elif frame in (FRAME_GLOBAL_TERRAIN_ALT_INT, FRAME_GLOBAL_TERRAIN_ALT):
            u = self.body.terrain(e - self.body.ox, n - self.body.oy) + self.body.oz + alt
        else:
            raise ValueError(frame)
        return e, n, u

    def global_target(
        self,
        frame: int,
        tm: int,
        lat_lon_alt: tuple[float, float, float],
        vxyz: tuple[float, float, float],
        yaw_in: float,
        yaw_rate_in: float,
    ) -> None:
        """A SET_POSITION_TARGET_GLOBAL_INT (degrees, the altitude as ``frame`` says)."""
        pos: tuple[float, float, float] | None = None
        vel: tuple[float, float, float] | None = None
        gt = None
        if not tm & (TM_X | TM_Y | TM_Z):
            lat, lon, alt = lat_lon_alt
            try:
                e, n, u = self.global_to_local(frame, lat, lon, alt)
            except ValueError:
                return
            pos = (e, n, u)
            gt = (lat, lon, alt)
        if not tm & (TM_VX | TM_VY | TM_VZ):
            vel = (vxyz[1], vxyz[0], -vxyz[2])
        yaw = None if tm & TM_YAW else float(yaw_in)
        yaw_rate = None if tm & TM_YAW_RATE else float(yaw_rate_in)
        sp = Setpoint(pos, vel, yaw, yaw_rate, frame, tm, self.now, gt)
        self._accept_setpoint(sp)

    def _accept_setpoint(self, sp: Setpoint) -> None:
        self.last_setpoint_t = self.now
        if sp.pos is None and sp.vel is None and sp.yaw is None and sp.yaw_rate is None:
            return  # acceleration/force-only targets are not modelled (keep-alive only)
        self.on_setpoint(sp)

    def on_setpoint(self, sp: Setpoint) -> None:
        self.setpoint = sp

    def attitude_target(self) -> None:
        """An attitude target: not flown, but it keeps the setpoint stream alive."""
        self.last_setpoint_t = self.now

    def setpoint_keepalive(self) -> None:
        """The client's control stream is alive (PX4's offboard_control_mode over DDS)."""
        self.last_setpoint_t = self.now

    def on_set_mode_message(self, custom_mode: int) -> int | None:
        """A SET_MODE message (not the command): the result to answer with (None: none)."""
        return None

    def on_request_data_stream(self, stream_id: int, rate: int, start: int) -> None:
        pass

    def on_set_origin(self, lat: float, lon: float, alt: float) -> None:
        if self.origin_set and not self.indoor:
            return
        self.plane = LocalTangentPlane(lat, lon, alt)
        self.geo = FastGeodetic(self.plane)
        self.origin_set = True
        self.send_message_now(MSG_GPS_GLOBAL_ORIGIN)
        self.ensure_home()

    def vision(self, x: float, y: float, z: float) -> None:
        """An external position estimate (NED metres in the EKF's frame)."""
        if not all(math.isfinite(v) for v in (x, y, z)):
            return
        self.vision_t = self.now
        self.vision_pos = (y, x, -z)

    # ------------------------------------------------------------ parameters
    def p(self, name: str, default: float = 0.0) -> float:
        """A parameter's value (``default`` when the firmware has no such parameter)."""
        return self.params.get(name, default)

    def send_param(self, idx: int, reply_index: int | None = None) -> None:
        p = self.params.by_index(idx)
        assert p is not None
        wire = self.params.wire_value(p)
        index = idx if reply_index is None else reply_index
        self.out.param_value(p.name, wire, p.ptype, len(self.params), index)

    def _send_named_param(self, name: str) -> None:
        """The value answering a read-by-name or a set."""
        self.send_param(self.params.index_of(name), self.named_param_reply_index)

    def request_param_list(self) -> None:
        """Send every parameter (a few per tick), then :meth:`after_param_list`."""
        self._param_queue = list(range(len(self.params)))
        self._param_hash_pending = True

    def read_param(self, index: int, name: str) -> None:
        """A read by index (``index >= 0``) or by name; an unknown one gets no answer."""
        if index >= 0:
            if self.params.by_index(index) is not None:
                self.send_param(index)
            return
        if name in self.params:
            self._send_named_param(name)

    def write_param(self, name: str, wire: float, sent_type: int) -> None:
        """A set (the value as the link carries it); answered with the value now held."""
        p = self.params.by_name(name)
        if p is None or (self.param_types_must_match and p.ptype != sent_type):
            return
        self.set_param(name, decode_value(p.ptype, wire, self.params.encoding))
        self._send_named_param(name)

    def set_param(self, name: str, value: float | int) -> None:
        self.params.set(name, value)
        self.on_param_changed(name)

    def on_param_changed(self, name: str) -> None:
        pass

    def _pump_params(self, per_tick: int) -> None:
        if not self._param_queue:
            if self._param_hash_pending:
                self._param_hash_pending = False
                self.after_param_list()
            return
        batch = self._param_queue[:per_tick]
        del self._param_queue[:per_tick]
        for idx in batch:
            self.send_param(idx)

    def after_param_list(self) -> None:
        pass

    # -------------------------------------------------------------- per tick
    def limits(self) -> Limits:
        """The controller limits (cached until a parameter, override or limits_key changes)."""
        key = (
            self.params.version,
            self.speed_override,
            self.climb_override,
            self.descent_override,
            self.limits_key(),
        )
        cached = self._limits_cache
        if cached is not None and cached[0] == key:
            return cached[1]
        lim = self.compute_limits()
        self._limits_cache = (key, lim)
        return lim

    _limits_cache: tuple[tuple[object, ...], Limits] | None = None

    def compute_limits(self) -> Limits:
        return Limits()

    def limits_key(self) -> object:
        """Whatever else (besides parameters and overrides) the limits depend on."""
        return None

    @abstractmethod
    def update_mode(self, dt: float) -> None:
        """The personality's mode logic for one tick (guidance targets, failsafes)."""

    def on_liftoff(self) -> None:
        pass

    def tick(self, now: float, dt: float) -> None:
        self.now = now
        self.tick_dt = dt
        self.ticks += 1
        self.update_mode(dt)
        b = self.body
        was_ground = b.on_ground
        touched = b.step(dt, self.guid, self.armed)
        if touched:
            self.touchdown_t = now
        if was_ground and not b.on_ground:
            self.touchdown_t = None
            self.landed_detected = False
            self.disarm_at = None  # the auto-disarm after landing is off once flying again
            self.on_liftoff()
        self.update_estimate(dt)
        self.post_physics(dt)
        if self.armed:
            self.battery = max(0.0, self.battery - dt * (0.08 if b.on_ground else 0.15))
        self._pump_params(self.params_per_tick)
        self.out.run_streams()

    params_per_tick = 40
    tick_dt = 0.02
    ticks = 0  # ticks run: the physics clock (``now`` jumps when a stalled loop catches up)

    def post_physics(self, dt: float) -> None:
        """The land detector, the landed state and the auto-disarms."""
        if not self.landed_detected and self.touchdown_settled():
            self.landed_detected = True
            self.landed_t = self.now
            delay = self.on_landed()
            if self.armed and delay is not None:
                self.disarm_at = self.now + delay
        if self.landed_detected:
            self.landed_state = LANDED_ON_GROUND
        else:
            self.update_air_state()
        if not self.armed:
            return
        if self.disarm_at is not None and self.now >= self.disarm_at:
            self.disarm_at = None
            if self.disarm_land_param is None or self.p(self.disarm_land_param, 2.0) > 0:
                self.disarm("land")
        elif self.landed_detected and self.idle_disarm_due():
            self.disarm("idle")

    @abstractmethod
    def on_landed(self) -> float | None:
        """The land detector has just fired: the delay of the disarm it starts, if any."""

    def update_air_state(self) -> None:
        """The landed state while the land detector says airborne."""
        if not self.body.on_ground and self.landed_state == LANDED_ON_GROUND:
            self.landed_state = LANDED_IN_AIR

    @abstractmethod
    def idle_disarm_due(self) -> bool:
        """Armed and landed long enough without taking off: disarm."""

    def _sync_estimate(self) -> None:
        b = self.body
        ee = self.est_err
        b.nx, b.ny, b.nz = ee.offset
        b.vbias = ee.vel_offset

    def open_loop_velocity(self) -> tuple[float, float, float]:
        """The local-frame velocity (ENU) flown without a position target (``vel_sp_overread``)."""
        g = self.guid
        sp = self.setpoint
        if g.kind != "vel" or (sp is not None and sp.frame in _BODY_FRAMES):
            return _ZERO_V
        ve, vn, vu = g.vel
        if g.z_rate is not None or g.z_pos is not None:
            vu = 0.0
        return ve, vn, vu

    def update_estimate(self, dt: float) -> None:
        b = self.body
        self.est_err.step(dt, b.on_ground, self.open_loop_velocity())
        self._sync_estimate()
        dx, dy, dz = self.sf.ekf_drift
        if self.sf.gps_lost and not self.vision_ok():
            # dead reckoning: the estimate wanders
            dx += self.rng.gauss(0.0, 0.3)
            dy += self.rng.gauss(0.0, 0.3)
        if dx or dy or dz:
            b.ox += dx * dt
            b.oy += dy * dt
            b.oz += dz * dt
        if self.vision_pos is not None and self.vision_ok() and (self.indoor or self.sf.gps_lost):
            vx, vy, vz = self.vision_pos
            a = min(1.0, dt / 0.3)
            b.ox += ((vx - b.x - b.nx) - b.ox) * a
            b.oy += ((vy - b.y - b.ny) - b.oy) * a
            b.oz += ((vz - b.z - b.nz) - b.oz) * a

    # ------------------------------------------------------ telemetry state
    # What the outbox reports, computed here; personalities override what differs.
    def base_mode(self) -> int:
        return 1

    def system_status(self) -> int:
        return STATE_STANDBY

    def heartbeat_modes(self) -> tuple[int, int]:
        """(base mode flags, custom mode) as the heartbeat reports them."""
        return self.base_mode(), self.mode

    def sensors(self) -> tuple[int, int, int]:
        present = SENSORS_BASE | SENSOR_PREARM
        if self.opts.rangefinder and self.rangefinder_enabled():
            present |= SENSOR_LASER
        health = present
        if not self.gps_ok():
            health &= ~SENSOR_GPS
        if not self.ekf_ready():
            health &= ~(0x4000 | SENSOR_PREARM)
        return present, present, health

    def battery_mv(self) -> int:
        return 12600

    def current_ca(self) -> int:
        return 1500 if self.armed else 0

    def quaternion(self) -> tuple[float, float, float, float]:
        b = self.body
        return euler_quaternion(b.roll, b.pitch, b.psi)

    def local_position_valid(self) -> bool:
        return self.ekf_ready()

    def local_ned(self) -> tuple[float, float, float, float, float, float] | None:
        """The estimate's (north, east, down) position and velocity; None while invalid."""
        if not self.local_position_valid():
            return None
        x, y, z = self.est_ned()
        ve, vn, vu = self.body.est_vel
        return x, y, z, vn, ve, -vu

    def global_position_valid(self) -> bool:
        return self.opts.gps or self.origin_set

    def gps_alt_ellipsoid(self, lat: float, lon: float, amsl: float) -> float:
        if self.opts.gps_alt_ellipsoid_is_amsl:
            return amsl
        return amsl + geoid_height(lat, lon)

    def gps_reading(self) -> GpsReading | None:
        """The receiver's fix now, noise drawn (each call draws); None without a GPS or
        while it is lost."""
        b = self.body
        if not self.opts.gps or self.sf.gps_lost:
            return None
        de, dn, du = self.est_err.gps_noise()
        e, n = b.x + de, b.y + dn
        if self.sf.gps_noise > 0:
            e += self.rng.gauss(0.0, self.sf.gps_noise)
            n += self.rng.gauss(0.0, self.sf.gps_noise)
        lat, lon = self.world_geo.lat_lon(e, n)
        amsl = self.world.amsl + b.z + du
        vel = math.hypot(b.vx, b.vy)
        course = math.degrees(math.atan2(b.vx, b.vy)) % 360.0 if vel > 0.2 else None
        ellipsoid = self.gps_alt_ellipsoid(lat, lon, amsl)
        return GpsReading(self.gps_fix_type, lat, lon, amsl, ellipsoid, vel, course)

    def home_q(self) -> list[float]:
        return [math.nan] * 4

    def home_ned(self) -> tuple[float, float, float]:
        hx, hy, hz = self.home_local
        return hy, hx, -hz

    def throttle_pct(self) -> int:
        if not self.armed:
            return 0
        return 0 if self.body.on_ground else 50

    def airspeed(self) -> float:
        b = self.body
        return math.hypot(b.vx - b.wind[0], b.vy - b.wind[1])

    def vtol_state(self) -> int:
        return 0

    def rangefinder_enabled(self) -> bool:
        return self.opts.rangefinder

    def rangefinder_limits_cm(self) -> tuple[int, int, int]:
        """(min_cm, max_cm, type)."""
        return 0, 10000, 0

    def distance_readings(self) -> list[RangeReading]:
        """The rangefinder's (facing down, tilt-corrected, spikes drawn) and each proximity
        sensor's reading now (beyond ``max`` reads ``max + 1`` cm)."""
        out: list[RangeReading] = []
        if self.opts.rangefinder and self.rangefinder_enabled():
            mn, mx, typ = self.rangefinder_limits_cm()
            b = self.body
            d = b.agl()
            cosang = math.cos(b.roll) * math.cos(b.pitch)
            if cosang > 0.3:
                d = d / cosang
            if self.sf.spike_probability > 0 and self.rng.random() < self.sf.spike_probability:
                lo, hi = self.sf.spike_amplitude
                d += self.rng.choice((-1.0, 1.0)) * self.rng.uniform(lo, hi)
            cm = round(d * 100)
            cm = 0 if cm < mn else min(cm, mx + 1)
            out.append(RangeReading(mn, mx, cm, typ, 0, 25))
        for ps in self.opts.proximity:
            rng = self.proximity_range(ps.orientation, ps.max_range)
            mn, mx = int(ps.min_range * 100), int(ps.max_range * 100)
            cm = mx + 1 if rng is None else max(mn, round(rng * 100))
            out.append(RangeReading(mn, mx, cm, ps.sensor_type, ps.sensor_id, ps.orientation))
        return out

    def proximity_range(self, orientation: int, max_range: float) -> float | None:
        b = self.body
        if orientation > 7:  # only the eight horizontal directions see obstacles
            return None
        ang = b.psi + orientation * math.pi / 4.0  # NED heading of the beam
        dx, dy = math.sin(ang), math.cos(ang)  # east, north
        best: float | None = None
        for ob in self.opts.obstacles:
            if ob.x2 is not None and ob.y2 is not None:
                t = ray_segment(b.x, b.y, dx, dy, ob.x, ob.y, ob.x2, ob.y2)
            else:
                t = ray_circle(b.x, b.y, dx, dy, ob.x, ob.y, ob.radius)
            if t is not None and t <= max_range and (best is None or t < best):
                best = t
        return best

    def reports_position_target(self) -> bool:
        """The controller's target is reported (POSITION_TARGET_LOCAL_NED)."""
        return self.armed and self.guid.kind != "idle"

    def reports_servo_output(self) -> bool:
        return True

    def autopilot_version_fields(self) -> tuple[int, int, int, list[int], int, list[int]]:
        """(flight_sw, middleware_sw, os_sw, flight_custom, uid, uid2)."""
        return 0, 0, 0, [0] * 8, 0, [0] * 18
