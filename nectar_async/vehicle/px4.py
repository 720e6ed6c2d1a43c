"""PX4 multirotor semantics: OFFBOARD with the setpoint pump, AUTO.* modes.

See docs/behaviour.md#firmware.

The offboard pump is a task of the drone's task group: it re-sends the last
setpoint at :attr:`Px4Drone.PUMP_RATE_HZ` (hold at the current pose when
idle).

Holding on PX4 is always a *position* setpoint, never a zero velocity: PX4's
velocity loop tracks the estimated velocity, whose error walks by about
±0.15 m/s, so a zero-velocity setpoint lets the vehicle wander by metres,
down to the ground (recorded on PX4 1.16 SIH, ``velocity-hold.md``), and a
velocity setpoint is tracked only loosely (``altitude-in-flight.md`` runs 3-4).
So the pump's idle hold is a position setpoint (the commanded pose), PID moves
hold their ``None`` axes in the SDK's loop, and every velocity (``move_velocity``
and the PID's ticks) goes out as a moving position target with the velocity as
feed-forward (:class:`~nectar_async.vehicle.setpoints.MovingTarget`): the axes
it does not move stay where they were. When the drone's context exits, or the
program dies, the pump stops with it and PX4's own offboard-loss failsafe
(COM_OF_LOSS_T) takes over, unlike a pump that outlives the script.
"""

from __future__ import annotations

import contextlib
import logging

from nectar_async.errors import ControlLostError
from nectar_async.transport.base import SpeedKind
from nectar_async.types import Firmware, LocalTarget
from nectar_async.vehicle.capabilities import Capabilities
from nectar_async.vehicle.drone import VehicleDrone
from nectar_async.vehicle.setpoints import OffboardChannel

__all__ = ["Px4Drone"]

logger = logging.getLogger(__name__)

_SPEED_PARAMS = {
    "horizontal": "MPC_XY_CRUISE",
    "up": "MPC_Z_VEL_MAX_UP",
    "down": "MPC_Z_VEL_MAX_DN",
}


class Px4Drone(VehicleDrone):
    """A PX4 multirotor: OFFBOARD for every SDK motion, fed by the setpoint pump."""

    firmware = Firmware.PX4
    OFFBOARD_MODE = "OFFBOARD"
    PRE_STREAM = 0.6
    """Seconds of setpoints streamed before asking for OFFBOARD (PX4 needs some within 1 s)."""

    _setpoint_channel = OffboardChannel

    @property
    def capabilities(self) -> Capabilities:
        # what the transport cannot carry (uXRCE-DDS: no global setpoints) it declares
        return Capabilities("px4", self._transport.excluded_methods)

    async def _start_stream(self) -> None:
        if self._last_setpoint is None:
            self._last_setpoint = self._hold_setpoint()
        await self._send(self._last_setpoint)
        await self.clock.sleep(self.PRE_STREAM)

    async def _enter_offboard(self) -> None:
        await self._start_stream()
        await self._transport.set_mode(self.OFFBOARD_MODE)

    # ------------------------------------------------------------------ hooks

    async def arm(self) -> None:
        self._require_ready("arm")
        await self._disarm_if_landed_armed()
        self._last_setpoint = self._hold_setpoint()
        if self.mode != self.OFFBOARD_MODE:
            await self._enter_offboard()
        else:
            await self._start_stream()
        await self._transport.arm()

    async def _command_takeoff(self, altitude: float) -> None:
        """Offboard climb: a position setpoint ``altitude`` m above the ground here."""
        p = self._ekf_pose()
        tk = self.takeoff_pose
        if p is None:
            raise RuntimeError("PX4 offboard takeoff needs the EKF local pose")
        ground = tk.local.position.z if tk is not None else p.z
        target = LocalTarget(p.x, p.y, ground + altitude, yaw=p.yaw)
        logger.info("offboard climb to z=%.2f m", target.z)
        if self.mode != self.OFFBOARD_MODE:
            await self._enter_offboard()
        await self._setpoints.position(target)

    async def _command_land(self) -> None:
        self._last_setpoint = self._hold_setpoint()
        await self._transport.set_mode("AUTO.LAND")

    async def _rtl_native(self, altitude: float | None, land: bool) -> None:
        if altitude is not None:
            await self.params.set("RTL_RETURN_ALT", altitude)
        await self.params.set("RTL_LAND_DELAY", 0.0 if land else -1.0)
        self._last_setpoint = self._hold_setpoint()
        await self._transport.set_mode("AUTO.RTL")

    HOLD_MODE = "AUTO.LOITER"
    """PX4's Hold mode: what ``on_exit="hold"`` leaves the vehicle in (it outlives the
    script, unlike an OFFBOARD hold, which the offboard-loss failsafe ends)."""

    async def _exit_hold(self) -> None:
        logger.info("switching to %s (PX4 Hold) before the setpoint pump stops", self.HOLD_MODE)
        await self._transport.set_mode(self.HOLD_MODE)

    async def _ensure_offboard_ready(self) -> None:
        if self.mode != self.OFFBOARD_MODE:
            logger.info("entering OFFBOARD (was %s)", self.mode)
            self._last_setpoint = self._hold_setpoint()
            await self._enter_offboard()

    RESUMABLE_MODES = frozenset({"AUTO.LOITER", "POSCTL", "ALTCTL"})
    """Modes PX4's offboard-loss failsafe may hold in; the SDK re-enters OFFBOARD from them
    when the link comes back (``COM_OBL_RC_ACT`` 0-2 or 5). A failsafe that chose
    AUTO.RTL or AUTO.LAND is not overridden."""

    HEARTBEAT_WAIT: float = 2.5
    """How long to wait for a fresh heartbeat (1 Hz) after the link comes back."""

    async def _resume_after_link_loss(self, operation: str) -> None:
        # the mode shown is the one from before the outage until a new heartbeat arrives
        state = self.telemetry.state
        seq = state.sequence
        with contextlib.suppress(TimeoutError):
            await state.wait_for(lambda _s: state.sequence > seq, self.HEARTBEAT_WAIT)
        mode = self.mode
        if mode == self.OFFBOARD_MODE or not self.is_armed:
            return
        if mode not in self.RESUMABLE_MODES:
            raise ControlLostError(
                f"{operation}: while the link was lost PX4's failsafe switched to {mode}; "
                "the SDK does not override a return or a landing (set COM_OBL_RC_ACT to 5, "
                "Hold, to let missions ride out outages)"
            )
        logger.warning("%s: PX4 is in %s after the link loss; re-entering OFFBOARD", operation,
                       mode)  # fmt: skip
        self._last_setpoint = self._hold_setpoint()
        await self._enter_offboard()

    async def _change_speed(self, speed: float, axis: SpeedKind) -> None:
        await self.params.set(_SPEED_PARAMS[axis], speed)
