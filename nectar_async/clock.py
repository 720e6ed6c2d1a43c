"""Monotonic time and sleeping behind one small interface.

The vehicle core never calls ``time`` or ``anyio.sleep`` directly: it asks its
clock, so tests (and a simulator in the same process) can share one.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

import anyio

__all__ = ["Clock", "SystemClock", "system_clock"]


@runtime_checkable
class Clock(Protocol):
    """Monotonic seconds and sleeping on the same time base."""

    def monotonic(self) -> float:
        """Seconds on a monotonic time base."""
        ...

    async def sleep(self, seconds: float) -> None:
        """Sleep for ``seconds`` (0 or negative: just yield)."""
        ...

    async def sleep_until(self, deadline: float) -> None:
        """Sleep until ``monotonic() >= deadline``."""
        ...


class SystemClock:
    """The real clock: ``time.monotonic`` and ``anyio.sleep``."""

    __slots__ = ()

    def monotonic(self) -> float:
        return time.monotonic()

    async def sleep(self, seconds: float) -> None:
        await anyio.sleep(max(0.0, seconds))

    async def sleep_until(self, deadline: float) -> None:
        await anyio.sleep(max(0.0, deadline - time.monotonic()))


system_clock = SystemClock()
"""The shared real clock (stateless, safe to share between vehicles)."""
