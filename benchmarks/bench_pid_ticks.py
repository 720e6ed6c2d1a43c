"""The PID tick alone: N moves on one event loop, no simulator, no sockets.

Each move flies towards a target it never reaches (the pose stands still) on a port
whose setpoint channel only counts what it is sent, on the system clock; the process's
CPU time over the window, divided by the ticks, is what the navigator's loop costs per
tick per move (the PID, the arrival checks, the scheduling and the task wake-ups),
without the telemetry or the transport. ``--floor`` runs instead N tasks that only sleep
until the same 100 Hz deadlines (the wake-ups every per-move loop pays) and count.

    python benchmarks/bench_pid_ticks.py [--count 100] [--seconds 5] [--floor] [--rounds 1]

Runs against whatever ``nectar_async`` is on the path: ``PYTHONPATH=/path/to/worktree``
measures another version with this same script.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import time
from typing import Any

from nectar_async.clock import system_clock
from nectar_async.control.pid import PositionPIDConfig
from nectar_async.types import AltitudeSource, LocalPose, TargetFrame, Vec3
from nectar_async.vehicle.navigator import VehicleNavigator
from nectar_async.vehicle.targets import AltitudeResolution, PidTarget


class _Port:
    """The least FlightPort a PID move needs: armed, linked, a still pose, a counting
    setpoint channel, no events."""

    def __init__(self, y: float) -> None:
        self.clock = system_clock
        self.pose = LocalPose(Vec3(0.0, y, 2.0), 0.0, Vec3(), timestamp=0.0)
        self.sent = 0
        self.armed = True
        self.mode = "GUIDED"
        self.connected = True
        self.reboots = 0
        self.grace = 10.0
        self.url = "bench://"
        self.wanted = False

    @property
    def setpoints(self) -> _Port:
        return self

    @property
    def events(self) -> _Port:
        return self

    @property
    def link(self) -> _Port:
        return self

    def emit(self, kind: str, **data: Any) -> None:
        return None

    def silence(self) -> float:
        return 0.0

    async def resume(self, operation: str) -> None:
        return None

    async def velocity(self, velocity: Vec3, frame: TargetFrame, **kw: Any) -> None:
        self.sent += 1

    async def hold(self, *args: Any) -> None:
        return None


async def _moves(count: int, seconds: float) -> dict[str, float]:
    config = PositionPIDConfig()
    ports = [_Port(float(i)) for i in range(count)]
    navs = [VehicleNavigator(p) for p in ports]  # type: ignore[arg-type]

    async def fly(nav: VehicleNavigator, port: _Port) -> None:
        target = PidTarget(
            Vec3(1000.0, port.pose.y, 2.0), (True, True, True), 0.0, None,
            AltitudeResolution(AltitudeSource.AUTO, None),
        )  # fmt: skip
        await nav.navigate_pid(
            target, pose=lambda: port.pose, precision=0.1, timeout=seconds + 2.0,
            pid_config=config,
        )  # fmt: skip

    tasks = [asyncio.create_task(fly(n, p)) for n, p in zip(navs, ports, strict=True)]
    await asyncio.sleep(1.0)  # warm-up
    for n in navs:
        n.stats.periods.clear()
    t0, c0 = time.monotonic(), time.process_time()
    s0 = sum(p.sent for p in ports)
    await asyncio.sleep(seconds)
    t1, c1 = time.monotonic(), time.process_time()
    ticks = sum(p.sent for p in ports) - s0
    periods = sorted(d for n in navs for d in n.stats.periods)
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return {
        "rate_hz": ticks / count / (t1 - t0),
        "p99_ms": 1000 * periods[int(0.99 * (len(periods) - 1))] if periods else math.nan,
        "cpu_pct": 100 * (c1 - c0) / (t1 - t0),
        "us_per_tick": 1e6 * (c1 - c0) / max(ticks, 1),
    }


async def _floor(count: int, seconds: float) -> dict[str, float]:
    period = 0.01
    ticks = 0

    async def loop() -> None:
        nonlocal ticks
        k = math.floor(time.monotonic() / period) + 1
        while True:
            await system_clock.sleep_until(k * period)
            k += 1
            ticks += 1

    tasks = [asyncio.create_task(loop()) for _ in range(count)]
    await asyncio.sleep(1.0)
    t0, c0, n0 = time.monotonic(), time.process_time(), ticks
    await asyncio.sleep(seconds)
    t1, c1, n = time.monotonic(), time.process_time(), ticks - n0
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return {
        "rate_hz": n / count / (t1 - t0),
        "p99_ms": math.nan,
        "cpu_pct": 100 * (c1 - c0) / (t1 - t0),
        "us_per_tick": 1e6 * (c1 - c0) / max(n, 1),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=100)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--floor", action="store_true", help="only the sleeping tasks")
    args = p.parse_args()
    run = _floor if args.floor else _moves
    for _ in range(args.rounds):
        r = asyncio.run(run(args.count, args.seconds))
        print(
            f"{'floor' if args.floor else 'moves'} {args.count:4d}: {r['rate_hz']:6.1f} Hz "
            f"p99 {r['p99_ms']:5.1f} ms  CPU {r['cpu_pct']:5.1f} %  "
            f"{r['us_per_tick']:6.1f} µs/tick/move",
            flush=True,
        )


if __name__ == "__main__":
    main()
