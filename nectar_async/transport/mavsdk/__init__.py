"""The MAVSDK transport (docs/transports.md); :func:`parse_mavsdk_url` needs no ``mavsdk``."""

from __future__ import annotations

from nectar_async.transport.mavsdk.transport import (
    DEFAULT_STREAM_RATES,
    MavsdkTransport,
    parse_mavsdk_url,
)

__all__ = ["DEFAULT_STREAM_RATES", "MavsdkTransport", "parse_mavsdk_url"]
