"""The MAVSDK transport: the transport contract on MAVSDK's native binding (``mavsdk`` 4.x).

``MavsdkTransport("mavsdk:udpin://0.0.0.0:14540")``; see
:mod:`nectar_async.transport.mavsdk.transport` for what travels through which MAVSDK
plugin and what MAVSDK cannot carry. :func:`parse_mavsdk_url` checks a connection URL
without opening anything (it works without the ``mavsdk`` package installed).
"""

from __future__ import annotations

from nectar_async.transport.mavsdk.transport import (
    DEFAULT_STREAM_RATES,
    MavsdkTransport,
    parse_mavsdk_url,
)

__all__ = ["DEFAULT_STREAM_RATES", "MavsdkTransport", "parse_mavsdk_url"]
