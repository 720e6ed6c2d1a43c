"""Shared plumbing of the CLI tools: opening a transport, expanding vehicle URLs."""

from __future__ import annotations

import re
from collections.abc import Sequence

from nectar_async.transport.base import VehicleTransport

__all__ = ["expand_urls", "open_transport"]

_PORT = re.compile(r"^(?P<head>.*:)(?P<port>\d{1,5})(?P<tail>(?::\d+)?)$")


def expand_urls(urls: Sequence[str], count: int, port_step: int | None = None) -> list[str]:
    """The connection strings of ``count`` vehicles starting at each URL.

    Simulated fleets put vehicle ``i`` on the first port plus ``i`` steps:
    ArduPilot SITL style TCP ports step by 10 (5760, 5770, ...), PX4 style
    UDP ports by 1 (14540, 14541, ...). ``port_step`` overrides the step.
    A ``count`` of 1 returns the URLs unchanged.
    """
    if count < 1:
        raise ValueError(f"--count must be >= 1, got {count}")
    if port_step is not None and port_step < 1:
        raise ValueError(f"--port-step must be >= 1, got {port_step}")
    if not urls:
        raise ValueError("give at least one connection string")
    if count == 1:
        return list(urls)
    out: list[str] = []
    for url in urls:
        if url.startswith("serial:") or url.startswith("/") or url.upper().startswith("COM"):
            raise ValueError(f"--count needs network connection strings, not {url!r}")
        m = _PORT.match(url)
        if m is None:
            raise ValueError(f"--count needs a connection string with a port, got {url!r}")
        step = port_step if port_step is not None else (10 if url.startswith("tcp") else 1)
        first = int(m.group("port"))
        last = first + step * (count - 1)
        if last > 65535:
            raise ValueError(f"--count {count} from port {first} goes past port 65535")
        out += [f"{m.group('head')}{first + step * i}{m.group('tail')}" for i in range(count)]
    return out


def open_transport(url: str) -> VehicleTransport:
    """A direct MAVLink transport for ``url`` (not started yet).

    Raises ``ValueError`` for a malformed connection string (before any I/O).
    """
    from nectar_async.transport.mavlink import PymavlinkTransport

    transport: VehicleTransport = PymavlinkTransport(url)
    return transport
