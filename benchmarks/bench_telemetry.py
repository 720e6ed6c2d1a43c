"""Telemetry cost: many PX4-like systems on one UDP port, CPU per received message.

The simulator (another process) serves ``--systems`` PX4 vehicles on one port, as
behind a MAVLink router, each streaming ATTITUDE, LOCAL_POSITION_NED and
GLOBAL_POSITION_INT at ``--rate`` Hz plus HEARTBEAT at 1 Hz (20 systems at 50 Hz:
3020 msg/s); stream requests from the clients are acknowledged and ignored, so every
client gets the same stream. Each client then runs alone in its own process, against
a fresh simulator, for ``--seconds`` after a warm-up, and reports its own CPU time
divided by what it received:

* ``raw``: the naive raw-pymavlink client (an asyncio ``DatagramProtocol``,
  pymavlink's ``parse_buffer`` per datagram, a dict of the latest message per system
  and type): the baseline;
* ``transports``: nectar's MAVLink transports on one link
  (``discover_vehicles``): decoded into the typed ENU topics;
* ``drones``: nectar drones on the shared link (``connect_all``): the transports plus
  everything a drone runs (link watch, state machines);
* ``mavsdk``: MAVSDK's asyncio API (one ``Mavsdk`` for every system, Telemetry
  subscriptions to attitude, NED position/velocity and global position): per update.

    python benchmarks/bench_telemetry.py [--systems 20] [--rate 50] [--seconds 10]
        [--clients raw transports drones mavsdk] [--rounds 1]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import socket
import subprocess
import sys
import time
from typing import Any

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

CLIENTS = ("raw", "transports", "drones", "mavsdk")
STREAMED = (30, 32, 33)  # ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ----------------------------------------------------------------- the simulator side


async def _serve(systems: int, port: int, rate: float) -> None:
    from nectar_async.sim import Simulator
    from nectar_async.sim.autopilot import Stream

    sim = Simulator(
        firmware="px4", count=systems, shared_port=True, udp_local_base_port=0,
        udp_remote_base_port=port, boot_time=0.1, ekf_time=0.5,
    )  # fmt: skip
    async with sim:
        for v in sim.vehicles:
            ap: Any = v.ap
            now = ap.now
            ap.streams = {0: Stream(1.0, now)}
            for i, mid in enumerate(STREAMED):
                ap.streams[mid] = Stream(1.0 / rate, now + i * 0.001)
            ap.set_message_interval = lambda mid, interval_us: 0  # same stream for all
        await asyncio.Event().wait()


# ----------------------------------------------------------------------- the clients


def _cpu() -> float:
    return time.process_time()


async def _measure(count: Any, warmup: float, seconds: float) -> dict[str, float]:
    await asyncio.sleep(warmup)
    profile = os.environ.get("BENCH_PROFILE")  # a path: cProfile the window into it
    prof = None
    if profile:
        import cProfile

        prof = cProfile.Profile()
        prof.enable()
    n0, c0, t0 = count(), _cpu(), time.monotonic()
    await asyncio.sleep(seconds)
    n1, c1, t1 = count(), _cpu(), time.monotonic()
    if prof is not None and profile:
        prof.disable()
        prof.dump_stats(profile)
    return {"messages": n1 - n0, "cpu_s": c1 - c0, "wall_s": t1 - t0}


async def _client_raw(port: int, systems: int, warmup: float, seconds: float) -> dict[str, float]:
    from pymavlink.dialects.v20 import common as mavlink

    latest: dict[tuple[int, int], Any] = {}
    received = 0

    class Proto(asyncio.DatagramProtocol):
        def __init__(self) -> None:
            self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            self.mav.robust_parsing = True

        def datagram_received(self, data: bytes, addr: Any) -> None:
            nonlocal received
            for m in self.mav.parse_buffer(data) or ():
                latest[(m.get_srcSystem(), m.get_msgId())] = m
                received += 1

    loop = asyncio.get_running_loop()
    transport, _ = await loop.create_datagram_endpoint(Proto, local_addr=("127.0.0.1", port))
    try:
        return await _measure(lambda: received, warmup, seconds)
    finally:
        transport.close()


async def _client_transports(
    port: int, systems: int, warmup: float, seconds: float
) -> dict[str, float]:
    from nectar_async.transport.mavlink import discover_vehicles

    async with discover_vehicles(f"udpin://127.0.0.1:{port}", count=systems, timeout=30) as ts:
        conn = ts[0].connection
        return await _measure(lambda: conn.stats().received, warmup, seconds)


async def _client_drones(
    port: int, systems: int, warmup: float, seconds: float
) -> dict[str, float]:
    from nectar_async import connect_all

    async with connect_all(
        f"udpin://127.0.0.1:{port}", count=systems, firmware="px4", timeout=30
    ) as drones:
        conn: Any = drones[0].transport.connection  # type: ignore[attr-defined]
        return await _measure(lambda: conn.stats().received, warmup, seconds)


async def _client_mavsdk(
    port: int, systems: int, warmup: float, seconds: float
) -> dict[str, float]:
    from mavsdk.asyncio import Mavsdk  # type: ignore[import-not-found]
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # type: ignore[import-not-found]
    from mavsdk.component_type import ComponentType  # type: ignore[import-not-found]
    from mavsdk.mavsdk import Configuration  # type: ignore[import-not-found]

    updates = 0

    async def follow(gen: Any) -> None:
        nonlocal updates
        async for _ in gen:
            updates += 1

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mav:
        await mav.add_any_connection(f"udpin://127.0.0.1:{port}")
        deadline = time.monotonic() + 30
        while await mav.system_count() < systems and time.monotonic() < deadline:  # noqa: ASYNC110
            await asyncio.sleep(0.2)
        tasks = []
        for system in await mav.get_systems():
            tel = TelemetryAsync(system)
            gens = (
                tel.subscribe_attitude_euler(),
                tel.subscribe_position_velocity_ned(),
                tel.subscribe_position(),
            )
            for gen in gens:
                tasks.append(asyncio.create_task(follow(gen)))
        try:
            return await _measure(lambda: updates, warmup, seconds)
        finally:
            for t in tasks:
                t.cancel()
            with contextlib.suppress(BaseException):
                await asyncio.gather(*tasks, return_exceptions=True)


_RUNNERS = {
    "raw": _client_raw,
    "transports": _client_transports,
    "drones": _client_drones,
    "mavsdk": _client_mavsdk,
}


# ------------------------------------------------------------------------ the driver


def _run_one(client: str, args: argparse.Namespace) -> dict[str, float]:
    port = _free_udp_port()
    sim = subprocess.Popen(
        [sys.executable, __file__, "--serve", str(port), "--systems", str(args.systems),
         "--rate", str(args.rate)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        out = subprocess.run(
            [sys.executable, __file__, "--client", client, "--port", str(port),
             "--systems", str(args.systems), "--seconds", str(args.seconds),
             "--warmup", str(args.warmup)],
            capture_output=True, text=True, timeout=args.seconds + args.warmup + 90,
        )  # fmt: skip
    finally:
        sim.terminate()
        sim.wait(10)
    if out.returncode != 0:
        raise RuntimeError(f"client {client} failed:\n{out.stderr[-2000:]}")
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--systems", type=int, default=20)
    p.add_argument("--rate", type=float, default=50.0)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--warmup", type=float, default=3.0)
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--clients", nargs="+", choices=CLIENTS, default=list(CLIENTS))
    p.add_argument("--serve", type=int, help=argparse.SUPPRESS)
    p.add_argument("--client", choices=CLIENTS, help=argparse.SUPPRESS)
    p.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.serve:
        asyncio.run(_serve(args.systems, args.serve, args.rate))
        return
    if args.client:
        r = asyncio.run(_RUNNERS[args.client](args.port, args.systems, args.warmup, args.seconds))
        print(json.dumps(r))
        return
    offered = args.systems * (len(STREAMED) * args.rate + 1)
    print(f"{args.systems} systems on one UDP port, {offered:.0f} msg/s offered, "
          f"{args.seconds:.0f} s per client")  # fmt: skip
    print(f"{'client':>11} {'round':>5} {'msg/s':>7} {'CPU %':>6} {'µs/msg':>7} {'vs raw':>7}")
    for rnd in range(args.rounds):
        base = math.nan
        for client in args.clients:
            try:
                r = _run_one(client, args)
            except (RuntimeError, subprocess.TimeoutExpired) as exc:
                print(f"{client:>11} {rnd:>5} failed: {exc}")
                continue
            per = 1e6 * r["cpu_s"] / max(r["messages"], 1)
            if client == "raw":
                base = per
            print(f"{client:>11} {rnd:>5} {r['messages'] / r['wall_s']:>7.0f} "
                  f"{100 * r['cpu_s'] / r['wall_s']:>6.1f} {per:>7.1f} {per / base:>6.2f}x",
                  flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
