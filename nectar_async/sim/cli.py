"""``nectar-async sim`` (docs/simulator.md, "Running it from the command line")."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gc
import hashlib
import sys

from .config import Obstacle, ProximitySensor
from .simulator import Simulator

# the Simulator keywords taken as parsed: NAME (the option of that name) or NAME=OPTION
_SIMULATOR_OPTIONS = (
    "firmware count home seed spacing shared_port dds dds_domain boot_time ekf_time vio "
    "telemetry_scale ideal host=bind tcp_base_port=tcp_port udp_out_base_port=udp_out "
    "udp_local_base_port=udp_local legacy_wpnav=legacy_params takeoff_spool_delay=spool_delay"
)


def _home(text: str) -> tuple[float, float, float]:
    parts = [float(p) for p in text.split(",")]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError("--home takes LAT,LON,ALT_AMSL")
    return parts[0], parts[1], parts[2]


def _wind(text: str) -> tuple[float, float]:
    parts = [float(p) for p in text.split(",")]
    if len(parts) != 2:
        raise argparse.ArgumentTypeError("--wind takes EAST,NORTH (m/s)")
    return parts[0], parts[1]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nectar-async sim",
        description="MAVLink multirotor simulator (ArduCopter / PX4 personalities).",
    )
    p.add_argument(
        "--firmware",
        choices=["ardupilot", "px4"],
        default="px4",
        help="the personality: ArduPilot Copter 4.7 SITL (TCP) or PX4 1.16 SIH (UDP) (px4)",
    )
    p.add_argument("--count", type=int, default=1, help="number of vehicles (sysid 1..N)")
    p.add_argument("--home", type=_home, default=None, help="LAT,LON,ALT_AMSL")
    p.add_argument("--spacing", type=float, default=0.0, help="metres east between vehicles")
    p.add_argument(
        "--shared-port",
        action="store_true",
        help="every vehicle on one port (ArduPilot: --tcp-port; PX4: --udp-local/--udp-remote), "
        "as behind a MAVLink router",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of every random process (noise, faults) (0)"
    )
    p.add_argument("--bind", default="127.0.0.1", help="address to bind (default loopback)")
    p.add_argument("--tcp-port", type=int, default=5760, help="ArduPilot TCP base port (+10*i)")
    p.add_argument(
        "--udp-out",
        type=int,
        default=None,
        metavar="PORT",
        help="ArduPilot: also send UDP to PORT+10*i (e.g. 14550)",
    )
    p.add_argument("--udp-remote", type=int, default=14540, help="PX4: send to PORT+i")
    p.add_argument("--udp-local", type=int, default=14580, help="PX4: send from/listen on PORT+i")
    p.add_argument(
        "--legacy-params", action="store_true", help="ArduPilot: WPNAV_* cm names, not WP_*"
    )
    p.add_argument(
        "--boot-time", type=float, default=1.0, help="seconds in BOOT before STANDBY (1.0)"
    )
    p.add_argument("--ekf-time", type=float, default=2.5, help="seconds until arming is possible")
    p.add_argument("--spool-delay", type=float, default=1.0, help="ArduPilot takeoff spool-up")
    p.add_argument("--no-rangefinder", action="store_true", help="no down distance sensor")
    p.add_argument("--indoor", action="store_true", help="no GPS; vision + EKF origin needed")
    p.add_argument("--vio", action="store_true", help="add a VIO component (compid 197)")
    p.add_argument(
        "--proximity",
        type=int,
        action="append",
        default=[],
        metavar="ORIENT",
        help="add a distance sensor facing MAV_SENSOR_ORIENTATION (repeatable)",
    )
    p.add_argument(
        "--obstacle",
        action="append",
        default=[],
        metavar="X,Y,R",
        help="a cylinder obstacle at ENU X,Y with radius R (repeatable)",
    )
    p.add_argument("--telemetry-scale", type=float, default=1.0, help="PX4 stream rate factor")
    p.add_argument(
        "--ideal",
        action="store_true",
        help="a perfect estimator and noise-free GPS (default: the recorded autopilot's "
        "imperfections: PX4's walking velocity estimate and GNSS noise)",
    )
    faults = p.add_argument_group("faults (applied to every vehicle)")
    faults.add_argument("--loss-up", type=float, default=0.0, help="client->vehicle loss 0..1")
    faults.add_argument("--loss-down", type=float, default=0.0, help="vehicle->client loss 0..1")
    faults.add_argument("--latency", type=float, default=0.0, help="seconds each way")
    faults.add_argument(
        "--jitter", type=float, default=0.0, help="seconds of random variation (±) around --latency"
    )
    faults.add_argument("--gps-noise", type=float, default=0.0, help="extra GPS_RAW_INT sigma (m)")
    faults.add_argument("--wind", type=_wind, default=None, help="EAST,NORTH m/s")
    faults.add_argument("--rangefinder-spikes", type=float, default=0.0, help="probability")
    p.add_argument(
        "--signing-passphrase",
        default=None,
        metavar="TEXT",
        help="MAVLink 2 signing with the SHA-256 of TEXT: sign everything, accept only signed",
    )
    p.add_argument(
        "--dds",
        action="store_true",
        help="PX4: also serve the uXRCE-DDS bridge's topics (rt/fmu, rt/px4_<i>/fmu; needs the "
        "dds extra), connect with px4dds://?domain=N&instance=I",
    )
    p.add_argument("--dds-domain", type=int, default=0, help="the DDS domain of --dds (0)")
    p.add_argument(
        "--mavros",
        action="store_true",
        help="also be a MAVROS node (ROS 2; needs the ros extra and the built mavros_msgs): "
        "/mavros, or /uas<sysid>/mavros with --count > 1; connect with mavros:///mavros?domain=N",
    )
    p.add_argument("--mavros-domain", type=int, default=0, help="the ROS domain of --mavros (0)")
    p.add_argument("--duration", type=float, default=None, help=argparse.SUPPRESS)
    return p


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Parse, accepting ``--home -35.36,149.16,584`` (a value that starts with '-')."""
    fixed: list[str] = []
    for a in sys.argv[1:] if argv is None else argv:
        if fixed and fixed[-1] in ("--home", "--wind") and a.startswith("-"):
            fixed[-1] += f"={a}"
        else:
            fixed.append(a)
    return build_parser().parse_args(fixed)


def make_simulator(args: argparse.Namespace) -> Simulator:
    prox = [ProximitySensor(orientation=o, sensor_id=10 + k) for k, o in enumerate(args.proximity)]
    obstacles = [Obstacle(x, y, r) for x, y, r in (map(float, t.split(",")) for t in args.obstacle)]
    named = (option.partition("=") for option in _SIMULATOR_OPTIONS.split())
    options = {keyword: getattr(args, option or keyword) for keyword, _, option in named}
    phrase = args.signing_passphrase
    sim = Simulator(
        **options,
        udp_remote_base_port=args.udp_remote or None,
        rangefinder=not args.no_rangefinder,
        gps=not args.indoor,
        proximity=prox,
        obstacles=obstacles,
        signing_key=hashlib.sha256(phrase.encode("utf-8")).digest() if phrase else None,
    )
    for v in sim.vehicles:
        v.set_packet_loss(uplink=args.loss_up, downlink=args.loss_down)
        v.set_latency(args.latency, args.jitter)
        v.set_gps_noise(args.gps_noise)
        if args.wind is not None:
            v.set_wind(*args.wind)
        if args.rangefinder_spikes:
            v.rangefinder_spikes(args.rangefinder_spikes)
    return sim


async def _serve(sim: Simulator, duration: float | None, mavros_domain: int | None = None) -> None:
    async with sim, contextlib.AsyncExitStack() as stack:
        for line in sim.describe():
            print(line, flush=True)
        if mavros_domain is not None:
            from .mavros import MavrosPersonality  # rclpy: imported only when asked for

            for v in sim.vehicles:
                ns = "/mavros" if len(sim.vehicles) == 1 else f"/uas{v.sysid}/mavros"
                await stack.enter_async_context(
                    MavrosPersonality(v, namespace=ns, domain_id=mavros_domain)
                )
                print(f"vehicle {v.sysid}: MAVROS node {ns} -> connect with "
                      f"mavros://{ns}?domain={mavros_domain}", flush=True)  # fmt: skip
        print("simulator running; Ctrl-C to stop", flush=True)
        # what exists now lives as long as the process (docs/simulator.md, "gc.freeze()")
        gc.freeze()
        if duration is None:
            await sim.run_forever()
        else:
            await asyncio.sleep(duration)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``nectar-async sim ...``; returns the process exit code."""
    args = parse_args(argv)
    try:
        if args.mavros and not 0 <= args.mavros_domain <= 232:
            raise ValueError(f"--mavros-domain must be 0..232, got {args.mavros_domain}")
        sim = make_simulator(args)
    except ValueError as exc:
        print(f"nectar-async sim: {exc}", file=sys.stderr)
        return 2
    try:
        asyncio.run(_serve(sim, args.duration, args.mavros_domain if args.mavros else None))
    except KeyboardInterrupt:
        print("stopped", flush=True)
    except OSError as exc:
        print(f"nectar-async sim: cannot open sockets: {exc}", file=sys.stderr)
        return 1
    except ImportError as exc:  # --mavros without rclpy / mavros_msgs
        print(f"nectar-async sim: --mavros: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    with contextlib.suppress(KeyboardInterrupt):
        sys.exit(main())
