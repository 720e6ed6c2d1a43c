"""Point-mass multirotor, velocity-tracking (docs/simulator.md, "Physics and guidance")."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

GRAVITY = 9.80665
LIFTOFF_DEMAND = 0.2
"""Vertical speed demand (m/s) that lifts a landed, armed vehicle off the ground."""
TerrainFn = Callable[[float, float], float]


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def euler_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """The (w, x, y, z) quaternion of Z-Y-X Euler angles (aircraft FRD -> NED)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def _flat(_x: float, _y: float) -> float:
    return 0.0


@dataclass(frozen=True, slots=True)
class Limits:
    """Controller limits in SI units (set from the firmware's parameters; shared, so
    immutable)."""

    speed_h: float = 5.0
    speed_up: float = 2.5
    speed_dn: float = 1.5
    accel_h: float = 2.5
    accel_z: float = 2.0
    yaw_rate: float = math.radians(60.0)


@dataclass
class Guidance:
    """What the controller is asked to do this tick (docs/simulator.md, "Physics and guidance")."""

    kind: str = "idle"
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_kind: str = "hold"
    yaw: float = 0.0
    yaw_rate: float = 0.0
    limits: Limits = field(default_factory=Limits)
    # vertical-only descent/climb rate override (m/s, ENU sign) with horizontal position hold
    z_rate: float | None = None
    # ``"vel"`` only: hold this height (ENU, estimate frame) while the horizontal axes fly
    # ``vel`` (a setpoint with the height as a position and north/east as velocities)
    z_pos: float | None = None


def _height_demand(dz: float, lim: Limits) -> float:
    """The vertical speed a height error ``dz`` (m, up) asks for."""
    lim_z = math.sqrt(2.0 * lim.accel_z * 0.7 * abs(dz))
    return max(-lim.speed_dn, -lim_z, min(lim.speed_up, lim_z, 1.2 * dz))


@dataclass(slots=True)
class Body:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    ax: float = 0.0
    ay: float = 0.0
    az: float = 0.0
    psi: float = 0.0  # NED heading, rad
    yaw_rate_now: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    spool: float = 0.0  # 0 = stopped, 1 = ready to lift
    on_ground: bool = True
    # estimate offset: estimate = truth + offset (EKF/vision drift faults)
    ox: float = 0.0
    oy: float = 0.0
    oz: float = 0.0
    # estimator error of the personality (sim/estimator.py): position and velocity
    nx: float = 0.0
    ny: float = 0.0
    nz: float = 0.0
    vbias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # wind (ENU m/s) and the controller's low-passed estimate of the disturbance
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    _dist_est: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    terrain: TerrainFn = _flat
    spool_time: float = 0.5
    lift_blocked: bool = False  # fault: motors spin but produce no lift

    @property
    def est(self) -> tuple[float, float, float]:
        return self.x + self.ox + self.nx, self.y + self.oy + self.ny, self.z + self.oz + self.nz

    @property
    def est_vel(self) -> tuple[float, float, float]:
        """The velocity the estimator reports (truth + velocity-estimate error)."""
        bx, by, bz = self.vbias
        return self.vx + bx, self.vy + by, self.vz + bz

    def ground_height(self) -> float:
        return self.terrain(self.x, self.y)

    def agl(self) -> float:
        return self.z - self.terrain(self.x, self.y)

    def step(self, dt: float, g: Guidance, armed: bool) -> bool:
        """Advance by ``dt``. Returns True on the tick the vehicle touches down."""
        # motors
        if armed:
            self.spool = min(1.0, self.spool + dt / max(self.spool_time, 1e-3))
        else:
            self.spool = 0.0
        thrust = armed and self.spool >= 1.0 and not self.lift_blocked
        lim = g.limits

        # desired velocity
        ex, ey, ez = self.est
        if g.kind == "pos":
            dx, dy, dz = g.pos[0] - ex, g.pos[1] - ey, g.pos[2] - ez
            dh = math.hypot(dx, dy)
            vh = 0.0
            if dh > 1e-4:
                vh = min(lim.speed_h, 1.0 * dh, math.sqrt(2.0 * lim.accel_h * 0.7 * dh))
                vdx, vdy = dx / dh * vh, dy / dh * vh
            else:
                vdx = vdy = 0.0
            vdx += g.vel[0]
            vdy += g.vel[1]
            vdz = g.z_rate if g.z_rate is not None else _height_demand(dz, lim) + g.vel[2]
        elif g.kind == "vel":
            vdx, vdy, vdz = g.vel
            if g.z_rate is not None:
                vdz = g.z_rate
            elif g.z_pos is not None:
                vdz = _height_demand(g.z_pos - ez, lim)
        else:
            vdx = vdy = vdz = 0.0
        # speed limits
        sh = math.hypot(vdx, vdy)
        if sh > lim.speed_h > 0:
            k = lim.speed_h / sh
            vdx *= k
            vdy *= k
        vdz = max(-max(lim.speed_dn, 0.05), min(max(lim.speed_up, 0.05), vdz))

        if self.on_ground:
            # Liftoff needs a clear climb demand (PX4/ArduPilot takeoff logic), not the
            # few cm/s a position hold on a wandering estimate asks for.
            if thrust and vdz > LIFTOFF_DEMAND and g.kind != "idle":
                self.on_ground = False
            else:
                self.vx = self.vy = self.vz = 0.0
                self.ax = self.ay = self.az = 0.0
                self.roll = self.pitch = 0.0
                self.yaw_rate_now = 0.0
                self.z = self.ground_height()
                return False

        # acceleration towards the desired velocity (first order, limited); the velocity
        # loop closes on the *estimated* velocity, so its error moves the truth
        tau = 0.35
        bx, by, bz = self.vbias
        axc = (vdx - self.vx - bx) / tau
        ayc = (vdy - self.vy - by) / tau
        azc = (vdz - self.vz - bz) / tau
        ah = math.hypot(axc, ayc)
        if ah > lim.accel_h > 0:
            k = lim.accel_h / ah
            axc *= k
            ayc *= k
        azc = max(-lim.accel_z * 1.5, min(lim.accel_z * 1.5, azc))
        # wind drag disturbance, partly compensated by the controller's estimate
        kd = 0.25
        wx, wy, wz = self.wind
        dxw, dyw, dzw = kd * (wx - self.vx), kd * (wy - self.vy), kd * (wz - self.vz)
        de = self._dist_est
        alpha = min(1.0, dt / 1.0)
        de[0] += (dxw - de[0]) * alpha
        de[1] += (dyw - de[1]) * alpha
        de[2] += (dzw - de[2]) * alpha
        if thrust:
            ax = axc + dxw - de[0]
            ay = ayc + dyw - de[1]
            az = azc + dzw - de[2]
        else:
            # no lift: gravity wins (motors stopped in the air, or lift fault)
            ax, ay = dxw, dyw
            az = -GRAVITY + (GRAVITY * self.spool * 0.9 if armed else 0.0) + dzw
        self.vx += ax * dt
        self.vy += ay * dt
        self.vz += az * dt
        self.x += self.vx * dt
        self.y += self.vy * dt
        self.z += self.vz * dt
        self.ax, self.ay, self.az = ax, ay, az

        # yaw
        rate = 0.0
        if g.yaw_kind == "angle":
            rate = 2.0 * wrap_pi(g.yaw - self.psi)
        elif g.yaw_kind == "rate":
            rate = g.yaw_rate
        elif (
            g.yaw_kind == "travel"
            and math.hypot(vdx, vdy) > 0.3
            and math.hypot(self.vx, self.vy) > 0.2
        ):
            rate = 2.0 * wrap_pi(math.atan2(vdx, vdy) - self.psi)
        rate = max(-lim.yaw_rate, min(lim.yaw_rate, rate))
        if not thrust:
            rate = 0.0
        self.yaw_rate_now = rate
        self.psi = wrap_pi(self.psi + rate * dt)

        # attitude from horizontal acceleration (forward/right in the body frame)
        s, c = math.sin(self.psi), math.cos(self.psi)
        a_fwd = ay * c + ax * s
        a_right = -ay * s + ax * c
        self.pitch = -math.atan2(a_fwd, GRAVITY)
        self.roll = math.atan2(a_right, GRAVITY)

        # ground contact
        gh = self.terrain(self.x, self.y)
        if self.z <= gh and self.vz <= 0.0:
            self.z = gh
            self.vx = self.vy = self.vz = 0.0
            self.ax = self.ay = self.az = 0.0
            self.roll = self.pitch = 0.0
            self.on_ground = True
            return True
        return False


def ray_circle(
    px: float, py: float, dx: float, dy: float, cx: float, cy: float, r: float
) -> float | None:
    """Distance along the unit ray (px, py) + t (dx, dy) to a circle, None if it misses."""
    fx, fy = px - cx, py - cy
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - r * r
    disc = b * b - c
    if disc < 0:
        return None
    sq = math.sqrt(disc)
    t = -b - sq
    if t < 0:
        t = -b + sq
    return t if t >= 0 else None


def ray_segment(
    px: float, py: float, dx: float, dy: float, ax: float, ay: float, bx: float, by: float
) -> float | None:
    """Distance along the unit ray to the segment (ax, ay)-(bx, by), None if it misses."""
    ex, ey = bx - ax, by - ay
    den = dx * ey - dy * ex
    if abs(den) < 1e-12:
        return None
    wx, wy = ax - px, ay - py
    t = (wx * ey - wy * ex) / den
    u = (wx * dy - wy * dx) / den
    if t >= 0 and 0 <= u <= 1:
        return t
    return None
