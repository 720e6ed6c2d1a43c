"""Parameter protocol of both personalities: list, read, set, typed encodings."""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from simharness import Harness

from nectar_async.sim.params import Encoding, decode_value, encode_value


def raw(value: float) -> bytes:
    return struct.pack("<f", value)


def test_encoding_functions_round_trip() -> None:
    # ArduPilot C-cast: DISARM_DELAY (INT8) = 10 travels as 10.0f = 00002041 (recording)
    assert raw(encode_value(2, 10, Encoding.C_CAST)).hex() == "00002041"
    # PX4 bytewise: MAV_SYS_ID (INT32) = 7 -> 07000000, COM_FLTMODE1 -1 -> ffffffff,
    # SYS_AUTOSTART 10040 -> 38270000 (recording)
    assert raw(encode_value(6, 7, Encoding.BYTEWISE)).hex() == "07000000"
    assert raw(encode_value(6, -1, Encoding.BYTEWISE)).hex() == "ffffffff"
    assert raw(encode_value(6, 10040, Encoding.BYTEWISE)).hex() == "38270000"
    for ptype, value in ((1, 200), (2, -5), (3, 60000), (4, -30000), (5, 4000000000), (6, -7)):
        wire = encode_value(ptype, value, Encoding.BYTEWISE)
        assert decode_value(ptype, wire, Encoding.BYTEWISE) == value
        wire = encode_value(ptype, value, Encoding.C_CAST)
        assert decode_value(ptype, wire, Encoding.C_CAST) == value
    assert decode_value(9, 1.5, Encoding.BYTEWISE) == 1.5


def _list(h: Harness) -> list[mav.MAVLink_param_value_message]:
    n = len(h.out)
    h.send(mav.MAVLink_param_request_list_message(1, 1))
    h.run(3.0)
    return [m for m in h.out[n:] if m.get_type() == "PARAM_VALUE"]


def test_ardupilot_list_read_set_c_cast() -> None:
    h = Harness("ardupilot")
    got = _list(h)
    count = got[0].param_count
    # 1349 params at boot + 15 RNGFND1_* with the rangefinder enabled = 1364 (recording)
    assert count == 1364 and len(got) == count
    assert [m.param_index for m in got] == list(range(count))
    assert (got[0].param_id, got[0].param_value, got[0].param_type) == ("FORMAT_VERSION", 120, 4)
    by = {m.param_id: m for m in got}
    assert raw(by["DISARM_DELAY"].param_value).hex() == "00002041"
    assert by["WP_SPD"].param_value == 10.0 and "WPNAV_SPEED" not in by  # 4.7 SI names
    assert by["RTL_ALT"].param_value == 1500 and by["GUID_TIMEOUT"].param_value == 3.0
    # read by name: index 65535; by index: the real index; unknown: no reply
    n = len(h.out)
    h.send(mav.MAVLink_param_request_read_message(1, 1, b"DISARM_DELAY", -1))
    h.send(mav.MAVLink_param_request_read_message(1, 1, b"", 0))
    h.send(mav.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1))
    h.send(mav.MAVLink_param_request_read_message(1, 1, b"", 30000))
    h.run(0.1)
    replies = [m for m in h.out[n:] if m.get_type() == "PARAM_VALUE"]
    assert [(m.param_id, m.param_index) for m in replies] == [
        ("DISARM_DELAY", 65535),
        ("FORMAT_VERSION", 0),
    ]
    # set: echo with index 65535; integer params take the C-cast value
    n = len(h.out)
    h.send(mav.MAVLink_param_set_message(1, 1, b"DISARM_DELAY", 5.0, 2))
    echo = [m for m in h.out[n:] if m.get_type() == "PARAM_VALUE"]
    assert [(m.param_id, m.param_value, m.param_index) for m in echo] == [
        ("DISARM_DELAY", 5.0, 65535)
    ]
    assert h.v.params["DISARM_DELAY"] == 5


def test_ardupilot_legacy_wpnav_and_rangefinder_params_appear() -> None:
    h = Harness("ardupilot", legacy_wpnav=True, rangefinder=False)
    assert "WPNAV_SPEED" in h.v.params and "WP_SPD" not in h.v.params
    assert h.v.params["WPNAV_SPEED"] == 1000.0  # cm/s
    assert len(h.v.params) == 1349
    n = len(h.out)
    h.send(mav.MAVLink_param_set_message(1, 1, b"RNGFND1_TYPE", 100.0, 2))
    echo = next(m for m in h.out[n:] if m.get_type() == "PARAM_VALUE")
    assert echo.param_count == 1364  # 15 RNGFND1_* appear at once, no reboot (recording)
    # the legacy speed still limits the physics: 1.5 m/s cap
    h.send(mav.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 150.0, 9))
    h.ap_airborne(2.0)
    h.local(0xDF8, x=15.0, y=0.0, z=-2.0)
    peak = 0.0
    for _ in range(200):
        h.run(0.05)
        peak = max(peak, abs(h.v.velocity[1]))
    assert 1.3 < peak <= 1.55


def test_px4_list_read_set_bytewise() -> None:
    h = Harness("px4")
    got = _list(h)
    assert len(got) == 912  # 911 + _HASH_CHECK (recording)
    assert got[0].param_count == 911
    assert [m.param_index for m in got[:-1]] == list(range(911))
    last = got[-1]
    assert (last.param_id, last.param_type, last.param_index) == ("_HASH_CHECK", 5, 65535)
    by = {m.param_id: m for m in got}
    assert raw(by["MAV_SYS_ID"].param_value).hex() == "01000000"
    assert raw(by["COM_FLTMODE1"].param_value).hex() == "ffffffff"
    assert by["MPC_XY_CRUISE"].param_value == 5.0 and by["COM_OF_LOSS_T"].param_value == 1.0
    n = len(h.out)
    h.send(mav.MAVLink_param_request_read_message(1, 1, b"MPC_XY_CRUISE", -1))
    h.send(mav.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1))
    h.send(mav.MAVLink_param_request_read_message(1, 1, b"", 5000))
    replies = [m for m in h.out[n:] if m.get_type() == "PARAM_VALUE"]
    assert [(m.param_id, m.param_index, m.param_count) for m in replies] == [
        ("MPC_XY_CRUISE", 613, 911)  # the real index (recording)
    ]
    # wrong type (REAL32 for INT32 NAV_DLL_ACT): no reply; right type: echo, real index
    n = len(h.out)
    h.send(mav.MAVLink_param_set_message(1, 1, b"NAV_DLL_ACT", 1.0, 9))
    assert not [m for m in h.out[n:] if m.get_type() == "PARAM_VALUE"]
    wire = encode_value(6, 3, Encoding.BYTEWISE)
    h.send(mav.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", wire, 6))
    echo = [m for m in h.out[n:] if m.get_type() == "PARAM_VALUE"]
    assert [(m.param_id, m.param_index) for m in echo] == [("COM_OBL_RC_ACT", 284)]
    assert raw(echo[0].param_value).hex() == "03000000"
    assert h.v.params["COM_OBL_RC_ACT"] == 3


@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_sysid_param_follows_vehicle(firmware: str) -> None:
    h = Harness(firmware)
    name = "MAV_SYSID" if firmware == "ardupilot" else "MAV_SYS_ID"
    assert h.v.params[name] == 1
