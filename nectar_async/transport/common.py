"""Pieces every transport shares: the bounded ``stream()`` fan-out, the rate-limited
logging of the autopilot's status texts, a peer's enumeration values."""

from __future__ import annotations

import contextlib
import logging
from collections import deque
from collections.abc import AsyncIterator, Callable
from enum import Enum

import anyio

__all__ = ["StatusTextLog", "StreamReader", "enum_or", "stream_from"]


def enum_or[E: Enum](cls: type[E], raw: object, default: E) -> E:
    """``cls(raw)``, or ``default`` for a value the peer sent that ``cls`` does not have."""
    try:
        return cls(raw)
    except ValueError:
        return default


TEXT_REPEAT_QUIET = 60.0
"""A STATUSTEXT repeated within this many seconds is logged at DEBUG, not again at its level.
Arming refusals ("PreArm: ...", "Arm: ...", PX4's "Arming denied ...") count as one text: the
SDK's arming wait reports the latest reason in its own lines."""

ARMING_PREFIXES = ("PreArm:", "Arm:", "Arming denied")
_ARMING_REFUSAL = "\x00arming refusal"

SEVERITY_LEVEL = {
    0: logging.CRITICAL,
    1: logging.CRITICAL,
    2: logging.ERROR,
    3: logging.ERROR,
    4: logging.WARNING,
    5: logging.INFO,
    6: logging.INFO,
    7: logging.DEBUG,
}
"""MAV_SEVERITY -> logging level."""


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
    """Every ``(topic, value)`` pushed to a new reader registered in ``sinks`` while
    ``running()``; the oldest items go first when the reader falls behind."""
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
