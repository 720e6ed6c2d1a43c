"""PymavlinkTransport: the direct MAVLink transport (UDP, TCP, serial), bound to one
autopilot. The I/O around the sans-I/O :mod:`.protocol` (its rules) and the :mod:`.decode`
telemetry; what it does on its own: docs/transports.md, section "PymavlinkTransport"."""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections import defaultdict
from collections.abc import AsyncIterator, Callable, Mapping, Sequence
from typing import Any

import anyio
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.clock import Clock, system_clock
from nectar_async.errors import (
    CapabilityNotSupportedError,
    CommandRejectedError,
    CommandTimeoutError,
    NotConnectedError,
    TransportClosedError,
)
from nectar_async.frames import enu_yaw_to_ned, yaw_to_heading
from nectar_async.transport import checks
from nectar_async.transport._shared import CommandActions, TransportBase
from nectar_async.transport.base import (
    Origin,
    Params,
    Payload,
    ProgressCallback,
    StreamRates,
    VehicleTransport,
)
from nectar_async.transport.mavids import (
    ARM_FORCE_MAGIC,
    IGNORE_VEL,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_REPOSITION,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_FRAME_BODY_NED,
    MAV_FRAME_BODY_OFFSET_NED,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_LOCAL_NED,
    TYPE_MASK_POSITION,
    TYPE_MASK_VELOCITY,
    CommandResult,
    message_interval,
    stream_messages,
)
from nectar_async.transport.mavlink.connection import (
    MavlinkConnection,
    MavlinkLinkStats,
    RawListener,
    signing_timestamp,
)
from nectar_async.transport.mavlink.decode import TelemetryDecoder
from nectar_async.transport.mavlink.modes import ModeCodec, codec_for_autopilot
from nectar_async.transport.mavlink.protocol import (
    AutopilotDiscovered,
    CapabilitiesReceived,
    LinkLost,
    LinkRestored,
    MavlinkEndpoint,
    Operation,
    RebootDetected,
)
from nectar_async.types import (
    Firmware,
    GeoPoint,
    GlobalTarget,
    LandedState,
    LocalPose,
    LocalTarget,
    SystemStatus,
    TargetFrame,
    Vec3,
    VehicleState,
    require_finite,
)

__all__ = [
    "DEFAULT_STREAM_RATES",
    "PymavlinkTransport",
    "discover_vehicles",
]

logger = logging.getLogger(__name__)

Message = Any

_SET_POSITION_TARGET_LOCAL_NED = mavlink.MAVLink_set_position_target_local_ned_message

DEFAULT_STREAM_RATES: Mapping[str, float] = {
    "ATTITUDE": 30.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 10.0,
    "GPS_RAW_INT": 5.0,
    "SYS_STATUS": 2.0,
    "EXTENDED_SYS_STATE": 5.0,
    "HOME_POSITION": 1.0,
    "DISTANCE_SENSOR": 10.0,
    "BATTERY_STATUS": 1.0,
    "VFR_HUD": 4.0,
}
"""Streams requested on connect (Hz). The 100 Hz PID loop benefits from a fast pose."""


_PUMP_AFTER = frozenset({0, 22, 77, 148})
"""Messages after which the protocol may have produced events or replies."""


def _message_id(name_or_id: str | int) -> int:
    if isinstance(name_or_id, int):
        return name_or_id
    msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name_or_id.upper()}", None)
    if msg_id is None:
        raise ValueError(f"unknown MAVLink message name {name_or_id!r}")
    return int(msg_id)


async def _preload_geoid_off_loop() -> None:
    """:func:`~nectar_async.transport.mavlink.decode.preload_geoid` in a worker thread."""
    from nectar_async.transport.mavlink import decode

    if decode._GEOID is not None:
        return
    try:
        await anyio.to_thread.run_sync(decode.preload_geoid)
    except Exception as exc:  # no geoid data: the first GPS message says so, as before
        logger.debug("geoid preload failed: %s", exc)


class PymavlinkTransport(
    TransportBase, CommandActions, VehicleTransport, Params, Payload, StreamRates, Origin
):
    """The direct MAVLink transport (see the module docstring)."""

    def __init__(
        self,
        url: str | None = None,
        *,
        system_id: int | None = None,
        source_system: int = 255,
        source_component: int = 190,
        mode_codec: ModeCodec | None = None,
        command_timeout: float = 0.5,
        command_retries: int = 5,
        signing_key: bytes | None = None,
        require_signing: bool = False,
        stream_rates: Mapping[str | int, float | None] | None = None,
        connection: MavlinkConnection | None = None,
        param_timeout: float = 0.5,
        param_retries: int = 5,
        link_timeout: float = 3.0,
        link_grace: float = 10.0,
        arm_confirm_timeout: float = 2.5,
        stream_buffer: int = 1024,
        clock: Clock = system_clock,
    ) -> None:
        if connection is None:
            if url is None:
                raise ValueError("give a connection string (url) or a shared connection")
            connection = MavlinkConnection(
                url,
                source_system=source_system,
                source_component=source_component,
                signing_key=signing_key,
                require_signing=require_signing,
            )
            self._owns_connection = True
        else:
            self._owns_connection = False
            source_system = connection.source_system
            source_component = connection.source_component
        if command_retries < 1:
            raise ValueError("command_retries (total sends per command) must be >= 1")
        self._conn = connection
        super().__init__(url if url is not None else connection.url, clock,
                         link_timeout=link_timeout, arm_confirm_timeout=arm_confirm_timeout,
                         stream_buffer=stream_buffer, codec=mode_codec,
                         firmware=mode_codec.firmware if mode_codec else None)  # fmt: skip
        self._proto = MavlinkEndpoint(
            system_id=system_id,
            source_system=source_system,
            source_component=source_component,
            command_timeout=command_timeout,
            command_attempts=command_retries,
            param_timeout=param_timeout,
            param_attempts=param_retries,
            link_timeout=link_timeout,
            link_grace=link_grace,
        )
        rates = {_message_id(name): rate for name, rate in DEFAULT_STREAM_RATES.items()}
        for key, rate in (stream_rates or {}).items():
            mid = _message_id(key)
            if rate is None:
                rates.pop(mid, None)
            else:
                rates[mid] = require_finite(f"stream_rates[{key!r}]", rate)
        self._stream_rates = rates
        self._fixed_codec = mode_codec
        self._decoder = TelemetryDecoder(
            self.telemetry,
            on_boot_time=self._proto.observe_boot_time,
            sinks=self._sinks,  # type: ignore[arg-type]
        )
        self._decoder.codec = mode_codec
        self._handlers = self._build_handlers()
        self._wake = anyio.Event()
        self._bound_route: int | None = None
        self._bound_component: int | None = None
        self._cmd_locks: defaultdict[int, anyio.Lock] = defaultdict(anyio.Lock)
        self._param_locks: defaultdict[str, anyio.Lock] = defaultdict(anyio.Lock)
        self._list_lock = anyio.Lock()
        self.reboot_count = 0  # boot time going backwards, heartbeat back in BOOT
        self.rejected_messages = 0  # a field held an impossible value (logged once)
        self._t0 = self._clock.monotonic()

    # ------------------------------------------------------------ plumbing

    def _build_handlers(self) -> dict[int, Any]:
        """The decoder's handlers, with the protocol's before them for the same message."""
        handlers: dict[int, Any] = dict(self._decoder.handlers)
        for mid, ph in self._proto.handlers.items():
            dh = handlers.get(mid)
            if dh is None:
                handlers[mid] = ph
            else:

                def both(m: Message, now: float, _p: Any = ph, _d: Any = dh) -> None:
                    _p(m, now)
                    _d(m, now)

                handlers[mid] = both
        return handlers

    def _on_message(self, m: Message, now: float) -> None:
        hdr = m._header
        mid = hdr.msgId
        handler = self._handlers.get(mid)
        if handler is not None:
            try:
                handler(m, now)
            except Exception as exc:
                # impossible field values (a latitude of 91°, ...) from a faulty peer:
                # drop the message, keep the receive path alive
                self.rejected_messages += 1
                log = logger.warning if self.rejected_messages == 1 else logger.debug
                log("dropped %s from system %d: %s", m.get_type(), hdr.srcSystem, exc)
                return
            if mid in _PUMP_AFTER:
                self._pump(now)
        if hdr.srcComponent == self._bound_component and self._proto.note_traffic(now):
            self._pump(now)  # the link came back: LinkRestored

    def _on_wildcard(self, m: Message, now: float) -> None:
        if self._bound_by(m, now) is not None:
            self._conn.remove_wildcard(self._on_wildcard)
            self._bind(m, now)

    def _bound_by(self, m: Message, now: float) -> int | None:
        """The system id when ``m`` is the heartbeat that bound the protocol, else None."""
        if m._header.msgId != 0:
            return None
        self._proto.receive(m, now)
        return self._proto.system_id if self._proto.component_id is not None else None

    def _bind(self, m: Message, now: float) -> None:
        """The first autopilot heartbeat bound the protocol: route its system to us."""
        sysid = self._proto.system_id
        assert sysid is not None
        try:
            self._conn.route(sysid, self._on_message)
        except ValueError:
            logger.error("system %d already has a transport on %s", sysid, self._conn.endpoint)
            return
        self._bound_route = sysid
        self._bound_component = self._proto.component_id
        self._pump(now)
        self._decoder.heartbeat(m, now)

    def _pump(self, now: float | None = None) -> None:
        """Process protocol events and flush its outbox."""
        proto = self._proto
        for ev in proto.events():
            self._on_event(ev, self._clock.monotonic() if now is None else now)
        sysid = proto.system_id
        for msg in proto.messages_to_send():
            try:
                self._conn.send_nowait(msg, sysid)
            except TransportClosedError:
                return

    def _on_event(self, ev: object, now: float) -> None:
        if isinstance(ev, AutopilotDiscovered):
            self._decoder.system_id = ev.system_id
            self._decoder.component_id = ev.component_id
            if self._fixed_codec is None:
                self._codec = codec_for_autopilot(ev.autopilot)
                self._decoder.codec = self._codec
            known = codec_for_autopilot(ev.autopilot) or self._codec  # ArduPilot, PX4, or given
            fw = known.firmware if known is not None else None
            self._firmware = fw
            self._decoder.firmware = fw
        elif isinstance(ev, (LinkRestored, RebootDetected)):
            if isinstance(ev, RebootDetected):
                self.reboot_count += 1
            self._schedule_stream_requests()
        elif isinstance(ev, LinkLost):
            self._decoder.disconnected(now)
        elif isinstance(ev, CapabilitiesReceived):
            logger.info(
                "autopilot %s: capabilities %#x, parameter encoding %s",
                self._proto.system_id,
                ev.capabilities,
                self._proto.param_encoding.value,
            )

    async def _request_streams(self) -> None:
        # A lost or closed link ends this round quietly: LinkRestored schedules a new one.
        try:
            await self._request_version_and_streams()
        except TransportClosedError:
            return
        except NotConnectedError as exc:
            logger.info("stream requests interrupted (%s); retried when the link returns", exc)
            return
        with contextlib.suppress(CommandRejectedError, CommandTimeoutError, NotConnectedError):
            await self.request_message(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        self._streams_requested.set()

    async def _request_version_and_streams(self) -> None:
        try:
            await self.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        except (CommandRejectedError, CommandTimeoutError) as exc:
            logger.warning("AUTOPILOT_VERSION request failed: %s", exc)
        pending = list(self._stream_rates.items())
        for round_ in range(self.STREAM_REQUEST_ROUNDS):
            unanswered: list[tuple[int, float]] = []
            for msg_id, rate in pending:
                try:
                    await self.set_message_interval(msg_id, rate)
                except CommandTimeoutError as exc:
                    unanswered.append((msg_id, rate))  # a lossy link: ask again next round
                    if round_ == self.STREAM_REQUEST_ROUNDS - 1:
                        logger.warning(
                            "stream request for message %d at %g Hz failed: %s", msg_id, rate, exc
                        )
                except CommandRejectedError as exc:
                    logger.warning(
                        "stream request for message %d at %g Hz refused: %s", msg_id, rate, exc
                    )
            if not unanswered:
                break
            pending = unanswered
            await self._clock.sleep(1.0)

    async def _timer_loop(self) -> None:
        proto = self._proto
        while True:
            now = self._clock.monotonic()
            proto.handle_timeout(now)
            self._pump(now)
            delay = min(max(proto.next_deadline() - self._clock.monotonic(), 0.0), 0.5)
            wake = self._wake
            with self._clock.move_on_after(delay):
                await wake.wait()
            if wake.is_set():
                self._wake = anyio.Event()

    def _kick(self) -> None:
        self._pump()
        self._wake.set()

    async def _await[T](self, op: Operation[T], cancel: Callable[[], None] | None = None) -> T:
        done = anyio.Event()
        op.add_done_callback(lambda _op: done.set())
        self._kick()
        try:
            await done.wait()
        except BaseException:
            if not op.done and cancel is not None:
                cancel()
            raise
        return op.result()

    def _require_bound(self) -> int:
        self._require_running()
        sysid = self._proto.system_id
        if sysid is None or self._proto.component_id is None:
            raise NotConnectedError(
                f"no autopilot heartbeat on {self._url} yet; await wait_connected() first"
            )
        return sysid

    def _time_boot_ms(self) -> int:
        return int((self._clock.monotonic() - self._t0) * 1000) & 0xFFFFFFFF

    # ------------------------------------------------------------ lifecycle

    async def start(self) -> None:
        if self._check_startable():
            return
        await _preload_geoid_off_loop()
        if self._owns_connection:
            await self._conn.open()
        elif not self._conn.is_running:
            raise TransportClosedError("the shared MAVLink connection is not open")
        await self._start_tasks((self._timer_loop, "the timer loop"))
        self._t0 = self._clock.monotonic()
        try:
            sysid = self._proto.system_id
            if sysid is not None:
                self._conn.route(sysid, self._on_wildcard_until_bound)
                self._bound_route = sysid
                # a heartbeat already heard on a shared connection binds us at once
                if sysid in self._conn.autopilots:
                    self._on_wildcard_until_bound(
                        self._conn.autopilots[sysid], self._clock.monotonic()
                    )
            else:
                self._conn.add_wildcard(self._on_wildcard)
        except BaseException:
            await self.stop()
            raise

    def _on_wildcard_until_bound(self, m: Message, now: float) -> None:
        if self._proto.component_id is not None:
            self._on_message(m, now)
        elif (sysid := self._bound_by(m, now)) is not None:
            self._conn.unroute(sysid, self._on_wildcard_until_bound)
            self._bind(m, now)

    async def stop(self) -> None:
        if not self._running:
            self._closed = True
            return
        self._running = False
        self._closed = True
        self._proto.close(TransportClosedError(f"transport {self._url} was closed"))
        self._conn.remove_wildcard(self._on_wildcard)
        if self._bound_route is not None:
            self._conn.unroute(self._bound_route, self._on_message)
            self._conn.unroute(self._bound_route, self._on_wildcard_until_bound)
        try:  # inside a cancelled scope the task group's exit raises the cancellation
            await self._stop_tasks()
        finally:
            if self._owns_connection:
                await self._conn.aclose()
        self._close_telemetry()

    # ------------------------------------------------------------ properties

    @property
    def connection(self) -> MavlinkConnection:
        """The shared MAVLink connection (link, codec, stats)."""
        return self._conn

    @property
    def protocol(self) -> MavlinkEndpoint:
        """The sans-I/O protocol state (parameters cache, capabilities, ...)."""
        return self._proto

    @property
    def is_connected(self) -> bool:
        return self._running and self._proto._peer.connected  # (read by every PID tick)

    @property
    def reboots(self) -> int:
        return self.reboot_count

    def silence(self) -> float:
        """Seconds since the autopilot last sent anything (any message; inf: never)."""
        return self._proto.silence(self._clock.monotonic())

    @property
    def system_id(self) -> int | None:
        return self._proto.system_id

    @property
    def component_id(self) -> int | None:
        return self._proto.component_id

    @property
    def autopilot_capabilities(self) -> int | None:
        """AUTOPILOT_VERSION.capabilities (MAV_PROTOCOL_CAPABILITY bits) once received."""
        return self._proto.capabilities

    def link_stats(self) -> MavlinkLinkStats:
        return self._conn.stats()

    def add_raw_listener(self, callback: RawListener) -> None:
        """``callback(packet, unix_time, incoming)`` for every raw packet on the link."""
        self._conn.add_raw_listener(callback)

    def remove_raw_listener(self, callback: RawListener) -> None:
        self._conn.remove_raw_listener(callback)

    # ------------------------------------------------------------ commands

    async def send_command(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        use_int: bool = False,
        timeout: float | None = None,
        progress: ProgressCallback | None = None,
        frame: int = 0,
    ) -> CommandResult:
        """Send any MAV_CMD, wait for its final ACK (``use_int``: params 5/6 as int32 x/y)."""
        self._require_bound()
        async with self._cmd_locks[command]:
            op = self._proto.start_command(
                command,
                params,
                now=self._clock.monotonic(),
                use_int=use_int,
                frame=frame,
                timeout=timeout,
                progress=progress,
            )
            return await self._await(op, lambda: self._proto.cancel_command(command))

    STREAM_REQUEST_ROUNDS: int = 3
    """Rounds of SET_MESSAGE_INTERVAL requests; a request that got no ACK is asked again."""
    EFFECT_WAIT: float = 1.5
    """How long to look for an unacknowledged command's effect (docs/transports.md)."""

    async def _command(self, command: int, params: Sequence[float], what: str) -> None:
        """RTL, speed, actuators and the gripper (:class:`CommandActions`): :meth:`send_command`."""
        await self.send_command(command, params)

    async def _command_or_effect(
        self,
        command: int,
        params: tuple[float, ...],
        shows: Callable[[VehicleState], bool],
        what: str,
        wait: float | None = None,
    ) -> None:
        """Send a command; done too when every ACK was lost but the state ``shows`` it."""
        state = self.telemetry.state

        def effect() -> bool:
            v = state.value
            return v is not None and shows(v)

        try:
            await self.send_command(command, params)
        except (CommandTimeoutError, CommandRejectedError) as exc:
            if isinstance(exc, CommandRejectedError) and exc.attempts < 2:
                raise  # a plain refusal of the first send
            # every ACK lost, or a retry refused because the first send already worked
            # (ArduPilot answers a second NAV_TAKEOFF with FAILED once it is climbing)
            with self._clock.move_on_after(self.EFFECT_WAIT if wait is None else wait):
                await state.wait_for(lambda _v: effect(), None)
            if not effect():
                raise
            logger.info("%s: %s, but the telemetry shows it done", what,
                        "no ACK arrived" if isinstance(exc, CommandTimeoutError)
                        else "a retry was refused")  # fmt: skip

    async def _send_arm(self, arm: bool, force: bool, seq: int) -> str:
        what = "arm" if arm else "disarm"
        params = (1.0 if arm else 0.0, ARM_FORCE_MAGIC if force else 0.0)
        shows = self._arm_shown(arm, seq)
        await self._command_or_effect(MAV_CMD_COMPONENT_ARM_DISARM, params, shows, what)
        return what

    def _mode_codec(self, mode: str) -> ModeCodec:
        if self._codec is None:
            raise CapabilityNotSupportedError(
                f"set_mode({mode!r}): no mode codec for this autopilot; pass mode_codec="
            )
        return self._codec

    async def _send_mode(self, name: str, timeout: float) -> None:
        assert self._codec is not None
        params = self._codec.set_mode_params(name)
        await self._command_or_effect(
            MAV_CMD_DO_SET_MODE, params, lambda s: s.mode == name and s.connected, f"mode {name}"
        )

    async def command_takeoff(self, altitude: float) -> None:
        alt = checks.takeoff_altitude(altitude)
        self._require_bound()
        if self._firmware is Firmware.PX4:
            # PX4 reads param7 as AMSL; the portable way is MIS_TAKEOFF_ALT + NaN.
            await self.set_param("MIS_TAKEOFF_ALT", alt)
            nan = math.nan
            await self.send_command(MAV_CMD_NAV_TAKEOFF, (nan, 0.0, 0.0, nan, nan, nan, nan))
        else:
            await self._command_or_effect(
                MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt),
                lambda _s: self._taking_off(), "takeoff", self.TAKEOFF_EFFECT_WAIT,
            )  # fmt: skip

    TAKEOFF_EFFECT_WAIT: float = 6.0
    """A takeoff shows only once the motors have spooled up (ArduPilot: 3.3 s measured)."""

    def _taking_off(self) -> bool:
        ls = self.telemetry.landed_state.value
        st = self.telemetry.state.value
        if st is None or not st.armed:
            return False
        if ls in (LandedState.TAKEOFF, LandedState.IN_AIR):
            return True
        # without EXTENDED_SYS_STATE: ArduPilot reports ACTIVE only once it has lifted off
        return ls is None and st.system_status is SystemStatus.ACTIVE

    async def command_land(self) -> None:
        self._require_bound()
        unset = math.nan if self._firmware is Firmware.PX4 else 0.0
        await self.send_command(MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, unset, unset, unset, unset))

    async def set_stream_rate(self, topic: str, rate_hz: float) -> None:
        ids = stream_messages(topic)
        rate = require_finite("rate_hz", rate_hz)
        for msg_id in ids:
            await self.set_message_interval(msg_id, rate)

    async def set_message_interval(self, message_id: int, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for one MAVLink message (MAVLink-only extra)."""
        if not isinstance(message_id, int) or message_id < 0:
            raise ValueError(f"message_id must be a MAVLink message id, got {message_id!r}")
        rate = require_finite("rate_hz", rate_hz)
        interval = message_interval(rate)
        await self.send_command(MAV_CMD_SET_MESSAGE_INTERVAL, (float(message_id), interval))

    async def request_message(self, message_id: int, *params: float) -> None:
        """MAV_CMD_REQUEST_MESSAGE: ask for one message now."""
        await self.send_command(MAV_CMD_REQUEST_MESSAGE, (float(message_id), *params))

    async def reposition(self, target: GlobalTarget, *, speed: float | None = None) -> None:
        """MAV_CMD_DO_REPOSITION (COMMAND_INT, AMSL) with the change-mode flag set."""
        v = checks.reposition(target, speed)
        heading = math.nan if target.yaw is None else yaw_to_heading(target.yaw)
        lat_e7, lon_e7 = round(target.latitude * 1e7), round(target.longitude * 1e7)
        params = (v, 1.0, 0.0, heading, lat_e7, lon_e7, target.altitude_amsl)
        await self.send_command(MAV_CMD_DO_REPOSITION, params, use_int=True, frame=0)

    async def setup_signing(self, key: bytes | None) -> None:
        """SETUP_SIGNING (docs/transports.md, section "Putting the key on the autopilot")."""
        sysid = self._require_bound()
        if key is not None and (not isinstance(key, bytes) or len(key) != 32):
            raise ValueError("a MAVLink signing key is 32 bytes (signing_key_from_passphrase)")
        raw, stamp = (key, signing_timestamp()) if key is not None else (bytes(32), 0)
        comp = self._proto.component_id or 0
        msg = mavlink.MAVLink_setup_signing_message(sysid, comp, list(raw), stamp)
        self._conn.send_nowait(msg, sysid)

    async def set_origin(self, latitude: float, longitude: float, altitude_amsl: float) -> None:
        """SET_GPS_GLOBAL_ORIGIN, retried until the GPS_GLOBAL_ORIGIN echo shows it."""
        lat, lon, alt = checks.position(latitude, longitude, altitude_amsl)
        sysid = self._require_bound()
        lat_e7, lon_e7 = round(lat * 1e7), round(lon * 1e7)

        def matches(p: GeoPoint) -> bool:
            return (
                abs(p.latitude * 1e7 - lat_e7) <= 1.5
                and abs(p.longitude * 1e7 - lon_e7) <= 1.5
                and p.amsl is not None
                and abs(p.amsl - alt) < 0.01
            )

        async def send() -> None:
            self._conn.send_nowait(
                mavlink.MAVLink_set_gps_global_origin_message(
                    sysid, lat_e7, lon_e7, round(alt * 1000), int(time.time() * 1e6)
                ),
                sysid,
            )
            with contextlib.suppress(CommandRejectedError, CommandTimeoutError):
                await self.request_message(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)

        per_try = max(1.0, self._proto.command_timeout * 2)
        await self._confirm_origin(send, matches, "SET_GPS_GLOBAL_ORIGIN",
                                   self._proto.command_attempts, per_try)  # fmt: skip

    # ------------------------------------------------------------ parameters

    def _per_attempt(self, total: float | None) -> float | None:
        """Split a caller's total parameter timeout over the protocol's attempts."""
        if total is None:
            return None
        require_finite("timeout", total)
        if total <= 0:
            raise ValueError(f"timeout must be positive, got {total}")
        return total / max(1, self._proto.param_attempts)

    async def get_param(self, name: str, *, timeout: float | None = None) -> float:
        """``timeout`` bounds the whole read, retries included."""
        self._require_bound()
        op = self._proto.start_param_read(
            name, now=self._clock.monotonic(), timeout=self._per_attempt(timeout)
        )
        entry = await self._await(op)
        return float(entry.value)

    async def set_param(self, name: str, value: float, *, timeout: float | None = None) -> float:
        """Set a parameter (type from the cache, else read first); returns the echoed value."""
        require_finite(f"parameter {name}", value)
        self._require_bound()
        async with self._param_locks[name]:
            entry = self._proto.params.get(name)
            if entry is None:
                await self.get_param(name, timeout=timeout)
                entry = self._proto.params[name]
            op = self._proto.start_param_set(
                name,
                value,
                entry.param_type,
                now=self._clock.monotonic(),
                timeout=self._per_attempt(timeout),
            )
            echoed = await self._await(op)
            return float(echoed.value)

    async def get_all_params(
        self, *, timeout: float | None = None, progress: ProgressCallback | None = None
    ) -> dict[str, float]:
        self._require_bound()
        async with self._list_lock:
            op = self._proto.start_param_list(
                now=self._clock.monotonic(),
                timeout=60.0 if timeout is None else timeout,
                progress=progress,
            )
            return await self._await(op)

    # ------------------------------------------------------------ setpoints

    def _target_ids(self) -> tuple[int, int]:
        peer = self._proto._peer  # (a setpoint per vehicle per 10 ms asks for these)
        sysid, comp = peer.system_id, peer.component_id
        if not self._running or sysid is None or comp is None:
            self._require_bound()  # raises the reason
        assert sysid is not None and comp is not None
        return sysid, comp

    async def _send_velocity(
        self, velocity: Vec3, frame: TargetFrame, yaw_rate: float | None, yaw: float | None
    ) -> None:
        write = self.velocity_writer(frame, yaw=yaw, rate=yaw_rate is not None)
        # an ignored rate: -0.0, so that the wire's -yaw_rate is 0.0
        write(velocity.x, velocity.y, velocity.z, -0.0 if yaw_rate is None else yaw_rate)

    def velocity_writer(
        self, frame: TargetFrame, *, yaw: float | None = None, rate: bool = True
    ) -> Callable[[float, float, float, float], None]:
        """The fused setpoint path of a PID move, resolved once per move: ``write(vx, vy,
        vz, yaw_rate)`` sends what ``send_velocity_target(Vec3(vx, vy, vz), frame,
        yaw_rate=yaw_rate, yaw=yaw)`` sends (``rate`` False: ``yaw_rate=None``), with the
        frame's conversion and type mask fixed."""
        if frame not in (TargetFrame.BODY, TargetFrame.LOCAL):
            raise ValueError("velocity targets take TargetFrame.BODY or TargetFrame.LOCAL")
        body = frame is TargetFrame.BODY  # FLU -> FRD, a yaw heading-relative cw; ENU -> NED
        mav_frame = MAV_FRAME_BODY_NED if body else MAV_FRAME_LOCAL_NED
        mask = TYPE_MASK_VELOCITY | (IGNORE_YAW if yaw is None else 0)
        mask |= 0 if rate else IGNORE_YAW_RATE
        yaw_ned = 0.0 if yaw is None else (-yaw if body else enu_yaw_to_ned(yaw))
        send = self._conn.fields_writer(_SET_POSITION_TARGET_LOCAL_NED)
        peer, monotonic, finite = self._proto._peer, self._clock.monotonic, math.isfinite

        def write(vx: float, vy: float, vz: float, yaw_rate: float) -> None:
            if not finite(vx + vy + vz + yaw_rate):  # a NaN or infinity (or an overflow)
                checks.velocity_target(Vec3(vx, vy, vz), frame, None, yaw_rate)
            n, e, d = (vx, -vy, -vz) if body else (vy, vx, -vz)
            sysid, comp = peer.system_id, peer.component_id
            if not self._running or sysid is None or comp is None:
                sysid, comp = self._target_ids()  # raises the reason
            boot_ms = int((monotonic() - self._t0) * 1000) & 0xFFFFFFFF  # _time_boot_ms()
            send((boot_ms, sysid, comp, mav_frame, mask, 0.0, 0.0, 0.0, n, e, d,
                  0.0, 0.0, 0.0, yaw_ned, -yaw_rate), sysid)  # fmt: skip

        return write

    def _send_target(
        self,
        cls: Any,
        frame: int,
        mask: int,
        position: tuple[float, float, float],
        velocity: tuple[float, float, float],
        yaw: float,
        yaw_rate: float,
    ) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT (the same field layout)."""
        sysid, comp = self._target_ids()
        fields = (self._time_boot_ms(), sysid, comp, frame, mask, *position, *velocity,
                  0.0, 0.0, 0.0, yaw, yaw_rate)  # fmt: skip
        self._conn.send_fields(cls, fields, sysid)

    async def send_local_target(self, target: LocalTarget) -> None:
        self.send_local_target_nowait(target)

    def send_local_target_nowait(self, target: LocalTarget) -> None:
        """:meth:`send_local_target`, written without waiting."""
        checks.local_target(target)
        mask = TYPE_MASK_POSITION
        if target.frame is TargetFrame.BODY:
            mav_frame = MAV_FRAME_BODY_OFFSET_NED
            x, y, z = target.x, -target.y, -target.z
            yaw_ned = -target.yaw if target.yaw is not None else 0.0
        else:
            mav_frame = MAV_FRAME_LOCAL_NED
            x, y, z = target.y, target.x, -target.z
            yaw_ned = enu_yaw_to_ned(target.yaw) if target.yaw is not None else 0.0
        if target.yaw is None:
            mask |= IGNORE_YAW
        vn = ve = vd = 0.0
        ff = target.velocity
        if ff is not None:  # a moving target: position and its velocity (feed-forward)
            mask &= ~IGNORE_VEL
            vn, ve, vd = ff.y, ff.x, -ff.z
        self._send_target(_SET_POSITION_TARGET_LOCAL_NED, mav_frame, mask, (x, y, z),
                          (vn, ve, vd), yaw_ned, 0.0)  # fmt: skip

    async def send_global_target(self, target: GlobalTarget) -> None:
        checks.global_target(target)
        mask = TYPE_MASK_POSITION | (IGNORE_YAW if target.yaw is None else 0)
        yaw_ned = enu_yaw_to_ned(target.yaw) if target.yaw is not None else 0.0
        position = (round(target.latitude * 1e7), round(target.longitude * 1e7),
                    target.altitude_amsl)  # fmt: skip
        cls = mavlink.MAVLink_set_position_target_global_int_message
        self._send_target(cls, MAV_FRAME_GLOBAL_INT, mask, position, (0.0, 0.0, 0.0), yaw_ned, 0.0)

    async def send_vision_pose(self, pose: LocalPose) -> None:
        checks.vision_pose(pose)
        sysid = self._require_bound()
        p = pose.position
        usec = int((self._clock.monotonic() - self._t0) * 1e6)
        self._conn.send_fields(
            mavlink.MAVLink_vision_position_estimate_message,
            (usec, p.y, p.x, -p.z, pose.roll, -pose.pitch, enu_yaw_to_ned(pose.yaw)),
            sysid,
        )
        now = self._clock.monotonic()
        self._decoder.publish(self.telemetry.vision_pose, checks.stamped(pose, now))

    def __repr__(self) -> str:
        return (
            f"PymavlinkTransport({self._url!r}, system_id={self._proto.system_id}, "
            f"firmware={self._firmware.value if self._firmware else None})"
        )


@contextlib.asynccontextmanager
async def discover_vehicles(
    url: str,
    *,
    count: int,
    timeout: float = 10.0,
    **transport_options: Any,
) -> AsyncIterator[list[PymavlinkTransport]]:
    """One running transport per autopilot on one link (docs/transports.md, "One link...")."""
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    conn_kwargs = {
        k: transport_options.pop(k)
        for k in ("source_system", "source_component", "signing_key", "require_signing")
        if k in transport_options
    }
    async with MavlinkConnection(url, **conn_kwargs) as conn:
        try:
            ids = await conn.wait_autopilots(count, timeout)
        except TimeoutError as exc:
            raise NotConnectedError(str(exc)) from None
        async with contextlib.AsyncExitStack() as stack:
            transports = []
            for sysid in ids:
                t = PymavlinkTransport(
                    connection=conn, system_id=sysid, url=url, **transport_options
                )
                await stack.enter_async_context(t)
                transports.append(t)
            for t in transports:
                await t.wait_connected(timeout)
            yield transports
