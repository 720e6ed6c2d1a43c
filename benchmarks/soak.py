"""Soak: N vehicles fly missions for a long time over a faulty link; watch memory and tasks.

The simulator runs in its own process with link faults on (loss, latency, jitter);
this process flies every vehicle from one event loop, mission after mission
(takeoff, a square of BODY moves, a yaw turn, the return to the takeoff point, a
velocity segment, land), and prints every ``--report`` seconds: elapsed time,
resident memory, asyncio task count, missions and motions completed and failed.
At the end: memory growth from the first report, and whether every motion
completed (exit status 1 if one failed).

    python benchmarks/soak.py --vehicles 10 --minutes 30          # the full soak
    python benchmarks/soak.py --vehicles 2 --minutes 1 --report 15 # the CI smoke version
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import anyio

import nectar_async
from nectar_async.sim.process import SimProcess
from nectar_async.types import MoveReference


@dataclass
class Tally:
    missions: int = 0
    motions_ok: int = 0
    motions_failed: int = 0
    failures: list[str] = field(default_factory=list)


def rss_mb() -> float:
    """Resident set size of this process (MB), from /proc (Linux)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


async def fly(url: str, tally: Tally, stop_at: float) -> None:
    async def step(name: str, ok: object) -> None:
        if ok is False:
            raise RuntimeError(f"{name} returned False")
        tally.motions_ok += 1

    fast = {"_SPIN_UP_DELAY": 0.5}
    t0 = time.monotonic()
    async with nectar_async.connect(
        url, simulator=True, timeout=30.0, sequencer_constants=fast
    ) as drone:
        while time.monotonic() < stop_at:
            try:
                await step("takeoff", await drone.takeoff(2.0))
                for x, y in ((2.0, 0.0), (0.0, 2.0), (-2.0, 0.0), (0.0, -2.0)):
                    await step("move_to", await drone.move_to(x=x or None, y=y or None))
                await step("yaw", await drone.move_to(yaw=90.0))
                home = await drone.move_to(x=0.0, y=0.0, reference=MoveReference.TAKEOFF,
                                           precision=0.3)  # fmt: skip
                await step("return", home)
                await drone.move_velocity(vx=0.5, duration=2.0)
                tally.motions_ok += 1
                await step("land", await drone.land())
                tally.missions += 1
            except Exception as exc:
                tally.motions_failed += 1
                tally.failures.append(f"{url}: {type(exc).__name__}: {exc}")
                print(f"FAILED at {time.monotonic() - t0:.0f} s: {tally.failures[-1]}", flush=True)
                await anyio.sleep(1.0)
                try:
                    if drone.is_airborne:
                        await drone.land()
                except Exception as again:
                    tally.failures.append(f"{url}: landing after the failure: {again}")


async def main_async(args: argparse.Namespace) -> int:
    extra = [
        "--boot-time", "0.3", "--ekf-time", "1.0", "--spool-delay", "0.5", "--spacing", "5",
        "--loss-up", str(args.loss), "--loss-down", str(args.loss),
        "--latency", str(args.latency), "--jitter", str(args.jitter),
    ]  # fmt: skip
    tally = Tally()
    reports: list[tuple[float, float, int]] = []
    with SimProcess(args.firmware, args.vehicles, seed=args.seed, extra=extra) as sim:
        start = time.monotonic()
        stop_at = start + args.minutes * 60.0

        async def reporter() -> None:
            print(f"{'t (s)':>7} {'RSS MB':>8} {'tasks':>6} {'missions':>9} {'motions ok':>11} "
                  f"{'failed':>7}", flush=True)  # fmt: skip
            while True:
                t = time.monotonic() - start
                mem = rss_mb()
                tasks = len(asyncio.all_tasks())
                reports.append((t, mem, tasks))
                print(f"{t:7.0f} {mem:8.1f} {tasks:6d} {tally.missions:9d} {tally.motions_ok:11d} "
                      f"{tally.motions_failed:7d}", flush=True)  # fmt: skip
                await anyio.sleep(args.report)

        async with anyio.create_task_group() as tg:
            tg.start_soon(reporter)
            async with anyio.create_task_group() as fleet:
                for url in sim.urls:
                    fleet.start_soon(fly, url, tally, stop_at)
            tg.cancel_scope.cancel()
    t, mem, tasks = time.monotonic() - start, rss_mb(), len(asyncio.all_tasks())
    first_mem = reports[1][1] if len(reports) > 1 else reports[0][1]
    print(f"\n{args.vehicles} {args.firmware} vehicles, {t / 60:.1f} min, loss {args.loss:.0%} "
          f"each way, latency {args.latency * 1000:.0f}±{args.jitter * 1000:.0f} ms")  # fmt: skip
    print(f"missions completed {tally.missions}, motions ok {tally.motions_ok}, "
          f"failed {tally.motions_failed}")  # fmt: skip
    print(f"memory {first_mem:.1f} MB after the first report -> {mem:.1f} MB at the end "
          f"({mem - first_mem:+.1f} MB); tasks at the end {tasks}")  # fmt: skip
    for f in tally.failures[:20]:
        print("FAILED", f)
    return 0 if tally.motions_failed == 0 and tally.missions > 0 else 1


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--firmware", choices=["ardupilot", "px4"], default="px4")
    p.add_argument("--vehicles", type=int, default=10)
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--loss", type=float, default=0.05, help="packet loss each way, 0..1")
    p.add_argument("--latency", type=float, default=0.02)
    p.add_argument("--jitter", type=float, default=0.01)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--report", type=float, default=60.0, help="seconds between report lines")
    args = p.parse_args()
    logging.basicConfig(level=logging.ERROR)
    return anyio.run(main_async, args)


if __name__ == "__main__":
    sys.exit(main())
