"""What the drone reads from its telemetry to fly: fresh poses, yaw, the rangefinder,
the distance sensors, the altitude source of a takeoff or landing, and the takeoff
reference (:class:`TakeoffPose`).

A reading older than the drone's ``POSE_MAX_AGE`` (``RANGEFINDER_MAX_AGE`` for the
rangefinder) is no reading: navigation never flies on a stale pose. The drone, its
motion code and its ports share one :class:`Readings`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from nectar_async.errors import NotArmedError, NotConnectedError, TakeoffError
from nectar_async.frames import heading_to_yaw
from nectar_async.telemetry import Topic
from nectar_async.transport.base import TransportTelemetry, VehicleTransport
from nectar_async.types import (
    Attitude,
    DistanceReading,
    GeoPoint,
    LocalPose,
    SensorOrientation,
    Vec3,
    require_finite,
)
from nectar_async.vehicle.targets import LIDAR_ALTITUDE_LIMIT

__all__ = [
    "DroneStatus",
    "Readings",
    "ReadingsHost",
    "TakeoffPose",
    "require_armed",
    "require_ready",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class TakeoffPose:
    """Where the vehicle took off: EKF pose, vision pose, GPS point, rel_alt."""

    local: LocalPose
    vision: LocalPose | None = None
    gps: GeoPoint | None = None
    rel_alt: float | None = None

    @property
    def yaw(self) -> float:
        return self.local.yaw


class ReadingsHost(Protocol):
    """What the readings need from the drone (its limits are read on every call, so a
    drone's own ``POSE_MAX_AGE`` applies)."""

    @property
    def telemetry(self) -> TransportTelemetry: ...

    @property
    def url(self) -> str: ...

    @property
    def POSE_MAX_AGE(self) -> float: ...

    @property
    def RANGEFINDER_MAX_AGE(self) -> float: ...


class DroneStatus(Protocol):
    """The drone's link and arming status, as its helpers read it."""

    @property
    def url(self) -> str: ...

    @property
    def transport(self) -> VehicleTransport: ...

    @property
    def is_ready(self) -> bool: ...

    @property
    def is_armed(self) -> bool: ...


def require_ready(drone: DroneStatus, operation: str) -> None:
    """Raise :class:`NotConnectedError` unless the vehicle can be commanded."""
    if not drone.is_ready:
        t = drone.transport
        raise NotConnectedError(
            f"{operation}: the vehicle at {drone.url} is not ready (transport running: "
            f"{t.is_running}, heartbeat: {t.is_connected}); check the link"
        )


def require_armed(drone: DroneStatus, operation: str) -> None:
    """Raise :class:`NotArmedError` unless the motors are armed."""
    if not drone.is_armed:
        raise NotArmedError(
            f"{operation}: the vehicle at {drone.url} is not armed; call takeoff() first"
        )


class Readings:
    """Fresh readings of one drone's telemetry, and its takeoff reference."""

    def __init__(self, host: ReadingsHost) -> None:
        self._host = host
        self._t = host.telemetry
        self._vision_fallback_warned = False
        self.takeoff: TakeoffPose | None = None
        """Origin of TAKEOFF moves: from ``takeoff()`` or ``set_takeoff_position()``."""

    def fresh(self, topic: Topic[Any], max_age: float) -> Any:
        """The topic's value, or None when it is missing or older than ``max_age`` s."""
        return topic.fresh(max_age)

    def rangefinder(self) -> float | None:
        """A fresh, finite down-facing distance (m), or None."""
        v: float | None = self.fresh(self._t.rangefinder, self._host.RANGEFINDER_MAX_AGE)
        return v if v is not None and math.isfinite(v) else None

    def yaw(self) -> float | None:
        """A fresh yaw (ENU rad): the EKF pose's, else the attitude's, else the compass'."""
        max_age = self._host.POSE_MAX_AGE
        p: LocalPose | None = self.fresh(self._t.local_pose, max_age)
        if p is not None:
            return p.yaw
        a: Attitude | None = self.fresh(self._t.attitude, max_age)
        if a is not None:
            return a.yaw
        h: float | None = self.fresh(self._t.heading, max_age)
        return None if h is None else heading_to_yaw(h)

    def ekf_pose(self) -> LocalPose | None:
        """A fresh EKF local pose, or None."""
        p: LocalPose | None = self.fresh(self._t.local_pose, self._host.POSE_MAX_AGE)
        return p

    def vision_pose(self) -> LocalPose | None:
        """A fresh vision pose, else (with one warning) the EKF local pose."""
        p: LocalPose | None = self.fresh(self._t.vision_pose, self._host.POSE_MAX_AGE)
        if p is None:
            if not self._vision_fallback_warned:
                logger.warning(
                    "pose source VISION: no vision pose (send_vision_pose / VIO); "
                    "navigating on the EKF local pose"
                )
                self._vision_fallback_warned = True
            return self.ekf_pose()
        return p

    def distance_sensors(self) -> Mapping[int, DistanceReading]:
        """Latest reading per distance sensor id."""
        v = self._t.distance_sensors.value
        return {} if v is None else v

    def distance(self, orientation: SensorOrientation) -> DistanceReading | None:
        """Latest reading of a sensor facing ``orientation``, or None."""
        best: DistanceReading | None = None
        for r in self.distance_sensors().values():
            if r.orientation is orientation and (best is None or r.timestamp > best.timestamp):
                best = r
        return best

    def altitude_reader(self, target: float | None) -> Callable[[], float | None]:
        """Altitude source for takeoff/landing detection, chosen once per manoeuvre.

        A fresh down rangefinder (when the target is within its range and the
        LIDAR limit), else the EKF local z, else rel_alt.
        """
        rng = self.rangefinder()
        rng_max = LIDAR_ALTITUDE_LIMIT
        down = self.distance(SensorOrientation.DOWN)
        if down is not None:
            rng_max = min(rng_max, down.max_distance)
        ceiling = target if target is not None else (rng if rng is not None else math.inf)
        if rng is not None and ceiling < 0.9 * rng_max:
            return self.rangefinder
        if self.ekf_pose() is not None:
            return lambda: (lambda p: None if p is None else p.position.z)(self.ekf_pose())
        return lambda: self._t.rel_alt.value

    # takeoff reference -------------------------------------------------------------

    def capture_takeoff(self) -> TakeoffPose:
        """Take the current pose as the takeoff reference."""
        t = self._t
        p = t.local_pose.value
        if p is None:
            p = LocalPose(Vec3(), self.yaw() or 0.0)
            logger.warning("takeoff pose: no EKF local pose yet; using the origin")
        self.takeoff = TakeoffPose(
            local=p, vision=t.vision_pose.value, gps=t.gps.value, rel_alt=t.rel_alt.value
        )
        logger.info(
            "takeoff pose: (%.2f, %.2f, %.2f) yaw %.1f°", p.x, p.y, p.z, math.degrees(p.yaw)
        )
        return self.takeoff

    def takeoff_below(self) -> TakeoffPose:
        """A takeoff pose for a vehicle found in the air: right below it, at home's height
        (``rel_alt`` 0), so that ``takeoff(h)`` goes to ``h`` above home."""
        p, rel = self.ekf_pose(), self._t.rel_alt.value
        if p is None or rel is None:
            missing = "EKF pose" if p is None else "height above home (rel_alt)"
            raise TakeoffError(
                "takeoff on a vehicle already in the air needs its EKF pose and its height "
                f"above home; {self._host.url} has sent no {missing}"
            )
        below = LocalPose(Vec3(p.x, p.y, p.z - rel), p.yaw)
        self.takeoff = TakeoffPose(local=below, gps=self._t.gps.value, rel_alt=0.0)
        logger.info("takeoff pose: %.2f m below the vehicle (home's height)", rel)
        return self.takeoff

    def set_takeoff(self, position: Vec3 | None, yaw: float | None) -> TakeoffPose:
        """The takeoff reference at ``position`` (ENU m) and ``yaw`` (degrees, ENU) in the
        EKF local frame (the current pose's where not given)."""
        t = self._t
        cur = t.local_pose.value
        pos = (position or (cur.position if cur else Vec3())).checked("position")
        if yaw is not None:
            yaw_rad = math.radians(require_finite("yaw", yaw))
        else:
            yaw_rad = cur.yaw if cur else 0.0
        self.takeoff = TakeoffPose(
            local=LocalPose(pos, yaw_rad), gps=t.gps.value, rel_alt=t.rel_alt.value
        )
        return self.takeoff
