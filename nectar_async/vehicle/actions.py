"""The drone's actions: takeoff, land, return (rtl) and the ``on_exit`` action
(docs/behaviour.md#takeoff, #landing, #rtl, #on-exit).

Each checks its inputs, then hands the manoeuvre to the sequencer (takeoff, landing
detection) or to the motions (an RTL that navigates home), under the motion guard that
holds the vehicle when the call is interrupted. The drone owns one :class:`Actions` and
forwards its public calls to it.
"""

from __future__ import annotations

import logging
from typing import Protocol

import anyio

from nectar_async.clock import Clock
from nectar_async.types import MoveReference, NavigationMethod, RTLMethod, require_finite
from nectar_async.vehicle.commanded import CommandedPose
from nectar_async.vehicle.limits import check_ceiling, check_retries
from nectar_async.vehicle.motion import (
    FirmwareControl,
    Motion,
    MotionHost,
    done_or_raise,
    positive,
)
from nectar_async.vehicle.navigator import VehicleNavigator
from nectar_async.vehicle.options import ExitAction
from nectar_async.vehicle.readings import Readings, require_ready
from nectar_async.vehicle.sequencer import FlightSequencer
from nectar_async.vehicle.setpoints import SetpointChannel

__all__ = ["Actions", "ActionsHost"]

logger = logging.getLogger(__name__)


class ActionsHost(MotionHost, Protocol):
    """The drone as its actions see it: what its motions see, and its sequencer, exit
    timeout, in-air state and mode."""

    EXIT_TIMEOUT: float
    sequencer: FlightSequencer

    @property
    def is_airborne(self) -> bool: ...

    @property
    def mode(self) -> str: ...


class Actions:
    """One drone's takeoff, landing and return (see the module docstring)."""

    def __init__(
        self,
        host: ActionsHost,
        motion: Motion,
        readings: Readings,
        commanded: CommandedPose,
        setpoints: SetpointChannel,
        control: FirmwareControl,
    ) -> None:
        self._host = host
        self._motion = motion
        self._readings = readings
        self._commanded = commanded
        self._setpoints = setpoints
        self._control = control

    @property
    def navigator(self) -> VehicleNavigator:
        return self._host.navigator

    @property
    def clock(self) -> Clock:
        return self._host.clock

    @done_or_raise("takeoff")
    async def takeoff(
        self,
        altitude: float = 1.5,
        max_retries: int = 2,
        adjust_altitude: bool = True,
        precision: float = 0.12,
        timeout: float = 25.0,
    ) -> bool:
        """Arm and take off to ``altitude`` m. True when done; ``TakeoffError`` when every
        attempt failed (docs/behaviour.md#takeoff). On a vehicle already in the air it
        goes to ``altitude`` (above the takeoff point, or above home without one)."""
        ceiling = self._host.MAX_ALTITUDE
        check_ceiling("takeoff", "altitude", positive("altitude", altitude), ceiling)
        check_retries("max_retries", max_retries)
        positive("precision", precision), positive("timeout", timeout)
        sequencer = self._host.sequencer
        async with self._motion.guard("takeoff"):
            if not sequencer.is_airborne():
                self._commanded.forget()
            ok = await sequencer.takeoff(
                altitude=altitude,
                max_retries=max_retries,
                adjust_altitude=adjust_altitude,
                precision=precision,
                timeout=timeout,
            )
            tk = self._readings.takeoff
            if ok and tk is not None and self._commanded.value.z is None:
                # the takeoff target is the first commanded height (adjust_altitude=False)
                self._commanded.set(z=tk.local.z + altitude)
            return ok

    @done_or_raise("land")
    async def land(self, timeout: float = 60.0) -> bool:
        """Land and wait for touchdown, FCU confirmation and the disarm. True when on the
        ground and disarmed; ``MotionTimeoutError`` when not landed within ``timeout``;
        ``MotionError`` when landed but the autopilot refused to disarm
        (docs/behaviour.md#landing).
        """
        self._commanded.forget()
        positive("timeout", timeout)
        async with self._motion.guard("land"):
            return await self._host.sequencer.land(timeout=timeout)

    @done_or_raise("rtl")
    async def rtl(
        self,
        altitude: float | None = None,
        method: RTLMethod = RTLMethod.NAVIGATE,
        land: bool = True,
        *,
        timeout: float = 120.0,
    ) -> bool:
        """Return to the takeoff position. True when home (and landed if ``land``);
        ``MotionTimeoutError`` when not within ``timeout`` (docs/behaviour.md#rtl)."""
        if altitude is not None:
            altitude = require_finite("altitude", altitude)
            if altitude <= 0.0:
                raise ValueError(f"rtl altitude must be > 0 m, got {altitude}")
            check_ceiling("rtl", "altitude", altitude, self._host.MAX_ALTITUDE)
        timeout = positive("timeout", timeout)
        require_ready(self._host, "rtl")
        if method is RTLMethod.NATIVE:
            self._commanded.forget()
            logger.info("rtl NATIVE (altitude %s, land %s)", altitude, land)
            self._setpoints.last = None
            await self._control.rtl_native(altitude, land)
            if not land:
                return True
            async with self._motion.guard("rtl"):
                read_alt = self._readings.altitude_reader(None)
                return await self._host.sequencer.wait_landed(
                    read_alt(), read_alt, self._host.clock.monotonic() + timeout
                )
        if self._readings.takeoff is None:
            raise ValueError(
                "rtl(NAVIGATE) needs a takeoff pose: take off or set_takeoff_position()"
            )
        logger.info("rtl NAVIGATE (altitude %s, land %s)", altitude, land)
        ekf = NavigationMethod.PID_EKF
        home = MoveReference.TAKEOFF
        if altitude is not None:
            await self._motion.move_to(z=altitude, reference=home, method=ekf, timeout=timeout)
        # RTL (docs/behaviour.md#rtl) flies move_to(x=0, y=0, z=0, TAKEOFF), whose z=0 the
        # ground-collision guard turns into "hold altitude" with a warning; z=None is that
        # same move, minus the warning a user would otherwise see on every RTL.
        await self._motion.move_to(x=0.0, y=0.0, z=None, reference=home, method=ekf,
                                   precision=0.3, timeout=timeout)  # fmt: skip
        if land:
            return await self.land()
        return True

    async def leave_safe(self, action: ExitAction, exc: BaseException | None) -> None:
        """The ``on_exit`` action, shielded from the cancellation that may be ending the
        block, bounded by the drone's ``EXIT_TIMEOUT``. Never raises: the block's own
        exception matters more, and a clean exit is not turned into an error (it is
        logged)."""
        host = self._host
        why = "the block ended" if exc is None else f"the block ended with {type(exc).__name__}"
        limit = host.EXIT_TIMEOUT
        with anyio.CancelScope(shield=True), anyio.move_on_after(limit) as scope:
            try:
                if not (host.is_ready and host.is_armed):
                    logger.debug("on_exit=%s: not armed (or not heard): nothing to do", action)
                    return
                logger.warning(
                    "on_exit=%s: %s, the vehicle armed (mode %s)", action, why, host.mode
                )
                if action == "land":
                    await self.land()
                elif action == "rtl":
                    await self.rtl(method=RTLMethod.NATIVE, land=True)
                else:
                    await self._control.exit_hold()
                logger.info(
                    "on_exit=%s done: mode %s, armed %s, airborne %s",
                    action, host.mode, host.is_armed, host.is_airborne,
                )  # fmt: skip
            except Exception as err:  # logged: it never masks the block's own error
                logger.error("on_exit=%s failed: %r (mode %s)", action, err, host.mode)
        if scope.cancelled_caught:
            logger.error(
                "on_exit=%s: not done within %.0f s (mode %s); the autopilot carries on",
                action, limit, host.mode,
            )  # fmt: skip
