"""The sans-I/O protocol core, driven by in-memory peers (no sockets, explicit time)."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.errors import (
    CommandRejectedError,
    CommandTimeoutError,
    ConnectionLostError,
    NotConnectedError,
    ParameterError,
)
from nectar_async.transport.mavlink.protocol import (
    AutopilotDiscovered,
    CapabilitiesReceived,
    CommandBusyError,
    LinkLost,
    LinkRestored,
    MavlinkEndpoint,
    ParamEncoding,
    RebootDetected,
    command_name,
    decode_param_value,
    encode_param_value,
)

from .mavwire import Wire, ack, bytewise, heartbeat, kinds, param_value

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
INT8, INT32, UINT32, REAL32 = 2, 6, 5, 9


def bound(**kw: object) -> tuple[MavlinkEndpoint, Wire]:
    """An endpoint that has discovered autopilot 1/1 at t=0."""
    ep = MavlinkEndpoint(**kw)  # type: ignore[arg-type]
    ap = Wire(1, 1)
    ep.receive(ap(heartbeat()), 0.0)
    ep.events()
    ep.messages_to_send()
    return ep, ap


# ------------------------------------------------------------------ discovery


def test_discovery_ignores_gcs_cameras_and_peripherals() -> None:
    ep = MavlinkEndpoint()
    ep.receive(Wire(200, 190)(heartbeat(vtype=mavlink.MAV_TYPE_GCS, autopilot=8)), 0.0)
    ep.receive(Wire(1, 100)(heartbeat(vtype=mavlink.MAV_TYPE_CAMERA, autopilot=8)), 0.1)
    ep.receive(Wire(1, 154)(heartbeat(vtype=mavlink.MAV_TYPE_GIMBAL, autopilot=8)), 0.2)
    assert ep.system_id is None and not ep.is_connected
    assert ep.events() == []
    ep.receive(Wire(1, 1)(heartbeat()), 0.3)
    assert (ep.system_id, ep.component_id, ep.is_connected) == (1, 1, True)
    assert ep.events() == [
        AutopilotDiscovered(1, 1, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 2),
        LinkRestored(1),
    ]


def test_bound_system_id_ignores_other_autopilots() -> None:
    ep = MavlinkEndpoint(system_id=2)
    ep.receive(Wire(1, 1)(heartbeat()), 0.0)
    assert ep.component_id is None and not ep.is_connected
    ep.receive(Wire(2, 1)(heartbeat(autopilot=mavlink.MAV_AUTOPILOT_PX4)), 0.1)
    assert ep.system_id == 2 and ep.is_connected
    assert ep.autopilot == mavlink.MAV_AUTOPILOT_PX4
    # a second component of the same system does not keep the link alive
    ep.events()
    cam = Wire(2, 100)
    for t in (1.0, 2.0, 3.0, 3.5):
        ep.receive(cam(heartbeat()), t)
        ep.handle_timeout(t)
    assert not ep.is_connected
    assert any(isinstance(e, LinkLost) for e in ep.events())


def test_gcs_heartbeat_at_one_hz() -> None:
    ep = MavlinkEndpoint()
    sent = []
    for i in range(31):
        t = i * 0.1
        ep.handle_timeout(t)
        sent += [(t, m) for m in ep.messages_to_send()]
    times = [round(t, 1) for t, _ in sent]
    assert times == [0.0, 1.0, 2.0, 3.0]
    m = sent[0][1]
    assert m.get_type() == "HEARTBEAT" and m.type == mavlink.MAV_TYPE_GCS
    assert m.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    assert 0.0 < ep.next_deadline() - 3.0 <= 1.0


def test_link_lost_after_three_seconds_and_back_within_the_grace() -> None:
    ep, ap = bound()
    op = ep.start_command(ARM, (1,), now=2.0, timeout=5.0)
    ep.handle_timeout(2.9)
    assert ep.is_connected and ep.events() == []
    ep.handle_timeout(3.0)
    assert not ep.is_connected
    assert ep.events() == [LinkLost(1, 3.0)]
    assert not op.done  # rides out the loss
    ep.receive(ap(heartbeat()), 4.0)
    assert ep.is_connected and ep.events() == [LinkRestored(1)]
    ep.receive(ap(ack(ARM, 0)), 4.1)
    assert op.done and op.error is None


def test_any_message_of_the_autopilot_keeps_the_link_alive() -> None:
    """Three lost heartbeats in a row happen every ~2 min at 20 % loss: not a lost link."""
    ep, ap = bound()
    att = mavlink.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for i in range(1, 101):
        ep.receive(ap(att), i * 0.1)
        ep.handle_timeout(i * 0.1)
    assert ep.is_connected and ep.events() == []
    assert ep.silence(10.0) == pytest.approx(0.0)
    ep.handle_timeout(13.0)
    assert not ep.is_connected and ep.events() == [LinkLost(1, 3.0)]
    ep.receive(ap(att), 13.5)  # any message restores it
    assert ep.is_connected and ep.events() == [LinkRestored(1)]


def test_a_link_that_stays_lost_fails_pending_operations_after_the_grace() -> None:
    ep, _ap = bound(command_timeout=0.5, command_attempts=3, link_grace=10.0)
    op = ep.start_command(ARM, (1,), now=0.5)
    t = 0.5
    sends = 0
    while t < 12.9:
        t = round(t + 0.1, 1)
        ep.handle_timeout(t)
        sends += sum(m.get_type() == "COMMAND_LONG" for m in ep.messages_to_send())
    assert not op.done  # retries went on during the loss without using up the attempts
    assert sends > 10 and op.attempts <= 3
    ep.handle_timeout(13.0)
    assert op.done and isinstance(op.error, ConnectionLostError)
    assert "nothing received for 13.0 s" in str(op.error)


def test_reboot_detected_from_boot_time_and_heartbeat_status() -> None:
    ep, ap = bound()
    ep.receive(ap(param_value("X", 1.0, REAL32, 1, 0)), 0.1)
    ep.observe_boot_time(50_000)
    ep.observe_boot_time(50_500)
    assert ep.events() == []
    ep.observe_boot_time(300)
    (ev,) = ep.events()
    assert isinstance(ev, RebootDetected) and "300" in ev.reason
    assert ep.params == {} and ep.capabilities is None
    ep.receive(ap(heartbeat(status=mavlink.MAV_STATE_BOOT)), 1.0)
    assert isinstance(ep.events()[0], RebootDetected)
    ep.receive(ap(heartbeat(status=mavlink.MAV_STATE_BOOT)), 2.0)
    assert ep.events() == []  # still booting, not another reboot


def version(caps: int, sw: int = 0) -> object:
    z8 = [0] * 8
    return mavlink.MAVLink_autopilot_version_message(
        caps, sw, 0, 0, 0, z8, z8, z8, 0, 0, 0, [0] * 18
    )


def test_capabilities_choose_param_encoding() -> None:
    ep, ap = bound()
    assert ep.param_encoding is ParamEncoding.C_CAST  # ArduPilot heartbeat, no capabilities yet
    ep.receive(ap(version(0xFBEF, 0x04070000)), 0.1)
    assert ep.events() == [CapabilitiesReceived(0xFBEF, 0x04070000)]
    assert ep.param_encoding is ParamEncoding.C_CAST  # ArduPilot sets neither bit
    px4, ap4 = MavlinkEndpoint(), Wire(1, 1)
    px4.receive(ap4(heartbeat(autopilot=mavlink.MAV_AUTOPILOT_PX4)), 0.0)
    assert px4.param_encoding is ParamEncoding.BYTEWISE
    px4.receive(ap4(version(0x20000)), 0.1)
    assert px4.param_encoding is ParamEncoding.C_CAST  # the explicit bit wins
    px4.receive(ap4(version(0xE8FF)), 0.2)
    assert px4.param_encoding is ParamEncoding.BYTEWISE  # PX4's real capabilities (0x10 set)


# ------------------------------------------------------------------ commands


def test_command_long_ack_accepted() -> None:
    ep, ap = bound()
    op = ep.start_command(ARM, (1, 21196), now=1.0)
    (m,) = ep.messages_to_send()
    assert m.get_type() == "COMMAND_LONG"
    assert (m.target_system, m.target_component, m.command, m.confirmation) == (1, 1, ARM, 0)
    assert (m.param1, m.param2, m.param7) == (1.0, 21196.0, 0.0)
    ep.receive(ap(ack(ARM, 0)), 1.05)
    assert op.done and op.result().result == 0 and op.result().attempts == 1


def test_ack_matching_on_command_system_component_and_target() -> None:
    ep, ap = bound()
    op = ep.start_command(ARM, (1,), now=0.0)
    ep.receive(Wire(2, 1)(ack(ARM, 0)), 0.1)  # other system
    ep.receive(Wire(1, 100)(ack(ARM, 0)), 0.1)  # other component
    ep.receive(ap(ack(TAKEOFF, 0)), 0.1)  # other command
    ep.receive(ap(ack(ARM, 0, target=(254, 190))), 0.1)  # for another GCS
    assert not op.done
    ep.receive(ap(ack(ARM, 4, target=(0, 0))), 0.2)  # broadcast target matches
    assert op.done and isinstance(op.error, CommandRejectedError)


def test_retransmission_with_increasing_confirmation_then_timeout() -> None:
    ep, _ap = bound(command_timeout=0.5, command_attempts=3)
    op = ep.start_command(TAKEOFF, (0, 0, 0, 0, 0, 0, 3), now=0.0)
    confirmations = [m.confirmation for m in ep.messages_to_send()]
    for t in (0.25, 0.5, 0.75, 1.0, 1.25, 1.5):
        ep.receive(_ap(heartbeat()), t - 0.01)  # the autopilot is heard; its ACKs are lost
        ep.handle_timeout(t)
        confirmations += [
            m.confirmation for m in ep.messages_to_send() if m.get_type() == "COMMAND_LONG"
        ]
    assert confirmations == [0, 1, 2]
    assert op.done
    err = op.error
    assert isinstance(err, CommandTimeoutError) and err.attempts == 3
    assert "NAV_TAKEOFF(22)" in str(err)
    # the id is free again
    ep.start_command(TAKEOFF, (), now=2.0)


def test_in_progress_extends_the_wait_and_reports_progress() -> None:
    ep, ap = bound(command_timeout=0.5, in_progress_timeout=2.0)
    seen: list[float] = []
    op = ep.start_command(ARM, (1,), now=0.0, progress=seen.append)
    ep.messages_to_send()
    ep.receive(ap(ack(ARM, mavlink.MAV_RESULT_IN_PROGRESS, progress=40)), 0.1)
    for t in (0.6, 1.1, 1.6, 2.0):
        ep.handle_timeout(t)
    assert not op.done
    assert [m for m in ep.messages_to_send() if m.get_type() == "COMMAND_LONG"] == []
    ep.receive(ap(ack(ARM, mavlink.MAV_RESULT_IN_PROGRESS, progress=255)), 2.0)
    ep.receive(ap(ack(ARM, 0)), 2.5)
    assert seen[0] == 40.0 and math.isnan(seen[1])
    assert op.result().progress == 255 and op.result().attempts == 1


def test_in_progress_then_silence_times_out() -> None:
    ep, ap = bound(in_progress_timeout=1.0)
    op = ep.start_command(ARM, (1,), now=0.0)
    ep.receive(ap(ack(ARM, mavlink.MAV_RESULT_IN_PROGRESS, progress=10)), 0.1)
    ep.handle_timeout(1.05)
    assert not op.done
    ep.handle_timeout(1.1)
    assert isinstance(op.error, CommandTimeoutError)


def test_rejection_carries_the_statustext() -> None:
    ep, ap = bound()
    ep.receive(ap(mavlink.MAVLink_statustext_message(2, b"old text", 0, 0)), 0.5)
    op = ep.start_command(ARM, (1,), now=1.0)
    ep.receive(
        ap(mavlink.MAVLink_statustext_message(2, b"Arm: Need Position Estimate", 0, 0)), 1.01
    )
    ep.receive(ap(ack(ARM, mavlink.MAV_RESULT_FAILED)), 1.02)
    err = op.error
    assert isinstance(err, CommandRejectedError)
    assert err.result == 4 and err.result_name == "FAILED"
    assert err.detail == "Arm: Need Position Estimate"


def test_rejection_joins_a_chunked_statustext() -> None:
    """PX4 splits texts over 50 chars into chunks sharing an id (recorded: the arming
    refusal arrives as "...failures firs" + "t\\t")."""
    ep, ap = bound()
    op = ep.start_command(ARM, (1,), now=1.0)
    head = b"Arming denied: Resolve system health failures firs"
    ep.receive(ap(mavlink.MAVLink_statustext_message(2, head, 7, 0)), 1.01)
    ep.receive(ap(mavlink.MAVLink_statustext_message(2, b"t\t", 7, 1)), 1.011)
    ep.receive(ap(mavlink.MAVLink_statustext_message(2, b"second", 8, 0)), 1.012)
    ep.receive(ap(ack(ARM, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)), 1.02)
    err = op.error
    assert isinstance(err, CommandRejectedError)
    assert err.detail == "Arming denied: Resolve system health failures first; second"


def test_one_outstanding_command_per_id() -> None:
    ep, ap = bound()
    ep.start_command(ARM, (1,), now=0.0)
    with pytest.raises(CommandBusyError):
        ep.start_command(ARM, (0,), now=0.0)
    other = ep.start_command(TAKEOFF, (), now=0.0)  # a different id is fine
    ep.receive(ap(ack(TAKEOFF, 0)), 0.1)
    assert other.done


def test_command_int_encoding() -> None:
    ep, ap = bound()
    op = ep.start_command(
        mavlink.MAV_CMD_DO_REPOSITION,
        (-1, 1, 0, math.nan, -353632620, math.nan, 600.0),
        use_int=True,
        frame=mavlink.MAV_FRAME_GLOBAL_INT,
        now=0.0,
    )
    (m,) = ep.messages_to_send()
    assert m.get_type() == "COMMAND_INT" and m.frame == mavlink.MAV_FRAME_GLOBAL_INT
    assert (m.x, m.y, m.z) == (-353632620, 0x7FFFFFFF, 600.0)
    ep.receive(ap(ack(mavlink.MAV_CMD_DO_REPOSITION, 0)), 0.1)
    assert op.done and op.error is None


def test_command_validation_and_not_connected() -> None:
    ep = MavlinkEndpoint()
    with pytest.raises(NotConnectedError):
        ep.start_command(ARM, (), now=0.0)
    ep, _ = bound()
    with pytest.raises(ValueError, match="at most 7"):
        ep.start_command(ARM, (0,) * 8, now=0.0)
    with pytest.raises(ValueError, match="int32"):
        ep.start_command(ARM, (0, 0, 0, 0, 1e12), use_int=True, now=0.0)
    assert ep.messages_to_send() == []
    assert command_name(400) == "COMPONENT_ARM_DISARM(400)"
    assert command_name(31999) == "MAV_CMD(31999)"


# ------------------------------------------------------------------ parameter encodings


def test_observed_encodings() -> None:
    # ArduPilot DISARM_DELAY (INT8) = 10 arrives as 10.0f (bytes 00 00 20 41)
    assert struct.pack("<f", encode_param_value(10, INT8, ParamEncoding.C_CAST)) == bytes.fromhex(
        "00002041"
    )
    assert decode_param_value(10.0, INT8, ParamEncoding.C_CAST) == 10.0
    # PX4 MAV_SYS_ID (INT32) = 7 arrives as bytes 07 00 00 00
    wire = encode_param_value(7, INT32, ParamEncoding.BYTEWISE)
    assert struct.pack("<f", wire) == bytes.fromhex("07000000")
    assert decode_param_value(wire, INT32, ParamEncoding.BYTEWISE) == 7.0
    # COM_FLTMODE1 = -1 is ff ff ff ff (a NaN as a float): exact bytes decode right
    assert decode_param_value(math.nan, INT32, ParamEncoding.BYTEWISE, b"\xff\xff\xff\xff") == -1.0
    assert decode_param_value(1.5, REAL32, ParamEncoding.BYTEWISE) == 1.5


@given(st.integers(-(2**31), 2**31 - 1))
def test_bytewise_int32_roundtrip(v: int) -> None:
    wire = encode_param_value(v, INT32, ParamEncoding.BYTEWISE)
    raw = struct.pack("<i", v)
    assert decode_param_value(wire, INT32, ParamEncoding.BYTEWISE, raw) == float(v)


@given(st.integers(-128, 127))
def test_int8_roundtrip_both_encodings(v: int) -> None:
    for enc in ParamEncoding:
        wire = encode_param_value(v, INT8, enc)
        assert decode_param_value(wire, INT8, enc, struct.pack("<f", wire)) == float(v)


def test_encoding_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="out of range"):
        encode_param_value(200, INT8, ParamEncoding.C_CAST)
    with pytest.raises(ValueError, match="integer"):
        encode_param_value(1.5, INT32, ParamEncoding.BYTEWISE)
    with pytest.raises(ValueError, match="finite"):
        encode_param_value(math.inf, REAL32, ParamEncoding.C_CAST)


# ------------------------------------------------------------------ parameter protocol


def test_read_by_name_accepts_index_65535() -> None:
    ep, ap = bound()
    op = ep.start_param_read("DISARM_DELAY", now=0.0)
    (m,) = ep.messages_to_send()
    assert m.get_type() == "PARAM_REQUEST_READ" and m.param_index == -1
    assert m.param_id == "DISARM_DELAY"
    ep.receive(ap(param_value("DISARM_DELAY", 10.0, INT8, 1349, 65535)), 0.02)
    entry = op.result()
    assert (entry.value, entry.param_type, entry.count) == (10.0, INT8, 1349)


def test_read_of_unknown_name_fails_after_retries() -> None:
    ep, ap = bound(param_timeout=0.5, param_attempts=3)
    op = ep.start_param_read("NO_SUCH", now=0.0)
    ep.receive(ap(param_value("OTHER", 1.0, REAL32, 10, 3)), 0.1)  # unrelated
    sent = len(ep.messages_to_send())
    for t in (0.5, 1.0, 1.5):
        ep.receive(ap(heartbeat()), t - 0.01)  # heard, but no reply: no such name
        ep.handle_timeout(t)
        sent += len([m for m in ep.messages_to_send() if m.get_type() == "PARAM_REQUEST_READ"])
    assert sent == 3
    assert isinstance(op.error, ParameterError) and "NO_SUCH" in str(op.error)


def test_set_confirmed_by_echo_with_bytewise_encoding() -> None:
    ep, ap = bound()
    ep.receive(ap(heartbeat(autopilot=mavlink.MAV_AUTOPILOT_PX4)), 0.0)
    assert ep.param_encoding is ParamEncoding.BYTEWISE
    op = ep.start_param_set("MAV_SYS_ID", 7, INT32, now=0.0)
    (m,) = ep.messages_to_send()
    assert m.get_type() == "PARAM_SET" and m.param_type == INT32
    assert struct.pack("<f", m.param_value) == bytes.fromhex("07000000")
    ep.receive(ap(param_value("MAV_SYS_ID", bytewise(7), INT32, 911, 510)), 0.02)
    assert op.result().value == 7.0 and ep.params["MAV_SYS_ID"].index == 510


def test_set_whose_echo_keeps_another_value_fails() -> None:
    ep, ap = bound(param_timeout=0.5, param_attempts=2)
    op = ep.start_param_set("WPNAV_SPEED", 5000.0, REAL32, now=0.0)
    ep.receive(ap(param_value("WPNAV_SPEED", 1000.0, REAL32, 1349, 65535)), 0.02)
    assert not op.done
    ep.handle_timeout(0.5)
    resent = [m for m in ep.messages_to_send() if m.get_type() == "PARAM_SET"]
    assert len(resent) == 2  # first send and one retry
    ep.receive(ap(param_value("WPNAV_SPEED", 1000.0, REAL32, 1349, 65535)), 0.6)
    ep.handle_timeout(1.0)
    assert isinstance(op.error, ParameterError) and "kept 1000.0" in str(op.error)


def test_partial_list_re_requests_missing_indices() -> None:
    ep, ap = bound(list_gap_timeout=0.3)
    progress: list[float] = []
    op = ep.start_param_list(now=0.0, progress=progress.append)
    assert kinds(ep.messages_to_send()) == ["PARAM_REQUEST_LIST"]
    for i in (0, 1, 3, 4):
        ep.receive(ap(param_value(f"P{i}", float(i), REAL32, 5, i)), 0.01 * (i + 1))
    ep.receive(ap(param_value("_HASH_CHECK", 1.0, UINT32, 5, 65535)), 0.06)  # PX4 extra
    ep.receive(ap(param_value("STAT_RUNTIME", 9.0, INT32, 5, 65535)), 0.07)  # unsolicited
    ep.handle_timeout(0.2)
    assert not op.done and kinds(ep.messages_to_send()) == ["HEARTBEAT"]
    ep.handle_timeout(0.4)
    (req,) = ep.messages_to_send()
    assert req.get_type() == "PARAM_REQUEST_READ" and req.param_index == 2
    ep.receive(ap(param_value("P2", 2.0, REAL32, 5, 2)), 0.45)
    assert op.result() == {f"P{i}": float(i) for i in range(5)}
    assert progress == [0.2, 0.4, 0.6, 0.8, 1.0]


def test_list_incomplete_after_rounds_fails() -> None:
    ep, ap = bound(list_gap_timeout=0.3, list_rounds=2)
    op = ep.start_param_list(now=0.0)
    ep.receive(ap(param_value("P0", 0.0, REAL32, 3, 0)), 0.01)
    t = 0.01
    while not op.done and t < 5:
        t += 0.1
        ep.handle_timeout(t)
    assert isinstance(op.error, ParameterError)
    assert "got 1 of 3" in str(op.error)
    rereads = [m for m in ep.messages_to_send() if m.get_type() == "PARAM_REQUEST_READ"]
    assert sorted(m.param_index for m in rereads) == [1, 1, 2, 2]


def test_list_with_no_answer_retries_then_fails() -> None:
    ep, _ = bound(param_timeout=0.5, param_attempts=2)
    op = ep.start_param_list(now=0.0)
    t = 0.0
    while not op.done and t < 10:
        t += 0.25
        ep.handle_timeout(t)
    assert isinstance(op.error, ParameterError) and "unknown" in str(op.error)
    assert kinds(ep.messages_to_send()).count("PARAM_REQUEST_LIST") == 2


def test_param_name_validation() -> None:
    ep, _ = bound()
    with pytest.raises(ValueError, match="16"):
        ep.start_param_read("A" * 17, now=0.0)
    with pytest.raises(ValueError, match="non-empty"):
        ep.start_param_read("", now=0.0)
    with pytest.raises(ValueError, match="range"):
        ep.start_param_set("X", 1000, INT8, now=0.0)
    assert ep.messages_to_send() == []


def test_close_fails_everything_pending() -> None:
    ep, _ = bound()
    ops = [
        ep.start_command(ARM, (), now=0.0),
        ep.start_param_read("A", now=0.0),
        ep.start_param_set("B", 1.0, REAL32, now=0.0),
        ep.start_param_list(now=0.0),
    ]
    ep.close(RuntimeError("closed"))
    assert all(op.done and isinstance(op.error, RuntimeError) for op in ops)
    assert ep.next_deadline() < math.inf  # only the heartbeat / link timers remain
