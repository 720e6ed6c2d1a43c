"""Cost per message from bytes to an updated Topic, against raw pymavlink ``parse_buffer``.

Both sides get the same byte stream, one MAVLink packet per call (as UDP delivers
it). The stream is a recorded session (``/work/shared/data/*/*.tlog``: 8-byte
big-endian microsecond timestamp + raw packet) when present, else a generated
telemetry mix at realistic rates. Run::

    python benchmarks/bench_transport_decode.py [--repeat 5] [--cpu] [path.tlog ...]

Prints, per stream: raw pymavlink us/msg, nectar (parse + route + decode +
publish) us/msg and the ratio. ``--cpu`` times both with this process's CPU time
instead of the wall clock (steadier on a machine that other work keeps busy).
"""

from __future__ import annotations

import argparse
import glob
import logging
import math
import sys
import time
from pathlib import Path

import anyio
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.transport.mavlink import MavlinkConnection, PymavlinkTransport


def read_tlog(path: Path) -> list[bytes]:
    """Raw packets of a .tlog (timestamp + packet records)."""
    data = path.read_bytes()
    packets: list[bytes] = []
    i = 0
    while i + 8 < len(data):
        i += 8  # timestamp
        magic = data[i]
        if magic == 0xFD:
            n = 10 + data[i + 1] + 2 + (13 if data[i + 2] & 1 else 0)
        elif magic == 0xFE:
            n = 6 + data[i + 1] + 2
        else:
            raise ValueError(f"{path}: no MAVLink packet at byte {i}")
        packets.append(data[i : i + n])
        i += n
    return packets


def generated_stream(seconds: float = 60.0) -> list[bytes]:
    """A telemetry mix at the rates the transport requests (30/30/10/5/5/2/1 Hz...)."""
    enc = mavlink.MAVLink(None, 1, 1)
    out: list[bytes] = []

    def pack(msg: object) -> None:
        out.append(bytes(msg.pack(enc)))  # type: ignore[attr-defined]
        enc.seq = (enc.seq + 1) % 256

    for k in range(int(seconds * 30)):
        t = k / 30.0
        ms = int(t * 1000)
        yaw = 0.3 * math.sin(t)
        pack(mavlink.MAVLink_attitude_message(ms, 0.01, -0.02, yaw, 0.001, 0.002, 0.003))
        pack(mavlink.MAVLink_local_position_ned_message(ms, t, 2 * t, -3.0, 1.0, 2.0, 0.0))
        if k % 3 == 0:
            pack(mavlink.MAVLink_global_position_int_message(
                ms, -353632620 + k, 1491652373 + k, 587000, 3000, 100, 200, 0, 9000))  # fmt: skip
        if k % 6 == 0:
            pack(mavlink.MAVLink_gps_raw_int_message(
                ms * 1000, 6, -353632620, 1491652373, 587000, 121, 200, 0, 0, 10))  # fmt: skip
            pack(mavlink.MAVLink_extended_sys_state_message(3, 2))
            pack(mavlink.MAVLink_vfr_hud_message(0.0, 1.0, 90, 50, 587.0, 0.0))
        if k % 3 == 1:
            pack(mavlink.MAVLink_distance_sensor_message(ms, 20, 1000, 300, 4, 0, 25, 0))
        if k % 15 == 0:
            pack(
                mavlink.MAVLink_sys_status_message(0, 0, 0, 500, 12600, 1000, 84, 0, 0, 0, 0, 0, 0)
            )
        if k % 30 == 0:
            pack(mavlink.MAVLink_heartbeat_message(2, 3, 0xD9, 4, 4, 3))
            pack(mavlink.MAVLink_battery_status_message(
                0, 0, 0, 32767, [12600] + [65535] * 9, 1000, 500, 200, 84))  # fmt: skip
            pack(mavlink.MAVLink_home_position_message(
                -353632620, 1491652373, 584000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0))  # fmt: skip
    return out


def first_autopilot(packets: list[bytes]) -> int:
    mav = mavlink.MAVLink(None)
    for p in packets:
        for m in mav.parse_buffer(p) or []:
            if m.get_type() == "HEARTBEAT" and m.autopilot != 8:
                return int(m.get_srcSystem())
    raise ValueError("no autopilot heartbeat in the stream")


_timer = time.perf_counter


def bench_raw(packets: list[bytes]) -> tuple[float, int]:
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    n = 0
    t0 = _timer()
    for p in packets:
        msgs = mav.parse_buffer(p)
        if msgs:
            n += len(msgs)
    return _timer() - t0, n


async def bench_nectar(packets: list[bytes], sysid: int) -> tuple[float, int, int]:
    conn = MavlinkConnection("udpin://127.0.0.1:0")
    async with conn, PymavlinkTransport(connection=conn, system_id=sysid, url="bench") as t:
        topics = t.telemetry.topics().values()
        before = sum(tp.sequence for tp in topics)
        n0 = conn.stats().received
        feed = conn.feed
        t0 = _timer()
        for p in packets:
            feed(p)
        dt = _timer() - t0
        published = sum(tp.sequence for tp in topics) - before
        return dt, conn.stats().received - n0, published


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tlogs", nargs="*", help="tlog files (default: /work/shared/data/*/*.tlog)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--generated", action="store_true", help="also run the generated mix")
    ap.add_argument("--cpu", action="store_true", help="time with CPU time, not wall time")
    args = ap.parse_args(argv)
    global _timer
    if args.cpu:
        _timer = time.process_time
    # STATUSTEXTs are logged by the transport (part of the cost); keep them off the terminal
    logging.basicConfig(level=logging.INFO, handlers=[logging.NullHandler()])
    paths = [Path(p) for p in args.tlogs] or [
        Path(p) for p in sorted(glob.glob("/work/shared/data/*/*flight.tlog"))
    ]
    streams: list[tuple[str, list[bytes]]] = []
    for path in paths:
        if path.is_file():
            streams.append((f"{path.parent.name}/{path.name}", read_tlog(path)))
    if not streams or args.generated:
        streams.append(("generated telemetry mix, 60 s", generated_stream()))
    print(f"{'stream':48s} {'msgs':>7s} {'pymavlink':>11s} {'nectar':>11s} {'ratio':>6s}")
    for name, packets in streams:
        sysid = first_autopilot(packets)
        anyio.run(bench_nectar, packets, sysid)  # warm-up: imports, geoid grid, caches
        raws: list[float] = []
        runs: list[tuple[float, int, int]] = []
        for _ in range(args.repeat):  # interleaved, best of N: robust to a busy machine
            raws.append(bench_raw(packets)[0])
            runs.append(anyio.run(bench_nectar, packets, sysid))
        raw = min(raws)
        ours = min(r[0] for r in runs)
        n = runs[0][1]
        print(
            f"{name:48s} {n:7d} {raw / n * 1e6:8.2f} us {ours / n * 1e6:8.2f} us "
            f"{ours / raw:5.2f}x   ({runs[0][2]} topic updates)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
