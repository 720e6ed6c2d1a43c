"""The link-neutral autopilot core's public entry points (what the DDS and MAVLink layers
call) and the firmware rules that live in the personalities, not in the core."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav
from simharness import Harness

from nectar_async.sim.autopilot import FRAME_GLOBAL_RELATIVE_ALT_INT, Command


def test_execute_answers_through_the_callback_before_the_follow_up() -> None:
    h = Harness("ardupilot")
    h.run(1.2)
    answers: list[tuple[int, int]] = []
    n = len(h.out)
    cmd = Command(512, (148.0, 0, 0, 0, 0, 0, 0), 255, 190)  # REQUEST_MESSAGE AUTOPILOT_VERSION
    result = h.ap.execute(cmd, lambda c, r: answers.append((c.command, r)))
    assert result == 0 and answers == [(512, 0)]
    sent = [m.get_type() for m in h.out[n:]]
    assert "COMMAND_ACK" not in sent  # the callback answered instead of the outbox
    assert sent == ["AUTOPILOT_VERSION"]
    # without a callback the outbox ACKs (to the sender), then the follow-up
    n = len(h.out)
    assert h.ap.execute(cmd) == 0
    ack, av = h.out[n:]
    assert ack.get_type() == "COMMAND_ACK" and (ack.target_system, ack.target_component) == (
        255, 190,
    )  # fmt: skip
    assert av.get_type() == "AUTOPILOT_VERSION"


def test_a_refused_command_is_answered_and_not_followed() -> None:
    h = Harness("px4")
    h.run(1.2)
    h.v.command_faults.refuse.append((512, 4))
    answers: list[int] = []
    cmd = Command(512, (148.0, 0, 0, 0, 0, 0, 0), 255, 190)
    n = len(h.out)
    assert h.ap.execute(cmd, lambda c, r: answers.append(r)) == 4
    assert answers == [4] and h.out[n:] == []


def test_text_listeners_hear_the_text_the_link_suffixes() -> None:
    h = Harness("px4")
    heard: list[tuple[int, str]] = []
    h.ap.text_listeners.append(lambda sev, text: heard.append((sev, text)))
    h.ap.statustext(6, "Takeoff detected")
    assert heard == [(6, "Takeoff detected")]
    assert h.msgs("STATUSTEXT")[-1].text == "Takeoff detected\t"  # PX4's MAVLink log: a tab
    a = Harness("ardupilot")
    a.ap.statustext(6, "Arming motors")
    assert a.msgs("STATUSTEXT")[-1].text == "Arming motors"


def test_the_frame6_quirk_is_px4s_and_off_by_default() -> None:
    lat, lon = 47.397742, 8.545594
    results = {}
    for firmware, quirk in (("px4", False), ("px4", True), ("ardupilot", True)):
        h = Harness(firmware, px4_frame6_quirk=quirk, home=(lat, lon, 488.0))
        h.ap.home_local = (0.0, 0.0, 1.0)  # home 1 m above the EKF origin
        _, _, up = h.ap.global_to_local(FRAME_GLOBAL_RELATIVE_ALT_INT, lat, lon, 4.0)
        results[firmware, quirk] = up
    assert results["px4", False] == 5.0  # 4 m above home
    assert results["px4", True] == 3.0  # PX4's sign error, when asked for
    assert results["ardupilot", True] == 5.0  # not ArduPilot's


def test_a_read_by_name_carries_each_firmwares_index() -> None:
    for firmware, name, want in (("ardupilot", "RTL_ALT", 65535), ("px4", "MPC_XY_CRUISE", None)):
        h = Harness(firmware)
        n = len(h.out)
        h.send(mav.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
        (pv,) = [m for m in h.out[n:] if m.get_type() == "PARAM_VALUE"]
        assert pv.param_id == name
        own = h.ap.params.index_of(name)
        assert pv.param_index == (own if want is None else want)
        assert math.isfinite(pv.param_value)
