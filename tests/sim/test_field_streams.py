"""The simulator's messages leave as constructor arguments (no message object); what goes
on the wire is what the MAVLink layer's ``fields_*`` make, packed as pymavlink packs it."""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from simharness import Harness


@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_field_streams_send_what_the_builders_make(firmware: str) -> None:
    h = Harness(firmware, rangefinder=True)
    h.run(2.0)  # booted, EKF ready: position streams valid
    ap = h.ap
    ap.body.vx, ap.body.vy, ap.body.psi = 1.25, -0.5, 0.7  # non-trivial values
    table = h.v.mavlink.table
    busy = {30, 31, 32, 33, 74, 105, 132, 245, 331}  # the 100/50/30 Hz streams and sensors
    assert set(table) >= busy
    drawn = {2, 24}  # SYSTEM_TIME (the wall clock), GPS_RAW_INT (noise drawn per call)
    enc = mav.MAVLink(None, srcSystem=ap.sysid, srcComponent=1)
    for mid, (cls, fields) in table.items():
        got = fields()
        if got is None:  # nothing to say in this state (no target, no origin...)
            assert mid not in busy, cls.__name__
            continue
        many = got if isinstance(got, list) else [got]  # DISTANCE_SENSOR: one per sensor
        for args in many:
            assert len(args) == len(cls.fieldnames), cls.__name__  # every field, in order
        n = len(h.out)
        built: list[bytes] = []
        h.v._write = built.append  # type: ignore[method-assign]
        ap.send_message_now(mid)
        h.v._write = h._capture  # type: ignore[method-assign]
        assert len(built) == len(many), cls.__name__
        if mid not in drawn:
            for buf, args in zip(built, many, strict=True):
                want = cls(*args)  # pymavlink's own packing of the same arguments
                enc.seq = buf[4]
                assert buf == bytes(want.pack(enc)), cls.__name__
        assert all(type(m) is cls for m in h.v.mavlink.build(mid))
        assert len(h.out) == n


def test_listeners_still_get_message_objects() -> None:
    h = Harness("ardupilot")
    h.run(2.0)
    seen: list[Any] = []
    h.v.add_listener(lambda m, src, comp: seen.append(m))
    n = len(h.out)
    h.ap.send_message_now(30)
    assert [m.get_type() for m in seen] == ["ATTITUDE"]
    assert [m.get_type() for m in h.out[n:]] == ["ATTITUDE"]  # and it went on the wire
