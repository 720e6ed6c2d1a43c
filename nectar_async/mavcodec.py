"""Direct MAVLink 2 packing of scalar messages, shared by the transport and the simulator.

pymavlink's ``MAVLink.send`` / ``message.pack`` build a header object and several
bytearray copies per message; for an unsigned MAVLink 2 frame of a message whose fields
are all scalar numbers (setpoints, most telemetry) the same bytes come from one
``struct`` pack, the CRC and a join. Both ends use this: the MAVLink transport for its
setpoints, the simulator for its telemetry (it sends thousands of messages a second
with many vehicles). Signed frames and messages with arrays or strings stay with
pymavlink (``pack_message`` returns None for them).
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["FastPacker", "fast_packer", "frame", "pack_message", "packer_for"]

HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
mcrf4xx: Callable[[bytes, int], int] | None = getattr(mavlink, "mcrf4xx", None)
"""pymavlink's C CRC (fastcrc); None when it is missing (then nothing packs directly)."""

FastPacker = tuple[Callable[[Any], Any], Callable[..., bytes], bytes, int]
"""(field getter in wire order, struct pack, CRC extra byte, message id)."""

_PACKERS: dict[type[Any], FastPacker | None] = {}


def fast_packer(cls: type[Any]) -> FastPacker | None:
    """How to pack a message class directly: only when every field is a scalar number."""
    try:
        if any(cls.array_lengths) or "char" in cls.fieldtypes or not cls.ordered_fieldnames:
            return None
        return (
            operator.attrgetter(*cls.ordered_fieldnames),
            cls.unpacker.pack,
            bytes((cls.crc_extra,)),
            int(cls.id),
        )
    except AttributeError:  # not a generated pymavlink message class
        return None


def packer_for(cls: type[Any]) -> FastPacker | None:
    """:func:`fast_packer`, cached per class."""
    if cls in _PACKERS:
        return _PACKERS[cls]
    packer = _PACKERS[cls] = fast_packer(cls)
    return packer


def frame(payload: bytes, crc_extra: bytes, mid: int, seq: int, src: int, comp: int) -> bytes:
    """An unsigned MAVLink 2 frame around a packed payload (trailing zeros trimmed)."""
    plen = len(payload)
    while plen > 1 and payload[plen - 1] == 0:  # MAVLink 2 trims trailing zeros
        plen -= 1
    if plen != len(payload):
        payload = payload[:plen]
    header = HEADER.pack(253, plen, 0, 0, seq, src, comp, mid & 0xFFFF, mid >> 16)
    crc16 = mcrf4xx
    assert crc16 is not None
    crc = crc16(crc_extra, crc16(payload, crc16(header[1:], 0xFFFF)))
    return b"".join((header, payload, _CRC.pack(crc)))


def pack_message(msg: Any, seq: int, src: int, comp: int) -> bytes | None:
    """``msg`` as an unsigned MAVLink 2 frame, or None where pymavlink must pack it."""
    if mcrf4xx is None:
        return None
    packer = packer_for(type(msg))  # (not msg.id: some messages have a field named "id")
    if packer is None:
        return None
    getter, pack, crc_extra, mid = packer
    values = getter(msg)
    payload = pack(*values) if isinstance(values, tuple) else pack(values)
    return frame(payload, crc_extra, mid, seq, src, comp)
