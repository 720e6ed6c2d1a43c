"""``nectar-async telemetry URL``: a live terminal view of one or more vehicles.

::

    nectar-async telemetry tcp://127.0.0.1:5760                # one vehicle, live
    nectar-async telemetry tcp://127.0.0.1:5760 --count 3      # 5760, 5770, 5780
    nectar-async telemetry udpin://0.0.0.0:14540 udpin://0.0.0.0:14541 --once  # one snapshot

Per vehicle: link state, mode, armed, system and landed state; ENU position,
velocity and yaw; GPS fix and position; the four altitude kinds (relative to
home, AMSL, WGS84 ellipsoid, AGL from the down rangefinder); compass heading;
battery; every distance sensor; link statistics; the last status text.

The view is redrawn in place with plain ANSI escapes (no curses) on a
terminal; on a pipe each refresh is printed as a block. ``--once`` waits for
the first heartbeat and a short settle time, prints one snapshot and exits
(scriptable, and what the tests use). ``--duration S`` stops after S seconds.
This tool only listens and requests streams: it never arms, changes modes or
sends setpoints.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Sequence
from typing import Any, TextIO

import anyio

from nectar_async.errors import NotConnectedError
from nectar_async.tools._connect import expand_urls, open_transport
from nectar_async.transport.base import Link, LinkStats, TransportTelemetry
from nectar_async.types import GeoPoint

__all__ = ["main", "render_vehicle", "run"]

_CLEAR_SCREEN = "\x1b[H\x1b[2J"
_HOME = "\x1b[H"
_CLEAR_EOL = "\x1b[K"
_CLEAR_BELOW = "\x1b[J"
_HIDE_CURSOR = "\x1b[?25l"
_SHOW_CURSOR = "\x1b[?25h"

_STALE_AFTER = 3.0
"""Seconds after which a value is shown as stale."""


def _num(value: float | None, fmt: str = ".2f", unit: str = "") -> str:
    if value is None or not math.isfinite(value):
        return "—"
    return f"{value:{fmt}}{unit}"


def _age(topic: Any) -> str:
    age = float(topic.age())
    if math.isinf(age):
        return ""
    return f"  (stale {age:.0f} s)" if age > _STALE_AFTER else ""


def render_vehicle(
    label: str, telemetry: TransportTelemetry, stats: LinkStats | None = None
) -> list[str]:
    """The lines of one vehicle's panel (pure: reads only the latest topic values)."""
    tel = telemetry
    lines = [f"== {label} " + "=" * max(0, 66 - len(label))]

    st = tel.state.value
    if st is None:
        lines.append("  waiting for a heartbeat...")
    else:
        fw = st.firmware.name if st.firmware is not None else "unknown"
        link = "connected" if st.connected else "LOST"
        lines.append(
            f"  link {link:<9} sys {st.system_id:<3} {fw:<9}  mode {st.mode:<12} "
            f"{'ARMED' if st.armed else 'disarmed':<8}  status {st.system_status.name}"
            + _age(tel.state)
        )
    landed = tel.landed_state.value
    lines.append(f"  landed state  {landed.name if landed is not None else '—'}")

    pose = tel.local_pose.value
    if pose is None:
        lines.append("  position ENU  —")
    else:
        lines.append(
            f"  position ENU  x {_num(pose.x, '+8.2f')}  y {_num(pose.y, '+8.2f')}  "
            f"z {_num(pose.z, '+8.2f')} m   yaw {_num(math.degrees(pose.yaw), '+7.1f')}°"
            + _age(tel.local_pose)
        )
        v = pose.velocity
        lines.append(
            f"  velocity ENU  x {_num(v.x, '+8.2f')}  y {_num(v.y, '+8.2f')}  "
            f"z {_num(v.z, '+8.2f')} m/s"
        )
    vision = tel.vision_pose.value
    if vision is not None:
        lines.append(
            f"  vision pose   x {_num(vision.x, '+8.2f')}  y {_num(vision.y, '+8.2f')}  "
            f"z {_num(vision.z, '+8.2f')} m" + _age(tel.vision_pose)
        )

    gps: GeoPoint | None = tel.gps.value
    info = tel.gps_info.value
    fix = (
        f"{info.fix.name}, {info.satellites} sats, eph {_num(info.eph, '.1f')}"
        if info is not None
        else "—"
    )
    if gps is None:
        lines.append(f"  GPS           —  ({fix})")
    else:
        lines.append(
            f"  GPS           {gps.latitude:+.7f} {gps.longitude:+.7f}  ({fix})" + _age(tel.gps)
        )
    rel = tel.rel_alt.value
    if rel is None and gps is not None:
        rel = gps.relative_altitude
    agl = tel.rangefinder.value
    lines.append(
        f"  altitude      rel {_num(rel, '.2f', ' m')}   AMSL "
        f"{_num(gps.amsl if gps else None, '.2f', ' m')}   ellipsoid "
        f"{_num(gps.altitude if gps else None, '.2f', ' m')}   AGL {_num(agl, '.2f', ' m')}"
    )
    origin_topic = getattr(tel, "origin", None)
    origin = origin_topic.value if origin_topic is not None else None
    if isinstance(origin, GeoPoint):
        lines.append(
            f"  EKF origin    {origin.latitude:+.7f} {origin.longitude:+.7f}  "
            f"AMSL {_num(origin.amsl, '.2f', ' m')}"
        )
    heading = tel.heading.value
    lines.append(f"  heading       {_num(heading, '.1f', '°')} (compass, NED)")

    bat = tel.battery.value
    if bat is None:
        lines.append("  battery       —")
    else:
        remaining = None if bat.remaining is None else 100.0 * bat.remaining
        lines.append(
            f"  battery       {_num(bat.voltage, '.2f', ' V')}  {_num(bat.current, '.1f', ' A')}"
            f"  {_num(remaining, '.0f', ' %')}"
        )

    sensors = tel.distance_sensors.value
    if sensors:
        parts = [
            f"#{r.sensor_id} {r.orientation.name.lower()} {r.distance:.2f} m"
            + ("" if r.in_range else " (out of range)")
            for r in sorted(sensors.values(), key=lambda r: r.sensor_id)
        ]
        lines.append("  distance      " + ", ".join(parts))
    else:
        lines.append("  distance      —")

    if stats is not None:
        lines.append(
            f"  link stats    rx {stats.received}  tx {stats.sent}  dropped {stats.dropped}  "
            f"bad {stats.malformed}  rx {stats.bytes_received / 1024:.1f} KiB  "
            f"tx {stats.bytes_sent / 1024:.1f} KiB"
        )
    text = tel.status_text.value
    if text is not None:
        lines.append(f"  status text   [{text.severity}] {text.text}")
    return lines


def _render_all(transports: Sequence[Link], *, live: bool = True) -> list[str]:
    """Every panel under a header; ``live`` (a view redrawn until Ctrl-C) says how to quit,
    a ``--once`` snapshot does not."""
    quit_hint = "   (Ctrl-C to quit)" if live else ""
    lines = [f"nectar-async telemetry   {time.strftime('%H:%M:%S')}{quit_hint}", ""]
    for t in transports:
        lines += render_vehicle(t.url, t.telemetry, t.link_stats())
        lines.append("")
    return lines


def _draw(out: TextIO, lines: list[str], *, tty: bool, first: bool) -> None:
    if tty:
        head = _CLEAR_SCREEN if first else _HOME
        out.write(head + "".join(line + _CLEAR_EOL + "\n" for line in lines) + _CLEAR_BELOW)
    else:
        out.write("\n".join(lines) + "\n")
    out.flush()


async def run(
    urls: Sequence[str],
    *,
    once: bool = False,
    duration: float | None = None,
    interval: float = 0.5,
    timeout: float = 10.0,
    settle: float = 1.5,
    out: TextIO | None = None,
) -> int:
    """Watch the vehicles at ``urls`` (usable from Python). Returns the exit status."""
    stream = out if out is not None else sys.stdout
    tty = bool(getattr(stream, "isatty", lambda: False)())
    transports = [open_transport(url) for url in urls]
    async with contextlib.AsyncExitStack() as stack:
        for transport in transports:
            await stack.enter_async_context(transport)
        missing: list[str] = []

        async def _wait(t: Link) -> None:
            try:
                await t.wait_connected(timeout)
            except NotConnectedError:
                missing.append(t.url)

        async with anyio.create_task_group() as tg:
            for transport in transports:
                tg.start_soon(_wait, transport)
        if missing and once:
            sys.stderr.write(
                f"nectar-async telemetry: no heartbeat within {timeout:g} s from "
                + ", ".join(missing)
                + "\n"
            )
            return 1
        if once:
            # Give the streams a moment so every panel has its first values.
            await anyio.sleep(settle)
            _draw(stream, _render_all(transports, live=False), tty=False, first=True)
            return 0
        deadline = None if duration is None else anyio.current_time() + duration
        next_draw = anyio.current_time()
        first = True
        if tty:
            stream.write(_HIDE_CURSOR)
        try:
            while deadline is None or anyio.current_time() < deadline:
                _draw(stream, _render_all(transports), tty=tty, first=first)
                first = False
                next_draw += interval
                await anyio.sleep_until(next_draw)
        finally:
            if tty:
                stream.write(_SHOW_CURSOR)
                stream.flush()
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nectar-async telemetry",
        description="Live terminal view of the telemetry of one or more vehicles.",
    )
    p.add_argument("urls", nargs="+", metavar="URL", help="connection string(s)")
    p.add_argument(
        "--count",
        type=int,
        default=1,
        metavar="N",
        help="watch N vehicles per URL on consecutive ports (TCP +10, UDP +1 per vehicle)",
    )
    p.add_argument("--port-step", type=int, default=None, metavar="K", help="port step for --count")
    p.add_argument("--once", action="store_true", help="print one snapshot and exit")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument(
        "--interval", type=float, default=0.5, metavar="S", help="refresh period (default 0.5 s)"
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="seconds to wait for the first heartbeat (default 10)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``nectar-async telemetry``."""
    parser = _parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    for name in ("duration", "interval", "timeout"):
        value = getattr(args, name)
        if value is not None and (not math.isfinite(value) or value <= 0):
            parser.error(f"--{name} must be a positive number of seconds, got {value}")
    try:
        urls = expand_urls(args.urls, args.count, args.port_step)
    except ValueError as exc:
        parser.error(str(exc))
    try:
        return anyio.run(
            lambda: run(
                urls,
                once=args.once,
                duration=args.duration,
                interval=args.interval,
                timeout=args.timeout,
            )
        )
    except ValueError as exc:  # a malformed connection string
        sys.stderr.write(f"nectar-async telemetry: {exc}\n")
        return 2
    except KeyboardInterrupt:
        return 0
