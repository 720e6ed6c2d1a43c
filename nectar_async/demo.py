"""``nectar-async demo``: fly a short mission on the built-in simulator, or on a vehicle.

Starts the simulator in-process (ephemeral loopback ports), connects to it like
any vehicle and flies: takeoff, a BODY square with a yaw turn at each corner, a
GPS waypoint with POSITION_GLOBAL, RTL and land, printing progress as it goes.

With ``--connect URL`` the same mission flies on that vehicle or SITL instead
(no simulator is started). That arms real motors, so the command first asks for
``yes`` on the terminal; ``--yes`` skips the question, and without a terminal
(stdin not a TTY) and without ``--yes`` it refuses.

    nectar-async demo [--firmware ardupilot|px4] [--record DIR]
    nectar-async demo --connect URL [--firmware ardupilot|px4] [--yes]
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from contextlib import AsyncExitStack
from typing import Any

import anyio

__all__ = ["DemoError", "main", "run_demo"]

WAYPOINT_EAST = 6.0
WAYPOINT_NORTH = 6.0
WAYPOINT_ALTITUDE = 4.0
"""The GPS waypoint: metres east and north of the start, metres above home."""

GPS_WAIT = 30.0
"""With ``--connect``: seconds to wait for a GPS position before arming."""


class DemoError(Exception):
    """The demo cannot fly (no GPS position on the vehicle, ...); the message says why."""


def _connection_string(text: str) -> str:
    """argparse type of ``--connect``: a malformed string is a usage error, before any I/O.

    Checked by the parser of the transport it selects: ``mavsdk:<url>`` the MAVSDK one,
    anything else the built-in MAVLink one.
    """
    from nectar_async.vehicle.connect import MAVSDK_PREFIX

    try:
        if text.strip().startswith(MAVSDK_PREFIX):
            from nectar_async.transport.mavsdk import parse_mavsdk_url

            parse_mavsdk_url(text)
        else:
            from nectar_async.transport.mavlink.link import parse_connection_string

            parse_connection_string(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0 or math.isinf(value):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nectar-async demo",
        description="Fly takeoff, a BODY square, a GPS waypoint, RTL and land on the "
        "built-in simulator, or with --connect on a vehicle or SITL.",
    )
    p.add_argument(
        "--connect",
        metavar="URL",
        type=_connection_string,
        default=None,
        help="fly on this vehicle or SITL instead of the built-in simulator (a connection "
        "string: tcp:127.0.0.1:5760, udpin://0.0.0.0:14540, serial:///dev/ttyACM0:57600, ...; "
        "mavsdk:<url> flies through MAVSDK)",
    )
    p.add_argument(
        "--firmware",
        choices=["ardupilot", "px4"],
        default=None,
        help="the simulator's personality (default px4); with --connect, the vehicle's "
        "firmware (default: from its heartbeat)",
    )
    p.add_argument("--yes", action="store_true", help="with --connect: arm without asking first")
    p.add_argument(
        "--timeout",
        type=_seconds,
        default=15.0,
        metavar="S",
        help="with --connect: seconds to wait for the vehicle's heartbeat (default 15)",
    )
    p.add_argument("--record", metavar="DIR", default=None,
                   help="record the flight (flight.tlog + flight.jsonl) into DIR")  # fmt: skip
    p.add_argument("--side", type=float, default=2.0, help="side of the square (m)")
    p.add_argument("--altitude", type=float, default=2.0, help="takeoff altitude (m)")
    p.add_argument("--quiet", action="store_true", help="only the step lines, no 1 Hz progress")
    return p


async def run_demo(
    firmware: str | None = "px4",
    *,
    record: str | None = None,
    side: float = 2.0,
    altitude: float = 2.0,
    out: Any = None,
    quiet: bool = False,
    url: str | None = None,
    timeout: float = 15.0,
) -> int:
    """The demo mission as a coroutine; returns 0 once it has flown.

    Every step returns when done or raises (``MotionTimeoutError`` when one is not
    done in time, the vehicle then holding); :func:`main` turns an error into one
    line and exit status 1.

    Without ``url`` it flies the built-in simulator (``firmware`` is its
    personality, None: px4). With ``url`` it flies that vehicle (``firmware``
    None: from the heartbeat; ``timeout`` seconds for it) and asks nothing:
    the confirmation is :func:`main`'s. Raises :class:`DemoError` when the
    vehicle cannot fly the mission (no GPS position within ``GPS_WAIT``) and
    whatever :func:`nectar_async.connect` raises.
    """
    from nectar_async.geo.gps import GPSUtils
    from nectar_async.sim.simulator import Simulator
    from nectar_async.types import Firmware, NavigationMethod
    from nectar_async.vehicle import connect

    stream = out or sys.stdout
    t0 = time.monotonic()

    bars: list[ProgressView] = []

    def say(text: str) -> None:
        for view in bars:
            view.end()
        print(f"[{time.monotonic() - t0:6.1f} s] {text}", file=stream, flush=True)

    async with AsyncExitStack() as stack:
        start: tuple[float, float] | None = None
        if url is None:
            firmware = firmware or "px4"
            ports: dict[str, Any] = (
                {"tcp_base_port": 0}
                if firmware == "ardupilot"
                else {"udp_local_base_port": 0, "udp_remote_base_port": None}
            )
            sim = await stack.enter_async_context(Simulator(firmware=firmware, **ports))
            v = sim.vehicles[0]
            start = v.home[0], v.home[1]
            say(f"simulator up: {firmware} on {v.connection_string}")
            drone = await stack.enter_async_context(connect(v.connection_string, simulator=True))
        else:
            say(f"connecting to {url}")
            drone = await stack.enter_async_context(
                connect(url, firmware=Firmware(firmware) if firmware else "auto", timeout=timeout)
            )
        say(f"connected: {type(drone).__name__}, mode {drone.mode}")
        if start is None:
            # Before arming: a vehicle without a position cannot fly the GPS leg.
            try:
                fix = await drone.gps.wait_value(GPS_WAIT)
            except TimeoutError:
                raise DemoError(
                    f"no GPS position from {url} within {GPS_WAIT:.0f} s; the demo flies a "
                    "GPS waypoint, so it needs a vehicle with GPS (nothing was armed)"
                ) from None
            start = fix.latitude, fix.longitude
            say(f"start position {start[0]:.7f}, {start[1]:.7f}")
        if record is not None:
            from nectar_async.recording import record_flight

            await stack.enter_async_context(record_flight(drone, record))
            say(f"recording to {record}")

        if _is_tty(stream) and not quiet:
            view = ProgressView(stream)
            tg = await stack.enter_async_context(anyio.create_task_group())
            tg.start_soon(view.follow, drone)
            stack.callback(tg.cancel_scope.cancel)
            bars.append(view)

        def where() -> str:
            p = drone.local_pose.value
            if p is None:
                return "?"
            return f"({p.x:+.2f}, {p.y:+.2f}, {p.z:+.2f}) m, yaw {math.degrees(p.yaw):+.0f}°"

        say(f"takeoff to {altitude:.1f} m")
        await drone.takeoff(altitude)
        say(f"airborne at {where()}")
        for corner in range(4):
            say(f"square side {corner + 1}: {side:.1f} m forward (BODY)")
            await drone.move_to(x=side)
            say(f"  turn 90° left at {where()}")
            await drone.move_to(yaw=90.0)
        lat, lon = GPSUtils.destination(start[0], start[1], WAYPOINT_EAST, WAYPOINT_NORTH)
        say(f"GPS waypoint {lat:.7f}, {lon:.7f} at {WAYPOINT_ALTITUDE:.0f} m (POSITION_GLOBAL)")
        await drone.move_to_gps(
            lat, lon, WAYPOINT_ALTITUDE, method=NavigationMethod.POSITION_GLOBAL
        )
        say(f"  at {where()}")
        say("RTL and land")
        await drone.rtl()
        say(f"landed at {where()}, armed={drone.is_armed}")
    say("demo complete")
    return 0


def _is_tty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class ProgressView:
    """Terminal bars for the drone's progress events (climb, distance to go).

    :meth:`end` closes the active bar; the demo calls it before each step line so a
    line never lands on a half-drawn bar.
    """

    MIN_DISTANCE = 0.05
    """A move shorter than this (a yaw-only turn) gets no distance bar."""

    def __init__(self, stream: Any) -> None:
        from nectar_async.tools.progress import Progress

        self._progress = Progress
        self._stream = stream
        self._bar: Any = None
        self._task = ""
        self._skip = False

    def end(self) -> None:
        if self._bar is not None:
            self._bar.finish()
        self._bar, self._task, self._skip = None, "", False

    def on_event(self, kind: str, data: Any) -> None:
        if kind != "progress":
            if kind in ("phase", "target"):
                self.end()
            return
        task = str(data.get("task"))
        if task != self._task:
            self.end()
            self._task = task
            if task == "climb":
                goal = max(float(data.get("goal") or 0.0), 0.01)
                self._bar = self._progress("takeoff climb", total=goal, unit="m",
                                           stream=self._stream)  # fmt: skip
            elif task == "land":
                start = max(float(data.get("start") or 0.0), 0.01)
                self._bar = self._progress("landing, height to go", total=start, unit="m",
                                           stream=self._stream)  # fmt: skip
            elif task == "arming":
                self._skip = True  # the arming wait speaks through its log lines
            else:
                first = float(data.get("distance") or 0.0)
                self._skip = first < self.MIN_DISTANCE
                if not self._skip:
                    self._bar = self._progress("distance to go", total=first, unit="m",
                                               stream=self._stream)  # fmt: skip
        if self._bar is None:
            return
        if task == "climb":
            self._bar.update(float(data.get("climb") or 0.0))
        elif task == "land":
            self._bar.update_remaining(max(float(data.get("altitude") or 0.0), 0.0))
        else:
            self._bar.update_remaining(float(data.get("distance") or 0.0))

    async def follow(self, drone: Any) -> None:
        async for event in drone.events:
            self.on_event(event.kind, event.data)


async def show_progress(drone: Any, stream: Any) -> None:
    """Draw the drone's progress events as terminal bars until the drone closes."""
    await ProgressView(stream).follow(drone)


def _plan(args: argparse.Namespace) -> str:
    return (
        f"arm and take off to {args.altitude:.1f} m, fly a {args.side:.1f} m square (turning "
        f"90° at each corner), a GPS waypoint {WAYPOINT_EAST:.0f} m east and "
        f"{WAYPOINT_NORTH:.0f} m north of the start at {WAYPOINT_ALTITUDE:.0f} m, then return "
        "to launch and land"
    )


def confirm(args: argparse.Namespace, stdin: Any, stdout: Any, stderr: Any) -> bool:
    """With ``--connect``: may the demo arm that vehicle? (True with ``--yes``.)

    Asks for ``yes`` on a terminal; without one it refuses (a script must say ``--yes``).
    """
    if args.connect is None or args.yes:
        return True
    if not _is_tty(stdin):
        stderr.write(
            f"nectar-async demo: --connect {args.connect} arms and flies a real vehicle, and "
            "there is no terminal to confirm on (stdin is not a TTY); pass --yes to fly "
            "anyway\n"
        )
        return False
    stdout.write(
        f"This will {_plan(args)}, on the vehicle at {args.connect}.\n"
        "Clear the area around it and keep a way to take over (RC transmitter, ground "
        "station).\nType yes to fly: "
    )
    stdout.flush()
    answer = stdin.readline()
    if answer.strip().lower() == "yes":
        return True
    stderr.write("nectar-async demo: not confirmed, nothing was armed\n")
    return False


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if not confirm(args, sys.stdin, sys.stdout, sys.stderr):
        return 1
    if not args.quiet:
        handler = logging.StreamHandler(sys.stdout)
        handler.setFormatter(logging.Formatter("           %(message)s"))
        # The autopilot's warnings (refusals, failsafes: WARNING and above from the whole
        # library) on stdout; on a terminal the progress is drawn as bars, elsewhere the
        # vehicle's 1 Hz progress log lines (INFO) are printed instead.
        root = logging.getLogger("nectar_async")
        root.addHandler(handler)
        root.setLevel(logging.WARNING)
        if not _is_tty(sys.stdout):
            logging.getLogger("nectar_async.vehicle").setLevel(logging.INFO)
    from nectar_async.errors import NectarError

    try:
        return anyio.run(
            lambda: run_demo(
                args.firmware,
                record=args.record,
                side=args.side,
                altitude=args.altitude,
                quiet=args.quiet,
                url=args.connect,
                timeout=args.timeout,
            )
        )
    except (NectarError, DemoError, OSError, ImportError) as exc:
        # A vehicle that is not there, refuses or fails, or a missing extra (mavsdk:): one
        # clear line, no traceback.
        sys.stderr.write(f"nectar-async demo: {type(exc).__name__}: {exc}\n")
        return 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
