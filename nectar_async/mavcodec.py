"""Direct MAVLink 2 packing and decoding, shared by the transport and the simulator.

pymavlink's ``MAVLink.send`` / ``message.pack`` build a header object and several
bytearray copies per message; for an unsigned MAVLink 2 frame of a message whose fields
are all scalar numbers (setpoints, most telemetry) the same bytes come from one
``struct`` pack, the CRC and a join. Both ends use this: the MAVLink transport for its
setpoints, the simulator for its telemetry (it sends thousands of messages a second
with many vehicles). Signed frames and messages with arrays or strings stay with
pymavlink (``pack_message`` returns None for them).

Decoding is the mirror image (:class:`StreamDecoder`): every whole, unsigned MAVLink 2
frame of a message of the dialect becomes the object pymavlink's parser would build, in
one ``struct`` unpack, without pymavlink's byte-by-byte state machine; everything else
goes to pymavlink.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable
from keyword import iskeyword
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = [
    "ArgsPacker",
    "FastPacker",
    "FramePacker",
    "StreamDecoder",
    "args_packer",
    "decode_frames",
    "fast_packer",
    "frame",
    "frame_packer",
    "pack_message",
    "packer_for",
]

HEADER = struct.Struct("<BBBBBBBHB")
_HEADER_TAIL = struct.Struct("<BBBBBBHB")  # the header after its magic byte (the CRC's start)
_CRC = struct.Struct("<H")
_LENGTHS = tuple(bytes((n,)) for n in range(256))  # a payload length as its header byte
mcrf4xx: Callable[[bytes, int], int] | None = getattr(mavlink, "mcrf4xx", None)
"""pymavlink's C CRC (fastcrc); None when it is missing (then nothing packs directly)."""

FastPacker = tuple[Callable[[Any], Any], Callable[..., bytes], bytes, int]
"""(field getter in wire order, struct pack, CRC extra byte, message id)."""

_PACKERS: dict[type[Any], FastPacker | None] = {}


def fast_packer(cls: type[Any]) -> FastPacker | None:
    """How to pack a message class directly: when no field is a string (numeric arrays are
    read element by element, as pymavlink's own pack does)."""
    try:
        if "char" in cls.fieldtypes or not cls.ordered_fieldnames:
            return None
        widths = [int(n) for n in cls.array_lengths]  # wire order
        names = [str(n) for n in cls.ordered_fieldnames]
        if any(widths):
            if not all(n.isidentifier() for n in names):  # pragma: no cover
                return None
            items = []
            for name, width in zip(names, widths, strict=True):
                items += [f"m.{name}[{k}]" for k in range(width)] if width else [f"m.{name}"]
            getter = eval(f"lambda m: ({', '.join(items)},)", {})  # pymavlink's field names
        else:
            getter = operator.attrgetter(*names)
        return (getter, cls.unpacker.pack, bytes((cls.crc_extra,)), int(cls.id))
    except AttributeError:  # not a generated pymavlink message class
        return None


def packer_for(cls: type[Any]) -> FastPacker | None:
    """:func:`fast_packer`, cached per class."""
    if cls in _PACKERS:
        return _PACKERS[cls]
    packer = _PACKERS[cls] = fast_packer(cls)
    return packer


ArgsPacker = tuple[Callable[[tuple[Any, ...]], bytes], bytes, int]
"""(payload from the constructor's arguments, CRC extra byte, message id)."""

FramePacker = Callable[[int, tuple[Any, ...]], bytes]
"""``pack(seq, args)``: the whole frame of ``cls(*args)`` with sequence number ``seq``."""

_ARGS_PACKERS: dict[type[Any], ArgsPacker | None] = {}


def _wire_args(cls: type[Any]) -> str | None:
    """The constructor's arguments ``a`` (every field, in declaration order; numeric
    arrays as sequences of their full length) in wire order, as call arguments; None
    for classes with string fields (pymavlink packs those)."""
    try:
        if "char" in cls.fieldtypes or not cls.ordered_fieldnames:
            return None
        declared = [str(n) for n in cls.fieldnames]
        width = dict(zip(cls.ordered_fieldnames, map(int, cls.array_lengths), strict=True))
    except AttributeError:  # not a generated pymavlink message class
        return None
    items = []
    for name in cls.ordered_fieldnames:
        k = declared.index(name)
        items.append(f"*a[{k}]" if width[name] else f"a[{k}]")  # an array: its full length
    return ", ".join(items)


def args_packer(cls: type[Any]) -> ArgsPacker | None:
    """How to pack a message of ``cls`` straight from the arguments its constructor
    takes (see :func:`_wire_args`), without building the message object: the wire
    reordering is generated once per class. None for classes with string fields."""
    if cls in _ARGS_PACKERS:
        return _ARGS_PACKERS[cls]
    items = _wire_args(cls)
    out: ArgsPacker | None = None
    if items is not None:
        fn = eval(f"lambda a: pack({items})", {"pack": cls.unpacker.pack})  # pymavlink's names
        out = (fn, bytes((cls.crc_extra,)), int(cls.id))
    _ARGS_PACKERS[cls] = out
    return out


_FRAME_SOURCE = """
def pack_frame(seq, a):
    body = pack({size}, 0, 0, seq, {src}, {comp}, {mid_lo}, {mid_hi}, {items})
    if body[-1] == 0:  # MAVLink 2 trims trailing zeros (keeping one payload byte)
        trimmed = body.rstrip(b"\\0")
        if len(trimmed) < 10:
            trimmed = body[:10]
        body = LENGTHS[len(trimmed) - 9] + trimmed[1:]
    return b"\\xfd" + body + crc_pack(crc16(body + crc_extra, 0xFFFF))
"""


def frame_packer(cls: type[Any], src: int, comp: int) -> FramePacker | None:
    """How to pack a whole unsigned MAVLink 2 frame of ``cls`` from source ``src``/``comp``
    straight from its constructor's arguments: the header and payload in one ``struct``
    pack, the CRC, one join (the bytes of :func:`frame` over :func:`args_packer`'s
    payload). None where :func:`args_packer` is None or the C CRC is missing."""
    plan = args_packer(cls)
    if plan is None or mcrf4xx is None:
        return None
    _, crc_extra, mid = plan
    fmt = cls.unpacker.format
    namespace: dict[str, Any] = {
        "pack": struct.Struct(_HEADER_TAIL.format + fmt.lstrip("<")).pack,
        "crc_extra": crc_extra,
        "LENGTHS": _LENGTHS,
        "crc_pack": _CRC.pack,
        "crc16": mcrf4xx,
    }
    source = _FRAME_SOURCE.format(
        size=cls.unpacker.size,
        src=int(src),
        comp=int(comp),
        mid_lo=mid & 0xFFFF,
        mid_hi=mid >> 16,
        items=_wire_args(cls),
    )
    exec(source, namespace)  # generated from pymavlink's field names
    pack_frame: FramePacker = namespace["pack_frame"]
    return pack_frame


def frame(payload: bytes, crc_extra: bytes, mid: int, seq: int, src: int, comp: int) -> bytes:
    """An unsigned MAVLink 2 frame around a packed payload (trailing zeros trimmed)."""
    if payload[-1] == 0:  # MAVLink 2 trims trailing zeros (keeping one byte)
        payload = payload.rstrip(b"\0") or b"\0"
    body = _HEADER_TAIL.pack(len(payload), 0, 0, seq, src, comp, mid & 0xFFFF, mid >> 16) + payload
    crc16 = mcrf4xx
    assert crc16 is not None
    return b"\xfd" + body + _CRC.pack(crc16(body + crc_extra, 0xFFFF))  # crc_extra last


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


# ------------------------------------------------------------------ decoding

_Builder = Callable[[tuple[Any, ...], int, int, int, int, int, int, bytes, bytes, int], Any]
_FastDecoder = tuple[Callable[[bytes, int], tuple[Any, ...]], int, bytes, _Builder]
_UNKNOWN: Any = object()
_FAST_DECODERS: dict[int, _FastDecoder | None] = {}

_HEADER_DEFAULTS = {"incompat_flags": 0}
"""The header attribute every directly decoded frame has alike (it is unsigned)."""


_BUILDER_SOURCE = """
def build(t, mid, compat, plen, seq, src, comp, msgbuf, payload, crc):
    h = new(header_cls)
    h.mlen = plen
    h.seq = seq
    h.srcSystem = src
    h.srcComponent = comp
    h.msgId = mid
    h.compat_flags = compat
    m = new(cls)
    m._header = h
    m._payload = payload
    m._msgbuf = msgbuf
    m._crc = crc
    {fields}
    return m
"""


def _field_expressions(cls: type[Any]) -> list[str]:
    """Each declared field of ``cls`` as an expression over its unpacked wire tuple ``t``,
    as pymavlink's decoder computes it: scalars as they are, numeric arrays as lists,
    char arrays as bytes without their trailing NULs."""
    lengths = [int(n) for n in cls.lengths]
    out = []
    for j, order in enumerate(int(k) for k in cls.orders):
        tip = sum(lengths[:order])
        width = lengths[order]
        if cls.fieldtypes[j] == "char":
            out.append(f"t[{tip}].rstrip(NUL)")
        elif width == 1:
            out.append(f"t[{tip}]")
        else:
            out.append(f"list(t[{tip}:{tip + width}])")
    return out


def _class_defaults(cls: type[Any]) -> dict[str, Any]:
    """What pymavlink's constructor sets alike on every message of ``cls``: the builder
    leaves them to class attributes, so a message sets only its own values (in 3.12 an
    object whose attributes are set one by one keeps them inline, without a dict)."""
    return {
        "_fieldnames": cls.fieldnames,
        "_type": cls.msgname,
        "_signed": False,
        "_link_id": None,
        "_instances": None,
        "_instance_field": cls.instance_field,
        "_instance_offset": cls.instance_offset,
    }


def _builder(cls: type[Any]) -> _Builder:
    """A function that builds ``cls`` from its unpacked wire tuple, as pymavlink does.

    The result has the class, attributes and values pymavlink's decoder gives it
    (declaration-order fields from the wire-order tuple, the header, the frame),
    without the constructor chain: this is most of the decoding cost of a small message.
    """
    names = [str(n) for n in cls.fieldnames]
    if not all(n.isidentifier() and not iskeyword(n) for n in names):  # pragma: no cover
        raise ValueError(f"unexpected field names in {cls.__name__}")
    header_cls = mavlink.MAVLink_header
    for owner, defaults in ((cls, _class_defaults(cls)), (header_cls, _HEADER_DEFAULTS)):
        for key, value in defaults.items():
            if key not in owner.__dict__:  # (set once; instances pymavlink builds shadow them)
                setattr(owner, key, value)
    exprs = _field_expressions(cls)
    fields = "\n    ".join(f"m.{n} = {e}" for n, e in zip(names, exprs, strict=True))
    namespace: dict[str, Any] = {
        "new": object.__new__,
        "header_cls": header_cls,
        "cls": cls,
        "NUL": b"\x00",
    }
    exec(_BUILDER_SOURCE.format(fields=fields), namespace)  # generated from pymavlink names
    build: _Builder = namespace["build"]
    return build


def _fast_decoder(msg_id: int) -> _FastDecoder | None:
    """How to decode a message id directly: any message of the dialect (None: unknown)."""
    cls = mavlink.mavlink_map.get(msg_id)
    if cls is None or not hasattr(cls, "unpacker"):
        return None
    return (cls.unpacker.unpack_from, cls.unpacker.size, bytes((cls.crc_extra,)), _builder(cls))


def decode_frames(data: bytes, start: int = 0) -> tuple[list[Any], int]:
    """Decode the whole, unsigned MAVLink 2 frames of known messages from ``start`` on.

    Returns the messages (as pymavlink's decoder builds them) and where it stopped:
    the end of the data, an incomplete frame, or the first byte it does not handle
    that way (a signed, MAVLink 1, unknown or corrupt frame, or bytes between frames).
    """
    msgs: list[Any] = []
    append = msgs.append
    i = start
    n = len(data)
    crc16 = mcrf4xx
    assert crc16 is not None
    decoders = _FAST_DECODERS
    header = HEADER.unpack_from
    while n - i >= 12:
        stx, plen, incompat, compat, seq, src, comp, mid_lo, mid_hi = header(data, i)
        if stx != 253 or incompat:  # MAVLink 1, or signed: pymavlink's
            break
        end = i + 12 + plen
        if end > n:
            break
        mid = mid_lo | (mid_hi << 16)
        dec = decoders.get(mid, _UNKNOWN)
        if dec is _UNKNOWN:
            dec = decoders[mid] = _fast_decoder(mid)
        if dec is None:
            break
        unpack_from, size, crc_extra, build = dec
        crc = data[end - 2] | (data[end - 1] << 8)
        if crc16(crc_extra, crc16(data[i + 1 : end - 2], 0xFFFF)) != crc:
            break  # pymavlink reports it (BAD_DATA)
        if plen < size:  # MAVLink 2 trims trailing zeros
            t = unpack_from(data[i + 10 : end - 2] + bytes(size - plen), 0)
        else:
            t = unpack_from(data, i + 10)
        append(build(t, mid, compat, plen, seq, src, comp, data[i:end], data[i + 6 : end - 2], crc))
        i = end
    return msgs, i


class StreamDecoder:
    """Messages from a MAVLink byte stream, frames possibly split across chunks.

    Whole unsigned MAVLink 2 frames of known messages decode directly
    (:func:`decode_frames`); a frame cut at the end of a chunk waits here for the rest;
    any other whole frame (signed, unknown id, bad CRC) goes alone to ``mav``'s pymavlink
    parser, and anything else (MAVLink 1, bytes between frames) goes to it with the rest
    of the chunk, until its parser has consumed everything it holds. The messages, their
    order and pymavlink's BAD_DATA reports are what ``mav.parse_buffer`` alone would give.
    """

    __slots__ = ("mav", "rest")

    def __init__(self, mav: Any) -> None:
        self.mav = mav
        self.rest = b""
        """The start of a frame cut off at the end of the last chunk."""

    def reset(self) -> None:
        """Forget any partial frame (after a parser error)."""
        self.rest = b""
        self.mav.buf = bytearray()
        self.mav.buf_index = 0

    def decode(self, data: bytes) -> list[Any]:
        mav = self.mav
        if mcrf4xx is None or len(mav.buf) != mav.buf_index:
            return mav.parse_buffer(data) or []
        buf = self.rest + data if self.rest else data
        self.rest = b""
        n = len(buf)
        out: list[Any] = []
        pos = 0
        while True:
            msgs, end = decode_frames(buf, pos)
            if msgs:
                out.extend(msgs)
                mav.total_bytes_received += end - pos
                mav.total_packets_received += len(msgs)
            pos = end
            if pos >= n:
                return out
            if buf[pos] != 253:  # MAVLink 1 or bytes between frames: pymavlink resyncs
                out.extend(mav.parse_buffer(buf[pos:]) or ())
                return out
            if n - pos < 10:
                self.rest = buf[pos:]
                return out
            size = 12 + buf[pos + 1] + (13 if buf[pos + 2] & 1 else 0)
            if n - pos < size:  # the rest of this frame comes with the next chunk
                self.rest = buf[pos:]
                return out
            out.extend(mav.parse_buffer(buf[pos : pos + size]) or ())
            pos += size
            if len(mav.buf) != mav.buf_index:  # pymavlink is resyncing: it takes the rest
                out.extend(mav.parse_buffer(buf[pos:]) or ())
                return out
