"""The simulator: N vehicles, one physics/telemetry tick loop, their sockets."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import random
import time
from typing import TYPE_CHECKING, Any, Self

from .config import DEFAULT_HOME_ARDUPILOT, DEFAULT_HOME_PX4, VehicleOptions
from .geodesy import LocalTangentPlane
from .links import Link, TcpServerEndpoint, UdpEndpoint
from .vehicle import SimVehicle

if TYPE_CHECKING:  # pragma: no cover
    from .px4_dds import Px4DdsBridge

log = logging.getLogger(__name__)

FIRMWARES = ("ardupilot", "px4")


@dataclasses.dataclass
class TickStats:
    ticks: int = 0
    overruns: int = 0
    skipped: int = 0
    max_lag: float = 0.0
    busy: float = 0.0  # seconds of CPU spent in ticks
    started: float = 0.0


class Simulator:
    """A MAVLink multirotor simulator (ArduCopter or PX4 personality): its arguments,
    endpoints and ports in docs/simulator.md ("Running it from Python").

    ::

        async with Simulator(firmware="px4", count=3) as sim:
            v = sim.vehicles[0]
            print(v.connection_string)   # udpin:127.0.0.1:14540 (pymavlink style)
    """

    def __init__(
        self,
        firmware: str = "px4",
        count: int = 1,
        home: tuple[float, float, float] | None = None,
        seed: int = 0,
        *,
        rate_hz: float = 50.0,
        host: str = "127.0.0.1",
        tcp_base_port: int = 5760,
        udp_out_base_port: int | None = None,
        udp_local_base_port: int = 14580,
        udp_remote_base_port: int | None = 14540,
        options: VehicleOptions | None = None,
        spacing: float = 0.0,
        shared_port: bool = False,
        dds: bool = False,
        dds_domain: int = 0,
        dds_config: str | None = None,
        px4_version: str = "main",
        **option_overrides: Any,
    ) -> None:
        if firmware not in FIRMWARES:
            raise ValueError(f"firmware must be one of {FIRMWARES}, not {firmware!r}")
        if dds and firmware != "px4":
            raise ValueError("dds=True is PX4's uXRCE-DDS bridge: it needs firmware='px4'")
        if count < 1:
            raise ValueError("count must be >= 1")
        self.firmware = firmware
        self.count = count
        self.home = home or (
            DEFAULT_HOME_ARDUPILOT if firmware == "ardupilot" else DEFAULT_HOME_PX4
        )
        self.seed = seed
        self.rate_hz = rate_hz
        self.dt = 1.0 / rate_hz
        self.host = host
        self.stats = TickStats()
        self._task: asyncio.Task[None] | None = None
        base = options or VehicleOptions()
        if option_overrides:
            base = dataclasses.replace(base, **option_overrides)
        plane = LocalTangentPlane(*self.home)
        self.vehicles: list[SimVehicle] = []
        for i in range(count):
            opts = dataclasses.replace(
                base,
                sysid=i + 1,
                proximity=list(base.proximity),
                obstacles=list(base.obstacles),
                param_overrides=dict(base.param_overrides),
            )
            if spacing:
                lat, lon, _, _ = plane.to_geodetic(i * spacing, 0.0, 0.0)
                opts.home = (lat, lon, self.home[2])
            else:
                opts.home = self.home
            rng = random.Random(seed * 7919 + i)
            if firmware == "ardupilot":
                tcp = tcp_base_port + 10 * i if tcp_base_port else 0
                udp_bind = 0 if udp_out_base_port is not None else None
                remote = (udp_out_base_port + 10 * i) if udp_out_base_port else None
                v = SimVehicle(i, firmware, opts, rng, host, tcp, udp_bind, remote)
            else:
                bind = udp_local_base_port + i if udp_local_base_port else 0
                remote = udp_remote_base_port + i if udp_remote_base_port else None
                v = SimVehicle(i, firmware, opts, rng, host, None, bind, remote)
            self.vehicles.append(v)
        self.shared_port = shared_port
        self._shared: TcpServerEndpoint | UdpEndpoint | None = None
        if shared_port:
            self._share_one_endpoint(tcp_base_port, udp_local_base_port, udp_remote_base_port)
        self.dds_bridges: list[Px4DdsBridge] = []
        if dds:
            from .px4_dds import Px4DdsBridge

            self.dds_bridges = [
                Px4DdsBridge(v, dds_domain, i, dds_config, px4_version=px4_version)
                for i, v in enumerate(self.vehicles)
            ]

    def _share_one_endpoint(self, tcp_port: int, udp_local: int, udp_remote: int | None) -> None:
        first = self.vehicles[0]
        if self.firmware == "ardupilot":
            tcp = TcpServerEndpoint(self.host, tcp_port, self._dispatch, first.signing)
            tcp.on_connect = self._dispatch_connect
            self._shared = tcp
            for v in self.vehicles:
                v.share_endpoint(tcp, None)
        else:
            host = self.host if self.host != "0.0.0.0" else "127.0.0.1"
            remote = (host, udp_remote) if udp_remote else None
            udp = UdpEndpoint(self.host, udp_local, remote, self._dispatch, signing=first.signing)
            self._shared = udp
            for v in self.vehicles:
                v.share_endpoint(None, udp)

    def _dispatch(self, msgs: list[Any], link: Link) -> None:
        for v in self.vehicles:
            v.on_shared_messages(msgs, link)

    def _dispatch_connect(self, link: Link) -> None:
        for v in self.vehicles:
            v.on_shared_connect(link)

    # ------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        now = loop.time()
        try:
            if self._shared is not None:
                await self._shared.start()
            for v in self.vehicles:
                await v.start(now)
            for bridge in self.dds_bridges:
                bridge.start()
        except BaseException:
            await self._stop_endpoints()
            raise
        self.stats = TickStats(started=now)
        self._task = asyncio.create_task(self._run(), name="nectar-sim-tick")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        await self._stop_endpoints()

    async def _stop_endpoints(self) -> None:
        for bridge in self.dds_bridges:
            bridge.stop()
        for v in self.vehicles:
            await v.stop()
        if self._shared is not None:
            await self._shared.stop()

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.stop()

    async def run_forever(self) -> None:
        """Run until cancelled (the CLI uses this)."""
        if self._task is None:
            await self.start()
        assert self._task is not None
        await self._task

    # ----------------------------------------------------------------- loop
    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        dt = self.dt
        next_t = loop.time()
        st = self.stats
        while True:
            now = loop.time()
            lag = now - next_t
            if lag > st.max_lag and st.ticks > 5:
                st.max_lag = lag
            if lag > 0.25:
                # far behind (debugger, suspended process): skip, do not fast-forward physics
                skipped = int(lag / dt)
                st.skipped += skipped
                next_t += skipped * dt
            t0 = time.perf_counter()
            for bridge in self.dds_bridges:
                try:
                    bridge.take_inputs(now)
                except Exception:
                    log.exception("vehicle %d DDS input failed", bridge.vehicle.sysid)
            for v in self.vehicles:
                try:
                    v.tick(now, dt)
                except Exception:  # one broken vehicle must not stop the others
                    log.exception("vehicle %d tick failed", v.sysid)
            for bridge in self.dds_bridges:
                try:
                    bridge.publish(now)
                except Exception:
                    log.exception("vehicle %d DDS tick failed", bridge.vehicle.sysid)
            st.busy += time.perf_counter() - t0
            st.ticks += 1
            next_t += dt
            delay = next_t - loop.time()
            if delay < 0:
                st.overruns += 1
                await asyncio.sleep(0)
            else:
                await asyncio.sleep(delay)

    # ---------------------------------------------------------------- info
    def describe(self) -> list[str]:
        """One line per vehicle: where to connect."""
        out = []
        for v in self.vehicles:
            if v.tcp_port is not None:
                line = f"vehicle {v.sysid}: ArduCopter on {v.connection_string}"
                if v.udp_remote_port:
                    line += f" (+ UDP out to 127.0.0.1:{v.udp_remote_port})"
            else:
                to = (
                    f"to 127.0.0.1:{v.udp_remote_port}"
                    if v.udp_remote_port
                    else "to whoever sends to it first"
                )
                line = (
                    f"vehicle {v.sysid}: PX4 sending from udp 127.0.0.1:{v.udp_port} {to} "
                    f"-> connect with {v.mavsdk_address}"
                )
            out.append(line)
        for b in self.dds_bridges:
            out.append(
                f"vehicle {b.vehicle.sysid}: PX4 uXRCE-DDS on domain {b.domain} under "
                f"{b.namespace} -> connect with px4dds://?domain={b.domain}&instance={b.instance}"
            )
        return out
