"""ArduCopter 4.7-dev SITL personality (docs/simulator.md, "ArduPilot rules")."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import ClassVar

from . import autopilot as core
from .estimator import ARDUPILOT_SITL
from .params import Encoding, ParamStore, load_table
from .physics import Limits, wrap_pi

MODES: dict[int, str] = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    11: "DRIFT",
    13: "SPORT",
    14: "FLIP",
    15: "AUTOTUNE",
    16: "POSHOLD",
    17: "BRAKE",
    18: "THROW",
    19: "AVOID_ADSB",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
    22: "FLOWHOLD",
    23: "FOLLOW",
    24: "ZIGZAG",
    25: "SYSTEMID",
    26: "AUTOROTATE",
    27: "AUTO_RTL",
    28: "TURTLE",
}
MODE_NUMBERS = {v: k for k, v in MODES.items()}
STABILIZE, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, CIRCLE, LAND, POSHOLD, BRAKE = (
    0, 2, 3, 4, 5, 6, 7, 9, 16, 17,
)  # fmt: skip
SMART_RTL, AUTO_RTL = 21, 27
POSITION_MODES = {AUTO, GUIDED, LOITER, RTL, CIRCLE, POSHOLD, BRAKE, SMART_RTL, 23, 24, AUTO_RTL}
POS_CONTROL_MODES = (POSITION_MODES - {RTL}) | {LAND}  # the horizontal controller runs
NOT_ARMABLE = {LAND, RTL, SMART_RTL, AUTO_RTL, CIRCLE, BRAKE}

# 4.7 renames: legacy name -> (new name, scale legacy->new)
WPNAV_RENAMES: list[tuple[str, str, float]] = [
    ("WPNAV_SPEED", "WP_SPD", 0.01),
    ("WPNAV_SPEED_UP", "WP_SPD_UP", 0.01),
    ("WPNAV_SPEED_DN", "WP_SPD_DN", 0.01),
    ("WPNAV_ACCEL", "WP_ACC", 0.01),
    ("WPNAV_ACCEL_Z", "WP_ACC_Z", 0.01),
    ("WPNAV_RADIUS", "WP_RADIUS_M", 0.01),
]

RNGFND1_SUBPARAMS: list[tuple[str, int, float]] = [
    ("RNGFND1_PIN", 2, -1),
    ("RNGFND1_SCALING", 9, 3.0),
    ("RNGFND1_OFFSET", 9, 0.0),
    ("RNGFND1_FUNCTION", 2, 0),
    ("RNGFND1_MIN", 9, 0.2),
    ("RNGFND1_MAX", 9, 10.0),
    ("RNGFND1_STOP_PIN", 2, -1),
    ("RNGFND1_RMETRIC", 2, 1),
    ("RNGFND1_PWRRNG", 4, 0),
    ("RNGFND1_GNDCLR", 9, 0.1),
    ("RNGFND1_ADDR", 2, 0),
    ("RNGFND1_POS_X", 9, 0.0),
    ("RNGFND1_POS_Y", 9, 0.0),
    ("RNGFND1_POS_Z", 9, 0.0),
    ("RNGFND1_ORIENT", 2, 25),
]

# REQUEST_DATA_STREAM groups (ArduPilot SRx_* stream ids)
STREAM_GROUPS: dict[int, list[int]] = {
    1: [105],
    2: [1, 24],
    3: [36],
    6: [33, 32],
    10: [30],
    11: [74],
    12: [147, 132, 2],
}


def make_params(sysid: int, legacy_wpnav: bool, rangefinder: bool) -> ParamStore:
    store = ParamStore(load_table("ardupilot_copter"), Encoding.C_CAST)
    if not legacy_wpnav:
        for old, new, scale in WPNAV_RENAMES:
            if old in store:
                store.rename(old, new, scale)
    store.set("MAV_SYSID", sysid)
    if rangefinder:
        store.set("RNGFND1_TYPE", 100)
        add_rangefinder_params(store)
    return store


def add_rangefinder_params(store: ParamStore) -> None:
    for name, ptype, value in RNGFND1_SUBPARAMS:
        if name not in store:
            store.add(name, ptype, value)


class ArduCopter(core.Autopilot):
    autopilot_type = 3  # MAV_AUTOPILOT_ARDUPILOTMEGA
    firmware = "ardupilot"
    estimator_model = ARDUPILOT_SITL
    capabilities = 0xFBEF
    named_param_reply_index = 65535  # not the parameter's index
    default_land_detect_delay = 1.7
    params_per_tick = 45  # ~2000 PARAM_VALUE/s, as measured (1349 in 0.63 s)
    indoor_needs_origin = True
    gps_fix_type = 6
    texts: ClassVar[dict[str, str]] = dict.fromkeys(("gcs", "land", "idle"), "Disarming motors")
    texts["gps"] = "EKF Failsafe: changed to LAND Mode"

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)  # type: ignore[arg-type]
        self.mode = STABILIZE
        self.takeoff: dict[str, float] | None = None
        self.guided_sp: core.Setpoint | None = None
        self.ekf_announced = False
        self.boot_announced = False
        self.prearm_t = -1e9
        self.streams[0] = core.Stream(1.0, self.now)

    # ----------------------------------------------------------- params view
    def compute_limits(self) -> Limits:
        pf = self.params.first
        sh = self.speed_override or pf(("WP_SPD", 1.0), ("WPNAV_SPEED", 0.01), default=10.0)
        up = self.climb_override or pf(("WP_SPD_UP", 1.0), ("WPNAV_SPEED_UP", 0.01), default=2.5)
        dn = self.descent_override or pf(("WP_SPD_DN", 1.0), ("WPNAV_SPEED_DN", 0.01), default=1.5)
        acc = pf(("WP_ACC", 1.0), ("WPNAV_ACCEL", 0.01), default=2.5)
        accz = pf(("WP_ACC_Z", 1.0), ("WPNAV_ACCEL_Z", 0.01), default=1.0)
        rate = self.p("ATC_RATE_Y_MAX", 0.0)
        yaw_rate = math.radians(rate if rate > 0 else self.p("ATC_SLEW_YAW", 6000.0) / 100.0)
        return Limits(sh, up, dn, acc, max(accz, 0.5), yaw_rate)

    def rangefinder_enabled(self) -> bool:
        return self.p("RNGFND1_TYPE") != 0

    def rangefinder_limits_cm(self) -> tuple[int, int, int]:
        version = self.params.version
        hit = self._rangefinder_limits
        if hit is None or hit[0] != version:
            mn, mx = int(self.p("RNGFND1_MIN", 0.2) * 100), int(self.p("RNGFND1_MAX", 10.0) * 100)
            hit = self._rangefinder_limits = (version, (mn, mx, 4))
        return hit[1]

    _rangefinder_limits: tuple[int, tuple[int, int, int]] | None = None

    def on_param_changed(self, name: str) -> None:
        if name == "RNGFND1_TYPE" and self.p("RNGFND1_TYPE") != 0:
            add_rangefinder_params(self.params)

    # ---------------------------------------------------------------- status
    def booted(self) -> bool:
        return self.uptime() >= self.opts.boot_time

    def base_mode(self) -> int:
        bm = 0x51
        if self.armed:
            bm |= 0x80
        if not self.booted() or self.mode in POS_CONTROL_MODES or (self.mode == RTL and self.armed):
            bm |= 0x08
        return bm

    def system_status(self) -> int:
        if not self.booted():
            return core.STATE_BOOT
        if self.failsafe:
            return core.STATE_CRITICAL
        if self.landed_detected:
            return core.STATE_STANDBY
        return core.STATE_ACTIVE

    def vtol_state(self) -> int:
        return 3

    def local_position_valid(self) -> bool:
        return self.ekf_ready() and (self.origin_set or not self.indoor)

    def autopilot_version_fields(self) -> tuple[int, int, int, list[int], int, list[int]]:
        custom = list(b"2598e9d4")
        uid2 = [*b"6d1219c7c4c5404aa", 0]
        return 0x04070000, 0, 0, custom, 0, uid2

    # ----------------------------------------------------------------- modes
    def mode_name(self) -> str:
        return MODES.get(self.mode, str(self.mode))

    def request_mode(self, number: int, sub: int = 0) -> int:
        if number not in MODES:
            self.statustext(core.SEV_WARNING, f"No such mode {number}")
            return core.FAILED
        if number in POSITION_MODES and self.armed and not self.ekf_ready():
            text = f"Mode change failed: {MODES[number]} requires position"
            self.statustext(core.SEV_WARNING, text)
            return core.FAILED
        if number != self.mode:
            self.mode = number
            self.clear_hold()
            self.cmd_yaw = None
            self.guided_sp = None
            if self.takeoff is not None and number != GUIDED:
                self.takeoff = None
            if number == RTL:
                self.rtl_phase = "climb"
            if self.failsafe and number not in (LAND,):
                self.failsafe = False
        return core.ACCEPTED

    def on_set_mode_message(self, custom_mode: int) -> int | None:
        return self.request_mode(custom_mode)  # ACKed with command 11 (SET_MODE's id)

    def on_request_data_stream(self, stream_id: int, rate: int, start: int) -> None:
        for g in list(STREAM_GROUPS) if stream_id == 0 else [stream_id]:
            for mid in STREAM_GROUPS.get(g, []):
                if start and rate > 0:
                    self.streams[mid] = core.Stream(1.0 / rate, self.now)
                else:
                    self.streams.pop(mid, None)

    # -------------------------------------------------------------- commands
    def land_now(self) -> None:
        self.request_mode(LAND)

    def cmd_rtl(self) -> int:
        return self.request_mode(RTL)

    def cmd_reposition(self, cmd: core.Command) -> int:
        """As Copter's COMMAND_INT handler (docs/simulator.md, "ArduPilot rules")."""
        if not cmd.is_int:
            return core.UNSUPPORTED  # Copter takes DO_REPOSITION as COMMAND_INT only
        p = cmd.params
        if self.mode != GUIDED and not core.ival(p[1]) & 1:
            return core.DENIED
        lat, lon = cmd.lat_lon()
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or not math.isfinite(p[6]):
            return core.DENIED
        try:
            e, n, u = self.global_to_local(cmd.frame, lat, lon, p[6])
        except ValueError:
            return core.DENIED
        if self.mode != GUIDED and self.request_mode(GUIDED) != core.ACCEPTED:
            return core.FAILED
        sp = core.Setpoint((e, n, u), None, None, None, cmd.frame, core.TM_POSITION_ONLY, self.now,
                      (lat, lon, p[6]))  # fmt: skip
        self._accept_setpoint(sp)
        return core.ACCEPTED

    def arm_refusal(self) -> str | None:
        if not self.booted():
            reason: str | None = "AHRS: EKF3 still initialising"
        elif self.mode in NOT_ARMABLE:
            reason = "Mode not armable"
        elif self.indoor and not self.origin_set:
            reason = "Need Position Estimate" if self.mode in POSITION_MODES else None
        elif self.mode in POSITION_MODES and not self.ekf_ready():
            reason = "Need Position Estimate"
        elif self.uptime() < self.opts.ekf_time * 0.6:
            reason = "Gyros inconsistent"
        else:
            reason = None
        return None if reason is None else f"Arm: {reason}"

    def on_armed(self) -> None:
        self.landed_t = self.now
        self.send_message_now(242)
        self.statustext(core.SEV_INFO, "Arming motors")

    def on_disarmed(self) -> None:
        self.takeoff = None
        self.guided_sp = None

    def flying(self) -> bool:
        return self.armed and not self.landed_detected

    def cmd_takeoff(self, alt: float) -> int:
        if self.mode != GUIDED or not self.armed or not self.landed_detected or self.takeoff:
            return core.FAILED
        if not math.isfinite(alt) or alt <= 0:
            return core.FAILED
        u = self.body.est[2]
        self.takeoff = {"t": self.now + self.opts.takeoff_spool_delay, "alt": u + alt, "lifting": 0}
        if self.cf.fail_liftoffs > 0:
            self.cf.fail_liftoffs -= 1
            self.body.lift_blocked = True
        self.clear_hold()
        return core.ACCEPTED

    def condition_yaw(self, angle: float, rate: float, direction: float, relative: float) -> int:
        if self.mode not in (GUIDED, AUTO) or not self.armed:
            return core.FAILED
        tgt = math.radians(angle)
        if relative >= 0.5:
            tgt = self.body.psi + (-tgt if direction < 0 else tgt)
        self.cmd_yaw = (wrap_pi(tgt), math.radians(rate) if rate > 0 else 0.0)
        return core.ACCEPTED

    def on_setpoint(self, sp: core.Setpoint) -> None:
        super().on_setpoint(sp)
        if self.mode != GUIDED or not self.armed:
            return
        if self.landed_detected and self.takeoff is None:
            return  # GUIDED on the ground needs NAV_TAKEOFF first
        self.guided_sp = sp
        self.cmd_yaw = None
        self.clear_hold()
        if sp.pos is not None and sp.vel is None:
            # as set_destination: a position target replaces the integrated velocity target
            self._vel_target = [*sp.pos, 0.0, 0.0, 0.0]
            self._vel_target_tick = self.ticks
        if self.takeoff is not None and self.takeoff.get("lifting") and not self.body.on_ground:
            self.takeoff = None
            self.landed_state = core.LANDED_IN_AIR

    # ------------------------------------------------------------ per tick
    def announce(self) -> None:
        """The boot and EKF status texts (and the origin and home the GPS gives)."""
        if not self.boot_announced and self.booted():
            self.boot_announced = True
            self.statustext(core.SEV_INFO, "ArduCopter V4.7.0-dev (2598e9d4)")
            self.statustext(core.SEV_INFO, "Frame: QUAD/X")
        if not self.ekf_announced and self.ekf_ready() and (self.opts.gps or self.origin_set):
            self.ekf_announced = True
            if self.opts.gps:
                self.statustext(core.SEV_INFO, "EKF3 IMU0 is using GPS")
                if not self.origin_set:
                    self.origin_set = True
                    self.send_message_now(49)
                self.ensure_home()
            else:
                self.statustext(core.SEV_INFO, "EKF3 IMU0 is using external nav data")
        if self.booted() and not self.ekf_ready() and self.now - self.prearm_t > 30.0:
            self.prearm_t = self.now
            self.statustext(core.SEV_CRITICAL, "PreArm: Need Position Estimate")

    def update_mode(self, dt: float) -> None:
        self.announce()
        self.check_gps_failsafe()
        lim = self.limits()
        m = self.mode
        if not self.armed or (self.landed_detected and self.takeoff is None and m != LAND):
            self.idle()
            return
        if m == GUIDED:
            self.run_guided(lim)
        elif m == LAND:
            self.run_land(lim)
        elif m == RTL:
            self.run_rtl(lim)
        elif m in (STABILIZE, 1):
            self.descend_in_place(1.5, lim)
        else:
            self.hold(lim)
        if self.cmd_yaw is not None and self.cmd_yaw[1] > 0:
            self.guid.limits = replace(lim, yaw_rate=self.cmd_yaw[1])

    def run_guided(self, lim: Limits) -> None:
        to = self.takeoff
        if to is not None:
            if self.now < to["t"]:
                self.idle()
                return
            to["lifting"] = 1
            e, n, _u = self.body.est
            self.goto((e, n, to["alt"]), "hold", lim=replace(lim, speed_h=0.0))
            self.guid.yaw_kind = "hold"
            return
        sp = self.guided_sp
        timeout = self.p("GUID_TIMEOUT", 3.0)
        if sp is not None and sp.pos is None and sp.vel is not None and self.now - sp.t > timeout:
            self.guided_sp = sp = None  # a velocity target timed out: brake and hold
            self.clear_hold()
        if sp is None:
            self.hold(lim)
        else:
            self.track_setpoint(sp, lim, self.p("WP_YAW_BEHAVIOR", 2) != 0)

    def fly_velocity(
        self,
        vel: tuple[float, float, float],
        yaw_kind: str,
        yaw: float = 0.0,
        yaw_rate: float = 0.0,
        lim: Limits | None = None,
        z_pos: float | None = None,  # mixed masks are a PX4 feature: never set here
    ) -> None:
        """GUIDED velocity control: shaped and integrated into a position target
        (docs/simulator.md, "ArduPilot rules")."""
        lm = lim or self.limits()
        dt = self.tick_dt
        vt = self._vel_target
        # re-seeded from the estimate when velocity was not flown on the last two ticks
        # (counted in ticks: a stalled loop's missed ticks run with bunched timestamps)
        if vt is None or self.ticks - self._vel_target_tick > 2:
            e, n, u = self.body.est
            ve, vn, vu = self.body.est_vel
            vt = self._vel_target = [e, n, u, ve, vn, vu]
        self._vel_target_tick = self.ticks
        # shape the velocity: acceleration-limited towards the request
        dvx, dvy, dvz = vel[0] - vt[3], vel[1] - vt[4], vel[2] - vt[5]
        dh = math.hypot(dvx, dvy)
        step_h = max(lm.accel_h, 0.5) * dt
        if dh > step_h:
            dvx, dvy = dvx * step_h / dh, dvy * step_h / dh
        step_z = max(lm.accel_z, 0.5) * dt
        dvz = max(-step_z, min(step_z, dvz))
        vt[3] += dvx
        vt[4] += dvy
        vt[5] += dvz
        vt[0] += vt[3] * dt
        vt[1] += vt[4] * dt
        vt[2] += vt[5] * dt
        self.goto((vt[0], vt[1], vt[2]), yaw_kind, yaw, yaw_rate, lm, (vt[3], vt[4], vt[5]))

    _vel_target: list[float] | None = None
    _vel_target_tick = -(10**9)

    def land_rate(self, lim: Limits) -> float:
        if self.body.agl() > self.p("LAND_ALT_LOW", 1000.0) / 100.0:
            return self.p("LAND_SPEED_HIGH", 0.0) / 100.0 or lim.speed_dn
        return self.p("LAND_SPEED", 50.0) / 100.0

    def run_rtl(self, lim: Limits) -> None:
        b = self.body
        e, n, u = b.est
        hx, hy, hz = self.home_local
        rl = replace(lim, speed_h=self.p("RTL_SPEED", 0.0) / 100.0 or lim.speed_h)
        final = self.p("RTL_ALT_FINAL", 0.0) / 100.0
        if self.rtl_phase == "climb":
            target = max(u, hz + max(self.p("RTL_ALT", 1500.0) / 100.0, 0.0))
            if self.hold_pos is None:
                self.hold_pos = (e, n, target)
            self.goto((self.hold_pos[0], self.hold_pos[1], target), "hold", lim=rl)
            self.guid.yaw_kind = "hold"
            if u >= target - 0.2:
                self.rtl_phase = "return"
                self.rtl_alt = target
                self.clear_hold()
        elif self.rtl_phase == "return":
            self.goto((hx, hy, self.rtl_alt), "travel", lim=rl)
            if math.hypot(e - hx, n - hy) < 0.3 and math.hypot(b.vx, b.vy) < 0.3:
                self.rtl_phase = "loiter"
                self.rtl_t = self.now
        elif self.rtl_phase == "loiter":
            self.goto((hx, hy, self.rtl_alt), "hold", lim=rl)
            if self.now - self.rtl_t >= self.p("RTL_LOIT_TIME", 5000.0) / 1000.0:
                self.rtl_phase = "final" if final > 0 else "land"
        elif self.rtl_phase == "final":
            self.goto((hx, hy, hz + final), "hold", lim=rl)
        else:
            self.run_land(lim, over_home=True)

    def landing(self) -> bool:
        """LAND, or RTL's last leg."""
        return self.mode == LAND or (self.mode == RTL and self.rtl_phase == "land")

    def on_liftoff(self) -> None:
        if self.takeoff is not None:
            self.landed_state = core.LANDED_TAKEOFF

    def on_landed(self) -> float | None:
        self.takeoff = None
        self.guided_sp = None
        return 0.35 if self.landing() else None

    def update_air_state(self) -> None:
        b = self.body
        if self.takeoff is not None and self.takeoff.get("lifting") and not b.on_ground:
            self.landed_state = core.LANDED_TAKEOFF
            if b.est[2] >= self.takeoff["alt"] - 0.05:
                self.takeoff = None
                self.landed_state = core.LANDED_IN_AIR
                self.clear_hold()
        elif self.landing():
            self.landed_state = core.LANDED_LANDING
        elif not b.on_ground:
            self.landed_state = core.LANDED_IN_AIR

    def idle_disarm_due(self) -> bool:
        dd = self.p("DISARM_DELAY", 10.0)
        return self.takeoff is None and 0 < dd <= self.now - max(self.landed_t, self.arm_t)
