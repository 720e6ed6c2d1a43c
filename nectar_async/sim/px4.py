"""PX4 1.16 SIH personality, onboard/API link (docs/simulator.md, "PX4 rules")."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import ClassVar

from . import autopilot as core
from .estimator import PX4_SIH
from .params import Encoding, ParamStore, encode_value, load_table
from .physics import Limits

# (main, sub) -> name
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = (
    1, 2, 3, 4, 5, 6, 7,
)  # fmt: skip
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6
MODES: dict[tuple[int, int], str] = {
    (MAIN_MANUAL, 0): "MANUAL",
    (MAIN_ALTCTL, 0): "ALTCTL",
    (MAIN_POSCTL, 0): "POSCTL",
    (MAIN_AUTO, SUB_READY): "AUTO.READY",
    (MAIN_AUTO, SUB_TAKEOFF): "AUTO.TAKEOFF",
    (MAIN_AUTO, SUB_LOITER): "AUTO.LOITER",
    (MAIN_AUTO, SUB_MISSION): "AUTO.MISSION",
    (MAIN_AUTO, SUB_RTL): "AUTO.RTL",
    (MAIN_AUTO, SUB_LAND): "AUTO.LAND",
    (MAIN_AUTO, 8): "AUTO.FOLLOW_TARGET",
    (MAIN_AUTO, 9): "AUTO.PRECLAND",
    (MAIN_ACRO, 0): "ACRO",
    (MAIN_OFFBOARD, 0): "OFFBOARD",
    (MAIN_STABILIZED, 0): "STABILIZED",
}
MODE_BY_NAME = {v: k for k, v in MODES.items()}
MANUAL_MODES = {MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_ACRO, MAIN_STABILIZED}
MANUAL_TEXT = {
    MAIN_MANUAL: "Manual",
    MAIN_ALTCTL: "Altitude",
    MAIN_POSCTL: "Position",
    MAIN_ACRO: "Acro",
    MAIN_STABILIZED: "Stabilized",
}

ARM_DENIED = "Arming denied: Resolve system health failures first"
OFFBOARD_LOSS_ACTIONS = {3: ("rtl", SUB_RTL), 4: ("land", SUB_LAND)}  # COM_OBL_RC_ACT; else hold

# Default rates (Hz) of the onboard/API link, as configured in PX4 (measured ~2 % lower)
DEFAULT_RATES: dict[int, float] = {
    0: 1.0,  # HEARTBEAT
    30: 100.0,  # ATTITUDE
    31: 50.0,  # ATTITUDE_QUATERNION
    105: 50.0,  # HIGHRES_IMU
    33: 50.0,  # GLOBAL_POSITION_INT
    32: 30.0,  # LOCAL_POSITION_NED
    331: 30.0,  # ODOMETRY
    141: 10.0,  # ALTITUDE
    132: 10.0,  # DISTANCE_SENSOR
    74: 10.0,  # VFR_HUD
    24: 8.0,  # GPS_RAW_INT (GPS-driven)
    1: 5.0,  # SYS_STATUS
    245: 5.0,  # EXTENDED_SYS_STATE
    230: 1.0,  # ESTIMATOR_STATUS
    2: 1.0,  # SYSTEM_TIME
    147: 0.5,  # BATTERY_STATUS
    242: 0.5,  # HOME_POSITION
    85: 10.0,  # POSITION_TARGET_LOCAL_NED (only while controllers run)
    87: 10.0,  # POSITION_TARGET_GLOBAL_INT (idem)
    36: 10.0,  # SERVO_OUTPUT_RAW (idem)
}


def make_params(sysid: int) -> ParamStore:
    store = ParamStore(load_table("px4_sih"), Encoding.BYTEWISE)
    store.set("MAV_SYS_ID", sysid)
    return store


def _height_of(sp: core.Setpoint) -> float:
    """The height a setpoint asks for (a position's or a mixed mask's), -inf if none."""
    if sp.pos is not None:
        return sp.pos[2]
    return sp.z_pos if sp.z_pos is not None else -math.inf


def encode_mode(main: int, sub: int) -> int:
    return (main << 16) | (sub << 24)


class Px4(core.Autopilot):
    autopilot_type = 12  # MAV_AUTOPILOT_PX4
    firmware = "px4"
    estimator_model = PX4_SIH
    capabilities = 0xE8FF
    named_param_reply_index = None  # the parameter's own index (ArduPilot: 65535)
    statustext_suffix = "\t"  # PX4's MAVLink log ends each text with a tab
    board_version = 1
    version_custom_in_middleware = True
    default_land_detect_delay = 1.0
    params_per_tick = 20  # ~1000 PARAM_VALUE/s (911 in 0.9 s measured)
    accepts_mixed_z_position = True
    unknown_message_result = core.DENIED
    param_types_must_match = True
    default_rates = DEFAULT_RATES
    refused = core.TEMPORARILY_REJECTED
    disarm_land_param = "COM_DISARM_LAND"
    texts: ClassVar[dict[str, str]] = {
        "gcs": "Disarmed by external command",
        "land": "Disarmed by landing",
        "idle": "Disarmed by auto preflight disarming",
        "gps": "Failsafe activated",
        "not_landed": "Disarming denied: not landed",
        "landing": "Landing at current position",
    }

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)  # type: ignore[arg-type]
        self.main, self.sub = MAIN_AUTO, SUB_LOITER
        self.mode = encode_mode(self.main, self.sub)
        self.mode_at_arm = (self.main, self.sub)
        self.takeoff_alt: float | None = None
        self.takeoff_phase = ""
        self.takeoff_done_t = 0.0
        self.ready_announced = False
        self.origin_set = bool(self.opts.gps)
        self.reposition: tuple[float, float, float] | None = None
        self.sent_origin_once = False
        self.reset_streams()

    def reset_streams(self) -> None:
        self.streams.clear()
        scale = self.opts.telemetry_scale
        for mid, hz in DEFAULT_RATES.items():
            rate = hz if mid == 0 else hz * scale
            if rate > 0:
                # random phase so that many vehicles do not all send in the same tick
                phase = 0.0 if mid == 0 else self.rng.random() / rate
                self.streams[mid] = core.Stream(1.0 / rate, self.now + phase)

    # ----------------------------------------------------------- params view
    def limits_key(self) -> object:
        return self.main

    def compute_limits(self) -> Limits:
        sh = self.p("MPC_XY_CRUISE", 5.0)
        if self.speed_override and self.main == MAIN_AUTO:
            sh = self.speed_override
        return Limits(
            sh,
            self.p("MPC_Z_VEL_MAX_UP", 3.0),
            self.p("MPC_Z_VEL_MAX_DN", 1.5),
            self.p("MPC_ACC_HOR", 3.0),
            max(self.p("MPC_ACC_UP_MAX", 4.0) * 0.5, 0.5),
            math.radians(self.p("MPC_YAWRAUTO_MAX", 60.0)),
        )

    def global_to_local(self, frame: int, lat: float, lon: float, alt: float) -> tuple[float, ...]:
        if self.opts.px4_frame6_quirk and frame in core.RELATIVE_ALT_FRAMES:  # sign wrong
            e, n = self.plane.horizontal_from_geodetic(lat, lon)
            return e, n, alt - self.home_local[2]
        return super().global_to_local(frame, lat, lon, alt)

    def after_param_list(self) -> None:
        h = self.params.hash_check()
        wire = encode_value(5, h, Encoding.BYTEWISE)
        self.out.param_value("_HASH_CHECK", wire, 5, len(self.params), 65535)

    # ---------------------------------------------------------------- status
    def ready(self) -> bool:
        """Pre-flight checks pass (EKF ready)."""
        return self.ekf_ready()

    def offboard_alive(self) -> bool:
        return self.now - self.last_setpoint_t <= self.p("COM_OF_LOSS_T", 1.0)

    def mode_armable(self) -> bool:
        if self.main == MAIN_OFFBOARD:
            return self.offboard_alive()
        if self.main in MANUAL_MODES:
            return False  # no RC
        return not (
            self.main == MAIN_AUTO and self.sub in (SUB_RTL, SUB_LAND) and self.body.on_ground
        )

    def base_mode(self) -> int:
        bm = 0x01
        if self.main == MAIN_AUTO:
            bm |= 0x1C
        elif self.main == MAIN_OFFBOARD:
            # 0x11 from the first setpoint on (also once the stream stopped), 0x01 before
            if self.last_setpoint_t > -1e8:
                bm |= 0x10
        elif self.main == MAIN_ACRO:
            bm |= 0x40
        else:
            bm |= 0x50
        if self.armed:
            bm |= 0x80
        return bm

    def system_status(self) -> int:
        if self.failsafe:
            return core.STATE_CRITICAL
        if self.armed:
            return core.STATE_ACTIVE
        if not self.ready() or not self.mode_armable():
            return core.STATE_UNINIT
        return core.STATE_STANDBY

    def position_failsafe(self) -> bool:
        """The offboard-loss failsafe flies (and reports) POSCTL."""
        return self.failsafe and self.failsafe_action == "position"

    def mode_name(self) -> str:
        if self.position_failsafe():
            return "POSCTL"
        return MODES.get((self.main, self.sub), f"{self.main}.{self.sub}")

    def heartbeat_modes(self) -> tuple[int, int]:
        if self.position_failsafe():
            self.mode = encode_mode(MAIN_POSCTL, 0)
            return 0x51 | (0x80 if self.armed else 0), self.mode
        self.mode = encode_mode(self.main, self.sub)
        return self.base_mode(), self.mode

    def home_q(self) -> list[float]:
        return list(self.quaternion())

    def battery_mv(self) -> int:
        return 15300

    def current_ca(self) -> int:
        return -100

    def airspeed(self) -> float:
        return math.nan

    def autopilot_version_fields(self) -> tuple[int, int, int, list[int], int, list[int]]:
        custom = [0, 0, 0, 27, 61, 205, 46, 117]
        return 17825984, 17825984, 101854463, custom, 5283920058631409239, [8] + [0] * 17

    def reports_position_target(self) -> bool:
        if self.body.on_ground and self.main != MAIN_AUTO:
            return False
        return super().reports_position_target()

    def reports_servo_output(self) -> bool:
        return self.armed

    # ----------------------------------------------------------------- modes
    def _set_mode(self, main: int, sub: int) -> None:
        if (main, sub) != (self.main, self.sub):
            self.clear_hold()
            self.cmd_yaw = None
            self.reposition = None
        self.main, self.sub = main, sub
        self.mode = encode_mode(main, sub)
        if self.failsafe:
            self.failsafe = False
            self.failsafe_action = ""
        if main == MAIN_AUTO and sub == SUB_RTL:
            self.start_rtl()
        if main == MAIN_AUTO and sub == SUB_LAND and not self.body.on_ground:
            self.landed_state = core.LANDED_LANDING

    def request_mode(self, main: int, sub: int) -> int:
        if main == MAIN_AUTO and sub == 0:
            sub = SUB_LOITER
        if (main, sub) not in MODES:
            return core.UNSUPPORTED
        if self.armed and (
            main in MANUAL_MODES or (main == MAIN_OFFBOARD and not self.offboard_alive())
        ):
            name = "Offboard" if main == MAIN_OFFBOARD else MANUAL_TEXT[main]
            self.statustext(core.SEV_CRITICAL, f"Switching to {name} is currently not available")
            return core.TEMPORARILY_REJECTED
        if main == MAIN_AUTO and sub == SUB_TAKEOFF:
            self.begin_takeoff(None)
        else:
            self._set_mode(main, sub)
        return core.ACCEPTED

    def on_set_mode_message(self, custom_mode: int) -> int | None:
        self.request_mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
        return None  # PX4 answers SET_MODE with the heartbeat only

    # -------------------------------------------------------------- commands
    def land_now(self) -> None:
        self._set_mode(MAIN_AUTO, SUB_LAND)

    def cmd_rtl(self) -> int:
        self._set_mode(MAIN_AUTO, SUB_RTL)
        return core.ACCEPTED

    def arm_refusal(self) -> str | None:
        return None if self.ready() and self.mode_armable() else ARM_DENIED

    def on_armed(self) -> None:
        self.mode_at_arm = (self.main, self.sub)
        self.statustext(core.SEV_INFO, "Armed by external command")
        if self.main == MAIN_AUTO and self.sub == SUB_TAKEOFF:
            self.begin_takeoff(self.takeoff_alt)

    def on_disarmed(self) -> None:
        self.takeoff_phase = ""
        self.failsafe = False
        self.failsafe_action = ""
        # "mode after disarming": PX4 restores the mode selected before arming
        main, sub = self.mode_at_arm
        if main == MAIN_AUTO and sub in (SUB_TAKEOFF, SUB_LAND, SUB_RTL):
            main, sub = MAIN_AUTO, SUB_LOITER
        self.main, self.sub = main, sub
        self.mode = encode_mode(main, sub)
        self.clear_hold()

    def cmd_takeoff(self, alt: float) -> int:
        if not math.isfinite(alt):
            rel = self.p("MIS_TAKEOFF_ALT", 2.5)
            self.statustext(core.SEV_INFO, f"Using default takeoff altitude: {rel:.1f} m")
        else:
            rel = alt - self.home_geo[2]  # AMSL
            if rel < 1.0:
                self.statustext(core.SEV_WARNING, "Takeoff altitude below home, using 1 m")
                rel = 1.0
        self.begin_takeoff(rel)
        return core.ACCEPTED

    def begin_takeoff(self, rel: float | None) -> None:
        if rel is None:
            rel = self.p("MIS_TAKEOFF_ALT", 2.5)
        self._set_mode(MAIN_AUTO, SUB_TAKEOFF)
        self.takeoff_alt = rel
        self.takeoff_phase = ""
        if self.armed:
            e, n, u = self.body.est
            base = self.home_local[2]
            self.takeoff_target = (e, n, base + rel if self.body.on_ground else max(base + rel, u))
            self.takeoff_phase = "climb"
            if self.body.on_ground and self.cf.fail_liftoffs > 0:
                self.cf.fail_liftoffs -= 1
                self.body.lift_blocked = True

    takeoff_target: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def cmd_reposition(self, cmd: core.Command) -> int:
        p = cmd.params
        lat, lon = cmd.lat_lon()
        alt = p[6]
        e, n, u = self.body.est
        if math.isfinite(lat) and math.isfinite(lon) and (lat or lon):
            e, n = self.plane.horizontal_from_geodetic(lat, lon)
        if math.isfinite(alt):
            u = alt - self.plane.amsl
        self._set_mode(MAIN_AUTO, SUB_LOITER)
        self.reposition = (e, n, u)
        if math.isfinite(p[0]) and p[0] > 0:  # param1: ground speed (-1/NaN: unchanged)
            self.speed_override = p[0]
        return core.ACCEPTED

    def on_setpoint(self, sp: core.Setpoint) -> None:
        super().on_setpoint(sp)
        if sp.pos is None:
            self.clear_hold()

    # ------------------------------------------------------------ per tick
    def start_rtl(self) -> None:
        home_up = self.home_local[2]
        ret = self.rtl_alt = max(self.body.est[2], home_up + self.p("RTL_RETURN_ALT", 30.0))
        self.rtl_phase = "climb"
        self.statustext(core.SEV_INFO, "Returning to launch")
        amsl, above = self.plane.amsl + ret, ret - home_up
        self.statustext(
            core.SEV_INFO, f"RTL: start return at {amsl:.0f} m ({above:.0f} m above destination)"
        )
        self.clear_hold()

    def land_rate(self, lim: Limits) -> float:
        agl = self.body.agl()
        a1, a2 = self.p("MPC_LAND_ALT1", 10.0), self.p("MPC_LAND_ALT2", 5.0)
        fast = self.p("MPC_Z_V_AUTO_DN", 1.5)
        slow = self.p("MPC_LAND_SPEED", 0.7)
        if agl >= a1:
            return fast
        if agl <= a2 or a1 <= a2:
            return slow
        return slow + (fast - slow) * (agl - a2) / (a1 - a2)

    def update_mode(self, dt: float) -> None:
        if not self.ready_announced and self.ready():
            self.ready_announced = True
            if self.opts.gps or self.origin_set:
                self.ensure_home()
        if not self.sent_origin_once and self.origin_set and self.uptime() > 0.3:
            self.sent_origin_once = True
            self.send_message_now(49)
        lim = self.limits()
        b = self.body
        if not self.armed:
            self.idle()
            return
        if self.main == MAIN_OFFBOARD and not self.failsafe and not self.offboard_alive():
            self.trigger_offboard_failsafe()
        self.check_gps_failsafe()
        main, sub, sp = self.main, self.sub, self.setpoint
        if self.failsafe and self.failsafe_action in ("position", "land"):
            if b.on_ground:
                self.idle()
            else:
                self.descend_in_place(self.p("MPC_LAND_SPEED", 0.7), lim)
                if self.failsafe_action == "land":
                    self.landed_state = core.LANDED_LANDING
        elif self.failsafe:
            self.hold(lim)
        elif main == MAIN_OFFBOARD and sp is not None:
            if b.on_ground and _height_of(sp) <= b.est[2] + 0.05:
                self.idle()
            else:
                self.track_setpoint(sp, self.offboard_limits(), travel_yaw=False)
        elif main == MAIN_AUTO and sub == SUB_TAKEOFF:
            self.run_takeoff(lim)
        elif main == MAIN_AUTO and sub == SUB_LAND:
            self.run_land(lim)
        elif main == MAIN_AUTO and sub == SUB_RTL:
            self.run_rtl(lim)
        elif main == MAIN_AUTO and self.reposition is not None:
            self.goto(self.reposition, "travel", lim=lim)
        elif main == MAIN_AUTO and b.on_ground:
            self.idle()
        else:
            self.hold(lim)

    def offboard_limits(self) -> Limits:
        return replace(self.limits(), speed_h=self.p("MPC_XY_VEL_MAX", 12.0))

    def trigger_offboard_failsafe(self) -> None:
        self.statustext(core.SEV_CRITICAL, "Failsafe activated")
        act = int(self.p("COM_OBL_RC_ACT", 0))
        if act in (0, 1, 2):
            self.failsafe_action = "position"
        else:
            action, sub = OFFBOARD_LOSS_ACTIONS.get(act, ("hold", SUB_LOITER))
            self._set_mode(MAIN_AUTO, sub)
            self.failsafe_action = action
        self.failsafe = True
        self.clear_hold()

    def run_takeoff(self, lim: Limits) -> None:
        b = self.body
        if self.takeoff_phase == "":
            if b.on_ground:
                self.idle()
            else:
                self.hold(lim)
            return
        tko = min(self.p("MPC_TKO_SPEED", 1.5), lim.speed_up) * 0.5
        tl = Limits(0.0, tko, lim.speed_dn, lim.accel_h, 0.6, lim.yaw_rate)
        self.goto(self.takeoff_target, "hold", lim=tl)
        self.guid.yaw_kind = "hold"
        if self.takeoff_phase == "climb" and b.est[2] >= self.takeoff_target[2] - 0.12:
            self.takeoff_phase = "done"
            self.takeoff_done_t = self.now
            self.landed_state = core.LANDED_IN_AIR
        if self.takeoff_phase == "done" and self.now - self.takeoff_done_t >= 0.4:
            self.takeoff_phase = ""
            self._set_mode(MAIN_AUTO, SUB_LOITER)
            self.hold_pos = self.takeoff_target

    def run_rtl(self, lim: Limits) -> None:
        b = self.body
        e, n, u = b.est
        hx, hy, hz = self.home_local
        delay = self.p("RTL_LAND_DELAY", 0.0)
        descend_to = min(self.rtl_alt, hz + self.p("RTL_DESCEND_ALT", 10.0))
        if self.rtl_phase == "climb":
            if self.hold_pos is None:
                self.hold_pos = (e, n, self.rtl_alt)
            self.goto((self.hold_pos[0], self.hold_pos[1], self.rtl_alt), "hold", lim=lim)
            if u >= self.rtl_alt - 0.3 or (b.on_ground and not self.armed):
                self.rtl_phase = "return"
                self.clear_hold()
        elif self.rtl_phase == "return":
            self.goto((hx, hy, self.rtl_alt), "travel", lim=lim)
            if math.hypot(e - hx, n - hy) < 1.0:
                self.rtl_t = self.now
                self.rtl_phase = "descend"
                if delay == 0:
                    self.rtl_land()
                self.clear_hold()
        elif self.rtl_phase == "descend":
            self.goto((hx, hy, descend_to), "hold", lim=lim)
            if abs(u - descend_to) < 0.3 and delay >= 0 and self.now - self.rtl_t >= delay:
                self.rtl_land()
                self.clear_hold()
        else:
            self.run_land(lim, over_home=True)

    def rtl_land(self) -> None:
        self.statustext(core.SEV_INFO, "RTL: land at destination")
        self.rtl_phase = "land"
        self.landed_state = core.LANDED_LANDING

    def on_liftoff(self) -> None:
        self.statustext(core.SEV_INFO, "Takeoff detected")
        if self.main == MAIN_AUTO and self.sub == SUB_TAKEOFF:
            self.landed_state = core.LANDED_TAKEOFF
        else:
            self.landed_state = core.LANDED_IN_AIR

    def on_landed(self) -> float | None:
        self.statustext(core.SEV_INFO, "Landing detected")
        return self.p("COM_DISARM_LAND", 2.0)

    def idle_disarm_due(self) -> bool:
        return (
            self.disarm_at is None
            and self.takeoff_phase == ""
            and self.now - self.arm_t >= self.p("COM_DISARM_PRFLT", 10.0) > 0
            and self.landed_t <= self.arm_t
        )
