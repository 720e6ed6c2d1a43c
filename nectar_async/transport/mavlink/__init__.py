"""The direct MAVLink transport: links, sans-I/O protocol core, mode codecs, decoding."""

from __future__ import annotations

from nectar_async.transport.mavlink.connection import (
    MavlinkConnection,
    RawListener,
    signing_key_from_passphrase,
)
from nectar_async.transport.mavlink.link import Endpoint, parse_connection_string
from nectar_async.transport.mavlink.modes import (
    ArduCopterModes,
    ModeCodec,
    Px4Modes,
    codec_for_autopilot,
    codec_for_firmware,
)
from nectar_async.transport.mavlink.protocol import MavlinkEndpoint, ParamEncoding
from nectar_async.transport.mavlink.transport import (
    DEFAULT_STREAM_RATES,
    PymavlinkTransport,
    discover_vehicles,
)

__all__ = [
    "DEFAULT_STREAM_RATES",
    "ArduCopterModes",
    "Endpoint",
    "MavlinkConnection",
    "MavlinkEndpoint",
    "ModeCodec",
    "ParamEncoding",
    "Px4Modes",
    "PymavlinkTransport",
    "RawListener",
    "codec_for_autopilot",
    "codec_for_firmware",
    "discover_vehicles",
    "parse_connection_string",
    "signing_key_from_passphrase",
]
