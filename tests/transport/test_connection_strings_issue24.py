"""Issue #24, problem 11: ``udp:PORT`` listens on PORT; the simulator prints the one
canonical PX4 string; ``connect_all`` names ``--shared-port`` when it finds fewer
vehicles than asked."""

from __future__ import annotations

import pytest

from nectar_async import connect_all
from nectar_async.errors import NotConnectedError
from nectar_async.sim import Simulator
from nectar_async.transport.mavlink import parse_connection_string

CANONICAL_PX4 = "udpin://0.0.0.0:14540"


@pytest.mark.parametrize("url", ["udp:14540", "udpin:14540", "udp://14540", "udp://:14540"])
def test_a_bare_listening_port_listens_on_every_interface(url: str) -> None:
    ep = parse_connection_string(url)
    assert (ep.kind, ep.host, ep.port) == ("udpin", "0.0.0.0", 14540)
    assert str(ep) == CANONICAL_PX4
    assert parse_connection_string("tcpin:5760").host == "0.0.0.0"


@pytest.mark.parametrize("url", ["udpout:14550", "tcp:5760"])
def test_a_bare_remote_port_names_the_missing_host(url: str) -> None:
    with pytest.raises(ValueError, match="port without the remote host"):
        parse_connection_string(url)


def test_the_simulator_prints_the_canonical_px4_string() -> None:
    sim = Simulator(firmware="px4", count=2)  # describe() needs no running simulator
    lines = sim.describe()
    assert f"connect with {CANONICAL_PX4}" in lines[0], lines
    assert "connect with udpin://0.0.0.0:14541" in lines[1], lines
    assert not any("pymavlink" in line or "udpin:127.0.0.1" in line for line in lines), lines


@pytest.mark.flight
@pytest.mark.timeout(60)
async def test_connect_all_names_the_shared_port_option() -> None:
    async with Simulator(firmware="ardupilot", count=2, tcp_base_port=0, boot_time=0.2) as sim:
        url = sim.vehicles[0].connection_string  # the first vehicle's port only
        with pytest.raises(NotConnectedError) as info:
            async with connect_all(url, count=2, timeout=2.0):
                pass
    text = str(info.value)
    assert "found 1 autopilot(s) [1]" in text and "expected 2" in text
    assert "--shared-port" in text and "shared_port=True" in text
