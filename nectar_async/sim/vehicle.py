"""One simulated vehicle behind its sockets and faults (docs/simulator.md, "Vehicle and links")."""

from __future__ import annotations

import asyncio
import math
import random
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from nectar_async.mavcodec import FramePacker, args_packer, frame_packer, pack_message

from . import ardupilot, mavlink_in, px4
from .autopilot import Autopilot, turn
from .config import Obstacle, ProximitySensor, VehicleOptions
from .faults import CommandFaults, LinkFaults, SensorFaults
from .links import Link, Signing, TcpServerEndpoint, UdpEndpoint
from .mavlink_in import VIO_COMPID
from .mavlink_out import Emitted, MavlinkOut
from .params import ParamStore
from .physics import TerrainFn

SETUP_SIGNING = 256


def _fraction(name: str, value: float) -> float:
    """A probability in [0, 1] (a loss given in percent would silently drop everything)."""
    v = float(value)
    if not 0.0 <= v <= 1.0:  # also refuses NaN
        raise ValueError(f"{name} must be a fraction in [0, 1], got {value!r}")
    return v


def _seconds(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} must be a finite number of seconds >= 0, got {value!r}")
    return v


class SimVehicle:
    """A simulated multirotor (docs/simulator.md, "Vehicle and links")."""

    def __init__(
        self,
        index: int,
        firmware: str,
        opts: VehicleOptions,
        rng: random.Random,
        host: str,
        tcp_port: int | None,
        udp_bind_port: int | None,
        udp_remote_port: int | None,
    ) -> None:
        self.index = index
        self.firmware = firmware
        self.opts = opts
        self.sysid = opts.sysid
        self.rng = rng
        self.host = host
        self.link_faults = LinkFaults()
        self.sensor_faults = SensorFaults()
        self.command_faults = CommandFaults()
        if firmware == "ardupilot":
            self._params = ardupilot.make_params(opts.sysid, opts.legacy_wpnav, opts.rangefinder)
        else:
            self._params = px4.make_params(opts.sysid)
        for k, v in opts.param_overrides.items():
            if k in self._params:
                self._params.set(k, v)
        self._mav = mav.MAVLink(None, srcSystem=opts.sysid, srcComponent=1)
        self._frame_packers: dict[type[Any], FramePacker | None] = {}  # per class, its source
        self._vio_mav = mav.MAVLink(None, srcSystem=opts.sysid, srcComponent=VIO_COMPID)
        self.signing = Signing()
        self.set_signing_key(opts.signing_key)
        self._tcp: TcpServerEndpoint | None = None
        self._udp: UdpEndpoint | None = None
        self._owns_endpoints = True
        if tcp_port is not None:
            self._tcp = TcpServerEndpoint(host, tcp_port, self._on_messages, self.signing)
            self._tcp.on_connect = self._on_tcp_connect
        if udp_bind_port is not None:
            remote = (host if host != "0.0.0.0" else "127.0.0.1", udp_remote_port or 0)
            self._udp = UdpEndpoint(
                host,
                udp_bind_port,
                remote if udp_remote_port else None,
                self._on_messages,
                signing=self.signing,
            )
        self._loop: asyncio.AbstractEventLoop | None = None
        self.offline_until = 0.0
        self._pending_reboot: float | None = None
        self.reboots = 0
        self.sent_packets = 0
        self.received_packets = 0
        self._vio_next = 0.0
        self._vio_hb_next = 0.0
        self._vio_drift = [0.0, 0.0, 0.0]
        self._listeners: list[Callable[[Any, int, int], None]] = []
        self.mavlink: MavlinkOut
        """The autopilot's MAVLink output (made with it)."""
        self.ap: Autopilot = self._make_autopilot(0.0)

    # ------------------------------------------------------------ lifecycle
    def _make_autopilot(self, now: float) -> Autopilot:
        cls: type[Autopilot] = ardupilot.ArduCopter if self.firmware == "ardupilot" else px4.Px4
        return cls(
            self.opts,
            self._params,
            now,
            self._mavlink_out,
            self.rng,
            self.sensor_faults,
            self.command_faults,
        )

    def _mavlink_out(self, ap: Autopilot) -> MavlinkOut:
        out = MavlinkOut(ap, self._emit_fields)
        self.mavlink = out
        return out

    async def start(self, now: float) -> None:
        self._loop = asyncio.get_running_loop()
        old = self.ap
        self.ap = self._make_autopilot(now)
        self.ap.body.wind = old.body.wind
        if not self._owns_endpoints:
            return
        if self._tcp is not None:
            await self._tcp.start()
        if self._udp is not None:
            await self._udp.start()

    async def stop(self) -> None:
        if not self._owns_endpoints:
            return
        if self._tcp is not None:
            await self._tcp.stop()
        if self._udp is not None:
            await self._udp.stop()

    def share_endpoint(self, tcp: TcpServerEndpoint | None, udp: UdpEndpoint | None) -> None:
        """Send through an endpoint the simulator owns and shares between its vehicles (a
        MAVLink router's one port); the simulator feeds this vehicle what arrives there."""
        self._tcp, self._udp = tcp, udp
        self._owns_endpoints = False

    # ------------------------------------------------------------ endpoints
    @property
    def tcp_port(self) -> int | None:
        """ArduPilot: the TCP port the vehicle serves (5760 + 10*i by default)."""
        return self._tcp.port if self._tcp is not None else None

    @property
    def udp_port(self) -> int | None:
        """The local UDP port the vehicle sends from and listens on (PX4: 14580 + i)."""
        return self._udp.bind_port if self._udp is not None else None

    @property
    def udp_remote_port(self) -> int | None:
        """The UDP port the vehicle sends to until someone talks to it (PX4: 14540 + i)."""
        if self._udp is None or self._udp.default_remote is None:
            return None
        return self._udp.default_remote[1]

    @property
    def connection_string(self) -> str:
        """pymavlink connection string for a client (``tcp:...`` or ``udpin:...``)."""
        if self._tcp is not None:
            return self._tcp.connection_string
        if self.udp_remote_port:
            return f"udpin:127.0.0.1:{self.udp_remote_port}"
        return f"udpout:127.0.0.1:{self.udp_port}"

    @property
    def mavsdk_address(self) -> str:
        """MAVSDK connection URL (``tcpout://`` for ArduPilot, ``udpin://`` for PX4)."""
        if self._tcp is not None:
            return f"tcpout://127.0.0.1:{self._tcp.port}"
        if self.udp_remote_port:
            return f"udpin://0.0.0.0:{self.udp_remote_port}"
        return f"udpout://127.0.0.1:{self.udp_port}"

    @property
    def endpoint(self) -> dict[str, Any]:
        return {
            "sysid": self.sysid,
            "tcp_port": self.tcp_port,
            "udp_port": self.udp_port,
            "udp_remote_port": self.udp_remote_port,
            "connection_string": self.connection_string,
            "mavsdk_address": self.mavsdk_address,
        }

    # ------------------------------------------------------------- messages
    def on_shared_messages(self, msgs: list[Any], link: Link) -> None:
        """Messages that arrived on the shared endpoint (every vehicle sees every message;
        each autopilot ignores what is addressed to another system)."""
        self._on_messages(msgs, link)

    def on_shared_connect(self, link: Link) -> None:
        """A client connected to the shared TCP endpoint."""
        self._on_tcp_connect(link)

    def _on_tcp_connect(self, link: Link) -> None:
        # ArduPilot answers a new TCP client with a HEARTBEAT at once (two back to back
        # right after connect in the recording)
        if self._now() >= self.offline_until:
            self.ap.send_message_now(0)

    def _now(self) -> float:
        return self._loop.time() if self._loop is not None else 0.0

    def _send(self, msg: Any, enc: Any) -> None:
        now = self._now()
        if now < self.offline_until:
            return
        buf = None
        if not enc.signing.sign_outgoing:  # unsigned messages: packed directly
            buf = pack_message(msg, enc.seq, enc.srcSystem, enc.srcComponent)
        if buf is None:
            buf = msg.pack(enc)
        enc.seq = (enc.seq + 1) & 0xFF
        self._out(buf, now, msg, enc)

    def _emit_fields(self, item: Emitted) -> None:
        """Send a message given as class and arguments (docs/simulator.md, "Vehicle and links")."""
        cls, args = item
        enc = self._mav
        if args_packer(cls) is None or self._listeners or enc.signing.sign_outgoing:
            self._send(cls(*args), enc)
            return
        now = self._now()
        if now < self.offline_until:
            return
        self._out(self._frames([item])[0], now, None, enc)

    def _frames(self, batch: list[Emitted]) -> list[bytes]:
        """A batch's messages as unsigned frames, in order, numbered on from ``_mav``."""
        enc = self._mav
        seq = enc.seq
        out: list[bytes] = []
        append, packers = out.append, self._frame_packers
        for cls, args in batch:
            try:
                pack_frame = packers[cls]
            except KeyError:
                pack_frame = packers[cls] = frame_packer(cls, enc.srcSystem, enc.srcComponent)
            if pack_frame is None:  # a text field: pymavlink packs it
                enc.seq = seq
                append(cls(*args).pack(enc))
            else:
                append(pack_frame(seq, args))
            seq = (seq + 1) & 0xFF
        enc.seq = seq
        return out

    def _link_clean(self, now: float) -> bool:
        """Whether what the vehicle sends now goes straight to its endpoints: unsigned,
        no in-process listener, no link fault."""
        lf = self.link_faults
        return not (
            (self._udp is None and self._tcp is None)
            or self._listeners
            or self._mav.signing.sign_outgoing
            or lf.downlink_loss
            or lf.latency
            or lf.jitter
            or now < lf.outage_until
        )

    def _out(self, buf: bytes, now: float, msg: Any, enc: Any) -> None:
        """A packed message past the link faults to the listeners and the link."""
        lf = self.link_faults
        if now < lf.outage_until:
            return
        if lf.downlink_loss > 0 and self.rng.random() < lf.downlink_loss:
            return
        for listener in self._listeners:
            listener(msg, enc.srcSystem, enc.srcComponent)
        if lf.latency > 0.0 or lf.jitter > 0.0:
            d = lf.delay(self.rng)
            loop = self._loop
            if d > 0 and loop is not None:
                loop.call_later(d, self._write, buf)
                return
        self._write(buf)

    def _write(self, buf: bytes) -> None:
        self._write_frames([buf])

    def _write_frames(self, bufs: list[bytes]) -> None:
        self.sent_packets += len(bufs)
        if self._tcp is not None:
            if self._tcp_batch is not None:
                self._tcp_batch.extend(bufs)  # sent in one write at the end of the tick
            else:
                self._tcp.write(b"".join(bufs))
        if self._udp is not None:
            self._udp.write_many(bufs)  # one datagram per packet, as PX4 does

    _tcp_batch: list[bytes] | None = None

    def add_listener(self, listener: Callable[[Any, int, int], None]) -> None:
        """Also hand every message sent to ``listener`` (docs/simulator.md, "Vehicle and links")."""
        self._listeners = [*self._listeners, listener]

    def remove_listener(self, listener: Callable[[Any, int, int], None]) -> None:
        self._listeners = [x for x in self._listeners if x is not listener]

    def deliver(self, msgs: list[Any]) -> None:
        """Messages from an in-process peer, as if they had arrived on the link (link
        faults apply); each must have been packed (it carries its source ids)."""
        self._on_messages(msgs, None)

    def _on_messages(self, msgs: list[Any], link: Link | None) -> None:
        now = self._now()
        if now < self.offline_until:
            return
        lf = self.link_faults
        for m in msgs:
            if m.get_srcSystem() == self.sysid and m.get_srcComponent() in (1, VIO_COMPID):
                continue
            self.received_packets += 1
            if now < lf.outage_until:
                continue
            if lf.uplink_loss > 0 and self.rng.random() < lf.uplink_loss:
                continue
            d = lf.delay(self.rng)
            if d > 0 and self._loop is not None:
                self._loop.call_later(d, self._handle, m)
            else:
                self._handle(m)

    def _handle(self, m: Any) -> None:
        now = self._now()
        if now < self.offline_until:
            return
        if m.get_msgId() == SETUP_SIGNING and m.target_system in (0, self.sysid):
            # as ArduPilot and PX4: a key provisions signing, an all-zero key turns it off
            # (with a key already set, only a packet signed with it gets this far)
            key = bytes(m.secret_key)
            self.set_signing_key(None if not any(key) else key)
            return
        mavlink_in.handle(self.ap, self.mavlink, m, now)
        if self.ap.reboot_requested:
            self.ap.reboot_requested = False
            self._pending_reboot = now + 0.05

    # ----------------------------------------------------------------- tick
    def tick(self, now: float, dt: float) -> None:
        if self._pending_reboot is not None and now >= self._pending_reboot:
            self._pending_reboot = None
            self.reboot()
        if now < self.offline_until:
            return
        if self._reboot_done_pending:
            self._reboot_done_pending = False
            old = self.ap
            self.ap = self._make_autopilot(now)
            self.ap.body.wind = old.body.wind
            self.ap.body.terrain = old.body.terrain
            if self._tcp is not None:
                self._tcp.accepting = True
            if self._udp is not None and self._owns_endpoints:
                self._udp.reset_remote()
        # On a clean link (the default) the tick's messages are framed together after the
        # autopilot's tick, numbered as they were emitted; on TCP a tick's telemetry leaves
        # in one write (one segment, one wake-up of the client) instead of one per message.
        self._tcp_batch = [] if self._tcp is not None else None
        out = self.mavlink
        batch: list[Emitted] | None = None
        if self._link_clean(now):  # (the outbox appends straight to the tick's batch)
            batch = []
            out.emit_fields = batch.append
        try:
            try:
                self.ap.tick(now, dt)
            finally:
                if batch is not None:
                    out.emit_fields = self._emit_fields
                    if batch:
                        self._write_frames(self._frames(batch))
            if self.opts.vio:
                self._vio_tick(now, dt)
        finally:
            tcp, self._tcp_batch = self._tcp_batch, None
            if tcp and self._tcp is not None:
                self._tcp.write(tcp[0] if len(tcp) == 1 else b"".join(tcp))

    _reboot_done_pending = False

    def _vio_tick(self, now: float, dt: float) -> None:
        s = self.opts.vio_drift
        d = self._vio_drift
        if s > 0:
            k = math.sqrt(dt)
            d[0] += self.rng.gauss(0.0, s) * k
            d[1] += self.rng.gauss(0.0, s) * k
            d[2] += self.rng.gauss(0.0, s * 0.3) * k
        if now >= self._vio_hb_next:
            self._vio_hb_next = now + 1.0
            self._send(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3), self._vio_mav)
        if now >= self._vio_next:
            self._vio_next = max(self._vio_next + 1.0 / 30.0, now - 0.1)
            b = self.ap.body
            q = self.ap.quaternion()
            fwd, right = turn(b.vy, b.vx, -b.psi)
            msg = mav.MAVLink_odometry_message(
                self.ap.boot_us(), 20, 12, b.y + d[1], b.x + d[0], -b.z - d[2], list(q),
                fwd, right, -b.vz, 0.0, 0.0, b.yaw_rate_now,
                [0.01] + [0.0] * 20, [0.01] + [0.0] * 20, 0, 3, 100,
            )  # fmt: skip
            self._send(msg, self._vio_mav)

    # ------------------------------------------------------------ true state
    @property
    def position(self) -> tuple[float, float, float]:
        """True position, local ENU metres relative to the simulator's home."""
        b = self.ap.body
        return b.x, b.y, b.z

    @property
    def velocity(self) -> tuple[float, float, float]:
        b = self.ap.body
        return b.vx, b.vy, b.vz

    @property
    def estimate(self) -> tuple[float, float, float]:
        """The position the autopilot believes (ENU), i.e. truth + EKF/vision drift."""
        return self.ap.body.est

    @property
    def yaw(self) -> float:
        """ENU yaw in radians (0 = east, counter-clockwise)."""
        return (math.pi / 2.0 - self.ap.body.psi + math.pi) % (2.0 * math.pi) - math.pi

    @property
    def heading_deg(self) -> float:
        """Compass heading (NED, 0 = north, clockwise), degrees in [0, 360)."""
        return math.degrees(self.ap.body.psi) % 360.0

    @property
    def altitude(self) -> float:
        """Height above the home ground (true)."""
        return self.ap.body.z

    @property
    def agl(self) -> float:
        return self.ap.body.agl()

    @property
    def armed(self) -> bool:
        return self.ap.armed

    @property
    def mode(self) -> str:
        """Mode name: ArduCopter ``"GUIDED"``...; PX4 ``"OFFBOARD"``, ``"AUTO.LOITER"``..."""
        return self.ap.mode_name()  # type: ignore[attr-defined, no-any-return]

    @property
    def custom_mode(self) -> int:
        return self.ap.mode

    @property
    def landed(self) -> bool:
        """On the ground (physical contact)."""
        return self.ap.body.on_ground

    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE as reported in EXTENDED_SYS_STATE."""
        return self.ap.landed_state

    @property
    def system_status(self) -> int:
        return self.ap.system_status()

    @property
    def failsafe(self) -> bool:
        return self.ap.failsafe

    @property
    def ekf_ready(self) -> bool:
        return self.ap.ekf_ready()

    @property
    def geodetic(self) -> tuple[float, float, float, float]:
        """True (lat, lon, AMSL, ellipsoid height)."""
        b = self.ap.body
        return self.ap.world.to_geodetic(b.x, b.y, b.z)

    @property
    def home(self) -> tuple[float, float, float]:
        """Home as the autopilot holds it (lat, lon, AMSL)."""
        return self.ap.home_geo

    @property
    def params(self) -> ParamStore:
        """The parameter store (``v.params["WP_SPD"]``, ``v.params.as_dict()``)."""
        return self._params

    def set_param(self, name: str, value: float) -> None:
        self.ap.set_param(name, value)

    @property
    def servos(self) -> dict[int, int]:
        """DO_SET_SERVO: servo number -> PWM."""
        return self.ap.servos

    @property
    def actuators(self) -> dict[int, float]:
        """DO_SET_ACTUATOR: actuator number (1-based) -> value."""
        return self.ap.actuators

    @property
    def grippers(self) -> dict[int, int]:
        """DO_GRIPPER: instance -> action (0 release, 1 grab)."""
        return self.ap.grippers

    async def wait_for(
        self, pred: Callable[[SimVehicle], bool], timeout: float, poll: float = 0.02
    ) -> None:
        """Wait until ``pred(vehicle)`` holds; raises TimeoutError after ``timeout``."""
        async with asyncio.timeout(timeout):
            while not pred(self):  # noqa: ASYNC110 - state is polled, there is no event
                await asyncio.sleep(poll)

    # --------------------------------------------------------------- faults
    def set_packet_loss(self, uplink: float = 0.0, downlink: float = 0.0) -> None:
        """Drop packets: ``uplink`` client->vehicle, ``downlink`` vehicle->client (0..1)."""
        up, down = _fraction("uplink", uplink), _fraction("downlink", downlink)
        self.link_faults.uplink_loss = up
        self.link_faults.downlink_loss = down

    def set_latency(self, latency: float, jitter: float = 0.0) -> None:
        """Delay every packet (each direction) by ``latency`` ± ``jitter`` seconds."""
        lat, jit = _seconds("latency", latency), _seconds("jitter", jitter)
        self.link_faults.latency = lat
        self.link_faults.jitter = jit

    def outage(self, seconds: float) -> None:
        """Drop all traffic in both directions for ``seconds`` (the autopilot keeps running)."""
        self.link_faults.outage_until = self._now() + _seconds("seconds", seconds)

    def refuse_next_command(self, result: int = 1, command: int | None = None) -> None:
        """Refuse the next command with ``result`` (docs/simulator.md, "Vehicle and links")."""
        self.command_faults.refuse.append((command, result))

    def fail_next_liftoff(self, count: int = 1) -> None:
        """The next ``count`` takeoffs: motors arm and spin, the vehicle does not climb."""
        self.command_faults.fail_liftoffs += count

    def gps_loss(self, on: bool = True) -> None:
        """Lose GPS: no fix, the estimate drifts; in the air the EKF failsafe lands."""
        self.sensor_faults.gps_lost = on

    def set_gps_noise(self, sigma_m: float) -> None:
        self.sensor_faults.gps_noise = sigma_m

    def set_signing_key(self, key: bytes | None) -> None:
        """Sign with this 32-byte key, None: off (docs/simulator.md, "Vehicle and links")."""
        if key is not None and (not isinstance(key, bytes) or len(key) != 32):
            raise ValueError("a MAVLink signing key is 32 bytes")
        self.signing.key = key
        for enc in (self._mav, self._vio_mav):
            enc.signing.secret_key = key
            enc.signing.sign_outgoing = key is not None
            enc.signing.link_id = 0
            enc.signing.timestamp = int((time.time() - 1420070400) * 1e5)

    @property
    def rejected_signature(self) -> int:
        """Packets dropped because they were unsigned or signed with another key."""
        return self.signing.rejected

    def set_velocity_error(self, east: float = 0.0, north: float = 0.0, up: float = 0.0) -> None:
        """Pin the velocity-estimate error, m/s ENU (docs/simulator.md, "Vehicle and links")."""
        err = tuple(float(v) for v in (east, north, up))
        if not all(math.isfinite(v) for v in err):
            raise ValueError(f"velocity error must be finite m/s, got {err!r}")
        self.ap.est_err.fixed_bias = (err[0], err[1], err[2])

    def release_velocity_error(self) -> None:
        """Let the velocity-estimate error walk again (the personality's model)."""
        self.ap.est_err.fixed_bias = None

    def set_ekf_drift(self, east: float = 0.0, north: float = 0.0, up: float = 0.0) -> None:
        """Estimate drift in m/s (the reported position walks away from the truth)."""
        self.sensor_faults.ekf_drift = (east, north, up)

    def rangefinder_spikes(
        self, probability: float = 0.1, amplitude: tuple[float, float] = (0.2, 0.3)
    ) -> None:
        """Add ±amplitude m spikes to that fraction of down-rangefinder samples."""
        self.sensor_faults.spike_probability = _fraction("probability", probability)
        self.sensor_faults.spike_amplitude = amplitude

    def set_wind(self, east: float = 0.0, north: float = 0.0, up: float = 0.0) -> None:
        self.ap.body.wind = (east, north, up)

    def set_terrain(self, fn: TerrainFn | None) -> None:
        """Terrain height (m, relative to the home ground) at local (east, north)."""
        self.opts.terrain = fn
        self.ap.body.terrain = fn if fn is not None else (lambda _x, _y: 0.0)

    def add_obstacle(self, obstacle: Obstacle) -> None:
        self.opts.obstacles.append(obstacle)

    def add_proximity_sensor(self, sensor: ProximitySensor) -> None:
        self.opts.proximity.append(sensor)

    def reboot(self, downtime: float = 1.0) -> None:
        """Reboot the autopilot: TCP clients are dropped, nothing is sent for ``downtime``
        seconds, then it boots again (parameters are kept, as in eeprom)."""
        now = self._now()
        self.reboots += 1
        self.offline_until = now + downtime
        self._reboot_done_pending = True
        if self._tcp is not None and self._owns_endpoints:
            # (behind a shared port the router stays up: only this vehicle goes quiet)
            self._tcp.accepting = False
            self._tcp.drop_clients()
