"""The direct packer and decoder (nectar_async.mavcodec) match pymavlink exactly."""

from __future__ import annotations

import inspect
import random
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.mavcodec import decode_frames as _decode_fast
from nectar_async.mavcodec import fast_packer as _fast_packer
from nectar_async.transport.mavlink.connection import MavlinkConnection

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


def _any_message(cls: Any, rng: random.Random, zeros: bool) -> Any:
    """Random values for any message, arrays and strings included."""
    kwargs: dict[str, Any] = {}
    widths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # wire order
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = widths[name]
        if ftype == "char":
            k = 0 if zeros else rng.randint(0, max(n, 1))
            kwargs[name] = bytes(rng.choice(b"ABCxyz_019") for _ in range(k))
            continue

        def one(ftype: str = ftype) -> Any:
            if ftype in ("float", "double"):
                return 0.0 if zeros else rng.uniform(-1e4, 1e4)
            lo, hi = _INT_RANGES[ftype]
            return 0 if zeros else rng.randint(lo, hi)

        kwargs[name] = [one() for _ in range(n)] if n else one()
    return cls(**kwargs)


def _all_classes() -> list[Any]:
    return [
        cls
        for _, cls in inspect.getmembers(mavlink, inspect.isclass)
        if issubclass(cls, mavlink.MAVLink_message)
        and hasattr(cls, "unpacker")
        and mavlink.mavlink_map.get(cls.id) is cls
    ]


def _scalar_classes() -> list[Any]:
    out = []
    for _, cls in inspect.getmembers(mavlink, inspect.isclass):
        if (
            issubclass(cls, mavlink.MAVLink_message)
            and hasattr(cls, "unpacker")
            and _fast_packer(cls) is not None
            and not any(cls.array_lengths)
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
            expected = ref._buf.getvalue()
            ref._buf.seek(0)
            ref._buf.truncate()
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


def test_simulator_packing_matches_pymavlink_for_every_scalar_message() -> None:
    """The simulator's telemetry path (nectar_async.mavcodec.pack_message)."""
    from nectar_async.mavcodec import pack_message

    rng = random.Random(8)
    for cls in _scalar_classes():
        enc = mavlink.MAVLink(None, srcSystem=rng.randint(1, 255), srcComponent=1)
        enc.seq = rng.randint(0, 255)
        msg = _random_message(cls, rng, rng.random() < 0.3)
        assert pack_message(msg, enc.seq, enc.srcSystem, 1) == bytes(msg.pack(enc)), cls.__name__
    assert pack_message(mavlink.MAVLink_statustext_message(4, b"x"), 0, 1, 1) is None


def test_array_messages_pack_directly_and_strings_keep_pymavlink_packing() -> None:
    from nectar_async.mavcodec import pack_message

    assert _fast_packer(mavlink.MAVLink_param_set_message) is None  # char[16] name
    assert _fast_packer(mavlink.MAVLink_statustext_message) is None
    rng = random.Random(9)
    arrays = [c for c in _all_classes() if any(c.array_lengths) and "char" not in c.fieldtypes]
    assert mavlink.MAVLink_distance_sensor_message in arrays and len(arrays) > 20
    for cls in arrays:
        enc = mavlink.MAVLink(None, srcSystem=9, srcComponent=1)
        enc.seq = rng.randint(0, 255)
        msg = _any_message(cls, rng, rng.random() < 0.3)
        assert pack_message(msg, enc.seq, 9, 1) == bytes(msg.pack(enc)), cls.__name__
    conn = MavlinkConnection("udpin://127.0.0.1:0")
    data = conn.encode(mavlink.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 500.0, 9))
    (got,) = mavlink.MAVLink(None).parse_buffer(data) or []
    assert got.param_id == "WPNAV_SPEED" and got.param_value == 500.0


def _same(a: Any, b: Any) -> None:
    assert type(a) is type(b)
    assert a.to_dict() == b.to_dict()
    for attr in ("msgId", "incompat_flags", "compat_flags", "mlen", "seq", "srcSystem"):
        assert getattr(a._header, attr) == getattr(b._header, attr), attr
    assert a._header.srcComponent == b._header.srcComponent
    assert (a._msgbuf, a._payload, a._crc, a._signed) == (b._msgbuf, b._payload, b._crc, b._signed)
    for attr in ("_fieldnames", "_type", "_link_id", "_instances", "_instance_field"):
        assert getattr(a, attr) == getattr(b, attr), attr  # (class attributes of ours)
    for get in ("get_type", "get_msgId", "get_srcSystem", "get_srcComponent", "get_seq"):
        assert getattr(a, get)() == getattr(b, get)(), get


def test_fast_decoder_matches_pymavlink_for_every_scalar_message() -> None:
    rng = random.Random(11)
    enc = mavlink.MAVLink(None, 42, 1)
    for cls in _scalar_classes():
        for zeros in (False, True):
            frame = bytes(_random_message(cls, rng, zeros).pack(enc))
            enc.seq = (enc.seq + 1) % 256
            msgs, used = _decode_fast(frame)
            assert used == len(frame) and len(msgs) == 1, cls.__name__
            (ref,) = mavlink.MAVLink(None).parse_buffer(frame) or []
            _same(msgs[0], ref)


def test_fast_decoder_matches_pymavlink_for_every_message() -> None:
    """Arrays and strings too: every message of the dialect decodes as pymavlink's."""
    rng = random.Random(12)
    enc = mavlink.MAVLink(None, 42, 1)
    classes = _all_classes()
    assert len(classes) > len(_scalar_classes()) + 50
    for cls in classes:
        for zeros in (False, True):
            frame = bytes(_any_message(cls, rng, zeros).pack(enc))
            enc.seq = (enc.seq + 1) % 256
            msgs, used = _decode_fast(frame)
            assert used == len(frame) and len(msgs) == 1, cls.__name__
            (ref,) = mavlink.MAVLink(None).parse_buffer(frame) or []
            _same(msgs[0], ref)


def test_frames_cut_anywhere_decode_without_pymavlink() -> None:
    """A TCP or serial stream splits frames at any byte: the partial frame waits for
    the rest instead of sending the stream down pymavlink's byte-by-byte parser."""
    rng = random.Random(5)
    enc = mavlink.MAVLink(None, 3, 1)
    kinds = [
        mavlink.MAVLink_attitude_message,
        mavlink.MAVLink_distance_sensor_message,  # float[4]
        mavlink.MAVLink_statustext_message,  # char[50]
        mavlink.MAVLink_battery_status_message,  # uint16[10]
        mavlink.MAVLink_heartbeat_message,
    ]
    frames = []
    for _ in range(400):
        frames.append(bytes(_any_message(rng.choice(kinds), rng, False).pack(enc)))
        enc.seq = (enc.seq + 1) % 256
    stream = b"".join(frames)
    expected = mavlink.MAVLink(None).parse_buffer(stream) or []
    conn = MavlinkConnection("udpin://127.0.0.1:0")
    slow_calls = 0
    original = conn.mav.parse_buffer

    def counting(data: bytes) -> Any:
        nonlocal slow_calls
        slow_calls += 1
        return original(data)

    conn.mav.parse_buffer = counting  # type: ignore[method-assign]
    got: list[Any] = []
    conn.add_wildcard(lambda m, _now: got.append(m))
    pos = 0
    while pos < len(stream):
        step = rng.randint(1, 300)
        conn.feed(stream[pos : pos + step], now=0.0)
        pos += step
    assert slow_calls == 0
    assert len(got) == len(expected) == 400
    for a, b in zip(got, expected, strict=True):
        _same(a, b)
    assert conn.stats().malformed == 0 and conn.mav.total_packets_received == 400


def test_feed_splits_garbage_and_signed_or_text_frames_like_pymavlink() -> None:
    rng = random.Random(3)
    enc = mavlink.MAVLink(None, 7, 1)
    frames = []
    scalar = _scalar_classes()  # once: each call compiles a packer per class
    for k in range(300):
        kind = k % 6
        if kind == 0:
            msg: Any = mavlink.MAVLink_statustext_message(4, b"hello %d" % k)  # char field
        elif kind == 1:
            frames.append(b"\x00\x55garbage")  # bad bytes between frames
            msg = mavlink.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3)
        elif kind == 2:
            frame = bytearray(mavlink.MAVLink_attitude_message(k, 0.1, 0, 0, 0, 0, 0).pack(enc))
            frame[-1] ^= 0xFF  # bad CRC
            frames.append(bytes(frame))
            enc.seq = (enc.seq + 1) % 256
            continue
        else:
            msg = _random_message(rng.choice(scalar), rng, False)
        frames.append(bytes(msg.pack(enc)))
        enc.seq = (enc.seq + 1) % 256
    stream = b"".join(frames)
    reference = mavlink.MAVLink(None)
    reference.robust_parsing = True
    expected = [m for m in reference.parse_buffer(stream) or [] if m.get_msgId() >= 0]
    for trial in range(3):
        conn = MavlinkConnection("udpin://127.0.0.1:0")
        got: list[Any] = []
        conn.add_wildcard(lambda m, _now, got=got: got.append(m))
        if trial == 0:  # frame by frame, as a TCP peer usually delivers them
            for frame in frames:
                conn.feed(frame, now=0.0)
        pos = len(stream) if trial == 0 else 0
        while pos < len(stream):  # random chunking splits frames anywhere
            step = rng.randint(1, 200)
            conn.feed(stream[pos : pos + step], now=0.0)
            pos += step
        assert len(got) == len(expected)
        for a, b in zip(got, expected, strict=True):
            _same(a, b)
        assert conn.stats().malformed > 0


def test_args_packer_matches_pymavlink_for_every_numeric_message() -> None:
    """The simulator's busiest streams are packed from constructor arguments (no message
    object): the same frame as pymavlink's, for every message without strings."""
    from nectar_async.mavcodec import args_packer, frame

    rng = random.Random(9)
    checked = 0
    for cls in _all_classes():
        packer = args_packer(cls)
        if "char" in cls.fieldtypes:
            assert packer is None, cls.__name__
            continue
        assert packer is not None, cls.__name__
        pack, crc_extra, mid = packer
        for zeros in (False, True):
            msg = _any_message(cls, rng, zeros)
            args = tuple(getattr(msg, name) for name in cls.fieldnames)  # declaration order
            enc = mavlink.MAVLink(None, srcSystem=rng.randint(1, 255), srcComponent=1)
            enc.seq = rng.randint(0, 255)
            got = frame(pack(args), crc_extra, mid, enc.seq, enc.srcSystem, 1)
            assert got == bytes(msg.pack(enc)), cls.__name__
        checked += 1
    assert checked > 150


def test_frame_packer_matches_pymavlink_for_every_numeric_message() -> None:
    """The setpoints' whole-frame packer (header and payload in one pack): the same frame
    as pymavlink's, trailing zeros trimmed, for every message without strings."""
    from nectar_async.mavcodec import frame_packer

    rng = random.Random(11)
    checked = 0
    for cls in _all_classes():
        src = rng.randint(1, 255)
        pack = frame_packer(cls, src, 190)
        if "char" in cls.fieldtypes:
            assert pack is None, cls.__name__
            continue
        assert pack is not None, cls.__name__
        for zeros in (False, True):
            msg = _any_message(cls, rng, zeros)
            args = tuple(getattr(msg, name) for name in cls.fieldnames)  # declaration order
            enc = mavlink.MAVLink(None, srcSystem=src, srcComponent=190)
            enc.seq = rng.randint(0, 255)
            assert pack(enc.seq, args) == bytes(msg.pack(enc)), cls.__name__
        checked += 1
    assert checked > 150
