"""Sans-I/O harness: drive one SimVehicle with a synthetic clock, no sockets.

The autopilot core takes messages and time explicitly, so 30 s of flight run
in a fraction of a second. Outgoing packets are packed by the vehicle's own
encoder and parsed back, so the wire encoding is exercised too.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from nectar_async.sim import VehicleOptions, mavlink_in
from nectar_async.sim.vehicle import SimVehicle


class Harness:
    def __init__(self, firmware: str, seed: int = 0, **opts: Any) -> None:
        defaults: dict[str, Any] = {"boot_time": 0.3, "ekf_time": 1.0, "takeoff_spool_delay": 0.5}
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

    def cmd(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        n = len(self.out)
        self.send(mav.MAVLink_command_long_message(1, 1, command, 0, *p))
        acks = [m for m in self.out[n:] if m.get_type() == "COMMAND_ACK" and m.command == command]
        assert acks, f"no ACK for {command}"
        return int(acks[-1].result)

    def run(self, seconds: float, until: Callable[[SimVehicle], bool] | None = None) -> float:
        """Advance the clock; returns the time spent. Stops early when ``until`` holds."""
        start = self.t
        steps = round(seconds / self.dt)
        for _ in range(steps):
            self.t += self.dt
            self.v.tick(self.t, self.dt)
            if until is not None and until(self.v):
                break
        return self.t - start

    def msgs(self, mtype: str, since: float = -1.0) -> list[Any]:
        return [m for m in self.out if m.get_type() == mtype and m._t >= since]

    def texts(self) -> list[str]:
        return [m.text for m in self.msgs("STATUSTEXT")]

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
