"""Issue #24, problem 9: against an autopilot that requires MAVLink signing, an unsigned
client's parameter error says that signing may be required (it used to blame a missing
parameter or the link)."""

from __future__ import annotations

import pytest

from nectar_async import connect
from nectar_async.errors import ParameterError
from nectar_async.transport.mavlink import signing_key_from_passphrase

from .flight_helpers import FIRMWARES, simulator

pytestmark = [pytest.mark.flight]

KEY = signing_key_from_passphrase("nectar test passphrase")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_an_unsigned_parameter_read_says_signing_may_be_required(firmware: str) -> None:
    name = "RTL_ALT" if firmware == "ardupilot" else "RTL_RETURN_ALT"
    # PX4: the vehicle sends to a fixed port (an unsigned client's packets never reach it,
    # so it could not learn where to answer): the client listens there, as for PX4 SITL
    async with simulator(firmware, transport="mavsdk", signing_key=KEY) as sim:
        url = sim.vehicles[0].connection_string
        async with connect(url, simulator=True, timeout=10.0) as drone:  # no signing_key
            with pytest.raises(ParameterError) as info:
                await drone.params.get(name)
            text = str(info.value)
            assert "signing" in text and "signing_key" in text, text
        # the same read, signed, works: the hint was not a red herring
        async with connect(url, simulator=True, timeout=10.0, signing_key=KEY) as drone:
            assert await drone.params.get(name) > 0


@pytest.mark.timeout(60)
async def test_no_signing_hint_when_the_autopilot_does_not_sign() -> None:
    async with (
        simulator("ardupilot") as sim,
        connect(sim.vehicles[0].connection_string, timeout=10.0) as drone,
    ):
        with pytest.raises(ParameterError) as info:
            await drone.params.get("NOPE_PARAM")
    assert "no such parameter" in str(info.value) and "signing" not in str(info.value)
