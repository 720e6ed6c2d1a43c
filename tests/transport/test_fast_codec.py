"""MavlinkConnection.encode's direct packer produces pymavlink's exact bytes."""

from __future__ import annotations

import inspect
import random
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.transport.mavlink.connection import MavlinkConnection, _fast_packer

_INT_RANGES = {
    "uint8_t": (0, 255),
    "int8_t": (-128, 127),
    "uint16_t": (0, 65535),
    "int16_t": (-32768, 32767),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}


def _random_message(cls: Any, rng: random.Random, zeros: bool) -> Any:
    kwargs = {}
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if ftype in ("float", "double"):
            kwargs[name] = 0.0 if zeros else rng.uniform(-1e4, 1e4)
        else:
            lo, hi = _INT_RANGES[ftype]
            kwargs[name] = 0 if zeros else rng.randint(lo, hi)
    return cls(**kwargs)


def _scalar_classes() -> list[Any]:
    out = []
    for _, cls in inspect.getmembers(mavlink, inspect.isclass):
        if (
            issubclass(cls, mavlink.MAVLink_message)
            and hasattr(cls, "unpacker")
            and _fast_packer(cls) is not None
        ):
            out.append(cls)
    return out


def test_fast_packer_matches_pymavlink_for_every_scalar_message() -> None:
    classes = _scalar_classes()
    assert len(classes) > 100 and mavlink.MAVLink_set_position_target_local_ned_message in classes
    fast = MavlinkConnection("udpin://127.0.0.1:0", source_system=245, source_component=191)
    ref = MavlinkConnection("udpin://127.0.0.1:0", source_system=245, source_component=191)
    rng = random.Random(7)
    for cls in classes:
        for zeros in (False, True):  # all-zero payloads exercise the trailing-zero trim
            msg = _random_message(cls, rng, zeros)
            ref.mav.send(msg)  # pymavlink's own packing
            expected = b"".join(ref._buf.chunks)
            ref._buf.chunks.clear()
            assert fast.encode(msg) == expected, cls.__name__
    assert fast.mav.seq == ref.mav.seq
    assert fast.mav.total_packets_sent == ref.mav.total_packets_sent
    # the other end decodes them
    parser = mavlink.MAVLink(None)
    sp = mavlink.MAVLink_set_position_target_local_ned_message(
        1, 2, 3, 8, 0x0DC7, 0, 0, 0, 1.5, -0.5, 0.25, 0, 0, 0, 0, 0.1
    )
    (got,) = parser.parse_buffer(fast.encode(sp)) or []
    assert got.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and got.vx == 1.5
    assert got.get_srcSystem() == 245 and got.get_srcComponent() == 191


def test_char_and_array_messages_keep_pymavlink_packing() -> None:
    assert _fast_packer(mavlink.MAVLink_param_set_message) is None  # char[16] name
    assert _fast_packer(mavlink.MAVLink_statustext_message) is None
    assert _fast_packer(mavlink.MAVLink_gps_inject_data_message) is None  # uint8[110]
    conn = MavlinkConnection("udpin://127.0.0.1:0")
    data = conn.encode(mavlink.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 500.0, 9))
    (got,) = mavlink.MAVLink(None).parse_buffer(data) or []
    assert got.param_id == "WPNAV_SPEED" and got.param_value == 500.0
