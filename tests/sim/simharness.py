"""Sans-I/O harness: drive one SimVehicle with a synthetic clock, no sockets.

The autopilot core takes messages and time explicitly, so 30 s of flight run
in a fraction of a second. Outgoing packets are packed by the vehicle's own
encoder and parsed back, so the wire encoding is exercised too.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Any

from helpers import SIM_FAST
from pymavlink.dialects.v20 import ardupilotmega as mav

from nectar_async.sim import VehicleOptions, mavlink_in
from nectar_async.sim.vehicle import SimVehicle


def local_ned_args(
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
) -> tuple[int, int, float, float, float, float, float, float, float, float]:
    """(type_mask, frame, x, y, z, vx, vy, vz, yaw, yaw_rate) of a SET_POSITION_TARGET_LOCAL_NED
    with the given parts: the others (and the acceleration) masked out."""
    mask = 448
    if x is None and y is None and z is None:
        mask |= 7
    if vx is None and vy is None and vz is None:
        mask |= 56
    if yaw is None:
        mask |= 1024
    if yaw_rate is None:
        mask |= 2048
    return (mask, frame, x or 0.0, y or 0.0, z or 0.0, vx or 0.0, vy or 0.0, vz or 0.0,
            yaw or 0.0, yaw_rate or 0.0)  # fmt: skip


class Harness:
    def __init__(self, firmware: str, seed: int = 0, **opts: Any) -> None:
        defaults: dict[str, Any] = dict(SIM_FAST)
        defaults.update(opts)
        o = VehicleOptions(sysid=1, **defaults)
        if o.home is None:
            o.home = (
                (47.397742, 8.545594, 488.0)
                if firmware == "px4"
                else (-35.363262, 149.165237, 584.0)
            )
        self.v = SimVehicle(0, firmware, o, random.Random(seed), "127.0.0.1", None, None, None)
        self.t = 0.0
        self.dt = 0.02
        self.out: list[Any] = []
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        self._client = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        self.v._write = self._capture  # type: ignore[method-assign]
        self._streams: dict[int, tuple[float, float, Callable[[], None]]] = {}
        self._read = 0  # how far wait/collect/cmd have read ``out``, as a client reads a link

    def _capture(self, buf: bytes) -> None:
        for m in self._parser.parse_buffer(buf) or []:
            m._t = self.t
            m._agl = self.v.agl  # the truth when the message left
            self.out.append(m)

    @property
    def ap(self) -> Any:
        return self.v.ap

    def send(self, msg: Any) -> None:
        buf = msg.pack(self._client)
        self._client.seq = (self._client.seq + 1) & 0xFF
        parsed = self._parser.parse_buffer(buf)
        mavlink_in.handle(self.v.ap, self.v.mavlink, parsed[0], self.t)

    def _ack(self, n: int, command: int) -> int:
        acks = [m for m in self.out[n:] if m.get_type() == "COMMAND_ACK" and m.command == command]
        assert acks, f"no ACK for {command}"
        self._read = len(self.out)
        return int(acks[-1].result)

    def cmd(self, command: int, *params: float, confirmation: int = 0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        n = len(self.out)
        self.send(mav.MAVLink_command_long_message(1, 1, command, confirmation, *p))
        return self._ack(n, command)

    def cmd_int(self, command: int, *params: float, frame: int = 0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        n = len(self.out)
        x, y = int(p[4]), int(p[5])
        self.send(mav.MAVLink_command_int_message(1, 1, frame, command, 0, 0, *p[:4], x, y, p[6]))
        return self._ack(n, command)

    def interval(self, msg_id: int, hz: float) -> None:
        assert self.cmd(511, msg_id, 1e6 / hz) == 0

    def arm(self, timeout: float = 10.0) -> None:
        """Arm, retrying every 0.3 s (of simulated time) until accepted."""
        deadline = self.t + timeout
        while self.cmd(400, 1) != 0:
            assert self.t < deadline, "arming kept failing"
            self.run(0.3)

    def param_set(self, name: str, value: float, ptype: int) -> Any:
        n = len(self.out)
        self.send(mav.MAVLink_param_set_message(1, 1, name.encode(), value, ptype))
        (echo,) = [m for m in self.out[n:] if m.get_type() == "PARAM_VALUE"]
        assert echo.param_id == name
        return echo

    def stream(self, period: float, send: Callable[[], None]) -> int:
        """Call ``send`` every ``period`` seconds (from now on, before each tick) until
        :meth:`stop_stream`; the key to stop it."""
        key = max(self._streams, default=0) + 1
        self._streams[key] = (period, self.t, send)
        return key

    def stop_stream(self, key: int) -> None:
        del self._streams[key]

    def run(self, seconds: float, until: Callable[[SimVehicle], bool] | None = None) -> float:
        """Advance the clock; returns the time spent. Stops early when ``until`` holds."""
        start = self.t
        steps = round(seconds / self.dt)
        for _ in range(steps):
            for key, (period, due, send) in list(self._streams.items()):
                if self.t + 1e-9 >= due:
                    send()
                    self._streams[key] = (period, due + period, send)
            self.t += self.dt
            self.v.tick(self.t, self.dt)
            if until is not None and until(self.v):
                break
        return self.t - start

    def wait(
        self,
        mtype: str | tuple[str, ...],
        pred: Callable[[Any], bool] | None = None,
        timeout: float = 5.0,
    ) -> Any:
        """The next message of ``mtype`` (matching ``pred``) a client reading the link
        would get: the first not yet read by :meth:`wait`, :meth:`collect` or :meth:`cmd`,
        running the clock until it comes (an AssertionError after ``timeout`` simulated
        seconds)."""
        types = (mtype,) if isinstance(mtype, str) else mtype
        deadline = self.t + timeout
        while True:
            for i in range(self._read, len(self.out)):
                m = self.out[i]
                if m.get_type() in types and (pred is None or pred(m)):
                    self._read = i + 1
                    return m
            self._read = len(self.out)
            assert self.t < deadline, f"no {mtype} within {timeout} s"
            self.run(self.dt)

    def collect(self, seconds: float, mtype: str | None = None) -> list[Any]:
        """What was sent during the next ``seconds`` (of ``mtype`` only, if given)."""
        n = len(self.out)
        self.run(seconds)
        self._read = len(self.out)
        return [m for m in self.out[n:] if mtype is None or m.get_type() == mtype]

    def find(self, mtype: str, pred: Callable[[Any], bool]) -> Any:
        """The last message of ``mtype`` sent so far matching ``pred``, or None."""
        found = [m for m in self.out if m.get_type() == mtype and pred(m)]
        return found[-1] if found else None

    def msgs(self, mtype: str, since: float = -1.0) -> list[Any]:
        return [m for m in self.out if m.get_type() == mtype and m._t >= since]

    def texts(self) -> list[str]:
        return [m.text for m in self.msgs("STATUSTEXT")]

    def local_ned(self, *, frame: int = 1, **parts: float | None) -> None:
        """A local target of the given parts (:func:`local_ned_args`)."""
        self.local(*local_ned_args(frame=frame, **parts))

    def local(
        self,
        mask: int,
        frame: int = 1,
        x: float = 0,
        y: float = 0,
        z: float = 0,
        vx: float = 0,
        vy: float = 0,
        vz: float = 0,
        yaw: float = 0,
        yaw_rate: float = 0,
    ) -> None:
        self.send(
            mav.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, frame, mask, x, y, z, vx, vy, vz, 0, 0, 0, yaw, yaw_rate
            )
        )

    def global_target(self, lat: float, lon: float, alt: float, frame: int, yaw: float = 0) -> None:
        self.send(
            mav.MAVLink_set_position_target_global_int_message(
                0,
                1,
                1,
                frame,
                0x9F8,
                round(lat * 1e7),
                round(lon * 1e7),
                alt,
                0,
                0,
                0,
                0,
                0,
                0,
                yaw,
                0,
            )
        )

    # --- canned sequences ---------------------------------------------------
    def ap_takeoff(self, alt: float = 3.0) -> None:
        """GUIDED, arm, NAV_TAKEOFF, until EXTENDED_SYS_STATE says IN_AIR (as the socket
        helper ``simhelpers.ap_takeoff`` does)."""
        self.interval(245, 5)
        assert self.cmd(176, 1, 4) == 0
        self.arm()
        assert self.cmd(22, 0, 0, 0, 0, 0, 0, alt) == 0
        self.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 2, timeout=20)

    def ap_airborne(self, alt: float = 3.0) -> None:
        self.run(1.2)
        assert self.cmd(176, 1, 4) == 0
        assert self.cmd(400, 1) == 0
        assert self.cmd(22, 0, 0, 0, 0, 0, 0, alt) == 0
        self.run(20, until=lambda v: v.landed_state == 2)
        assert self.v.landed_state == 2

    def px4_airborne(self) -> None:
        self.run(1.2)
        assert self.cmd(400, 1) == 0
        assert self.cmd(22, *([float("nan")] * 7)) == 0
        self.run(20, until=lambda v: v.mode == "AUTO.LOITER" and not v.landed)
        assert self.v.mode == "AUTO.LOITER"


POS_YAW = 0x9F8  # position + yaw (PX4 recording)
VEL_ONLY = 3527  # velocity only, yaw and yaw rate ignored (ArduPilot recording)
