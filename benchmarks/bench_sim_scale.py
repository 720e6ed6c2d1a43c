"""50 simulated vehicles in one process, real time, one core: tick rate and lag.

Run:  python benchmarks/bench_sim_scale.py [--count 50] [--seconds 20] [--firmware px4]

Every vehicle streams its firmware's default telemetry to a UDP/TCP socket
(PX4: the full recorded default set, ~390 msgs/s per vehicle, sent to a local
port nobody reads, which costs the same sendto()), and half of them fly
(armed, taking off, holding) so physics and mode logic run too. Prints the
achieved tick rate, the tick lag, the CPU share of the tick loop and the
message rate. Pin it to one core with ``taskset -c 0`` for the strict figure.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import resource
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.sim import Simulator
from nectar_async.transport.mavlink.transport import DEFAULT_STREAM_RATES


async def run(firmware: str, count: int, seconds: float, scale: float) -> dict[str, float]:
    kwargs: dict[str, object] = {"boot_time": 0.2, "ekf_time": 0.5, "takeoff_spool_delay": 0.2}
    if firmware == "px4":
        kwargs.update(udp_local_base_port=0, udp_remote_base_port=39000, telemetry_scale=scale)
    else:
        kwargs.update(tcp_base_port=0, udp_out_base_port=39000)
    async with Simulator(firmware=firmware, count=count, **kwargs) as sim:  # type: ignore[arg-type]
        await asyncio.sleep(1.0)
        for v in sim.vehicles:
            if firmware == "ardupilot":
                # the streams nectar's drones ask for (ArduPilot sends none by default)
                for name, hz in DEFAULT_STREAM_RATES.items():
                    v.ap.set_message_interval(getattr(mavlink, f"MAVLINK_MSG_ID_{name}"), 1e6 / hz)
        for v in sim.vehicles[::2]:
            ap = v.ap
            if firmware == "ardupilot":
                ap.set_mode(4)  # type: ignore[attr-defined]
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
        }


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--firmware", choices=["px4", "ardupilot", "both"], default="both")
    ap.add_argument("--telemetry-scale", type=float, default=1.0)
    a = ap.parse_args()
    fws = ["px4", "ardupilot"] if a.firmware == "both" else [a.firmware]
    ok = True
    for fw in fws:
        r = asyncio.run(run(fw, a.count, a.seconds, a.telemetry_scale))
        print(f"--- {fw}: {r['vehicles']} vehicles ({r['flying']} flying), {r['wall_s']:.1f} s")
        print(f"tick rate        {r['tick_rate_hz']:.2f} Hz (target {r['target_hz']:.0f} Hz)")
        print(f"max tick lag     {r['max_tick_lag_ms']:.1f} ms, overruns {r['overruns']}")
        print(f"loop lag p99     {r['loop_lag_p99_ms']:.1f} ms")
        print(f"tick CPU share   {100 * r['tick_cpu_share']:.1f} % of one core")
        print(f"process CPU      {100 * r['process_cpu_share']:.1f} % of one core")
        print(f"messages sent    {r['msgs_per_s']:.0f} /s")
        real_time = r["tick_rate_hz"] >= 0.98 * r["target_hz"]
        print(f"real time        {'yes' if real_time else 'NO'}")
        ok = ok and real_time
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
