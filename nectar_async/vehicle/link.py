"""Riding out a lost link inside motions and waits.

Every loop of the vehicle core that waits on the vehicle (the PID loop, setpoint
navigation, the takeoff and landing waits) owns a :class:`LinkWatch`. While the
transport hears nothing from the autopilot the loop holds (the drone's hold
setpoint stays in force: PX4's pump keeps streaming it, ArduPilot keeps its
GUIDED target) and waits; a link that comes back within
:attr:`~nectar_async.vehicle.drone.VehicleDrone.LINK_GRACE` lets the call carry
on (after the firmware has retaken control if a failsafe took it, see
``_resume_after_link_loss``); a link that stays lost raises
:class:`~nectar_async.errors.ConnectionLostError` saying how long it was silent.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

from nectar_async.errors import AutopilotRebootedError, ConnectionLostError

if TYPE_CHECKING:
    from nectar_async.vehicle.drone import VehicleDrone

__all__ = ["LinkWatch"]

logger = logging.getLogger(__name__)


class LinkWatch:
    """Tracks the link during one motion or wait (see the module docstring)."""

    __slots__ = ("_drone", "_lost_since", "_operation", "_reboots", "_transport")

    def __init__(self, drone: VehicleDrone, operation: str) -> None:
        self._drone = drone
        self._transport = drone.transport
        self._operation = operation
        self._lost_since: float | None = None
        self._reboots = self._transport.reboots

    @property
    def lost(self) -> bool:
        return self._lost_since is not None

    def steady(self) -> bool:
        """The fast path of every tick: connected, not lost before, no reboot since."""
        return (
            self._lost_since is None
            and self._drone.is_fcu_connected
            and self._transport.reboots == self._reboots
        )

    async def ok(self) -> bool:
        """True while the link is up. False while it is lost (the caller holds); raises
        ConnectionLostError once it has been lost for longer than the grace period."""
        drone = self._drone
        if self._transport.reboots != self._reboots:
            raise AutopilotRebootedError(
                f"{self._operation}: the autopilot at {drone.url} rebooted; it comes back on "
                "the ground, disarmed: take off again once it is ready"
            )
        if drone.is_fcu_connected:
            if self._lost_since is not None:
                waited = drone.clock.monotonic() - self._lost_since
                self._lost_since = None
                logger.info("%s: link back after %.1f s; carrying on", self._operation, waited)
                await drone._resume_after_link_loss(self._operation)
            return True
        now = drone.clock.monotonic()
        if self._lost_since is None:
            self._lost_since = now
            logger.warning(
                "%s: link to %s lost; holding and waiting up to %.0f s for it",
                self._operation,
                drone.url,
                drone.LINK_GRACE,
            )
        elif now - self._lost_since > drone.LINK_GRACE:
            silent = drone.transport.silence()
            if not math.isfinite(silent):
                silent = now - self._lost_since
            raise ConnectionLostError(
                f"{self._operation}: the link to {drone.url} was lost and did not come back: "
                f"nothing received from the autopilot for {silent:.1f} s"
            )
        return False
