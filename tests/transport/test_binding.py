"""Binding a MAVLink transport to its autopilot, with and without a given system id: both
ways, every message of the bound autopilot keeps the link alive (not only heartbeats).
No sockets: messages are fed to the handlers the connection would call."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.transport.mavlink import PymavlinkTransport

from .mavwire import Wire, heartbeat

AP = Wire(1, 1)


@pytest.mark.parametrize("given_id", [None, 1])
def test_traffic_after_the_first_heartbeat_keeps_the_link(given_id: int | None) -> None:
    t = PymavlinkTransport("udpin://127.0.0.1:0", system_id=given_id)
    proto = t.protocol
    if given_id is None:
        t._on_wildcard(AP(heartbeat()), 0.0)
    else:  # what start() routes for a transport told its system id
        t.connection.route(given_id, t._on_wildcard_until_bound)
        t._on_wildcard_until_bound(AP(heartbeat()), 0.0)
    assert (t.system_id, t.component_id, proto.is_connected) == (1, 1, True)
    for now in (1.0, 2.0, 3.0, 4.0, 5.0):  # no heartbeat after the first: attitude only
        t._on_message(AP(mavlink.MAVLink_attitude_message(int(now * 1000), 0, 0, 0, 0, 0, 0)), now)
        proto.handle_timeout(now)
    assert proto.is_connected and proto.silence(5.0) == 0.0
    proto.handle_timeout(8.5)  # then silence: lost after link_timeout (3 s)
    assert not proto.is_connected
