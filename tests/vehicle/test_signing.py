"""MAVLink 2 signing end to end, on both simulator personalities.

The simulated autopilot holds the key (as SETUP_SIGNING provisions a real one),
signs what it sends and drops unsigned or wrongly signed packets. The drone
flies with ``signing_key`` + ``require_signing``; meanwhile a second client on
the same link (a second TCP client on ArduPilot's port, another UDP socket on
PX4's) injects disarm and mode commands unsigned and signed with another key:
they are ignored and counted, and the flight goes on.
"""

from __future__ import annotations

import socket
import time
from typing import Any

import anyio
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from nectar_async import connect
from nectar_async.transport.mavlink import signing_key_from_passphrase

from .flight_helpers import FIRMWARES, SEQ_FAST, enu, simulator

pytestmark = [pytest.mark.flight, pytest.mark.timeout(120)]

KEY = signing_key_from_passphrase("nectar test passphrase")
ROGUE_KEY = signing_key_from_passphrase("not the key")
FORCE_DISARM = 21196


def _rogue_packets(sysid: int, firmware: str) -> list[bytes]:
    out = []
    for key in (None, ROGUE_KEY):
        enc = mav.MAVLink(None, srcSystem=254, srcComponent=190)
        if key is not None:
            enc.signing.secret_key = key
            enc.signing.sign_outgoing = True
            enc.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        land = (1, 9, 0) if firmware == "ardupilot" else (1, 4, 6)  # LAND / AUTO.LAND
        cmds = [
            mav.MAVLink_command_long_message(sysid, 1, 400, 0, 0, FORCE_DISARM, 0, 0, 0, 0, 0),
            mav.MAVLink_command_long_message(sysid, 1, 176, 0, *land, 0, 0, 0, 0),
        ]
        out += [bytes(m.pack(enc)) for m in cmds]
    return out


def _inject(v: Any, firmware: str) -> None:
    """A second client on the same link sends the rogue packets."""
    packets = _rogue_packets(v.sysid, firmware)
    if firmware == "ardupilot":
        with socket.create_connection(("127.0.0.1", v.tcp_port), timeout=2) as s:
            for p in packets:
                s.sendall(p)
            time.sleep(0.3)
    else:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for p in packets:
                s.sendto(p, ("127.0.0.1", v.udp_port))


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_signed_flight_ignores_a_second_unsigned_or_wrongly_signed_client(
    firmware: str,
) -> None:
    async with simulator(firmware, signing_key=KEY) as sim:
        v = sim.vehicles[0]
        async with connect(
            v.connection_string,
            signing_key=KEY,
            require_signing=True,
            simulator=True,
            sequencer_constants=SEQ_FAST,
            timeout=10.0,
        ) as drone:
            assert await drone.takeoff(1.5)
            mode = drone.mode
            before = v.rejected_signature
            await anyio.to_thread.run_sync(_inject, v, firmware)
            await anyio.sleep(1.0)
            assert v.armed and v.mode == mode  # neither the disarm nor the mode change
            assert v.rejected_signature - before == 4  # counted: 2 unsigned + 2 wrong key
            assert await drone.move_to(x=1.5)
            assert enu(v)[2] > 1.0
            assert await drone.land()
            stats = drone.transport.link_stats()
            assert stats.signature_rejected == 0 and stats.received > 100  # all signed


async def test_the_key_is_provisioned_with_setup_signing_then_required() -> None:
    async with simulator("ardupilot") as sim:
        v = sim.vehicles[0]
        async with connect(v.connection_string, timeout=10.0) as drone:
            await drone.transport.setup_signing(KEY)  # type: ignore[attr-defined]
            with anyio.fail_after(3):
                while v.signing.key != KEY:  # noqa: ASYNC110 - simulator state, no event
                    await anyio.sleep(0.05)
        # from now on only signed traffic is accepted both ways
        async with connect(v.connection_string, signing_key=KEY, require_signing=True,
                           timeout=10.0) as drone:  # fmt: skip
            state = await drone.state.wait_for(lambda s: s.connected, timeout=5)
            assert state.connected
            await drone.transport.setup_signing(None)  # type: ignore[attr-defined]
            with anyio.fail_after(3):
                while v.signing.key is not None:  # noqa: ASYNC110
                    await anyio.sleep(0.05)
