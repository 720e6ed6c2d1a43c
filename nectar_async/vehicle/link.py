"""Riding out a lost link inside motions and waits.

Every loop of the vehicle core that waits on the vehicle (the PID loop, setpoint
navigation, the takeoff and landing waits) owns a :class:`LinkWatch`. While the
transport hears nothing from the autopilot the loop holds (the drone's hold
setpoint stays in force: PX4's pump keeps streaming it, ArduPilot keeps its
GUIDED target) and waits; a link that comes back within
the port's ``link.grace`` (the drone's ``LINK_GRACE``) lets the call carry
on (after the firmware has retaken control if a failsafe took it, see
``link.resume``); a link that stays lost raises
:class:`~nectar_async.errors.ConnectionLostError` saying how long it was silent.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

from nectar_async.errors import AutopilotRebootedError, ConnectionLostError

if TYPE_CHECKING:
    from nectar_async.vehicle.ports import FlightPort

__all__ = ["LinkWatch"]

logger = logging.getLogger(__name__)


class LinkWatch:
    """Tracks the link during one motion or wait (see the module docstring)."""

    __slots__ = ("_clock", "_link", "_lost_since", "_operation", "_reboots")

    def __init__(self, port: FlightPort, operation: str) -> None:
        self._link = port.link
        self._clock = port.clock
        self._operation = operation
        self._lost_since: float | None = None
        self._reboots = self._link.reboots

    @property
    def lost(self) -> bool:
        return self._lost_since is not None

    def steady(self) -> bool:
        """The fast path of every tick: connected, not lost before, no reboot since."""
        link = self._link
        return self._lost_since is None and link.connected and link.reboots == self._reboots

    async def ok(self) -> bool:
        """True while the link is up. False while it is lost (the caller holds); raises
        ConnectionLostError once it has been lost for longer than the grace period."""
        link = self._link
        if link.reboots != self._reboots:
            raise AutopilotRebootedError(
                f"{self._operation}: the autopilot at {link.url} rebooted; it comes back on "
                "the ground, disarmed: take off again once it is ready"
            )
        if link.connected:
            if self._lost_since is not None:
                waited = self._clock.monotonic() - self._lost_since
                self._lost_since = None
                logger.info("%s: link back after %.1f s; carrying on", self._operation, waited)
                await link.resume(self._operation)
            return True
        now = self._clock.monotonic()
        if self._lost_since is None:
            self._lost_since = now
            logger.warning(
                "%s: link to %s lost; holding and waiting up to %.0f s for it",
                self._operation,
                link.url,
                link.grace,
            )
        elif now - self._lost_since > link.grace:
            silent = link.silence()
            if not math.isfinite(silent):
                silent = now - self._lost_since
            raise ConnectionLostError(
                f"{self._operation}: the link to {link.url} was lost and did not come back: "
                f"nothing received from the autopilot for {silent:.1f} s"
            )
        return False
