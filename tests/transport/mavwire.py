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


class UdpAutopilot:
    """A tiny autopilot on a real UDP socket: heartbeats, ACKs every command, records the rest.

    Use inside a task group: ``tg.start_soon(ap.run, port)``. ``signing_key``
    signs what it sends and, with ``require_signing``, rejects unsigned input.
    """

    def __init__(
        self,
        system_id: int = 1,
        *,
        autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        signing_key: bytes | None = None,
        require_signing: bool = False,
        heartbeat_period: float = 0.1,
    ) -> None:
        import time

        self.system_id = system_id
        self.autopilot = autopilot
        self.heartbeat_period = heartbeat_period
        self.enc = mavlink.MAVLink(None, system_id, 1)
        self.dec = mavlink.MAVLink(None)
        self.dec.robust_parsing = True
        if signing_key is not None:
            for m in (self.enc, self.dec):
                m.signing.secret_key = signing_key
                m.signing.timestamp = int((time.time() - 1420070400) * 1e5)
            self.enc.signing.sign_outgoing = True
            if not require_signing:
                self.dec.signing.allow_unsigned_callback = lambda _m, _i: True
        self.received: list[Message] = []
        self.rejected = 0
        self.beating = True
        self.armed = False
        self.sock: Any = None
        self.send_lock: Any = None
        self.port = 0

    def pack(self, msg: Message) -> bytes:
        data = bytes(msg.pack(self.enc))
        self.enc.seq = (self.enc.seq + 1) % 256
        return data

    async def send(self, msg: Message) -> None:
        # the heartbeat task and the answering task share the socket, and anyio
        # refuses two concurrent sends on one socket
        async with self.send_lock:
            await self.sock.sendto(self.pack(msg), "127.0.0.1", self.port)

    async def run(self, port: int) -> None:
        import anyio

        self.port = port
        self.send_lock = anyio.Lock()
        async with await anyio.create_udp_socket(local_host="127.0.0.1") as sock:
            self.sock = sock
            async with anyio.create_task_group() as tg:
                tg.start_soon(self._beat)
                async for data, _addr in sock:
                    for m in self.dec.parse_buffer(data) or []:
                        if m.get_type() == "BAD_DATA":
                            self.rejected += 1
                            continue
                        self.received.append(m)
                        await self._answer(m)

    async def _beat(self) -> None:
        import anyio

        while True:
            if self.beating:
                base = 0x51 | (0x80 if self.armed else 0)
                await self.send(heartbeat(autopilot=self.autopilot, base_mode=base))
            await anyio.sleep(self.heartbeat_period)

    async def _answer(self, m: Message) -> None:
        if m.get_type() in ("COMMAND_LONG", "COMMAND_INT") and m.target_system == self.system_id:
            if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = m.param1 == 1
            await self.send(ack(m.command, 0, target=(m._header.srcSystem, m._header.srcComponent)))

    def of_type(self, name: str) -> list[Message]:
        return [m for m in self.received if m.get_type() == name]
