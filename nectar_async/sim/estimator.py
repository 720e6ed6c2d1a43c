"""Estimator and GNSS imperfections (docs/simulator.md, "Estimator model")."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace

__all__ = ["ARDUPILOT_SITL", "IDEAL", "PX4_SIH", "EstimatorError", "EstimatorModel"]


@dataclass(frozen=True, slots=True)
class EstimatorModel:
    """Magnitudes of the estimator and GNSS errors (SI units, 1-sigma)."""

    vel_error_h: float = 0.0
    vel_error_v: float = 0.0
    vel_error_tau: float = 40.0
    fuse_tau_h: float = 2.0
    fuse_tau_v: float = 1.5
    landed_z_offset: tuple[float, float] = (0.0, 0.0)
    landed_z_settle: float = 1.5
    landed_z_fade: float = 120.0
    gps_noise_h: float = 0.0
    gps_noise_v: float = 0.0
    air_pos_error_h: float = 0.0
    air_pos_error_v: float = 0.0
    air_pos_omega_h: float = 0.35
    air_pos_omega_v: float = 0.2
    air_pos_damping: float = 0.3
    air_vel_error_h: float = 0.0
    air_vel_error_v: float = 0.0
    air_vel_error_tau: float = 3.0
    vel_sp_overread: float = 0.0
    vel_sp_overread_tau: float = 0.3
    air_ramp: float = 3.0

    @property
    def has_inflight_error(self) -> bool:
        return bool(
            self.air_pos_error_h
            or self.air_pos_error_v
            or self.air_vel_error_h
            or self.air_vel_error_v
            or self.vel_sp_overread
        )

    @property
    def is_ideal(self) -> bool:
        return (
            self.vel_error_h == 0.0
            and self.vel_error_v == 0.0
            and self.landed_z_offset == (0.0, 0.0)
            and self.gps_noise_h == 0.0
            and self.gps_noise_v == 0.0
            and not self.has_inflight_error
        )

    def without_inflight_error(self) -> EstimatorModel:
        """This model with the in-flight terms off (their size before issue #22)."""
        return replace(
            self,
            air_pos_error_h=0.0,
            air_pos_error_v=0.0,
            air_vel_error_h=0.0,
            air_vel_error_v=0.0,
            vel_sp_overread=0.0,
        )


IDEAL = EstimatorModel()
"""A perfect estimate and a noise-free GNSS (``ideal=True``)."""

PX4_SIH = EstimatorModel(
    vel_error_h=0.08,
    vel_error_v=0.08,
    landed_z_offset=(-1.1, -0.4),
    gps_noise_h=0.2,
    gps_noise_v=0.5,
    air_pos_error_h=0.2,
    air_pos_error_v=0.33,
    air_vel_error_h=0.12,
    air_vel_error_v=0.12,
    vel_sp_overread=0.7,
)
"""PX4 1.16 SIH as recorded: walking velocity estimate (about ±0.15 m/s), EKF
position within a few decimetres of the truth on the ground (altitude 1-sigma
about 0.12 m, 0.13 m measured), EKF z -0.4..-1.1 m after landing, noisy GNSS;
in flight the estimate wanders further (truth minus estimate -0.9 .. +0.4 m
vertically, horizontal median 0.38 m, max 0.79 m), the velocity estimate by
about 0.25 m/s more, and a velocity setpoint covers about a third of its
distance (``altitude-in-flight.md``)."""

ARDUPILOT_SITL = EstimatorModel(vel_error_h=0.02, vel_error_v=0.01)
"""ArduPilot 4.7 SITL as recorded: an estimate within a few centimetres of the
truth, and SITL's default GPS has no noise (GPS_RAW_INT equals SIMSTATE)."""


class EstimatorError:
    """The current estimator error of one vehicle (see the module docstring)."""

    __slots__ = (
        "_air_axes",
        "_air_rates",
        "_air_rng",
        "_dt",
        "_land_target",
        "_landed",
        "_rng",
        "_walk",
        "_walk_axes",
        "air",
        "air_pos",
        "air_pos_rate",
        "air_vel",
        "bias",
        "fixed_bias",
        "land_z",
        "model",
        "overread",
        "pos",
    )

    def __init__(self, model: EstimatorModel, rng: random.Random) -> None:
        self.model = model
        self._rng = rng
        self.bias = [0.0, 0.0, 0.0]
        self.pos = [0.0, 0.0, 0.0]
        self.land_z = 0.0
        self._land_target = 0.0
        self._landed = False
        self.fixed_bias: tuple[float, float, float] | None = None
        # in-flight terms: position error q and its rate, velocity error c, the over-read
        # of an open-loop velocity setpoint, and the airborne weight (0 on the ground)
        self.air_pos = [0.0, 0.0, 0.0]
        self.air_pos_rate = [0.0, 0.0, 0.0]
        self.air_vel = [0.0, 0.0, 0.0]
        self.overread = [0.0, 0.0, 0.0]
        self.air = 0.0
        self._air_rng: random.Random | None = None
        self._dt = math.nan  # the tick the constants below are for (_prepare)
        # start from a draw of the stationary distribution, as a vehicle that has been up a while
        m = model
        sig = (m.vel_error_h, m.vel_error_h, m.vel_error_v)
        taus = (m.fuse_tau_h, m.fuse_tau_h, m.fuse_tau_v)
        for i in range(3):
            if sig[i] > 0.0:
                self.bias[i] = rng.gauss(0.0, sig[i])
                self.pos[i] = self.bias[i] * taus[i]
        if m.has_inflight_error:
            # a generator of their own, so that the other draws stay as without them
            air = random.Random(rng.getrandbits(64))
            self._air_rng = air
            psig = (m.air_pos_error_h, m.air_pos_error_h, m.air_pos_error_v)
            omega = (m.air_pos_omega_h, m.air_pos_omega_h, m.air_pos_omega_v)
            vsig = (m.air_vel_error_h, m.air_vel_error_h, m.air_vel_error_v)
            for i in range(3):
                if psig[i] > 0.0:
                    self.air_pos[i] = air.gauss(0.0, psig[i])
                    self.air_pos_rate[i] = air.gauss(0.0, psig[i] * omega[i])
                if vsig[i] > 0.0:
                    self.air_vel[i] = air.gauss(0.0, vsig[i])

    def _prepare(self, dt: float) -> None:
        """The per-axis constants of a tick of ``dt`` (computed as :meth:`step` used them)."""
        m = self.model
        self._dt = dt
        a = min(1.0, dt / m.vel_error_tau)
        diffusion = math.sqrt(2.0 * a)
        sig = (m.vel_error_h, m.vel_error_h, m.vel_error_v)
        taus = (m.fuse_tau_h, m.fuse_tau_h, m.fuse_tau_v)
        self._walk = a
        self._walk_axes = [(i, sig[i] > 0.0, sig[i] * diffusion, taus[i]) for i in range(3)]
        psig = (m.air_pos_error_h, m.air_pos_error_h, m.air_pos_error_v)
        omega = (m.air_pos_omega_h, m.air_pos_omega_h, m.air_pos_omega_v)
        vsig = (m.air_vel_error_h, m.air_vel_error_h, m.air_vel_error_v)
        zeta = m.air_pos_damping
        a = min(1.0, dt / m.air_vel_error_tau)
        diffusion = math.sqrt(2.0 * a)
        ko = min(1.0, dt / max(m.vel_sp_overread_tau, 1e-3))
        self._air_rates = dt / max(m.air_ramp, 1e-3), a, ko
        self._air_axes = [
            # q'' = -2 zeta w q' - w^2 q + noise (stationary variance s^2); c walks
            (i, psig[i] > 0.0, -2.0 * zeta * w, w * w, math.sqrt(4.0 * zeta * w * w * w * dt)
             * psig[i], vsig[i] > 0.0, vsig[i] * diffusion)
            for i, w in enumerate(omega)
        ]  # fmt: skip

    def step(
        self,
        dt: float,
        on_ground: bool,
        open_vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Advance by ``dt``; ``open_vel`` is the velocity (ENU) the flight controller
        flies open loop this tick (a velocity setpoint's axes), zero otherwise."""
        if dt != self._dt:
            self._prepare(dt)
        m = self.model
        b, p = self.bias, self.pos
        fixed = self.fixed_bias
        a = self._walk
        draw = self._rng.gauss  # (mu 0, sigma 1)
        for i, walks, kick, tau in self._walk_axes:
            if fixed is not None:
                b[i] = fixed[i]
            elif walks:
                b[i] += -b[i] * a + kick * draw()
            if b[i] or p[i]:
                p[i] += (b[i] - p[i] / tau) * dt
        if self._air_rng is not None:
            self._step_air(dt, on_ground, open_vel)
        lo, hi = m.landed_z_offset
        if lo or hi:
            if on_ground and not self._landed:
                self._landed = True
                self._land_target = self._rng.uniform(lo, hi)
            elif not on_ground:
                self._landed = False
            if self._landed:
                self.land_z += (self._land_target - self.land_z) * min(1.0, dt / m.landed_z_settle)
            elif self.land_z:
                self.land_z -= self.land_z * min(1.0, dt / m.landed_z_fade)

    def _step_air(self, dt: float, on_ground: bool, open_vel: tuple[float, float, float]) -> None:
        rng = self._air_rng
        assert rng is not None
        draw = rng.gauss
        ramp, a, ko = self._air_rates
        self.air = max(0.0, self.air - ramp) if on_ground else min(1.0, self.air + ramp)
        q, qd, c, o = self.air_pos, self.air_pos_rate, self.air_vel, self.overread
        k = self.model.vel_sp_overread
        for i, wanders, damp, w2, kick, walks, vkick in self._air_axes:
            if wanders:
                qd[i] += (damp * qd[i] - w2 * q[i]) * dt + kick * draw()
                q[i] += qd[i] * dt
            if walks:
                c[i] += -c[i] * a + vkick * draw()
            if k:
                o[i] += (k * open_vel[i] - o[i]) * ko

    @property
    def vel_offset(self) -> tuple[float, float, float]:
        """Estimated minus true velocity (ENU m/s): what the velocity loop is off by."""
        b = self.bias
        if self._air_rng is None or self.fixed_bias is not None:
            return b[0], b[1], b[2]
        w = self.air
        c, o = self.air_vel, self.overread
        return b[0] + w * c[0] + o[0], b[1] + w * c[1] + o[1], b[2] + w * c[2] + o[2]

    def mark_boot_ground(self) -> None:
        """At boot the vehicle is on the ground but has not landed: no landing offset yet."""
        self._landed = True
        self._land_target = 0.0

    @property
    def offset(self) -> tuple[float, float, float]:
        """Estimate minus truth (ENU m)."""
        p = self.pos
        if self._air_rng is None:
            return p[0], p[1], p[2] + self.land_z
        w = self.air
        q = self.air_pos
        return p[0] + w * q[0], p[1] + w * q[1], p[2] + w * q[2] + self.land_z

    def gps_noise(self) -> tuple[float, float, float]:
        """One GNSS sample's error (ENU m)."""
        m = self.model
        g = self._rng.gauss
        h = m.gps_noise_h
        v = m.gps_noise_v
        return (
            g(0.0, h) if h > 0.0 else 0.0,
            g(0.0, h) if h > 0.0 else 0.0,
            g(0.0, v) if v > 0.0 else 0.0,
        )
