"""Many vehicles on one link, first-class: the simulator puts N vehicles behind one port
(as a MAVLink router or a mesh radio does) and ``connect_all`` gives one drone each.

pymavlink (a third-party client) proves the shared port carries every system; the drones
then fly independently on it, judged by the simulator's truth.
"""

from __future__ import annotations

import time

import anyio
import pytest
from helpers import SIM_FAST, sim_ports
from pymavlink import mavutil

import nectar_async
from nectar_async.errors import NotConnectedError
from nectar_async.sim import Simulator

SEQ_FAST = {"_SPIN_UP_DELAY": 0.3}


def _shared(fw: str, count: int) -> Simulator:
    ports = sim_ports(fw, client_listens=True)
    return Simulator(firmware=fw, count=count, shared_port=True, spacing=4.0, **ports, **SIM_FAST)


def _systems_heard(url: str, seconds: float) -> set[int]:
    m = mavutil.mavlink_connection(url, source_system=250, autoreconnect=False)
    try:
        heard: set[int] = set()
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            m.mav.heartbeat_send(6, 8, 0, 0, 4)
            msg = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcComponent() == 1:
                heard.add(msg.get_srcSystem())
        return heard
    finally:
        m.close()


@pytest.mark.flight
@pytest.mark.timeout(240)
@pytest.mark.parametrize("fw", ["ardupilot", "px4"])
async def test_three_vehicles_one_port_three_drones(fw: str) -> None:
    async with _shared(fw, 3) as sim:
        url = sim.vehicles[0].connection_string
        assert {v.connection_string for v in sim.vehicles} == {url}  # one port for all
        heard = await anyio.to_thread.run_sync(_systems_heard, url, 3.0)
        assert heard == {1, 2, 3}

        async with nectar_async.connect_all(
            url, count=3, simulator=True, sequencer_constants=SEQ_FAST, timeout=20.0
        ) as drones:
            assert [d.transport.system_id for d in drones] == [1, 2, 3]
            first, middle, last = drones
            # a parameter goes to its own vehicle only
            name = "MPC_XY_VEL_MAX" if fw == "px4" else "WP_SPD"
            await last.params.set(name, 3.5)
            assert sim.vehicles[2].params.get(name) == pytest.approx(3.5)
            assert sim.vehicles[0].params.get(name) != pytest.approx(3.5)
            # two of them fly at once, to different heights; the third stays put
            async with anyio.create_task_group() as tg:
                tg.start_soon(first.takeoff, 1.0)
                tg.start_soon(last.takeoff, 2.0)
            z = [v.position[2] for v in sim.vehicles]
            assert z[0] == pytest.approx(1.0, abs=0.3)
            assert z[2] == pytest.approx(2.0, abs=0.3)
            assert z[1] < 0.1 and not sim.vehicles[1].armed and not middle.is_armed
            async with anyio.create_task_group() as tg:
                tg.start_soon(first.land)
                tg.start_soon(last.land)
            assert all(v.position[2] < 0.3 for v in sim.vehicles)


@pytest.mark.flight
async def test_connect_all_names_what_it_found_when_vehicles_are_missing() -> None:
    async with _shared("px4", 2) as sim:
        url = sim.vehicles[0].connection_string
        with pytest.raises(NotConnectedError, match="2"):
            async with nectar_async.connect_all(url, count=3, timeout=2.0):
                pass


async def test_connect_all_checks_its_arguments() -> None:
    for bad in (0, -1, True, 2.5):
        with pytest.raises(ValueError, match="count"):
            async with nectar_async.connect_all("udpin:127.0.0.1:1", count=bad):  # type: ignore[arg-type]
                pass
    with pytest.raises(ValueError, match="MAVSDK"):
        async with nectar_async.connect_all("mavsdk:udpin://0.0.0.0:14540", count=2):
            pass
