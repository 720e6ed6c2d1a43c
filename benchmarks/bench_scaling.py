"""Scaling: 1 to 100 vehicles flying PID moves from one event loop, against two baselines.

For each vehicle count, with the simulator (ArduPilot personality, one TCP port per
vehicle) in another process, three clients run one after the other, each in its own
process against a fresh simulator:

* ``ours``: nectar drones, one per vehicle, with their full default telemetry
  (``DEFAULT_STREAM_RATES``), take off, then all start a PID ``move_to`` at once; the
  PID loop's achieved rate, p50/p99 tick period and overruns are measured while all
  of them fly (until the first arrives), with this process's CPU;
* ``floor``: N asyncio tasks that only encode and send one SET_POSITION_TARGET_LOCAL_NED
  per 10 ms tick on the same kind of link (no telemetry, no control): the least a
  100 Hz loop over N vehicles can cost in Python;
* ``raw``: a naive raw-pymavlink receive client (an asyncio protocol per link,
  ``parse_buffer``, a dict of the latest message per type) that asks for the same
  streams as the drones and reads them for the same time: the cost of the telemetry
  alone, done plainly.

It prints a table (rate, p50/p99 period, overruns, CPU % of one core, CPU per
vehicle, the simulator's CPU) and writes a PNG plot of CPU against vehicles for the
three (``--plot``, needs matplotlib). Nothing is asserted; the figures go in notes.

    python benchmarks/bench_scaling.py [--counts 1 10 25 50 100] [--distance 8]
        [--seconds 8] [--plot benchmarks/scaling.png]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from bench_pid_loop import _cpu_seconds, _free_base, _wait_port
from bench_pid_loop import run as run_drones

RATE_HZ = 100.0


def _period_stats(periods: list[float]) -> dict[str, float]:
    periods = sorted(periods)
    if not periods:
        return {"rate_hz": 0.0, "p50_ms": float("nan"), "p99_ms": float("nan")}
    return {
        "rate_hz": 1.0 / statistics.fmean(periods),
        "p50_ms": 1000 * periods[len(periods) // 2],
        "p99_ms": 1000 * periods[int(0.99 * (len(periods) - 1))],
    }


async def _open_links(count: int, base: int, protocol: Any) -> list[Any]:
    loop = asyncio.get_running_loop()
    links = []
    for i in range(count):
        await _wait_port(base + 10 * i, 30.0)
        transport, proto = await loop.create_connection(protocol, "127.0.0.1", base + 10 * i)
        links.append((transport, proto))
    return links


async def run_floor(count: int, base: int, seconds: float, sim_pid: int) -> dict[str, float]:
    """N tasks, each encoding and sending one setpoint per tick: nothing else."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    links = await _open_links(count, base, asyncio.Protocol)
    periods: list[float] = []
    overruns = 0
    stop_at = time.monotonic() + 1.0 + seconds

    async def tick(i: int) -> None:
        nonlocal overruns
        transport = links[i][0]
        mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        period = 1.0 / RATE_HZ
        next_tick = last = time.monotonic()
        while next_tick < stop_at:
            now = time.monotonic()
            periods.append(now - last)
            last = now
            msg = mav.set_position_target_local_ned_encode(
                int(now * 1000) & 0xFFFFFFFF, i + 1, 1, 8, 0b0000_0111_1100_0111,
                0, 0, 0, 0.5, 0.0, 0.0, 0, 0, 0, 0, 0.1,
            )  # fmt: skip
            transport.write(msg.pack(mav))
            next_tick += period
            if next_tick < now - period:
                overruns += 1
                next_tick = now + period
            await asyncio.sleep(next_tick - time.monotonic())

    await asyncio.sleep(1.0)
    t0, c0, s0 = time.monotonic(), time.process_time(), _cpu_seconds(sim_pid)
    await asyncio.gather(*(tick(i) for i in range(count)))
    t1, c1, s1 = time.monotonic(), time.process_time(), _cpu_seconds(sim_pid)
    for transport, _ in links:
        transport.close()
    span = t1 - t0
    return {
        "vehicles": count,
        **_period_stats(periods[count:]),
        "overruns": overruns,
        "cpu_pct": 100 * (c1 - c0) / span,
        "sim_cpu_pct": 100 * (s1 - s0) / span,
    }


async def run_raw(count: int, base: int, seconds: float, sim_pid: int) -> dict[str, float]:
    """A naive raw-pymavlink client reading the drones' default streams."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from nectar_async.transport.mavlink.transport import DEFAULT_STREAM_RATES

    received = 0

    class Reader(asyncio.Protocol):
        def __init__(self) -> None:
            self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            self.mav.robust_parsing = True
            self.latest: dict[int, Any] = {}

        def data_received(self, data: bytes) -> None:
            nonlocal received
            for m in self.mav.parse_buffer(data) or ():
                self.latest[m.get_msgId()] = m
                received += 1

    links = await _open_links(count, base, Reader)
    for i, (transport, proto) in enumerate(links):
        mav = proto.mav
        for name, hz in DEFAULT_STREAM_RATES.items():
            mid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            msg = mav.command_long_encode(i + 1, 1, 511, 0, mid, 1e6 / hz, 0, 0, 0, 0, 0)
            transport.write(msg.pack(mav))
    await asyncio.sleep(3.0)
    n0, t0, c0 = received, time.monotonic(), time.process_time()
    s0 = _cpu_seconds(sim_pid)
    await asyncio.sleep(seconds)
    n1, t1, c1 = received, time.monotonic(), time.process_time()
    s1 = _cpu_seconds(sim_pid)
    for transport, _ in links:
        transport.close()
    span = t1 - t0
    return {
        "vehicles": count,
        "msg_per_s": (n1 - n0) / span,
        "cpu_pct": 100 * (c1 - c0) / span,
        "sim_cpu_pct": 100 * (s1 - s0) / span,
    }


def _client(kind: str, count: int, base: int, args: argparse.Namespace, sim_pid: int) -> Any:
    import anyio

    if kind == "ours":
        return anyio.run(run_drones, count, base, args.distance, sim_pid)
    if kind == "floor":
        return asyncio.run(run_floor(count, base, args.seconds, sim_pid))
    return asyncio.run(run_raw(count, base, args.seconds, sim_pid))


def _run(kind: str, count: int, args: argparse.Namespace) -> dict[str, float]:
    base = _free_base(count)
    sim = subprocess.Popen(
        [sys.executable, "-m", "nectar_async.cli", "sim", "--firmware", "ardupilot",
         "--count", str(count), "--tcp-port", str(base), "--spacing", "6",
         "--ekf-time", "1.0", "--spool-delay", "0.5"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        out = subprocess.run(
            [sys.executable, __file__, "--client", kind, "--count", str(count), "--base",
             str(base), "--sim-pid", str(sim.pid), "--distance", str(args.distance),
             "--seconds", str(args.seconds)],
            capture_output=True, text=True, timeout=600,
        )  # fmt: skip
    finally:
        sim.terminate()
        sim.wait(10)
    if out.returncode != 0:
        raise RuntimeError(f"{kind} with {count} vehicles failed:\n{out.stderr[-3000:]}")
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def _plot(
    rows: list[dict[str, Any]], path: str, baseline: list[dict[str, Any]] | None = None
) -> None:
    """CPU and p99 against vehicles; ``baseline``: an older version's rows, drawn grey."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    counts = [r["vehicles"] for r in rows]
    for key, label, style in (
        ("ours_cpu", "nectar drones (PID loop + telemetry)", "o-"),
        ("floor_cpu", "floor (encode + send only)", "s--"),
        ("raw_cpu", "raw pymavlink telemetry reader", "^:"),
    ):
        ax1.plot(counts, [r.get(key, float("nan")) for r in rows], style, label=label)
    if baseline:
        bc = [r["vehicles"] for r in baseline]
        ax1.plot(bc, [r.get("ours_cpu", float("nan")) for r in baseline], "o-", color="grey",
                 alpha=0.6, label="nectar drones, baseline version")  # fmt: skip
        ax2.plot(bc, [r.get("ours_p99", float("nan")) for r in baseline], "o-", color="grey",
                 alpha=0.6, label="ours p99, baseline")  # fmt: skip
    ax1.axhline(100, color="grey", lw=0.8)
    ax1.set_xlabel("vehicles")
    ax1.set_ylabel("client CPU, % of one core")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.plot(counts, [r.get("ours_p99", float("nan")) for r in rows], "o-", label="ours p99")
    ax2.plot(counts, [r.get("floor_p99", float("nan")) for r in rows], "s--", label="floor p99")
    ax2.axhline(10, color="grey", lw=0.8)
    ax2.set_xlabel("vehicles")
    ax2.set_ylabel("tick period p99 (ms), target 10")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--counts", type=int, nargs="+", default=[1, 10, 25, 50, 100])
    p.add_argument("--distance", type=float, default=8.0)
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--plot", default=None, help="write a PNG plot here")
    p.add_argument("--kinds", nargs="+", default=["ours", "floor", "raw"])
    p.add_argument("--json", default=None, help="write the rows here (JSON)")
    p.add_argument(
        "--baseline",
        default=None,
        help="an older version's rows, drawn grey: this script's --json, or the table it printed",
    )
    p.add_argument("--client", help=argparse.SUPPRESS)
    p.add_argument("--count", type=int, help=argparse.SUPPRESS)
    p.add_argument("--base", type=int, help=argparse.SUPPRESS)
    p.add_argument("--sim-pid", type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.client:
        print(json.dumps(_client(args.client, args.count, args.base, args, args.sim_pid)))
        return
    print(f"{'vehicles':>8} | {'ours Hz':>7} {'p50':>5} {'p99':>5} {'overrun':>7} {'CPU%':>5} "
          f"{'/veh':>5} {'sim%':>4} | {'floor Hz':>8} {'p99':>5} {'CPU%':>5} | "
          f"{'raw CPU%':>8} {'msg/s':>6} | {'ours/floor':>10}")  # fmt: skip
    rows: list[dict[str, Any]] = []
    for n in args.counts:
        row: dict[str, Any] = {"vehicles": n}
        for kind in args.kinds:
            try:
                r = _run(kind, n, args)
            except (RuntimeError, subprocess.TimeoutExpired) as exc:
                print(f"{n:>8} | {kind} failed: {exc}", flush=True)
                continue
            if kind == "ours":
                row.update(ours_hz=r["rate_hz"], ours_p50=r["p50_ms"], ours_p99=r["p99_ms"],
                           ours_over=r["overruns"], ours_cpu=r["cpu_pct"],
                           sim_cpu=r["sim_cpu_pct"])  # fmt: skip
            elif kind == "floor":
                row.update(floor_hz=r["rate_hz"], floor_p99=r["p99_ms"], floor_cpu=r["cpu_pct"])
            else:
                row.update(raw_cpu=r["cpu_pct"], raw_msgs=r["msg_per_s"])
        rows.append(row)
        nan = float("nan")
        g = row.get
        print(f"{n:>8} | {g('ours_hz', nan):>7.1f} {g('ours_p50', nan):>5.1f} "
              f"{g('ours_p99', nan):>5.1f} {g('ours_over', nan):>7.0f} {g('ours_cpu', nan):>5.0f} "
              f"{g('ours_cpu', nan) / n:>5.2f} {g('sim_cpu', nan):>4.0f} | "
              f"{g('floor_hz', nan):>8.1f} {g('floor_p99', nan):>5.1f} "
              f"{g('floor_cpu', nan):>5.0f} | "
              f"{g('raw_cpu', nan):>8.0f} {g('raw_msgs', nan):>6.0f} | "
              f"{g('ours_cpu', nan) / g('floor_cpu', nan):>9.2f}x", flush=True)  # fmt: skip
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    if args.plot:
        _plot(rows, args.plot, _load_rows(args.baseline) if args.baseline else None)
        print(f"plot: {args.plot}")


TABLE_KEYS = ("vehicles", "ours_hz", "ours_p50", "ours_p99", "ours_over", "ours_cpu", None,
              "sim_cpu", "floor_hz", "floor_p99", "floor_cpu", "raw_cpu", "raw_msgs")  # fmt: skip


def _load_rows(path: str) -> list[dict[str, Any]]:
    """Rows from this script's ``--json`` file, or parsed from the table it printed (an
    older version's run, saved as text)."""
    with open(path) as f:
        text = f.read()
    if text.lstrip().startswith("["):
        rows: list[dict[str, Any]] = json.loads(text)
        return rows
    rows = []
    for line in text.splitlines():
        cells = line.replace("|", " ").replace("x", " ").split()
        if len(cells) < len(TABLE_KEYS) or not cells[0].isdigit():
            continue
        row: dict[str, Any] = {}
        for key, cell in zip(TABLE_KEYS, cells, strict=False):
            if key is not None:
                row[key] = float(cell)
        rows.append(row)
    return rows


if __name__ == "__main__":
    main()
