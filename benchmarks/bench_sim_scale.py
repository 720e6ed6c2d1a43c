"""50 simulated vehicles in one process, real time, one core: tick rate and lag.

Run:  python benchmarks/bench_sim_scale.py [--count 50] [--seconds 20] [--firmware px4]
          [--link tcp|udp]

Every vehicle streams its firmware's default telemetry to a client in another process
that reads and discards it (PX4: the full recorded default set, ~390 msgs/s per
vehicle, by UDP to a socket bound per vehicle, as PX4 SITL sends to 14540+i where
the client listens); ArduPilot vehicles stream what nectar's drones ask for
(``DEFAULT_STREAM_RATES``) to a TCP client per vehicle (``--link tcp``, as in
``bench_scaling.py``) or by UDP (``--link udp``). Until 2026-12-20 the UDP datagrams
went to ports nothing bound: each then cost the simulator an ICMP port-unreachable on
loopback besides the ``sendto``, a cost no real client causes. Half of them fly
(armed, taking off, holding) so physics and mode logic run too. Prints the
achieved tick rate, the tick lag, the CPU share of the tick loop and the
message rate. Pin it to one core with ``taskset -c 0`` for the strict figure.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import math
import os
import resource
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.sim import Simulator
from nectar_async.transport.mavlink.transport import DEFAULT_STREAM_RATES

_SINK = """
import selectors, socket, sys
kind, base, count, step = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
sel = selectors.DefaultSelector()
for i in range(count):
    if kind == "tcp":
        s = socket.create_connection(("127.0.0.1", base + step * i))
    else:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.bind(("127.0.0.1", base + step * i))
    s.setblocking(False)
    sel.register(s, selectors.EVENT_READ)
print("ready", flush=True)
while True:
    for key, _ in sel.select():
        try:
            while True:
                if not key.fileobj.recv(1 << 16) and kind == "tcp":
                    sys.exit(0)  # the vehicle closed
        except BlockingIOError:
            pass
"""
"""Reads and discards what the vehicles send, in its own process: TCP connections to
ArduPilot's ports, or UDP sockets bound where the vehicles send (as a client would be;
a datagram to a port nothing binds costs the sender an ICMP port-unreachable round on
loopback, about twice the ``sendto``)."""


def _free_base(count: int, step: int, kind: int) -> int:
    """A base port from which ``count`` ports ``step`` apart are free (``kind``: a
    socket type)."""
    import socket

    for base in range(41000, 60000, 1000):
        try:
            for i in range(count):
                with socket.socket(socket.AF_INET, kind) as s:
                    s.bind(("127.0.0.1", base + step * i))
        except OSError:
            continue
        return base
    raise RuntimeError("no free port range")


async def run(
    firmware: str, count: int, seconds: float, scale: float, link: str = "tcp"
) -> dict[str, float]:
    import socket

    kwargs: dict[str, object] = {"boot_time": 0.2, "ekf_time": 0.5, "takeoff_spool_delay": 0.2}
    kind = "tcp" if firmware == "ardupilot" and link == "tcp" else "udp"
    step = 10 if firmware == "ardupilot" else 1
    base = _free_base(count, step, socket.SOCK_STREAM if kind == "tcp" else socket.SOCK_DGRAM)

    async def start_sink() -> asyncio.subprocess.Process:
        sink = await asyncio.create_subprocess_exec(
            sys.executable, "-c", _SINK, kind, str(base), str(count), str(step),
            stdout=asyncio.subprocess.PIPE,
        )  # fmt: skip
        assert sink.stdout is not None
        await asyncio.wait_for(sink.stdout.readline(), 60.0)
        return sink

    sink = None
    if kind == "udp":  # bound before the vehicles send
        sink = await start_sink()
    if firmware == "px4":
        kwargs.update(udp_local_base_port=0, udp_remote_base_port=base, telemetry_scale=scale)
    elif kind == "tcp":
        kwargs.update(tcp_base_port=base)
    else:
        kwargs.update(tcp_base_port=0, udp_out_base_port=base)
    try:
        async with Simulator(firmware=firmware, count=count, **kwargs) as sim:  # type: ignore[arg-type]
            if kind == "tcp":  # connects to the vehicles' ports
                sink = await start_sink()
            await asyncio.sleep(1.0)
            gc.freeze()  # as the simulator's command line does once it runs
            for v in sim.vehicles:
                if firmware == "ardupilot":
                    # the streams nectar's drones ask for (ArduPilot sends none by default)
                    for name, hz in DEFAULT_STREAM_RATES.items():
                        v.ap.set_message_interval(
                            getattr(mavlink, f"MAVLINK_MSG_ID_{name}"), 1e6 / hz
                        )
            for v in sim.vehicles[::2]:
                ap = v.ap
                if firmware == "ardupilot":
                    ap.request_mode(4)  # type: ignore[call-arg]
                    ap.arm_disarm(True, False)  # type: ignore[attr-defined]
                    ap.cmd_takeoff(3.0)  # type: ignore[attr-defined]
                else:
                    ap.arm_disarm(True, False)  # type: ignore[attr-defined]
                    ap.cmd_takeoff(math.nan)  # type: ignore[attr-defined]
            st = sim.stats
            t0, ticks0, busy0 = time.perf_counter(), st.ticks, st.busy
            sent0 = sum(v.sent_packets for v in sim.vehicles)
            cpu0 = resource.getrusage(resource.RUSAGE_SELF)
            st.max_lag = 0.0
            overruns0 = st.overruns
            lags: list[float] = []
            loop = asyncio.get_running_loop()
            while time.perf_counter() - t0 < seconds:
                want = loop.time() + 0.1
                await asyncio.sleep(0.1)
                lags.append(loop.time() - want)
            wall = time.perf_counter() - t0
            cpu1 = resource.getrusage(resource.RUSAGE_SELF)
            flying = sum(1 for v in sim.vehicles if not v.landed)
    finally:  # also when the simulator fails to start or the run fails
        if sink is not None and sink.returncode is None:
            sink.kill()
            await sink.wait()
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    return {
        "vehicles": count,
        "flying": flying,
        "wall_s": wall,
        "tick_rate_hz": (st.ticks - ticks0) / wall,
        "target_hz": sim.rate_hz,
        "max_tick_lag_ms": st.max_lag * 1000.0,
        "overruns": st.overruns - overruns0,
        "loop_lag_p99_ms": sorted(lags)[int(len(lags) * 0.99) - 1] * 1000.0,
        "tick_cpu_share": (st.busy - busy0) / wall,
        "process_cpu_share": cpu / wall,
        "msgs_per_s": (sum(v.sent_packets for v in sim.vehicles) - sent0) / wall,
        "cpu_us_per_vehicle_tick": 1e6 * cpu / max(1, (st.ticks - ticks0) * count),
    }


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--firmware", choices=["px4", "ardupilot", "both"], default="both")
    ap.add_argument("--telemetry-scale", type=float, default=1.0)
    ap.add_argument("--link", choices=["tcp", "udp"], default="tcp", help="ArduPilot's link")
    a = ap.parse_args()
    fws = ["px4", "ardupilot"] if a.firmware == "both" else [a.firmware]
    ok = True
    for fw in fws:
        r = asyncio.run(run(fw, a.count, a.seconds, a.telemetry_scale, a.link))
        print(f"--- {fw}: {r['vehicles']} vehicles ({r['flying']} flying), {r['wall_s']:.1f} s")
        print(f"tick rate        {r['tick_rate_hz']:.2f} Hz (target {r['target_hz']:.0f} Hz)")
        print(f"max tick lag     {r['max_tick_lag_ms']:.1f} ms, overruns {r['overruns']}")
        print(f"loop lag p99     {r['loop_lag_p99_ms']:.1f} ms")
        print(f"tick CPU share   {100 * r['tick_cpu_share']:.1f} % of one core")
        print(f"process CPU      {100 * r['process_cpu_share']:.1f} % of one core")
        print(f"messages sent    {r['msgs_per_s']:.0f} /s")
        print(f"CPU per vehicle  {r['cpu_us_per_vehicle_tick']:.0f} µs per tick")
        real_time = r["tick_rate_hz"] >= 0.98 * r["target_hz"]
        print(f"real time        {'yes' if real_time else 'NO'}")
        ok = ok and real_time
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
