"""parse_connection_string: both dialects, and errors that say what is wrong."""

from __future__ import annotations

import pytest

from nectar_async.transport.mavlink.link import Endpoint, parse_connection_string


@pytest.mark.parametrize(
    ("url", "kind", "host", "port"),
    [
        ("udpin://0.0.0.0:14540", "udpin", "0.0.0.0", 14540),
        ("udp://:14540", "udpin", "0.0.0.0", 14540),
        ("udp://127.0.0.1:14550", "udpin", "127.0.0.1", 14550),
        ("udpout://10.0.0.5:14580", "udpout", "10.0.0.5", 14580),
        ("tcpin://:5760", "tcpin", "0.0.0.0", 5760),
        ("tcpout://localhost:5760", "tcpout", "localhost", 5760),
        ("tcp://127.0.0.1:5762", "tcpout", "127.0.0.1", 5762),
        ("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
        ("udpout:192.168.1.2:14550", "udpout", "192.168.1.2", 14550),
        ("udp:127.0.0.1:14550", "udpin", "127.0.0.1", 14550),
        ("tcp:127.0.0.1:5760", "tcpout", "127.0.0.1", 5760),
        ("tcpin:0.0.0.0:5760", "tcpin", "0.0.0.0", 5760),
        ("UDPIN://:0", "udpin", "0.0.0.0", 0),
        ("udpout://[::1]:14580", "udpout", "::1", 14580),
    ],
)
def test_network_strings(url: str, kind: str, host: str, port: int) -> None:
    ep = parse_connection_string(url)
    assert (ep.kind, ep.host, ep.port) == (kind, host, port)
    assert ep.url == url
    assert ep.is_listening == (kind in ("udpin", "tcpin"))


@pytest.mark.parametrize(
    ("url", "device", "baud"),
    [
        ("serial:///dev/ttyACM0:57600", "/dev/ttyACM0", 57600),
        ("serial:///dev/ttyUSB1", "/dev/ttyUSB1", 57600),
        ("serial://COM3:115200", "COM3", 115200),
        ("/dev/ttyUSB0,57600", "/dev/ttyUSB0", 57600),
        ("/dev/ttyUSB0", "/dev/ttyUSB0", 57600),
        ("COM3", "COM3", 57600),
        ("com4,921600", "com4", 921600),
        ("serial:/dev/ttyAMA0,115200", "/dev/ttyAMA0", 115200),
        # either separator in either dialect
        ("serial:/dev/ttyACM0:921600", "/dev/ttyACM0", 921600),
        ("serial:COM3:115200", "COM3", 115200),
        ("serial:///dev/ttyACM0,921600", "/dev/ttyACM0", 921600),
    ],
)
def test_serial_strings(url: str, device: str, baud: int) -> None:
    ep = parse_connection_string(url)
    assert ep == Endpoint(kind="serial", device=device, baudrate=baud, url=url)


@pytest.mark.parametrize(
    ("url", "says", "example"),
    [
        ("", "empty", "udpin://"),
        ("udpx://:14540", "unknown scheme 'udpx'", "udpin://"),
        ("udp://:abc", "port 'abc' is not a number", "udpin://0.0.0.0:14540"),
        ("udpout://:14550", "remote host is missing", "udpout://127.0.0.1:14580"),
        ("tcp://127.0.0.1", "has no ':port'", "tcp://127.0.0.1:5760"),
        ("tcp://127.0.0.1:70000", "out of range", "tcp://127.0.0.1:5760"),
        ("tcpout://host:0", "out of range", "tcp://127.0.0.1:5760"),
        ("serial:///dev/ttyACM0:fast", "baud rate 'fast'", "serial:///dev/ttyACM0:57600"),
        ("/dev/ttyUSB0,-5", "baud rate '-5'", "serial:///dev/ttyACM0:57600"),
        ("serial://:57600", "device is missing", "serial:///dev/ttyACM0:57600"),
        ("bogus", "neither a known scheme", "udpin://"),
        ("udp://bad host:14540", "host 'bad host'", "udpin://"),
        ("tcp:", "has no ':port'", "tcp://"),
    ],
)
def test_errors_name_the_part_and_show_an_example(url: str, says: str, example: str) -> None:
    with pytest.raises(ValueError) as info:
        parse_connection_string(url)
    msg = str(info.value)
    assert says in msg and example in msg and repr(url) in msg


def test_not_a_string() -> None:
    with pytest.raises(ValueError, match="must be a str"):
        parse_connection_string(14540)  # type: ignore[arg-type]
