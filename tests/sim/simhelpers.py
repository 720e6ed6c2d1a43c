"""Helpers for the simulator tests: a blocking pymavlink client run in a thread.

The simulator runs on the test's event loop; the client (a third-party
library, pymavlink's mavutil) runs in a worker thread via asyncio.to_thread.
Every wait has a timeout. Ports are ephemeral (TCP) or freshly picked (UDP),
so these tests can run in parallel with other suites.
"""

from __future__ import annotations

import asyncio
import os
import time
from collections.abc import Callable, Iterable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from helpers import SIM_FAST
from helpers import free_udp_port as free_udp_port  # re-exported for the sim tests
from pymavlink import mavutil

FAST = SIM_FAST


async def run_client[T](fn: Callable[..., T], *args: Any, timeout: float = 90.0) -> T:
    """Run a blocking client function in a worker thread (the simulator keeps the loop)."""
    return await asyncio.wait_for(asyncio.to_thread(fn, *args), timeout)


class Client:
    """A minimal blocking GCS on pymavlink (sysid 255, compid 190)."""

    def __init__(self, url: str, target: int = 1, heartbeat: bool = True) -> None:
        self.m = mavutil.mavlink_connection(
            url,
            source_system=255,
            source_component=190,
            dialect="ardupilotmega",
            autoreconnect=False,
        )
        self.target = target
        self.seen: list[Any] = []
        if heartbeat:
            self.hb()
        self.wait("HEARTBEAT", timeout=5.0)

    def hb(self) -> None:
        self.m.mav.heartbeat_send(6, 8, 0, 0, 4)

    def close(self) -> None:
        self.m.close()

    def recv(self, timeout: float) -> Any | None:
        msg = self.m.recv_match(blocking=True, timeout=timeout)
        if msg is not None and msg.get_type() != "BAD_DATA":
            self.seen.append(msg)
            return msg
        return None

    def wait(
        self,
        types: str | Iterable[str],
        pred: Callable[[Any], bool] | None = None,
        timeout: float = 5.0,
    ) -> Any:
        tset = {types} if isinstance(types, str) else set(types)
        deadline = time.monotonic() + timeout
        last_hb = time.monotonic()
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"timeout waiting for {tset}")
            if time.monotonic() - last_hb > 1.0:
                self.hb()
                last_hb = time.monotonic()
            msg = self.recv(min(left, 0.2))
            if msg is None or msg.get_type() not in tset:
                continue
            if msg.get_srcSystem() != self.target and msg.get_type() != "BAD_DATA":
                continue
            if pred is None or pred(msg):
                return msg

    def find_seen(self, mtype: str, pred: Callable[[Any], bool] | None = None) -> Any | None:
        """A message already received (consumed by an earlier wait) matching ``pred``."""
        for m in self.seen:
            if m.get_type() == mtype and (pred is None or pred(m)):
                return m
        return None

    def collect(self, seconds: float, types: str | Iterable[str] | None = None) -> list[Any]:
        tset = None if types is None else ({types} if isinstance(types, str) else set(types))
        out = []
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            msg = self.recv(min(left, 0.1))
            if msg is not None and (tset is None or msg.get_type() in tset):
                out.append(msg)
        return out

    def drain(self, limit: float = 5.0) -> None:
        """Read what is already queued (kept in ``seen``), so a following wait only has to
        read fresh traffic: after a test thread slept, the socket holds seconds of PX4's
        full-rate streams, and parsing them could eat an ACK timeout under load."""
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            msg = self.m.recv_match(blocking=False)
            if msg is None:
                return
            if msg.get_type() != "BAD_DATA":
                self.seen.append(msg)

    def command(self, cmd: int, *params: float, confirmation: int = 0, timeout: float = 3.0) -> int:
        """COMMAND_LONG with a GCS's retransmission: up to 3 sends, ``timeout`` in all."""
        self.drain()
        p = list(params) + [0.0] * (7 - len(params))
        attempts = 3
        each = timeout / attempts
        for attempt in range(attempts):
            self.m.mav.command_long_send(self.target, 1, cmd, confirmation + attempt, *p)
            try:
                ack = self.wait("COMMAND_ACK", lambda a: a.command == cmd, timeout=each)
            except AssertionError:
                if attempt == attempts - 1:
                    raise
                continue
            return int(ack.result)
        raise AssertionError("unreachable")

    def command_int(self, cmd: int, *params: float, frame: int = 0, timeout: float = 3.0) -> int:
        self.drain()
        p = list(params) + [0.0] * (7 - len(params))
        self.m.mav.command_int_send(
            self.target, 1, frame, cmd, 0, 0, p[0], p[1], p[2], p[3], int(p[4]), int(p[5]), p[6]
        )
        ack = self.wait("COMMAND_ACK", lambda a: a.command == cmd, timeout=timeout)
        return int(ack.result)

    def interval(self, msg_id: int, hz: float) -> None:
        assert self.command(511, msg_id, 1e6 / hz) == 0

    def set_mode_ap(self, number: int) -> int:
        return self.command(176, 1, number)

    def set_mode_px4(self, main: int, sub: int = 0) -> int:
        return self.command(176, 1, main, sub)

    def arm(self, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            if self.command(400, 1) == 0:
                return
            if time.monotonic() > deadline:
                raise AssertionError("arming kept failing")
            time.sleep(0.3)

    def local_ned(
        self,
        *,
        x: float | None = None,
        y: float | None = None,
        z: float | None = None,
        vx: float | None = None,
        vy: float | None = None,
        vz: float | None = None,
        yaw: float | None = None,
        yaw_rate: float | None = None,
        frame: int = 1,
    ) -> None:
        mask = 0
        if x is None and y is None and z is None:
            mask |= 7
        if vx is None and vy is None and vz is None:
            mask |= 56
        mask |= 448
        if yaw is None:
            mask |= 1024
        if yaw_rate is None:
            mask |= 2048
        self.m.mav.set_position_target_local_ned_send(
            0, self.target, 1, frame, mask, x or 0.0, y or 0.0, z or 0.0,
            vx or 0.0, vy or 0.0, vz or 0.0, 0, 0, 0, yaw or 0.0, yaw_rate or 0.0,
        )  # fmt: skip

    def global_target(
        self, lat: float, lon: float, alt: float, frame: int, yaw: float = 0.0
    ) -> None:
        self.m.mav.set_position_target_global_int_send(
            0, self.target, 1, frame, 0xDF8 & ~0x400 | 0x800, int(lat * 1e7), int(lon * 1e7),
            alt, 0, 0, 0, 0, 0, 0, yaw, 0,
        )  # fmt: skip


def ap_takeoff(c: Client, alt: float = 3.0) -> None:
    """GUIDED, arm, NAV_TAKEOFF, wait until IN_AIR (EXTENDED_SYS_STATE requested)."""
    c.interval(245, 5)
    assert c.set_mode_ap(4) == 0
    c.arm()
    assert c.command(22, 0, 0, 0, 0, 0, 0, alt) == 0
    c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 2, timeout=20)
