"""Issue #24, problem 4: every connection failure is a ``NotConnectedError`` subclass that
names the cause and a hint (port in use and who usually holds it, device missing,
connection refused), not a bare ``OSError``, and a refused TCP port is said to be refused.
"""

from __future__ import annotations

import errno
import socket
import time

import anyio
import pytest
from helpers import closed_tcp_port

from nectar_async import connect, connect_all
from nectar_async.errors import (
    DeviceNotFoundError,
    LinkOpenError,
    LinkRefusedError,
    NotConnectedError,
    PortInUseError,
)
from nectar_async.transport.mavlink import parse_connection_string
from nectar_async.transport.mavlink.link import link_open_error


@pytest.mark.flight
async def test_a_udp_port_in_use_names_the_port_and_who_holds_it() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", 0))
        port = holder.getsockname()[1]
        with pytest.raises(PortInUseError) as info:
            async with connect(f"udpin://127.0.0.1:{port}", timeout=2.0):
                pass
    err = info.value
    assert isinstance(err, NotConnectedError) and isinstance(err, OSError)
    assert err.cause == "port in use" and err.errno == errno.EADDRINUSE
    assert f"port {port} is already in use by another program" in str(err)
    assert isinstance(err.__cause__, OSError)


def test_the_usual_holders_of_the_first_ports_are_named() -> None:
    busy = OSError(errno.EADDRINUSE, "Address already in use")
    px4 = link_open_error(parse_connection_string("udp://:14540"), busy)
    assert isinstance(px4, PortInUseError)
    assert "MAVSDK" in str(px4) and "simulator" in str(px4)
    gcs = link_open_error(parse_connection_string("udp://:14550"), busy)
    assert "QGroundControl" in str(gcs) and "MAVProxy" in str(gcs)


async def test_a_missing_serial_device_is_device_not_found() -> None:
    with pytest.raises(DeviceNotFoundError) as info:
        async with connect("serial:///dev/ttyNECTAR_NOPE0:57600", timeout=2.0):
            pass
    assert isinstance(info.value, NotConnectedError)
    assert "no such serial device '/dev/ttyNECTAR_NOPE0'" in str(info.value)
    assert "plugged in" in str(info.value)


@pytest.mark.flight
async def test_a_refused_tcp_port_says_connection_refused_and_keeps_trying() -> None:
    port = closed_tcp_port()
    started = time.monotonic()
    with pytest.raises(LinkRefusedError) as info:
        async with connect(f"tcp:127.0.0.1:{port}", timeout=2.0):
            pass
    elapsed = time.monotonic() - started
    assert 1.5 < elapsed < 5.0  # retried inside the timeout, then gave up
    err = info.value
    assert isinstance(err, NotConnectedError) and err.cause == "connection refused"
    assert "connection refused" in str(err) and "heard nothing" not in str(err)
    assert int(str(err).split("(")[1].split()[0]) >= 3  # several fast attempts


@pytest.mark.flight
async def test_a_tcp_vehicle_that_starts_late_is_still_found() -> None:
    """Retrying inside the timeout: a simulator started a second after connect() is found."""
    from nectar_async.sim import Simulator

    port = closed_tcp_port()

    async def late_simulator(ready: anyio.Event, done: anyio.Event) -> None:
        await anyio.sleep(1.0)
        async with Simulator(firmware="ardupilot", tcp_base_port=port, boot_time=0.2):
            ready.set()
            await done.wait()

    ready, done = anyio.Event(), anyio.Event()
    async with anyio.create_task_group() as tg:
        tg.start_soon(late_simulator, ready, done)
        async with connect(f"tcp:127.0.0.1:{port}", timeout=10.0) as drone:
            assert drone.is_fcu_connected
        done.set()


@pytest.mark.flight
async def test_connect_all_refused_and_every_link_error_is_a_not_connected_error() -> None:
    port = closed_tcp_port()
    with pytest.raises(LinkRefusedError):
        async with connect_all(f"tcp:127.0.0.1:{port}", count=2, timeout=1.5):
            pass
    for cls in (PortInUseError, DeviceNotFoundError, LinkRefusedError):
        assert issubclass(cls, LinkOpenError) and issubclass(cls, NotConnectedError)
