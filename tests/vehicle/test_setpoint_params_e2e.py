"""set_setpoint_config writes the FCU parameters the vehicle actually has."""

from __future__ import annotations

import pytest

from .flight_helpers import flight

pytestmark = [pytest.mark.flight]


@pytest.mark.parametrize("legacy", [False, True], ids=["WP_SI", "WPNAV_cm"])
async def test_ardupilot_setpoint_config_uses_the_reported_names(legacy: bool) -> None:
    async with flight("ardupilot", sim_kwargs={"legacy_wpnav": legacy}) as (_sim, v, drone):
        await drone.set_setpoint_config(
            {"horizontal_speed": 3.0, "climb_speed": 1.2, "jerk": 2.0, "waypoint_radius": 0.4}
        )
        p = v.params
        if legacy:
            assert "WP_SPD" not in p.as_dict()
            assert p["WPNAV_SPEED"] == pytest.approx(300.0)  # cm/s
            assert p["WPNAV_SPEED_UP"] == pytest.approx(120.0)
        else:
            assert "WPNAV_SPEED" not in p.as_dict()
            assert p["WP_SPD"] == pytest.approx(3.0)  # m/s
            assert p["WP_SPD_UP"] == pytest.approx(1.2)
        # WP_JERK is absent on this vehicle: its same-unit alias takes the value
        assert p["WPNAV_JERK"] == pytest.approx(2.0)


async def test_px4_setpoint_config_sets_mpc_params() -> None:
    async with flight("px4") as (_sim, v, drone):
        await drone.set_setpoint_config({"horizontal_speed": 3.5, "descent_speed": 0.8})
        assert v.params["MPC_XY_CRUISE"] == pytest.approx(3.5)
        assert v.params["MPC_Z_VEL_MAX_DN"] == pytest.approx(0.8)
