"""ArduPilot Copter semantics: GUIDED, FCU takeoff, LAND, RTL, WPNAV/WP_*.

See docs/behaviour.md#firmware.

ArduPilot 4.7 renamed and rescaled the WPNAV parameters (WPNAV_SPEED cm/s ->
WP_SPD m/s, ..., WPNAV_RADIUS cm -> WP_RADIUS_M m). Which set a vehicle has is
decided once, lazily, by asking it for ``WP_SPD`` (the recorded 4.7-dev SITL
still has only the legacy names).
"""

from __future__ import annotations

import logging
import math

from nectar_async.errors import CommandTimeoutError, ParameterError
from nectar_async.transport.base import Feature, Origin, SpeedKind
from nectar_async.types import Firmware, SystemStatus
from nectar_async.vehicle.capabilities import Capabilities
from nectar_async.vehicle.drone import VehicleDrone

__all__ = ["DEFAULT_EKF_ORIGIN", "ArduPilotDrone"]

logger = logging.getLogger(__name__)

DEFAULT_EKF_ORIGIN = (-35.3632620, 149.1652373, 584.0)
"""EKF origin set for indoor flight when the vehicle has none (lat, lon, AMSL m)."""

PARAM_ALIASES: dict[str, str] = {"WP_JERK": "WPNAV_JERK"}
"""Same-unit alternates tried when a vehicle lacks a name (docs/behaviour.md#firmware).
Firmware that renamed the WPNAV_* speeds to WP_* kept WPNAV_JERK (already m/s³) in some
builds, so the jerk limit falls back to it."""


class ArduPilotDrone(VehicleDrone):
    """An ArduCopter vehicle: GUIDED for every SDK motion."""

    firmware = Firmware.ARDUPILOT
    GUIDED_MODE = "GUIDED"
    PARAM_PROBE_TIMEOUT = 1.5
    EKF_ORIGIN_WAIT = 2.0

    ekf_origin: tuple[float, float, float] = DEFAULT_EKF_ORIGIN
    _legacy_names: bool | None = None
    _radius: float | None = None

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities("ardupilot", self._transport.excluded_methods)

    @property
    def legacy_param_names(self) -> bool | None:
        """True: WPNAV_* (cm) names; False: 4.7+ WP_* (SI); None: not probed yet."""
        return self._legacy_names

    async def _param_names(self) -> bool:
        """Probe once which parameter set the vehicle has; True = legacy WPNAV_*."""
        if self._legacy_names is None:
            try:
                await self.params.get("WP_SPD", timeout=self.PARAM_PROBE_TIMEOUT)
                self._legacy_names = False
            except (ParameterError, CommandTimeoutError, TimeoutError):
                self._legacy_names = True
            logger.info(
                "ArduPilot parameter names: %s",
                "legacy WPNAV_* (cm)" if self._legacy_names else "WP_* (SI, 4.7+)",
            )
        return self._legacy_names

    # ------------------------------------------------------------------ hooks

    async def arm(self) -> None:
        self._require_ready("arm")
        await self._disarm_if_landed_armed()
        if self.mode != self.GUIDED_MODE:
            await self._transport.set_mode(self.GUIDED_MODE)
        await self._transport.arm()

    RETAKE_MODES = frozenset({"LAND", "RTL"})
    """Modes a motion call takes the vehicle out of, back into GUIDED (a landing or return
    the SDK or an earlier script commanded); not while a failsafe (status CRITICAL) holds."""

    async def _ensure_offboard_ready(self) -> None:
        s = self.telemetry.state.value
        if (
            s is not None
            and s.armed
            and s.mode in self.RETAKE_MODES
            and s.system_status is not SystemStatus.CRITICAL
        ):
            logger.info("back to GUIDED for this motion (was %s)", s.mode)
            await self._transport.set_mode(self.GUIDED_MODE)

    async def _retake_control(self) -> None:
        if self.mode != self.GUIDED_MODE:
            logger.info("back to GUIDED (was %s)", self.mode)
            await self._transport.set_mode(self.GUIDED_MODE)

    async def _command_land(self) -> None:
        self._last_setpoint = None
        await self._transport.set_mode("LAND")

    async def _rtl_native(self, altitude: float | None, land: bool) -> None:
        params = self.params
        if altitude is not None:
            await params.set("RTL_ALT", round(altitude * 100.0))
        if land:
            await params.set("RTL_ALT_FINAL", 0)
        else:
            hover = altitude if altitude is not None else (self.telemetry.rel_alt.value or 2.0)
            await params.set("RTL_ALT_FINAL", round(max(hover, 1.0) * 100.0))
        await self._transport.set_mode("RTL")

    async def _prepare_position_setpoint(self, precision: float) -> None:
        """Keep the waypoint radius in step with the move's precision (when the transport
        has parameters; without them the autopilot's own radius stays)."""
        radius = max(0.05, min(precision, 10.0))
        if self._radius is not None and math.isclose(self._radius, radius, abs_tol=1e-3):
            return
        if not self._transport.capabilities.supports(Feature.PARAMETERS):
            return
        legacy = await self._param_names()
        if legacy:
            await self.params.set("WPNAV_RADIUS", round(radius * 100.0, 1))
        else:
            await self.params.set("WP_RADIUS_M", radius)
        self._radius = radius

    async def _change_speed(self, speed: float, axis: SpeedKind) -> None:
        self._transport.capabilities.require(Feature.SPEED_CHANGE)
        await self._transport.change_speed(speed, axis)

    async def _load_firmware_config(self) -> None:
        if self.is_indoor:
            await self._ensure_ekf_origin()
        await super()._load_firmware_config()

    async def _apply_setpoint_config(self) -> None:
        cfg = self._setpoint_config
        if cfg is None:
            return
        legacy = await self._param_names()
        for name, value in cfg.to_fcu_params(self.firmware, legacy_names=legacy).items():
            try:
                await self.params.set(name, value, timeout=self.PARAM_PROBE_TIMEOUT)
            except ParameterError:
                alias = PARAM_ALIASES.get(name)
                if alias is None:
                    raise
                logger.info("%s is not on this vehicle; setting %s instead", name, alias)
                await self.params.set(alias, value)
        self._radius = cfg.waypoint_radius

    async def _ensure_ekf_origin(self) -> None:
        """Indoors without GPS the EKF needs an origin before local commands work."""
        try:
            await self.telemetry.home.wait_value(self.EKF_ORIGIN_WAIT)
            return
        except TimeoutError:
            pass
        lat, lon, alt = self.ekf_origin
        logger.info("no EKF origin reported: setting it to %.7f, %.7f, %.1f m", lat, lon, alt)
        await Origin.of(self._transport, Feature.EKF_ORIGIN).set_origin(lat, lon, alt)
