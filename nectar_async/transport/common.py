"""Pieces every transport shares: stream fan-out, status-text logging, enums, quaternions."""

from __future__ import annotations

import contextlib
import logging
import math
from collections import deque
from collections.abc import AsyncIterator, Callable, Sequence
from enum import Enum

import anyio

from nectar_async.frames import ned_yaw_to_enu
from nectar_async.types import Attitude

__all__ = [
    "StatusTextLog",
    "StreamReader",
    "attitude_from_ned",
    "enum_or",
    "euler_from_quaternion",
    "finite_or_none",
    "located",
    "quaternion_from_euler",
    "stream_from",
]


def enum_or[E: Enum](cls: type[E], raw: object, default: E) -> E:
    """``cls(raw)``, or ``default`` for a value the peer sent that ``cls`` does not have."""
    try:
        return cls(raw)
    except ValueError:
        return default


def finite_or_none(value: float) -> float | None:
    """``value``, or None when it is not finite (a field the peer left unset)."""
    return value if math.isfinite(value) else None


def located(latitude: float, longitude: float, altitude: float) -> bool:
    """A position to publish: finite, and not (0, 0) (a position sent before the fix)."""
    finite = math.isfinite(latitude) and math.isfinite(longitude) and math.isfinite(altitude)
    return finite and not (latitude == 0.0 and longitude == 0.0)


def euler_from_quaternion(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a quaternion (ZYX, its own frames); ``ValueError`` for a bad one."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"not a rotation quaternion: ({w}, {x}, {y}, {z})")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def attitude_from_ned(
    roll: float, pitch: float, yaw: float, rates_frd: Sequence[float], timestamp: float
) -> tuple[Attitude, float]:
    """FRD/NED angles and rates (rad, rad/s) -> an FLU/ENU Attitude, the heading [0, 360)."""
    p, q, r = rates_frd
    att = Attitude(roll, -pitch, ned_yaw_to_enu(yaw), p, -q, -r, timestamp)
    return att, math.degrees(yaw) % 360.0


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """(w, x, y, z) of ZYX roll, pitch and yaw (the convention of ROS and PX4)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


TEXT_REPEAT_QUIET = 60.0
"""A STATUSTEXT repeated within this many seconds is logged at DEBUG, not again at its level.
Arming refusals ("PreArm: ...", "Arm: ...", PX4's "Arming denied ...") count as one text: the
SDK's arming wait reports the latest reason in its own lines."""

ARMING_PREFIXES = ("PreArm:", "Arm:", "Arming denied")
_ARMING_REFUSAL = "\x00arming refusal"

_LEVELS = (logging.CRITICAL, logging.ERROR, logging.WARNING, logging.INFO, logging.DEBUG)
SEVERITY_LEVEL = dict(enumerate(_LEVELS[i] for i in (0, 0, 1, 1, 2, 3, 3, 4)))
"""MAV_SEVERITY (0 emergency, 1 alert, ... 7 debug) -> logging level."""


class StreamReader:
    """One ``stream()`` reader: a bounded deque and a wake-up event."""

    __slots__ = ("dropped", "event", "items")

    def __init__(self, maxlen: int) -> None:
        self.items: deque[tuple[str, object]] = deque(maxlen=maxlen)
        self.event = anyio.Event()
        self.dropped = 0

    def push(self, name: str, value: object) -> None:
        items = self.items
        if len(items) == items.maxlen:
            self.dropped += 1
        items.append((name, value))
        if not self.event.is_set():
            self.event.set()


async def stream_from(
    sinks: list[StreamReader], maxlen: int, running: Callable[[], bool]
) -> AsyncIterator[tuple[str, object]]:
    """Every ``(topic, value)`` pushed to a new reader in ``sinks`` while ``running()``."""
    reader = StreamReader(maxlen)
    sinks.append(reader)
    try:
        while True:
            while reader.items:
                yield reader.items.popleft()
            if not running():
                return
            await reader.event.wait()
            reader.event = anyio.Event()
    finally:
        with contextlib.suppress(ValueError):
            sinks.remove(reader)


class StatusTextLog:
    """Logs the autopilot's texts once, their repeats quietly (an autopilot repeats its
    refusals: ArduPilot a PreArm line every 30 s and one per arming attempt)."""

    __slots__ = ("_logged", "_logger")

    def __init__(self, log: logging.Logger) -> None:
        self._logger = log
        self._logged: dict[str, float] = {}

    def log(self, system_id: object, text: str, severity: int, now: float) -> None:
        key = _ARMING_REFUSAL if text.startswith(ARMING_PREFIXES) else text
        last = self._logged.get(key)
        repeat = last is not None and now - last < TEXT_REPEAT_QUIET
        if not repeat:
            self._logged[key] = now
            if len(self._logged) > 64:
                self._logged.pop(next(iter(self._logged)))
        level = logging.DEBUG if repeat else SEVERITY_LEVEL.get(severity, logging.INFO)
        self._logger.log(level, "autopilot %s: %s", system_id, text)
