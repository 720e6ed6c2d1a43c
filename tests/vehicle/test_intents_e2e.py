"""The typed command intents (actuator, gripper, speed) reach the simulated autopilot.

The vehicle core asks the transport for intents; the MAVLink numbers
(DO_SET_ACTUATOR, DO_GRIPPER, DO_CHANGE_SPEED) live only in the transport.
"""

from __future__ import annotations

import pytest

from nectar_async.errors import CapabilityNotSupportedError
from nectar_async.transport.base import Feature

from .flight_helpers import FIRMWARES, TRANSPORTS, flight

pytestmark = [pytest.mark.flight, pytest.mark.timeout(60)]


@pytest.mark.parametrize("transport", TRANSPORTS)
@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_actuator_gripper_and_speed_reach_the_autopilot(
    firmware: str, transport: str
) -> None:
    async with flight(firmware, transport=transport) as (_sim, v, drone):
        await drone.state.wait_for(lambda s: s.connected, timeout=5)
        if drone.transport.capabilities.supports(Feature.ACTUATORS):
            await drone.set_actuator(2, 0.5)
            assert v.actuators.get(2) == pytest.approx(0.5)
        else:  # MAVSDK on ArduPilot (declared): refused before anything is sent
            assert transport == "mavsdk" and firmware == "ardupilot"
            sent = drone.transport.link_stats().sent
            with pytest.raises(CapabilityNotSupportedError, match="actuator"):
                await drone.set_actuator(2, 0.5)
            assert drone.transport.link_stats().sent == sent
            assert v.actuators.get(2) is None
        await drone.set_gripper(True)
        assert v.grippers.get(1) == 1
        await drone.set_gripper(False, instance=2)
        assert v.grippers.get(2) == 0
        if firmware == "px4" and not drone.transport.capabilities.supports(Feature.PARAMETERS):
            # PX4's speed is a parameter (MPC_XY_CRUISE); the uXRCE-DDS bridge has none
            sent = drone.transport.link_stats().sent
            with pytest.raises(CapabilityNotSupportedError, match="parameter"):
                await drone.set_speed(3.0)
            assert drone.transport.link_stats().sent == sent
            return
        await drone.set_speed(3.0)
        if firmware == "px4":
            assert v.params["MPC_XY_CRUISE"] == pytest.approx(3.0)
        else:
            assert v.ap.speed_override == pytest.approx(3.0)
