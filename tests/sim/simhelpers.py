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

    def interval(self, msg_id: int, hz: float) -> None:
        assert self.command(511, msg_id, 1e6 / hz) == 0

    def arm(self, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            if self.command(400, 1) == 0:
                return
            if time.monotonic() > deadline:
                raise AssertionError("arming kept failing")
            time.sleep(0.3)
