"""Estimator and GNSS imperfections, fitted to the recordings.

A perfect simulator hides real bugs: on real PX4 SIH a zero-velocity OFFBOARD
setpoint does not hold the vehicle, because the velocity controller tracks the
*estimated* velocity and that estimate is off by a slowly walking error of
about ±0.15 m/s (``data/px4-sih-1.16/velocity-hold.md``: 1.6 m down to the
ground within 10 s, 4 m sideways in 40 s). Position setpoints hold, within the
EKF's position error. ArduPilot SITL's estimate and GPS are essentially perfect
(``data/ardupilot-copter-4.7-sitl/velocity-hold.md``) and its GUIDED velocity
control integrates the velocity into a position target, so it holds anyway.

The model, per ENU axis, advanced every tick:

* velocity-estimate error ``b``: an Ornstein-Uhlenbeck process (stationary
  1-sigma ``vel_error_h`` / ``vel_error_v``, correlation time
  ``vel_error_tau``). The flight controller's velocity loop sees
  ``v_true + b``; a velocity setpoint of zero leaves the truth moving at
  ``-b``.
* position-estimate error ``p``: the velocity error integrated, pulled back by
  position fusion with time constant ``fuse_tau_*``
  (``dp/dt = b - p / tau``): a position hold holds the estimate, and the truth
  sits ``-p`` from it (a few decimetres, slowly varying).
* after a landing (PX4) the EKF altitude settles ``landed_z_offset`` metres off
  (recorded -0.4 to -1.1 m), fading once airborne (``landed_z_fade`` s).
* GPS_RAW_INT noise, white per sample, separate from the EKF output
  (PX4 SIH: altitude 1-sigma 0.51 m, horizontal about 0.2 m per axis, measured
  on the ground in ``offboard-flight.tlog``); GLOBAL_POSITION_INT is the EKF.

Every draw comes from the vehicle's seeded RNG, so runs are reproducible;
``VehicleOptions(ideal=True)`` turns everything off.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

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

    @property
    def is_ideal(self) -> bool:
        return (
            self.vel_error_h == 0.0
            and self.vel_error_v == 0.0
            and self.landed_z_offset == (0.0, 0.0)
            and self.gps_noise_h == 0.0
            and self.gps_noise_v == 0.0
        )


IDEAL = EstimatorModel()
"""A perfect estimate and a noise-free GNSS (``ideal=True``)."""

PX4_SIH = EstimatorModel(
    vel_error_h=0.08,
    vel_error_v=0.08,
    landed_z_offset=(-1.1, -0.4),
    gps_noise_h=0.2,
    gps_noise_v=0.5,
)
"""PX4 1.16 SIH as recorded: walking velocity estimate (about ±0.15 m/s), EKF
position within a few decimetres of the truth (altitude 1-sigma about 0.12 m,
0.13 m measured on the ground), EKF z -0.4..-1.1 m after landing, noisy GNSS."""

ARDUPILOT_SITL = EstimatorModel(vel_error_h=0.02, vel_error_v=0.01)
"""ArduPilot 4.7 SITL as recorded: an estimate within a few centimetres of the
truth, and SITL's default GPS has no noise (GPS_RAW_INT equals SIMSTATE)."""


class EstimatorError:
    """The current estimator error of one vehicle (see the module docstring)."""

    __slots__ = (
        "_land_target",
        "_landed",
        "_rng",
        "bias",
        "fixed_bias",
        "land_z",
        "model",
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
        # start from a draw of the stationary distribution, as a vehicle that has been up a while
        m = model
        sig = (m.vel_error_h, m.vel_error_h, m.vel_error_v)
        taus = (m.fuse_tau_h, m.fuse_tau_h, m.fuse_tau_v)
        for i in range(3):
            if sig[i] > 0.0:
                self.bias[i] = rng.gauss(0.0, sig[i])
                self.pos[i] = self.bias[i] * taus[i]

    def step(self, dt: float, on_ground: bool) -> None:
        m = self.model
        b, p = self.bias, self.pos
        fixed = self.fixed_bias
        sig = (m.vel_error_h, m.vel_error_h, m.vel_error_v)
        taus = (m.fuse_tau_h, m.fuse_tau_h, m.fuse_tau_v)
        a = min(1.0, dt / m.vel_error_tau)
        diffusion = math.sqrt(2.0 * a)
        gauss = self._rng.gauss
        for i in range(3):
            if fixed is not None:
                b[i] = fixed[i]
            elif sig[i] > 0.0:
                b[i] += -b[i] * a + sig[i] * diffusion * gauss(0.0, 1.0)
            if b[i] or p[i]:
                p[i] += (b[i] - p[i] / taus[i]) * dt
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

    def mark_boot_ground(self) -> None:
        """At boot the vehicle is on the ground but has not landed: no landing offset yet."""
        self._landed = True
        self._land_target = 0.0

    @property
    def offset(self) -> tuple[float, float, float]:
        """Estimate minus truth (ENU m)."""
        p = self.pos
        return p[0], p[1], p[2] + self.land_z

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
