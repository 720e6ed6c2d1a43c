"""In-memory MAVLink peers for the sans-I/O tests: real pymavlink encoding, no sockets."""

from __future__ import annotations

import struct
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

Message = Any


class Wire:
    """Messages as a given system/component sends them: packed and parsed back by pymavlink.

    The result carries a real header (source ids, sequence) and wire bytes, as the
    transport would receive it.
    """

    def __init__(self, system_id: int = 1, component_id: int = 1) -> None:
        self.enc = mavlink.MAVLink(None, system_id, component_id)
        self.dec = mavlink.MAVLink(None)

    def pack(self, msg: Message) -> bytes:
        data = bytes(msg.pack(self.enc))
        self.enc.seq = (self.enc.seq + 1) % 256
        return data

    def __call__(self, msg: Message) -> Message:
        out = self.dec.parse_buffer(self.pack(msg))
        assert out is not None and len(out) == 1
        return out[0]


def heartbeat(
    *,
    autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    vtype: int = mavlink.MAV_TYPE_QUADROTOR,
    base_mode: int = 0x51,
    custom_mode: int = 0,
    status: int = mavlink.MAV_STATE_STANDBY,
) -> Message:
    return mavlink.MAVLink_heartbeat_message(vtype, autopilot, base_mode, custom_mode, status, 3)


def ack(
    command: int, result: int, *, progress: int = 0, target: tuple[int, int] = (255, 190)
) -> Message:
    return mavlink.MAVLink_command_ack_message(command, result, progress, 0, target[0], target[1])


def param_value(name: str, raw: float, ptype: int, count: int, index: int) -> Message:
    return mavlink.MAVLink_param_value_message(name.encode(), raw, ptype, count, index)


def bytewise(value: int, fmt: str = "<i") -> float:
    """The float whose 4 bytes are ``value`` packed with ``fmt`` (PX4 encoding)."""
    return float(struct.unpack("<f", struct.pack(fmt, value).ljust(4, b"\x00"))[0])


def kinds(msgs: list[Message]) -> list[str]:
    return [m.get_type() for m in msgs]
