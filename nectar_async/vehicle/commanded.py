"""Hold what was commanded, not what was found (docs/behaviour.md#holding).

The height a mission holds is the last height it *commanded*: the takeoff target
first, then each ``z`` a motion asked for. A motion with ``z=None``, the hold between
motions and the end of a ``move_velocity`` with ``vz == 0`` all hold that height; the
same for the horizontal position and the heading after a motion that arrived: the hold
is the target that was reached, not the place where braking ended.

Taking "the value the vehicle happens to have" instead adds the estimator's error and
the last move's overshoot to every following target: on real PX4 the height held
between four ``z=None`` moves went 2.09 -> 2.67 -> 2.60 -> 2.94 m while the mission never
asked to change height (``px4-sih-1.16/altitude-in-flight.md``, run 2), where PX4's own
position hold keeps its estimate within about ±0.25 m of one setpoint for 70 s (run 1).

The commanded pose is kept in the EKF local frame (the frame the autopilot holds
positions in). A move that runs in another frame (GPS east/north + ``rel_alt``, a
vision pose) converts it through the offset between that frame and the EKF at the
move's start: both are outputs of one estimator, so the offset is constant (on PX4
``ekf_up - rel_alt`` is a constant 0.2 m, home being set at arming) and the held height
never switches reference on the way.

An interrupted or timed-out motion, a landing, a return, a disarm or a velocity without
an end forget what they leave uncertain: the vehicle then holds where it is, as before.
A commanded value the vehicle is far from (:attr:`CommandedPose.MAX_H` /
:attr:`~CommandedPose.MAX_V` / :attr:`~CommandedPose.MAX_YAW`: something else moved it)
is dropped with a warning rather than flown back to.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from nectar_async.frames import wrap_pi
from nectar_async.types import LocalPose, LocalTarget, Vec3
from nectar_async.vehicle.targets import ReferencePose

__all__ = ["Commanded", "CommandedPose", "FrameOffset"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Commanded:
    """Where the mission last told the vehicle to be, in the EKF local frame (ENU m,
    ENU rad); None on what it does not hold."""

    xy: tuple[float, float] | None = None
    z: float | None = None
    yaw: float | None = None

    @property
    def complete(self) -> bool:
        return self.xy is not None and self.z is not None and self.yaw is not None


@dataclass(frozen=True, slots=True)
class FrameOffset:
    """A move's frame minus the EKF local frame (position m, yaw rad) at its start."""

    position: Vec3
    yaw: float

    @classmethod
    def between(cls, frame: ReferencePose, ekf: LocalPose) -> FrameOffset:
        return cls(frame.position - ekf.position, wrap_pi(frame.yaw - ekf.yaw))


class CommandedPose:
    """The drone's commanded pose: set by motions that arrived, read by the next ones."""

    MAX_H: float = 1.5
    """A commanded horizontal position further than this (m) from the vehicle is dropped."""
    MAX_V: float = 1.0
    """A commanded height further than this (m) from the vehicle is dropped."""
    MAX_YAW: float = math.radians(20.0)
    """A commanded heading further than this (rad) from the vehicle's is dropped."""

    def __init__(self) -> None:
        self.value = Commanded()

    def forget(self, *, horizontal: bool = True, vertical: bool = True, yaw: bool = True) -> None:
        c = self.value
        self.value = Commanded(
            None if horizontal else c.xy, None if vertical else c.z, None if yaw else c.yaw
        )

    def set(
        self,
        *,
        xy: tuple[float, float] | None = None,
        z: float | None = None,
        yaw: float | None = None,
    ) -> None:
        """Record what a motion commanded (None: keep what was there)."""
        c = self.value
        self.value = Commanded(
            c.xy if xy is None else xy,
            c.z if z is None else z,
            c.yaw if yaw is None else wrap_pi(yaw),
        )

    # ------------------------------------------------------------------ reading

    def reference(
        self, current: ReferencePose, ekf: LocalPose | None
    ) -> tuple[ReferencePose, FrameOffset | None]:
        """The reference of a move in its frame: ``current`` with every commanded axis
        replaced by the commanded value (converted into the frame), and the frame's offset
        from the EKF (None without an EKF pose: nothing can be converted)."""
        if ekf is None:
            return current, None
        off = FrameOffset.between(current, ekf)
        c = self.value
        pos = current.position
        x, y, z, yaw = pos.x, pos.y, pos.z, current.yaw
        if c.xy is not None:
            d = math.hypot(c.xy[0] - ekf.x, c.xy[1] - ekf.y)
            if d <= self.MAX_H:
                x, y = c.xy[0] + off.position.x, c.xy[1] + off.position.y
            else:
                logger.warning(
                    "the vehicle is %.1f m from where it was told to be; holding where it is",
                    d,
                )
                self.forget(vertical=False, yaw=False)
        if c.z is not None:
            d = abs(c.z - ekf.z)
            if d <= self.MAX_V:
                z = c.z + off.position.z
            else:
                logger.warning(
                    "the vehicle is %.1f m off the commanded height; holding the height it has",
                    d,
                )
                self.forget(horizontal=False, yaw=False)
        if c.yaw is not None:
            d = abs(wrap_pi(c.yaw - ekf.yaw))
            if d <= self.MAX_YAW:
                yaw = wrap_pi(c.yaw + off.yaw)
            else:
                self.forget(horizontal=False, vertical=False)
        return ReferencePose(Vec3(x, y, z), yaw), off

    def commit(self, position: Vec3, yaw: float, off: FrameOffset | None) -> None:
        """A motion arrived at ``position`` / ``yaw`` (in the move's frame): that is now
        where the vehicle is told to be."""
        if off is None:
            self.value = Commanded()
            return
        p = position - off.position
        self.value = Commanded((p.x, p.y), p.z, wrap_pi(yaw - off.yaw))

    def hold_target(self, fallback: LocalTarget | None) -> LocalTarget | None:
        """A hold: the commanded pose where known, ``fallback`` (where the vehicle can stop)
        on the rest; None when neither says anything."""
        c = self.value
        if c.complete:
            assert c.xy is not None and c.z is not None
            return LocalTarget(c.xy[0], c.xy[1], c.z, yaw=c.yaw)
        if fallback is None:
            return None
        x, y = c.xy if c.xy is not None else (fallback.x, fallback.y)
        z = c.z if c.z is not None else fallback.z
        yaw = c.yaw if c.yaw is not None else fallback.yaw
        return LocalTarget(x, y, z, yaw=yaw)
