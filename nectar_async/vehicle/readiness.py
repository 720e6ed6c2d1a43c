"""Telemetry readiness: the streams a motion needs, and bounded waits for them
(docs/behaviour.md#connection).

A heartbeat says the autopilot is there; it does not say that its GPS fix, EKF pose or
home position have arrived. ``connect()`` waits (briefly, with progress logs) for the
streams the default motions need, and every motion call waits, within its own timeout,
for the streams *it* needs before it computes a target. A stream that does not come
raises :class:`~nectar_async.errors.TelemetryNotReadyError` naming it: the link is up,
so it is not a ``NotConnectedError``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Protocol

from nectar_async.clock import Clock
from nectar_async.errors import TelemetryNotReadyError
from nectar_async.transport.base import TransportTelemetry
from nectar_async.types import NavigationMethod, PoseSource


class VehicleDrone(Protocol):
    """What the readiness waits read of a drone (:class:`~nectar_async.vehicle.VehicleDrone`
    has it; a protocol, so this module does not import the drone that imports it)."""

    pose_source: PoseSource
    clock: Clock
    POSE_MAX_AGE: float

    @property
    def telemetry(self) -> TransportTelemetry: ...

    @property
    def url(self) -> str: ...


__all__ = [
    "CONNECT_READY_WAIT",
    "MOTION_READY_WAIT",
    "READY_POLL",
    "await_connect_telemetry",
    "await_motion_telemetry",
    "connect_streams",
    "missing_streams",
    "motion_streams",
    "motion_wait",
    "wait_for_streams",
]

logger = logging.getLogger(__name__)

CONNECT_READY_WAIT = 3.0
"""Longest time (s) ``connect()`` waits, after the heartbeat, for the streams of
:func:`connect_streams` (never longer than its ``timeout``). What has not arrived by then
is logged; the motions that need it wait for it themselves."""

MOTION_READY_WAIT = 10.0
"""Longest time (s) a motion waits for a missing stream before it raises
``TelemetryNotReadyError`` (never longer than the motion's own ``timeout``)."""

READY_POLL = 0.05
"""Poll period (s) of the readiness waits."""

_REPORT_INTERVAL = 1.0

_YAW_STREAMS = ("local_pose", "attitude", "heading")
"""Any one of these gives the heading a GPS-frame PID move needs."""


def motion_streams(
    operation: str, pose_source: PoseSource, method: NavigationMethod | None
) -> tuple[str, ...]:
    """The telemetry topics ``operation`` (``move_to``, ``move_to_gps``) needs with
    ``method`` on a drone whose pose source is ``pose_source``.

    ``"yaw"`` stands for any heading source (EKF pose, attitude or compass heading).
    """
    ekf = method in (NavigationMethod.PID_EKF, NavigationMethod.POSITION)
    if operation == "move_to_gps":
        if method is NavigationMethod.POSITION_GLOBAL:
            return ("gps", "home")
        if method is NavigationMethod.PID_EKF:
            return ("gps", "rel_alt", "local_pose")
        return ("gps", "rel_alt", "yaw")
    if method is NavigationMethod.POSITION_GLOBAL:
        return ("gps", "rel_alt", "yaw", "home")
    if ekf or pose_source is PoseSource.VISION:
        return ("local_pose",)
    return ("gps", "rel_alt", "yaw")


def connect_streams(pose_source: PoseSource) -> tuple[str, ...]:
    """What ``connect()`` waits for: the streams of a default ``move_to`` (PID on the pose
    source) and the EKF pose (takeoff and landing detection, holds)."""
    if pose_source is PoseSource.VISION:
        return ("local_pose",)
    return ("local_pose", "gps", "rel_alt")


def missing_streams(
    telemetry: TransportTelemetry, streams: Sequence[str], max_age: float
) -> list[str]:
    """The names in ``streams`` with no value, or none newer than ``max_age`` seconds."""
    missing: list[str] = []
    for name in streams:
        names = _YAW_STREAMS if name == "yaw" else (name,)
        if not any(_fresh(telemetry, n, max_age) for n in names):
            missing.append(name)
    return missing


def _fresh(telemetry: TransportTelemetry, name: str, max_age: float) -> bool:
    topic = getattr(telemetry, name)
    if topic.value is None:
        return False
    if name == "home":  # sent once (or at 1 Hz): any value will do
        return True
    return bool(topic.age() <= max_age)


async def wait_for_streams(
    telemetry: TransportTelemetry,
    streams: Sequence[str],
    *,
    timeout: float,
    operation: str,
    url: str,
    clock: Clock,
    max_age: float = 1.0,
    raise_missing: bool = True,
) -> list[str]:
    """Wait up to ``timeout`` s until every stream in ``streams`` has a fresh value.

    Returns at once when they all have one (the usual case: no wait at all). Logs what
    it waits for when it starts, every second, and when done. When ``timeout`` runs out
    it raises :class:`TelemetryNotReadyError` naming the missing streams, or with
    ``raise_missing=False`` returns their names (empty when all arrived).
    """
    missing = missing_streams(telemetry, streams, max_age)
    if not missing:
        return []
    started = clock.monotonic()
    deadline = started + max(0.0, timeout)
    logger.info(
        "%s: waiting up to %.1f s for telemetry from %s: %s",
        operation,
        timeout,
        url,
        ", ".join(missing),
    )
    next_report = started + _REPORT_INTERVAL
    while True:
        now = clock.monotonic()
        if now >= deadline:
            break
        await clock.sleep(min(READY_POLL, deadline - now))
        missing = missing_streams(telemetry, streams, max_age)
        now = clock.monotonic()
        if not missing:
            logger.info("%s: telemetry ready after %.1f s", operation, now - started)
            return []
        if now >= next_report:
            logger.info(
                "%s: still waiting for %s (%.0f s of %.0f)",
                operation,
                ", ".join(missing),
                now - started,
                timeout,
            )
            next_report += _REPORT_INTERVAL
    if not raise_missing:
        return missing
    raise TelemetryNotReadyError(
        f"{operation}: no {' / '.join(_describe(m) for m in missing)} from {url} within "
        f"{timeout:.1f} s, although the autopilot is heard; wait for its GPS fix / EKF "
        "(the autopilot's status texts say why), or check that it sends these streams",
        tuple(missing),
    )


_DESCRIPTIONS = {
    "gps": "GPS position ('gps': GLOBAL_POSITION_INT)",
    "rel_alt": "relative altitude ('rel_alt')",
    "local_pose": "EKF local pose ('local_pose': LOCAL_POSITION_NED)",
    "home": "home position ('home': HOME_POSITION)",
    "yaw": "heading ('local_pose', 'attitude' or 'heading')",
}


def _describe(name: str) -> str:
    return _DESCRIPTIONS.get(name, repr(name))


def motion_wait(timeout: float) -> float:
    """How long a motion with ``timeout`` waits for missing telemetry."""
    return min(MOTION_READY_WAIT, timeout) if math.isfinite(timeout) else MOTION_READY_WAIT


async def await_motion_telemetry(
    drone: VehicleDrone, operation: str, method: NavigationMethod, timeout: float
) -> None:
    """Before ``operation`` computes its target: wait (up to :func:`motion_wait` of its
    ``timeout``) for the streams it needs; ``TelemetryNotReadyError`` naming them after."""
    await wait_for_streams(
        drone.telemetry,
        motion_streams(operation, drone.pose_source, method),
        timeout=motion_wait(timeout),
        operation=operation,
        url=drone.url,
        clock=drone.clock,
        max_age=drone.POSE_MAX_AGE,
    )


async def await_connect_telemetry(drone: VehicleDrone, timeout: float) -> list[str]:
    """What ``connect()`` does after the heartbeat: wait up to ``min(timeout,
    CONNECT_READY_WAIT)`` for :func:`connect_streams` (and the home position, which not
    every firmware sends before a GPS fix). Never raises for a missing stream: a vehicle
    that is still booting gets its GPS fix later, and the motion that needs it waits for
    it. Returns the streams still missing (logged as a warning)."""
    budget = min(timeout, CONNECT_READY_WAIT)
    started = drone.clock.monotonic()
    missing = await wait_for_streams(
        drone.telemetry,
        connect_streams(drone.pose_source),
        timeout=budget,
        operation="connect",
        url=drone.url,
        clock=drone.clock,
        max_age=drone.POSE_MAX_AGE,
        raise_missing=False,
    )
    if missing:
        logger.warning(
            "connected to %s, but no %s yet after %.1f s (the autopilot may still be "
            "booting or have no GPS fix): motions that need them wait up to %.0f s each, "
            "then raise TelemetryNotReadyError",
            drone.url,
            ", ".join(missing),
            budget,
            MOTION_READY_WAIT,
        )
        return missing
    left = budget - (drone.clock.monotonic() - started)
    if drone.pose_source is PoseSource.GPS and left > 0:  # home: sent when known
        await wait_for_streams(
            drone.telemetry,
            ("home",),
            timeout=min(left, 1.5),
            operation="connect",
            url=drone.url,
            clock=drone.clock,
            raise_missing=False,
        )
    return []
