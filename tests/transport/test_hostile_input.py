"""Hostile input never crashes or hangs anything (property-based, hypothesis).

* The MAVLink byte stream: random bytes, truncated and corrupted frames, wrong
  CRCs, oversize payloads, bursts, in any chunking: ``MavlinkConnection.feed``
  never raises, its parser buffer stays bounded, malformed frames are counted,
  and a valid frame after the garbage is still decoded (the parser resyncs).
* Any field values in the messages the core consumes (NaN, inf, extremes):
  the telemetry decoder never raises.
* Connection strings, move targets, PID / setpoint YAML, parameter names and
  values: users only ever see the documented exceptions (``ValueError`` /
  ``ConfigError`` / ``ParameterError``), raised before anything is sent.
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.control.pid import PositionPIDConfig
from nectar_async.errors import ConfigError, NectarError
from nectar_async.transport.mavlink import MavlinkConnection, PymavlinkTransport
from nectar_async.transport.mavlink.link import parse_connection_string
from nectar_async.vehicle.setpoint_config import SetpointConfig
from nectar_async.vehicle.targets import validate_axes

from .mavwire import Wire, heartbeat

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
AP = Wire(1, 1)


def _frame(msg: Any) -> bytes:
    return bytes(AP.pack(msg))


def _valid_frames() -> list[bytes]:
    return [
        _frame(heartbeat()),
        _frame(mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)),
        _frame(mavlink.MAVLink_statustext_message(4, b"PreArm: hostile test")),
        _frame(mavlink.MAVLink_param_value_message(b"WP_SPD", 5.0, 9, 100, 3)),
    ]


def _corrupt(frame: bytes, how: int, pos: int, value: int) -> bytes:
    b = bytearray(frame)
    if how == 0:  # truncated
        return bytes(b[: max(1, pos % len(b))])
    if how == 1:  # wrong CRC
        b[-1] ^= 0xFF
        return bytes(b)
    if how == 2:  # a flipped byte anywhere
        b[pos % len(b)] ^= value or 1
        return bytes(b)
    if how == 3:  # oversize length field (payload claims more than the frame holds)
        b[1] = 255
        return bytes(b)
    return bytes(b) * 3  # a burst of duplicates


chunk_stream = st.lists(
    st.one_of(
        st.binary(min_size=0, max_size=300),
        st.tuples(
            st.sampled_from(range(4)),
            st.integers(0, 4),
            st.integers(0, 400),
            st.integers(0, 255),
        ),
    ),
    min_size=1,
    max_size=30,
)


@FAST
@given(chunk_stream, st.integers(1, 64))
def test_byte_stream_never_kills_the_receive_path(parts: list[Any], chunk: int) -> None:
    frames = _valid_frames()
    data = bytearray()
    for p in parts:
        if isinstance(p, bytes):
            data += p
        else:
            which, how, pos, value = p
            data += _corrupt(frames[which], how, pos, value)
    conn = MavlinkConnection("udpin://127.0.0.1:0")
    got: list[Any] = []
    conn.add_wildcard(lambda m, _now: got.append(m))
    for i in range(0, len(data), chunk):
        conn.feed(bytes(data[i : i + chunk]), now=0.0)
        assert len(conn.mav.buf) - conn.mav.buf_index <= 300  # bounded: at most one frame
    # whatever came before, a clean frame (after enough bytes to flush a bogus length) decodes
    before = len(got)
    conn.feed(bytes(300) + frames[1], now=0.0)
    assert any(m.get_type() == "ATTITUDE" for m in got[before:])
    assert conn.stats().received >= 1


def test_corrupted_frames_are_counted_as_malformed() -> None:
    conn = MavlinkConnection("udpin://127.0.0.1:0")
    bad = bytearray(_frame(mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0, 0, 0)))
    bad[-1] ^= 0xFF
    for _ in range(5):
        conn.feed(bytes(bad), now=0.0)
    assert conn.stats().malformed >= 5


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=32)
ints32 = st.integers(-(2**31), 2**31 - 1)


def _bound_transport() -> PymavlinkTransport:
    """A transport bound to autopilot 1/1 by a heartbeat (no sockets: messages are fed)."""
    t = PymavlinkTransport("udpin://127.0.0.1:0")
    t._on_wildcard(AP(heartbeat(autopilot=mavlink.MAV_AUTOPILOT_PX4)), 0.0)
    assert t.system_id == 1
    return t


@FAST
@given(st.lists(finite_or_not, min_size=12, max_size=12), st.lists(ints32, min_size=6, max_size=6))
def test_any_field_values_never_break_the_decoder(f: list[float], i: list[int]) -> None:
    t = _bound_transport()
    u16 = [abs(x) % 65536 for x in i]
    msgs = [
        mavlink.MAVLink_attitude_message(1, *f[:6]),
        mavlink.MAVLink_local_position_ned_message(1, *f[:6]),
        mavlink.MAVLink_global_position_int_message(1, i[0], i[1], i[2], i[3], 0, 0, 0, u16[4]),
        mavlink.MAVLink_gps_raw_int_message(
            1, u16[0] % 9, i[0], i[1], i[2], u16[1], u16[2], u16[3], u16[4], u16[5] % 256
        ),
        mavlink.MAVLink_distance_sensor_message(1, u16[0], u16[1], u16[2], 0, 1, u16[3] % 256, 0),
        mavlink.MAVLink_home_position_message(i[0], i[1], i[2], *f[:3], [1, 0, 0, 0], *f[3:6]),
        mavlink.MAVLink_extended_sys_state_message(u16[0] % 256, u16[1] % 256),
        mavlink.MAVLink_battery_status_message(0, 0, 0, 0, [u16[0]] * 10, 0, 0, 0, -1),
        heartbeat(),
        mavlink.MAVLink_odometry_message(
            1, 1, 12, *f[:3], [f[3], f[4], f[5], f[6]], *f[6:12], [math.nan] * 21, [math.nan] * 21
        ),
    ]
    for m in msgs:
        t._on_message(AP(m), 1.0)  # never raises; impossible values are dropped and counted
    assert t.telemetry.state.value is not None  # the heartbeat after them still got through


def test_an_impossible_latitude_is_dropped_counted_and_the_next_message_used() -> None:
    t = _bound_transport()
    gpi = mavlink.MAVLink_global_position_int_message
    t._on_message(AP(gpi(1, 910_000_000, 0, 0, 0, 0, 0, 0, 0)), 1.0)
    assert t.rejected_messages == 1 and t.telemetry.gps.value is None
    t._on_message(AP(gpi(2, 473_977_420, 85_455_940, 488_000, 0, 0, 0, 0, 0)), 1.1)
    g = t.telemetry.gps.value
    assert g is not None and g.latitude == pytest.approx(47.397742)


@FAST
@given(st.text(max_size=60))
def test_connection_strings_raise_value_error_or_parse(url: str) -> None:
    with contextlib.suppress(ValueError):
        parse_connection_string(url)


@FAST
@given(
    st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
    st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
    st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
    st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
)
def test_targets_are_finite_or_refused_with_value_error(
    x: float | None, y: float | None, z: float | None, yaw: float | None
) -> None:
    try:
        axes = validate_axes(x, y, z, yaw)
    except ValueError as exc:
        assert "finite" in str(exc) or "NaN" in str(exc) or "inf" in str(exc)
        return
    for v in (axes.x, axes.y, axes.z, axes.yaw_deg):
        assert v is None or math.isfinite(v)


yaml_text = st.one_of(
    st.text(max_size=200),
    st.sampled_from(
        [
            "x: {kp: .nan}",
            "x: [1, 2",
            "x: {kp: -1}\n",
            "x: {output_min: 2, output_max: 1}",
            "yaw: {kp: 1e999}",
            "!!python/object:os.system 'echo hi'",
            "x:\n  kp: 'fast'",
            "- 1\n- 2",
            "max_velocity_xy: -3",
            "max_velocity_xy: .inf",
        ]
    ),
)


@FAST
@given(yaml_text)
def test_pid_and_setpoint_yaml_only_raise_config_error(text: str) -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cfg.yaml"
        path.write_text(text, encoding="utf-8")
        for load in (PositionPIDConfig.from_yaml, SetpointConfig.from_yaml):
            with contextlib.suppress(ConfigError):
                load(path)


@FAST
@given(st.text(max_size=30), st.one_of(st.floats(allow_nan=True, allow_infinity=True), ints32))
def test_parameter_names_and_values_are_checked_before_the_wire(name: str, value: float) -> None:
    from nectar_async.transport.mavlink.protocol import MavlinkEndpoint

    ep = MavlinkEndpoint()
    ep.receive(AP(heartbeat()), 0.0)
    ep.messages_to_send()
    try:
        ep.start_param_set(name, value, 9, now=0.1)
    except (ValueError, NectarError):
        assert not [m for m in ep.messages_to_send() if m.get_type() == "PARAM_SET"]
        return
    # accepted: the name is a valid MAVLink parameter id and the value is finite
    assert 1 <= len(name.encode("ascii")) <= 16
    assert math.isfinite(float(value))


@pytest.mark.parametrize("bad", ["", "tcp:", "udp://:99999", "serial:", "tcp:host:port", "x" * 500])
def test_malformed_connection_strings_say_what_is_wrong(bad: str) -> None:
    with pytest.raises(ValueError):
        parse_connection_string(bad)
