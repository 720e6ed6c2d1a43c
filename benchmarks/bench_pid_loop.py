"""PID loop timing with 1, 10 and 50 vehicles flying at once from one event loop.

The simulator runs in another process (``nectar-async sim``, ArduPilot
personality on TCP); this process connects every vehicle, takes them all off,
then, once every vehicle is airborne, starts one PID ``move_to`` per vehicle
at the same moment and reports the PID loop's achieved rate and the p50/p99 of
its tick period (target 100 Hz), plus the CPU used by this process and by the
simulator while all of them fly (until the first arrives), in % of one core.

    python benchmarks/bench_pid_loop.py [--counts 1 10 50] [--distance 4]
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import time

import anyio

from nectar_async.vehicle import VehicleDrone, connect


def _free_base(count: int) -> int:
    for base in range(21000, 60000, 1000):
        ok = True
        for i in range(count):
            with socket.socket() as s:
                try:
                    s.bind(("127.0.0.1", base + 10 * i))
                except OSError:
                    ok = False
                    break
        if ok:
            return base
    raise RuntimeError("no free port range")


async def _wait_port(port: int, timeout: float) -> None:
    with anyio.fail_after(timeout):
        while True:
            try:
                s = await anyio.connect_tcp("127.0.0.1", port)
                await s.aclose()
                return
            except OSError:
                await anyio.sleep(0.2)


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a process (Linux /proc), in seconds."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def run(count: int, base: int, distance: float, sim_pid: int) -> dict[str, float]:
    drones: list[VehicleDrone] = []
    periods: list[float] = []
    overruns = 0
    for i in range(count):
        await _wait_port(base + 10 * i, 30.0)
    airborne = 0
    all_airborne = anyio.Event()
    window: dict[str, float] = {}
    profile = None
    if os.environ.get("BENCH_PROFILE"):  # a path: cProfile the all-flying window into it
        import cProfile

        profile = cProfile.Profile()

    async def fly(i: int) -> None:
        nonlocal overruns, airborne
        async with connect(f"tcp:127.0.0.1:{base + 10 * i}", simulator=True, timeout=30,
                           sequencer_constants={"_SPIN_UP_DELAY": 0.5}) as d:  # fmt: skip
            drones.append(d)
            await d.takeoff(2.0, adjust_altitude=False, timeout=60)
            # every vehicle starts its move together, so all of them fly at once
            airborne += 1
            if airborne == count:
                if profile is not None:
                    profile.enable()
                window["t0"] = time.monotonic()
                window["cpu0"] = time.process_time()
                window["sim0"] = _cpu_seconds(sim_pid)
                all_airborne.set()
            with anyio.fail_after(120):
                await all_airborne.wait()
            d.navigator.stats.periods.clear()
            await d.move_to(x=distance, precision=0.3, timeout=60)
            if "t1" not in window:  # the first arrival ends the all-flying window
                if profile is not None:
                    profile.disable()
                    profile.dump_stats(os.environ["BENCH_PROFILE"])
                window["t1"] = time.monotonic()
                window["cpu1"] = time.process_time()
                window["sim1"] = _cpu_seconds(sim_pid)
            periods.extend(d.navigator.stats.periods)
            overruns += d.navigator.stats.overruns
            await d.land()

    async with anyio.create_task_group() as tg:
        for i in range(count):
            tg.start_soon(fly, i)
    periods.sort()
    span = window["t1"] - window["t0"]
    mean = statistics.fmean(periods)
    return {
        "vehicles": count,
        "ticks": len(periods),
        "rate_hz": 1.0 / mean,
        "p50_ms": 1000 * periods[len(periods) // 2],
        "p99_ms": 1000 * periods[int(0.99 * (len(periods) - 1))],
        "max_ms": 1000 * periods[-1],
        "overruns": overruns,
        "cpu_pct": 100 * (window["cpu1"] - window["cpu0"]) / span,
        "cpu_us_per_tick": 1e6 * (window["cpu1"] - window["cpu0"]) / max(len(periods), 1),
        "sim_cpu_pct": 100 * (window["sim1"] - window["sim0"]) / span,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--counts", type=int, nargs="+", default=[1, 10, 50])
    p.add_argument("--distance", type=float, default=4.0)
    args = p.parse_args()
    print(f"{'vehicles':>8} {'ticks':>7} {'rate Hz':>8} {'p50 ms':>7} {'p99 ms':>7} "
          f"{'max ms':>7} {'overruns':>8} {'CPU %':>6} {'sim CPU %':>9}")  # fmt: skip
    for n in args.counts:
        t0 = time.monotonic()
        base = _free_base(n)
        proc = subprocess.Popen(
            [sys.executable, "-m", "nectar_async.cli", "sim", "--firmware", "ardupilot",
             "--count", str(n), "--tcp-port", str(base), "--spacing", "6",
             "--ekf-time", "1.0", "--spool-delay", "0.5"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            r = anyio.run(run, n, base, args.distance, proc.pid)
        finally:
            proc.terminate()
            proc.wait(10)
        print(f"{r['vehicles']:>8.0f} {r['ticks']:>7.0f} {r['rate_hz']:>8.1f} {r['p50_ms']:>7.2f} "
              f"{r['p99_ms']:>7.2f} {r['max_ms']:>7.1f} {r['overruns']:>8.0f} "
              f"{r['cpu_pct']:>6.0f} {r['sim_cpu_pct']:>9.0f}"
              f"   ({time.monotonic() - t0:.0f} s)", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
