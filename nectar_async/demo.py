"""``nectar-async demo``: fly a short mission on the built-in simulator.

Starts the simulator in-process (ephemeral loopback ports), connects to it like
any vehicle and flies: takeoff, a BODY square with a yaw turn at each corner, a
GPS waypoint with POSITION_GLOBAL, RTL and land, printing progress as it goes.

    nectar-async demo [--firmware ardupilot|px4] [--record DIR]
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

__all__ = ["main", "run_demo"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nectar-async demo",
        description="Fly takeoff, a BODY square, a GPS waypoint, RTL and land on the "
        "built-in simulator.",
    )
    p.add_argument("--firmware", choices=["ardupilot", "px4"], default="px4")
    p.add_argument("--record", metavar="DIR", default=None,
                   help="record the flight (flight.tlog + flight.jsonl) into DIR")  # fmt: skip
    p.add_argument("--side", type=float, default=2.0, help="side of the square (m)")
    p.add_argument("--altitude", type=float, default=2.0, help="takeoff altitude (m)")
    p.add_argument("--quiet", action="store_true", help="only the step lines, no 1 Hz progress")
    return p


async def run_demo(
    firmware: str = "px4",
    *,
    record: str | None = None,
    side: float = 2.0,
    altitude: float = 2.0,
    out: Any = None,
    quiet: bool = False,
) -> int:
    """The demo mission as a coroutine; returns a process exit code."""
    from nectar_async.geo.gps import GPSUtils
    from nectar_async.sim.simulator import Simulator
    from nectar_async.types import NavigationMethod
    from nectar_async.vehicle import connect

    stream = out or sys.stdout
    t0 = time.monotonic()

    bars: list[ProgressView] = []

    def say(text: str) -> None:
        for view in bars:
            view.end()
        print(f"[{time.monotonic() - t0:6.1f} s] {text}", file=stream, flush=True)

    ports: dict[str, Any] = (
        {"tcp_base_port": 0}
        if firmware == "ardupilot"
        else {"udp_local_base_port": 0, "udp_remote_base_port": None}
    )
    async with AsyncExitStack() as stack:
        sim = await stack.enter_async_context(Simulator(firmware=firmware, **ports))
        v = sim.vehicles[0]
        say(f"simulator up: {firmware} on {v.connection_string}")
        drone = await stack.enter_async_context(connect(v.connection_string, simulator=True))
        say(f"connected: {type(drone).__name__}, mode {drone.mode}")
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

        ok = True
        say(f"takeoff to {altitude:.1f} m")
        ok &= await drone.takeoff(altitude)
        say(f"airborne at {where()}")
        for corner in range(4):
            say(f"square side {corner + 1}: {side:.1f} m forward (BODY)")
            ok &= await drone.move_to(x=side)
            say(f"  turn 90° left at {where()}")
            ok &= await drone.move_to(yaw=90.0)
        home_lat, home_lon, _ = v.home
        lat, lon = GPSUtils.destination(home_lat, home_lon, 6.0, 6.0)
        say(f"GPS waypoint {lat:.7f}, {lon:.7f} at 4 m (POSITION_GLOBAL)")
        ok &= await drone.move_to_gps(lat, lon, 4.0, method=NavigationMethod.POSITION_GLOBAL)
        say(f"  at {where()}")
        say("RTL and land")
        ok &= await drone.rtl()
        say(f"landed at {where()}, armed={drone.is_armed}")
    say("demo complete" if ok else "demo finished with a step that did not arrive in time")
    return 0 if ok else 1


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


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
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
    return anyio.run(
        lambda: run_demo(
            args.firmware,
            record=args.record,
            side=args.side,
            altitude=args.altitude,
            quiet=args.quiet,
        )
    )


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
