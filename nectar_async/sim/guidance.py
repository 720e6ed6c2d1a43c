"""The guidance the personalities fly (docs/simulator.md, "Physics and guidance")."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from .physics import Body, Guidance, Limits


@dataclass
class Setpoint:
    """A parsed SET_POSITION_TARGET_* in the estimate's ENU frame."""

    pos: tuple[float, float, float] | None
    vel: tuple[float, float, float] | None
    yaw: float | None  # NED heading rad
    yaw_rate: float | None
    frame: int
    type_mask: int
    t: float
    global_target: tuple[float, float, float] | None = None  # lat, lon, alt as sent
    z_pos: float | None = None  # mixed mask: height as a position (ENU up), ``vel`` horizontal


class GuidanceMixin:
    """Part of :class:`.autopilot.Autopilot` (which holds this state and the limits)."""

    body: Body
    guid: Guidance
    hold_pos: tuple[float, float, float] | None
    hold_yaw: float | None
    cmd_yaw: tuple[float, float] | None  # (target, rate) from CONDITION_YAW
    limits: Callable[[], Limits]

    def hold(self, lim: Limits | None = None) -> None:
        """Hold the position (and heading) captured when the hold began."""
        hold_pos, hold_yaw = self._capture_hold()
        self._steer("pos", hold_pos, None, "angle", hold_yaw, None, lim)

    def _steer(
        self,
        kind: str,
        pos: tuple[float, float, float],
        z_rate: float | None,
        yaw_kind: str,
        yaw: float,
        yaw_rate: float | None,
        lim: Limits | None,
        vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Set the guidance (``yaw_rate`` None: the previous one stays)."""
        g = self.guid
        g.kind = kind
        g.pos = pos
        g.vel = vel
        g.z_rate = z_rate
        self._apply_yaw_cmd(g, yaw_kind, yaw)
        if yaw_rate is not None:
            g.yaw_rate = yaw_rate
        g.limits = lim or self.limits()

    def _capture_hold(self) -> tuple[tuple[float, float, float], float]:
        """The hold point and heading, captured (braking point, current heading) if unset."""
        if self.hold_pos is None:
            self.hold_pos = self._braking_point()
        if self.hold_yaw is None:
            self.hold_yaw = self.body.psi
        return self.hold_pos, self.hold_yaw

    def _braking_point(self) -> tuple[float, float, float]:
        b = self.body
        ex, ey, ez = b.est
        lim = self.limits()
        sp = math.hypot(b.vx, b.vy)
        if sp < 0.05:
            return ex, ey, ez
        d = sp * sp / (2.0 * max(lim.accel_h, 0.5))
        return ex + b.vx / sp * d, ey + b.vy / sp * d, ez + b.vz * 0.2

    def clear_hold(self) -> None:
        self.hold_pos = None
        self.hold_yaw = None

    def _apply_yaw_cmd(self, g: Guidance, kind: str, yaw: float = 0.0) -> None:
        """Yaw command, overridden by an active CONDITION_YAW."""
        if self.cmd_yaw is not None:
            g.yaw_kind = "angle"
            g.yaw = self.cmd_yaw[0]
            return
        g.yaw_kind = kind
        g.yaw = yaw

    def descend_in_place(self, rate: float, lim: Limits | None = None) -> None:
        """Vertical descent at ``rate`` m/s (positive), holding x/y."""
        hold_pos, hold_yaw = self._capture_hold()
        lm = lim or self.limits()
        lm = replace(lm, speed_dn=max(lm.speed_dn, abs(rate)))
        pos = (hold_pos[0], hold_pos[1], self.body.est[2])
        self._steer("pos", pos, -abs(rate), "angle", hold_yaw, None, lm)

    def goto(
        self,
        pos: tuple[float, float, float],
        yaw_kind: str,
        yaw: float = 0.0,
        yaw_rate: float = 0.0,
        lim: Limits | None = None,
        vel_ff: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self._steer("pos", pos, None, yaw_kind, yaw, yaw_rate, lim, vel_ff)

    def fly_velocity(
        self,
        vel: tuple[float, float, float],
        yaw_kind: str,
        yaw: float = 0.0,
        yaw_rate: float = 0.0,
        lim: Limits | None = None,
        z_pos: float | None = None,
    ) -> None:
        self.guid.z_pos = z_pos
        self._steer("vel", self.body.est, None, yaw_kind, yaw, yaw_rate, lim, vel)

    def idle(self) -> None:
        g = self.guid
        g.kind = "idle"
        g.z_rate = None
        g.vel = (0.0, 0.0, 0.0)

    def track_setpoint(self, sp: Setpoint, lim: Limits, travel_yaw: bool) -> None:
        """Follow a client setpoint (position and/or velocity, yaw or yaw rate)."""
        if sp.yaw is not None:
            yk, yaw, rate = "angle", sp.yaw, 0.0
        elif sp.yaw_rate is not None:
            yk, yaw, rate = "rate", 0.0, sp.yaw_rate
        elif travel_yaw:
            yk, yaw, rate = "travel", 0.0, 0.0
        else:
            if self.hold_yaw is None:
                self.hold_yaw = self.body.psi
            yk, yaw, rate = "angle", self.hold_yaw, 0.0
        if yk != "angle" or sp.yaw is not None:
            self.hold_yaw = None
        if sp.pos is not None:
            self.goto(sp.pos, yk, yaw, rate, lim, sp.vel or (0.0, 0.0, 0.0))
        elif sp.vel is not None:
            self.fly_velocity(sp.vel, yk, yaw, rate, lim, sp.z_pos)
        else:
            self.hold(lim)
            self.guid.yaw_kind = yk
            self.guid.yaw = yaw
            self.guid.yaw_rate = rate
        if yk == "rate":
            self.guid.yaw_kind = "rate"
