"""MavsdkTransport: the contract on MAVSDK 4.x's plugins (docs/transports.md, "MavsdkTransport")."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import math
import re
import threading
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any, TypeVar

import anyio
import anyio.to_thread

from nectar_async.clock import Clock, system_clock
from nectar_async.errors import (
    CapabilityNotSupportedError,
    CommandRejectedError,
    CommandTimeoutError,
    NotConnectedError,
    ParameterError,
)
from nectar_async.interfaces.threads import BlockingCalls, LoopInbox
from nectar_async.transport import checks
from nectar_async.transport._shared import TOPIC_RATES, TransportBase
from nectar_async.transport.base import (
    STREAM_TOPICS,
    Feature,
    LinkStats,
    Origin,
    Params,
    Payload,
    ProgressCallback,
    SpeedKind,
    StreamRates,
    TransportCapabilities,
    VehicleTransport,
    checked_stream_rates,
)
from nectar_async.transport.common import StatusTextLog, enum_or, finite_or_none, located
from nectar_async.transport.mavids import MAV_CMD_DO_SET_MODE
from nectar_async.transport.mavlink.decode import geoid_height
from nectar_async.transport.mavlink.modes import codec_for_firmware
from nectar_async.transport.mavsdk import convert
from nectar_async.types import (
    BatteryState,
    DistanceReading,
    Firmware,
    GeoPoint,
    GlobalTarget,
    GpsFix,
    GpsInfo,
    HomePosition,
    LandedState,
    LocalPose,
    LocalTarget,
    SensorOrientation,
    StatusText,
    SystemStatus,
    TargetFrame,
    Vec3,
    VehicleState,
    require_finite,
)

try:  # the native binding is an optional dependency (extra "mavsdk")
    import mavsdk as _mavsdk
    from mavsdk import logging as _mavsdk_logging
    from mavsdk.plugins import action, gripper, mavlink_direct, mocap, offboard, param, telemetry

    _IMPORT_ERROR: ImportError | None = None
except ImportError as _exc:  # pragma: no cover - exercised only without the extra
    _IMPORT_ERROR = _exc

__all__ = ["DEFAULT_STREAM_RATES", "MavsdkTransport", "parse_mavsdk_url"]

logger = logging.getLogger(__name__)
native_logger = logging.getLogger("nectar_async.transport.mavsdk.native")
"""MAVSDK's own log lines (its C++ core), forwarded instead of printed to stdout."""

T = TypeVar("T")

DEFAULT_STREAM_RATES = TOPIC_RATES
"""Topic rates (Hz) asked for on connect, as the MAVLink transport does."""

# ---------------------------------------------------------------------------- URLs

_NET_SCHEMES = frozenset({"udp", "udpin", "udpout", "tcp", "tcpin", "tcpout"})
_SERIAL_SCHEMES = frozenset({"serial", "serial_flowcontrol"})
_NET_RE = re.compile(r"^(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.\-]*):(?P<port>\d{1,5})$")
_SERIAL_RE = re.compile(r"^(?P<dev>/[^:]+|[A-Za-z]+\d*)(?::(?P<baud>\d+))?$")
_URL_HELP = (
    "a MAVSDK connection URL looks like mavsdk:udpin://0.0.0.0:14540, "
    "mavsdk:udpout://127.0.0.1:14580, mavsdk:tcpout://127.0.0.1:5760, "
    "mavsdk:tcpin://0.0.0.0:5760 or mavsdk:serial:///dev/ttyACM0:57600 "
    "(the 'mavsdk:' prefix is optional)"
)


def parse_mavsdk_url(url: str) -> str:
    """The MAVSDK URL in ``mavsdk:<url>`` or a bare one; ``ValueError`` for one MAVSDK refuses."""
    if not isinstance(url, str):
        raise ValueError(f"connection URL must be a string, got {type(url).__name__}; {_URL_HELP}")
    text = url.strip()
    if text.startswith("mavsdk:") and not text.startswith("mavsdk://"):
        text = text[len("mavsdk:") :]
    scheme, sep, rest = text.partition("://")
    if not sep:
        raise ValueError(f"{url!r} is not a MAVSDK URL (no '<scheme>://'); {_URL_HELP}")
    scheme = scheme.lower()
    if scheme in _NET_SCHEMES:
        m = _NET_RE.match(rest)
        if m is None:
            raise ValueError(f"{url!r}: expected {scheme}://<host>:<port>; {_URL_HELP}")
        port = int(m.group("port"))
        if not 1 <= port <= 65535:
            raise ValueError(f"{url!r}: port {port} is outside 1..65535")
        if scheme in ("udpout", "tcpout", "tcp") and not m.group("host"):
            raise ValueError(f"{url!r}: {scheme} needs the remote host; {_URL_HELP}")
        return f"{scheme}://{rest}"
    if scheme in _SERIAL_SCHEMES:
        m = _SERIAL_RE.match(rest)
        if m is None:
            raise ValueError(f"{url!r}: expected {scheme}://<device>[:<baud>]; {_URL_HELP}")
        baud = m.group("baud")
        if baud is not None and int(baud) <= 0:
            raise ValueError(f"{url!r}: baud rate must be positive")
        return f"{scheme}://{rest}"
    raise ValueError(f"{url!r}: unknown MAVSDK scheme {scheme!r}; {_URL_HELP}")


# ---------------------------------------------------------------------------- helpers

MAV_AUTOPILOT_INVALID = 8
_AUTOPILOT_FIRMWARE = {3: Firmware.ARDUPILOT, 12: Firmware.PX4}
_GPS_FALLBACK_AFTER = 2.0
_NATIVE_LEVEL = {0: logging.DEBUG, 1: logging.INFO, 2: logging.WARNING, 3: logging.ERROR}

# MAVSDK result names -> the MAV_RESULT a refusal is reported as
_REJECTED_AS = {
    "BUSY": 1,
    "COMMAND_DENIED": 2,
    "COMMAND_DENIED_LANDED_STATE_UNKNOWN": 2,
    "COMMAND_DENIED_NOT_LANDED": 2,
    "UNSUPPORTED": 3,
    "NO_VTOL_TRANSITION_SUPPORT": 3,
    "FAILED": 4,
    "NO_SETPOINT_SET": 4,
}
# convert.velocity_setpoint's kind: (Offboard method, its setpoint type)
_VELOCITY_SETPOINTS = {
    "ned": ("set_velocity_ned", "VelocityNedYaw"),
    "body": ("set_velocity_body", "VelocityBodyYawspeed"),
}
_ARGUMENT_ERRORS = frozenset({"PARAMETER_ERROR", "INVALID_ARGUMENT", "INVALID_REQUEST_DATA"})
_LINK_ERRORS = frozenset({"NO_SYSTEM", "CONNECTION_ERROR"})

_FEATURES_ALL = frozenset(Feature)
_ACTUATOR_NOTE_ARDUPILOT = (
    "MAVSDK's Action.set_actuator sends MAV_CMD_DO_SET_SERVO on ArduPilot (a servo channel "
    "and a raw PWM value), not MAV_CMD_DO_SET_ACTUATOR's -1..1 outputs"
)
_ACTUATOR_NOTE_UNKNOWN = (
    "not known before the autopilot is identified (MAVSDK carries it on PX4 only: on "
    "ArduPilot its Action.set_actuator sends DO_SET_SERVO with a raw PWM value)"
)

_install_lock = threading.Lock()
_native_log_installed = False


def _forward_native_log(level: Any, message: str, file: str | None, line: int) -> bool:
    native_logger.log(_NATIVE_LEVEL.get(int(level), logging.INFO), "%s", message)
    return True  # handled: MAVSDK does not print it


def _install_native_log() -> None:
    """Forward MAVSDK's log to :data:`native_logger` (process-wide, once)."""
    global _native_log_installed
    with _install_lock:
        if _native_log_installed:
            return
        _mavsdk_logging.log_subscribe(_forward_native_log)
        _native_log_installed = True


Handler = Callable[[Any, float], None]


class MavsdkTransport(TransportBase, VehicleTransport, Params, Payload, StreamRates, Origin):
    """The MAVSDK transport (its options: docs/transports.md, section "MavsdkTransport")."""

    def __init__(
        self,
        url: str,
        *,
        clock: Clock = system_clock,
        system_id: int | None = None,
        firmware: Firmware | str | None = None,
        source_system: int | None = None,
        source_component: int | None = None,
        stream_rates: Mapping[str, float | None] | None = None,
        call_timeout: float = 15.0,
        link_timeout: float | None = None,
        arm_confirm_timeout: float = 2.5,
        stream_buffer: int = 1024,
        forward_native_log: bool = True,
    ) -> None:
        self._mavsdk_url = parse_mavsdk_url(url)
        if _IMPORT_ERROR is not None:
            raise ImportError(
                "MavsdkTransport needs the 'mavsdk' package (>= 4, the native binding): "
                "pip install 'nectar-async[mavsdk]'"
            ) from _IMPORT_ERROR
        checks.ids(system_id=system_id, source_system=source_system,
                  source_component=source_component)  # fmt: skip
        fw = checks.firmware(firmware)
        rates = checked_stream_rates(DEFAULT_STREAM_RATES, stream_rates)
        super().__init__(url, clock, link_timeout=link_timeout,
                         arm_confirm_timeout=arm_confirm_timeout, stream_buffer=stream_buffer,
                         firmware=fw, codec=codec_for_firmware(fw) if fw else None)  # fmt: skip
        self._wanted_sysid = system_id
        self._fixed_firmware = fw
        self._source = (source_system, source_component)
        self._rates = rates
        self._call_timeout = require_finite("call_timeout", call_timeout)
        self._forward_native_log = forward_native_log

        # MAVSDK objects (created in start / on discovery)
        self._mavsdk: Any = None
        self._system: Any = None
        self._action: Any = None
        self._offboard: Any = None
        self._telem: Any = None
        self._param: Any = None
        self._mocap: Any = None
        self._gripper: Any = None
        self._direct: Any = None

        # lifecycle
        self._loop: asyncio.AbstractEventLoop | None = None
        self._accepting = False
        self._compid: int | None = None
        self._calls = BlockingCalls()
        self._inbox: LoopInbox[tuple[Handler, Any]] = LoopInbox(self._drain, maxlen=8192)
        self._lost_once = False

        # decoder state (loop thread)
        self._roll = 0.0
        self._pitch = 0.0
        self._yaw: float | None = None
        self._rates_frd = (0.0, 0.0, 0.0)
        self._fix = GpsFix.NO_GPS
        self._sats = 0
        self._last_gpi = -math.inf
        self._texts = StatusTextLog(logger)
        self._param_types: dict[str, type] = {}
        self._reboots = 0
        self._boot_us: int | None = None
        self._left_boot = False
        self._last_stream_request = -math.inf
        self._streaming = False  # MAVSDK re-sends an Offboard setpoint

    # ================================================================= plumbing

    def _post(self, handler: Handler, data: Any) -> None:
        """From a MAVSDK thread: queue ``data`` for ``handler`` on the event loop."""
        if self._accepting:
            self._inbox.push((handler, data))

    def _drain(self, batch: list[tuple[Handler, Any]]) -> None:
        if not self._running:
            return
        now = self._clock.monotonic()
        for handler, data in batch:
            if not self._connected and self._sysid is not None:
                self._link_restored()
            self._receive(handler, data, now)

    def _link_restored(self) -> None:
        self._connected = True
        if self._lost_once:
            logger.info("autopilot %s on %s heard again", self._sysid, self._mavsdk_url)
            self._schedule_stream_requests()

    def _callback(self, handler: Handler) -> Callable[[Any, Any], None]:
        def cb(data: Any, _user_data: Any = None) -> None:
            self._post(handler, data)

        return cb

    def _raw_callback(self, handler: Handler) -> Callable[[Any, Any], None]:
        """The bound autopilot's MavlinkDirect messages as ``(component, fields)``, the JSON
        parsed on MAVSDK's thread (the system id is set before the subscriptions)."""

        def cb(msg: Any, _user_data: Any = None) -> None:
            if int(msg.system_id) != self._sysid:
                return
            try:
                fields = json.loads(msg.fields_json)
            except (ValueError, TypeError):
                return
            self._post(handler, (int(msg.component_id), fields))

        return cb

    def _require_bound(self) -> None:
        self._require_running()
        if self._system is None or self._sysid is None:
            raise NotConnectedError(
                f"no autopilot discovered on {self._mavsdk_url} yet; await wait_connected() first"
            )

    async def _blocking(
        self,
        what: str,
        fn: Callable[..., T],
        *args: Any,
        translate: Callable[[str, Exception], Exception] | None = None,
        limit: float | None = None,
    ) -> T:
        """A blocking MAVSDK call in a worker thread, bounded; errors through ``translate``."""
        self._require_bound()
        self._sent += 1
        started = self._clock.monotonic()
        try:
            bound = self._call_timeout if limit is None else limit
            with self._clock.move_on_after(bound):
                return await self._calls.run(fn, *args)
        except _mavsdk.MavsdkError as exc:
            err = (translate or self._translate)(what, exc)
            if isinstance(err, CommandTimeoutError):
                err = CommandTimeoutError(
                    err.command, max(0.0, self._clock.monotonic() - started), err.attempts
                )
            raise err from exc
        # here only when the scope ran out (the body returned or raised otherwise)
        if translate is not None:
            raise translate(what, TimeoutError(f"no answer within {bound:.1f} s"))
        raise CommandTimeoutError(what, bound)

    def _translate(self, what: str, exc: Exception) -> Exception:
        result = getattr(exc, "result", None)
        name = getattr(result, "name", None) or type(exc).__name__
        detail = f"MAVSDK {name}"
        if name in _LINK_ERRORS:
            return NotConnectedError(f"{what}: {detail}; the autopilot is not connected")
        if name == "TIMEOUT":
            return CommandTimeoutError(
                f"{what} ({detail}, after MAVSDK's own retransmissions)", self._call_timeout
            )
        if name in _ARGUMENT_ERRORS:
            return ValueError(f"{what}: {detail}: MAVSDK refused the arguments")
        if name == "NO_SETPOINT_SET":
            detail += ": send a setpoint before entering offboard control"
        return CommandRejectedError(what, _REJECTED_AS.get(name, 4), detail)

    def _translate_param(self, what: str, exc: Exception) -> Exception:
        name = getattr(getattr(exc, "result", None), "name", None) or type(exc).__name__
        if isinstance(exc, TimeoutError):
            return ParameterError(f"{what}: {exc}")
        if name in _LINK_ERRORS:
            return self._translate(what, exc)
        if name == "TIMEOUT":
            return ParameterError(
                f"{what}: no reply (MAVSDK TIMEOUT); the autopilot has no such parameter "
                "or the link is down"
            )
        return ParameterError(f"{what}: MAVSDK {name}")

    # ================================================================= lifecycle

    async def start(self) -> None:
        if self._check_startable():
            return
        try:
            self._loop = asyncio.get_running_loop()
        except RuntimeError:
            raise RuntimeError("MavsdkTransport needs the asyncio backend") from None
        if self._forward_native_log:
            _install_native_log()
        config = _mavsdk.Configuration.create_with_component_type(
            _mavsdk.ComponentType.GROUND_STATION
        )
        sysid, compid = self._source
        if sysid is not None:
            config.system_id = sysid
        if compid is not None:
            config.component_id = compid
        self._mavsdk = _mavsdk.Mavsdk(config)
        try:
            await anyio.to_thread.run_sync(
                self._mavsdk.add_any_connection_with_handle, self._mavsdk_url
            )
        except BaseException as exc:
            mavsdk_obj, self._mavsdk = self._mavsdk, None
            with anyio.CancelScope(shield=True):
                await anyio.to_thread.run_sync(mavsdk_obj.destroy)
            self._closed = True
            if isinstance(exc, _mavsdk.MavsdkError):
                raise NotConnectedError(f"MAVSDK could not open {self._mavsdk_url}: {exc}") from exc
            raise
        self._inbox.open(self._loop)
        await self._start_tasks(
            (self._bind_task, "binding to the autopilot"),
            (self._watchdog_task, "the link watchdog"),
        )

    async def stop(self) -> None:
        self._accepting = False
        self._inbox.close()
        if not await self._stop_tasks():
            return
        # shielded: a caller being cancelled still releases the native instance (left to the
        # garbage collector, its destructor can run in a later test's thread and abort);
        # a MAVSDK call still running in a worker thread must end before its plugin goes
        with anyio.CancelScope(shield=True):
            if not await self._calls.wait_idle(self.STOP_GRACE, self._clock.sleep):
                logger.warning("%d MAVSDK call(s) still running at stop", self._calls.in_flight)
            mavsdk_obj, self._mavsdk = self._mavsdk, None
            self._system = None
            if mavsdk_obj is not None:
                await anyio.to_thread.run_sync(mavsdk_obj.destroy)
        self._close_telemetry()

    STOP_GRACE: float = 5.0
    """How long ``stop`` waits for MAVSDK calls still running in worker threads."""

    async def _bind_task(self) -> None:
        """Find the autopilot, create the plugins, subscribe, ask for the streams."""
        system = None
        while system is None:
            system = await anyio.to_thread.run_sync(self._find_system)
            if system is None:
                await self._clock.sleep(0.1)
        self._sysid = int(system.get_system_id())
        if self._firmware is None:
            fw = {1: Firmware.PX4, 2: Firmware.ARDUPILOT}.get(int(system.autopilot_type()))
            self._set_firmware(fw)
        await anyio.to_thread.run_sync(self._create_plugins, system)
        self._system = system  # commands are accepted from here on: the plugins exist
        self._accepting = True
        logger.info("MAVSDK bound to system %d on %s", self._sysid, self._mavsdk_url)
        self._schedule_stream_requests()

    async def _request_streams(self) -> None:
        self._last_stream_request = self._clock.monotonic()
        for topic, rate in list(self._rates.items()):
            try:
                await self.set_stream_rate(topic, rate)
            except NotConnectedError as exc:
                logger.info("stream requests interrupted (%s); retried when the link returns", exc)
                return
            except (CommandRejectedError, CommandTimeoutError) as exc:
                logger.warning("stream rate for %s at %g Hz not set: %s", topic, rate, exc)
        # ask for GPS_GLOBAL_ORIGIN once (ArduPilot sends it once at boot, PX4 on request);
        # it arrives through the MavlinkDirect subscription, the reply is only a fallback
        with contextlib.suppress(Exception):
            origin = await self._blocking(
                "get_gps_global_origin", self._telem.get_gps_global_origin
            )
            if self.telemetry.origin.value is None:
                self._publish_origin(
                    origin.latitude_deg,
                    origin.longitude_deg,
                    round(origin.altitude_m, 3),  # a float32 in MAVSDK, mm on the wire
                    self._clock.monotonic(),
                )
        self._streams_requested.set()

    def _rebooted(self, reason: str) -> None:
        self._reboots += 1
        logger.warning("autopilot %s rebooted (%s)", self._sysid, reason)
        self._param_types.clear()
        self._schedule_stream_requests()

    def _find_system(self) -> Any:
        """Blocking: the wanted autopilot among MAVSDK's systems, or None yet."""
        mavsdk_obj = self._mavsdk
        if mavsdk_obj is None:
            return None
        chosen = None
        for s in mavsdk_obj.get_systems():
            if (
                chosen is None
                and s.has_autopilot()
                and (self._wanted_sysid is None or s.get_system_id() == self._wanted_sysid)
            ):
                chosen = s
            else:
                s.destroy()
        return chosen

    def _create_plugins(self, system: Any) -> None:
        """Blocking: the plugins and every subscription."""
        self._action = action.Action(system)
        self._offboard = offboard.Offboard(system)
        self._telem = telemetry.Telemetry(system)
        self._param = param.Param(system)
        self._mocap = mocap.Mocap(system)
        self._gripper = gripper.Gripper(system)
        self._direct = mavlink_direct.MavlinkDirect(system)
        t, cb, raw = self._telem, self._callback, self._raw_callback
        t.subscribe_attitude_euler(cb(self._on_attitude))
        t.subscribe_attitude_angular_velocity_body(cb(self._on_body_rates))
        t.subscribe_position_velocity_ned(cb(self._on_local_position))
        t.subscribe_position(cb(self._on_position))
        t.subscribe_gps_info(cb(self._on_gps_info))
        t.subscribe_raw_gps(cb(self._on_raw_gps))
        t.subscribe_battery(cb(self._on_battery))
        t.subscribe_landed_state(cb(self._on_landed_state))
        t.subscribe_home(cb(self._on_home))
        t.subscribe_status_text(cb(self._on_status_text))
        d = self._direct
        d.subscribe_message("HEARTBEAT", raw(self._on_heartbeat))
        d.subscribe_message("DISTANCE_SENSOR", raw(self._on_distance_sensor))
        d.subscribe_message("GPS_GLOBAL_ORIGIN", raw(self._on_origin))

    def _link_lost(self, now: float) -> None:
        self._lost_once = True
        super()._link_lost(now)

    def _watch(self, now: float) -> None:
        super()._watch(now)
        if self._streams_stalled():
            logger.info(
                "autopilot %s: the attitude stream stopped while the link is up (a reboot "
                "that forgot the stream rates?); asking for the streams again",
                self._sysid,
            )
            self._schedule_stream_requests()

    STREAM_STALL: float = 2.0
    """Seconds without a requested ATTITUDE, other messages arriving, before the streams are
    asked for again (an ArduPilot rebooted within ``link_timeout`` forgot its rates)."""

    def _streams_stalled(self) -> bool:
        if not (self._connected and self._streams_requested.is_set()):
            return False
        if self._rates.get("attitude", 0.0) <= 0.0 or self._streams_task_running:
            return False
        now = self._clock.monotonic()
        return (
            self.telemetry.attitude.age() > self.STREAM_STALL
            and now - self._last_stream_request > 2.0 * self.STREAM_STALL
        )

    def _set_firmware(self, fw: Firmware | None) -> None:
        if fw is None or self._fixed_firmware is not None or fw is self._firmware:
            return
        self._firmware = fw
        self._codec = codec_for_firmware(fw)

    # ================================================================= properties

    @property
    def mavsdk_url(self) -> str:
        """The connection URL as MAVSDK takes it (without the ``mavsdk:`` prefix)."""
        return self._mavsdk_url

    @property
    def reboots(self) -> int:
        """Reboots noticed (boot time going back, or the heartbeat back in BOOT)."""
        return self._reboots

    @property
    def capabilities(self) -> TransportCapabilities:
        """Everything but actuators on ArduPilot (or before the firmware is known)."""
        fw = self._firmware
        if fw is Firmware.PX4:
            return TransportCapabilities("MAVSDK", _FEATURES_ALL)
        note = _ACTUATOR_NOTE_ARDUPILOT if fw is Firmware.ARDUPILOT else _ACTUATOR_NOTE_UNKNOWN
        return TransportCapabilities(
            "MAVSDK", _FEATURES_ALL - {Feature.ACTUATORS}, {Feature.ACTUATORS: note}
        )

    def _not_connected(self, timeout: float) -> Exception:
        return NotConnectedError(
            f"no autopilot heartbeat through MAVSDK on {self._mavsdk_url} within "
            f"{timeout:.1f} s; check the connection URL (udpin:// listens, udpout:// and "
            "tcpout:// connect), that the autopilot is running, and its system id"
        )

    def link_stats(self) -> LinkStats:
        """Updates in, calls and setpoints out, updates dropped and refused (no gaps, no bytes)."""
        return dataclasses.replace(super().link_stats(), dropped=self._inbox.dropped)

    # ================================================================= telemetry in

    def _on_heartbeat(self, data: tuple[int, dict[str, Any]], now: float) -> None:
        compid, f = data
        if self._compid is None:
            if int(f.get("autopilot", MAV_AUTOPILOT_INVALID)) == MAV_AUTOPILOT_INVALID:
                return  # a camera, a gimbal, a GCS on the same system id
            self._compid = compid
            self._set_firmware(_AUTOPILOT_FIRMWARE.get(int(f["autopilot"])))
        elif compid != self._compid:
            return
        custom = int(f.get("custom_mode", 0))
        base = int(f.get("base_mode", 0))
        codec = self._codec
        mode = codec.decode(custom, base) if codec is not None else f"UNKNOWN({custom})"
        status = enum_or(SystemStatus, int(f.get("system_status", 0)), SystemStatus.UNINIT)
        if status is SystemStatus.BOOT:
            if self._left_boot:
                self._left_boot = False
                self._rebooted("heartbeat status went back to BOOT")
        else:
            self._left_boot = True
        armed = bool(base & 0x80)
        state = VehicleState(True, armed, mode, status, self._firmware, self._sysid or 0, now)
        self._connected = True
        self._publish_state(state)

    def _on_body_rates(self, av: Any, now: float) -> None:
        self._rates_frd = (float(av.roll_rad_s), float(av.pitch_rad_s), float(av.yaw_rad_s))

    def _on_attitude(self, e: Any, now: float) -> None:
        p, q, r = self._rates_frd
        att, heading = convert.attitude_from_frd(
            float(e.roll_deg), float(e.pitch_deg), float(e.yaw_deg), p, q, r, now
        )
        if not (math.isfinite(att.roll) and math.isfinite(att.pitch) and math.isfinite(att.yaw)):
            raise ValueError(f"non-finite attitude {e}")
        self._roll, self._pitch, self._yaw = att.roll, att.pitch, att.yaw
        boot_us = int(e.timestamp_us)  # ATTITUDE's time_boot_ms
        if boot_us > 0:
            last = self._boot_us
            self._boot_us = boot_us
            if last is not None and boot_us + 1_000_000 < last:
                self._rebooted(
                    f"boot time went back from {last // 1000} ms to {boot_us // 1000} ms"
                )
        self._pub(self.telemetry.attitude, att)
        self._pub(self.telemetry.heading, heading)

    def _on_local_position(self, pv: Any, now: float) -> None:
        p, v = pv.position, pv.velocity
        pos = (float(p.north_m), float(p.east_m), float(p.down_m))
        if not all(map(math.isfinite, pos)):
            raise ValueError(f"non-finite local position {pv}")
        vn, ve, vd = (x if math.isfinite(x) else 0.0 for x in (
            float(v.north_m_s), float(v.east_m_s), float(v.down_m_s)))  # fmt: skip
        yaw = self._yaw or 0.0
        pose = convert.pose_from_ned(pos, (vn, ve, vd), self._roll, self._pitch, yaw, now)
        self._pub(self.telemetry.local_pose, pose)

    def _geo(self, lat: float, lon: float, amsl: float, rel: float | None, now: float) -> GeoPoint:
        return GeoPoint(lat, lon, amsl + geoid_height(lat, lon), amsl, rel, now)

    def _on_position(self, pos: Any, now: float) -> None:
        rel = float(pos.relative_altitude_m)
        if math.isfinite(rel):
            self._pub(self.telemetry.rel_alt, rel)
        lat = float(pos.latitude_deg)
        lon = float(pos.longitude_deg)
        amsl = float(pos.absolute_altitude_m)
        if not located(lat, lon, amsl):
            return  # no fix yet, as GLOBAL_POSITION_INT's (0, 0)
        self._last_gpi = now
        self._pub(
            self.telemetry.gps, self._geo(lat, lon, amsl, rel if math.isfinite(rel) else None, now)
        )

    def _on_gps_info(self, info: Any, now: float) -> None:
        self._fix = enum_or(GpsFix, int(info.fix_type), GpsFix.NO_FIX)
        sats = int(info.num_satellites)
        self._sats = sats if 0 <= sats != 255 else 0

    def _on_raw_gps(self, raw: Any, now: float) -> None:
        h_unc = float(raw.horizontal_uncertainty_m)
        v_unc = float(raw.vertical_uncertainty_m)
        hdop = float(raw.hdop)
        vdop = float(raw.vdop)
        # GPS_RAW_INT: h_acc/v_acc (mm) when filled, else eph/epv (HDOP/VDOP * 100, 65535 unknown)
        eph = h_unc if h_unc > 0 else (hdop if math.isfinite(hdop) and hdop < 655.0 else None)
        epv = v_unc if v_unc > 0 else (vdop if math.isfinite(vdop) and vdop < 655.0 else None)
        fix = self._fix
        self._pub(self.telemetry.gps_info, GpsInfo(fix, self._sats, eph, epv, now))
        lat, lon = float(raw.latitude_deg), float(raw.longitude_deg)
        amsl = float(raw.absolute_altitude_m)
        if (
            fix >= GpsFix.FIX_3D
            and now - self._last_gpi > _GPS_FALLBACK_AFTER
            and located(lat, lon, amsl)
        ):
            ell = float(raw.altitude_ellipsoid_m)
            if not (math.isfinite(ell) and ell != 0.0):
                ell = amsl + geoid_height(lat, lon)
            self._pub(self.telemetry.gps, GeoPoint(lat, lon, ell, amsl, None, now))

    def _on_battery(self, b: Any, now: float) -> None:
        if int(b.id) != 0:
            return
        rem = finite_or_none(float(b.remaining_percent))
        voltage = finite_or_none(float(b.voltage_v))
        self._pub(
            self.telemetry.battery,
            BatteryState(
                voltage if voltage is not None and voltage > 0 else None,
                finite_or_none(float(b.current_battery_a)),
                rem * 0.01 if rem is not None and rem >= 0 else None,
                now,
            ),
        )

    def _on_landed_state(self, ls: Any, now: float) -> None:
        self._pub(self.telemetry.landed_state, enum_or(LandedState, int(ls), LandedState.UNDEFINED))

    def _on_home(self, h: Any, now: float) -> None:
        lat, lon, amsl = float(h.latitude_deg), float(h.longitude_deg), float(h.absolute_altitude_m)
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(amsl)):
            return
        local = (float(h.local_north_m), float(h.local_east_m), float(h.local_down_m))
        enu = convert.ned_to_enu_vec(*local) if all(map(math.isfinite, local)) else Vec3()
        self._pub(self.telemetry.home, HomePosition(self._geo(lat, lon, amsl, 0.0, now), enu, now))

    def _on_status_text(self, st: Any, now: float) -> None:
        text = str(st.text).split("\x00", 1)[0].rstrip()
        if not text:
            return
        # MAVSDK's StatusTextType counts up from DEBUG (0) to EMERGENCY (7): MAV_SEVERITY reversed
        severity = 7 - max(0, min(7, int(st.type)))
        self._texts.log(self._sysid, text, severity, now)
        self._pub(self.telemetry.status_text, StatusText(text, severity, now))

    def _on_distance_sensor(self, data: tuple[int, dict[str, Any]], now: float) -> None:
        f = data[1]
        raw = int(f["orientation"])
        sensor_id = int(f.get("id", 0))
        quality = int(f.get("signal_quality", 0) or 0)
        self._merge_distance(DistanceReading(
            int(f["current_distance"]) * 0.01,
            SensorOrientation.from_raw(raw),
            int(f["min_distance"]) * 0.01,
            int(f["max_distance"]) * 0.01,
            sensor_id,
            int(f.get("type", 0)),
            quality if quality > 0 else None,
            raw,
            now,
        ))  # fmt: skip

    def _on_origin(self, data: tuple[int, dict[str, Any]], now: float) -> None:
        f = data[1]
        self._publish_origin(
            int(f["latitude"]) * 1e-7, int(f["longitude"]) * 1e-7, int(f["altitude"]) * 1e-3, now
        )

    def _publish_origin(self, lat: float, lon: float, amsl: float, now: float) -> None:
        self._pub(self.telemetry.origin, self._geo(lat, lon, amsl, None, now))

    # ================================================================= commands

    def _current_mode(self) -> str | None:
        st = self.telemetry.state.value
        return st.mode if st is not None else None

    async def _send_arm(self, arm: bool, force: bool, seq: int) -> str:
        """``Action.arm`` / ``arm_force``, ``Action.disarm`` / ``kill`` (forced)."""
        self._require_bound()
        a = self._action
        if arm:
            what, fn = ("arm (forced)", a.arm_force) if force else ("arm", a.arm)
        else:
            what, fn = ("disarm (forced: kill)", a.kill) if force else ("disarm", a.disarm)
        await self._blocking(what, fn)
        return what

    async def _send_mode(self, name: str, timeout: float) -> None:
        """A mode the plugins have (OFFBOARD, hold, land, RTL) through them, else DO_SET_MODE."""
        a = self._action
        if self._firmware is Firmware.PX4:
            plugin_modes: dict[str, tuple[str, Callable[[], Any]]] = {
                "OFFBOARD": ("mode OFFBOARD (Offboard.start)", self._offboard.start),
                "AUTO.LOITER": ("mode AUTO.LOITER (Action.hold)", a.hold),
                "AUTO.LAND": ("mode AUTO.LAND (Action.land)", a.land),
                "AUTO.RTL": ("mode AUTO.RTL (Action.return_to_launch)", a.return_to_launch),
            }
        else:
            await self._drop_stale_stream(name)
            plugin_modes = {
                "BRAKE": ("mode BRAKE (Action.hold)", a.hold),
                "LAND": ("mode LAND (Action.land)", a.land),
                "RTL": ("mode RTL (Action.return_to_launch)", a.return_to_launch),
            }
        entry = plugin_modes.get(name)
        if entry is not None:
            what, fn = entry
            await self._blocking(what, fn)
            return
        await self._do_set_mode(name)

    async def _do_set_mode(self, name: str) -> None:
        """MAV_CMD_DO_SET_MODE through MavlinkDirect (no plugin has the mode)."""
        assert self._codec is not None
        p1, p2, p3 = self._codec.set_mode_params(name)
        target = self._sysid or 1
        comp = self._compid or 1
        params = (p1, p2, p3, 0.0, 0.0, 0.0, 0.0)
        fields: dict[str, float] = {"target_system": target, "target_component": comp}
        fields |= {"command": MAV_CMD_DO_SET_MODE, "confirmation": 0}
        fields |= {f"param{i}": v for i, v in enumerate(params, 1)}
        msg = mavlink_direct.MavlinkMessage(
            message_name="COMMAND_LONG",
            system_id=0,
            component_id=0,
            target_system_id=target,
            target_component_id=comp,
            fields_json=json.dumps(fields),
        )
        what = f"mode {name} (DO_SET_MODE)"
        ack = await self._blocking(what, self._direct.send_command, msg)
        try:
            result = int(json.loads(ack.fields_json)["result"])
        except (ValueError, KeyError, TypeError):
            raise CommandTimeoutError(
                f"{what}: no readable COMMAND_ACK", self._call_timeout
            ) from None
        if result != 0:
            raise CommandRejectedError(what, result)

    async def _drop_stale_stream(self, mode: str | None) -> None:
        """ArduPilot: stop MAVSDK's setpoint stream before a mode change (docs/transports.md)."""
        if not self._streaming or self._firmware is not Firmware.ARDUPILOT:
            return
        if mode == "GUIDED" and self._current_mode() == "GUIDED":
            return
        self._streaming = False
        try:
            await self._blocking("Offboard.stop", self._offboard.stop)
        except (CommandRejectedError, CommandTimeoutError) as exc:
            # the stream stops either way; only MAVSDK's BRAKE switch failed
            logger.info("setpoint stream stopped (MAVSDK's switch to BRAKE failed: %s)", exc)

    async def command_takeoff(self, altitude: float) -> None:
        """``Action.set_takeoff_altitude`` then ``Action.takeoff``."""
        alt = checks.takeoff_altitude(altitude)
        self._require_bound()
        if self._streaming and self._firmware is Firmware.ARDUPILOT:
            await self._drop_stale_stream(None)
            await self.set_mode("GUIDED")
        await self._blocking("set_takeoff_altitude", self._action.set_takeoff_altitude, alt)
        await self._blocking("takeoff", self._action.takeoff)

    async def _fcu(self, action: str, *args: Any) -> None:
        """``Action.<action>(*args)``, the setpoint stream stopped first (ArduPilot)."""
        self._require_bound()
        await self._drop_stale_stream(None)
        await self._blocking(action, getattr(self._action, action), *args)

    async def command_land(self) -> None:
        """FCU land (``Action.land``)."""
        await self._fcu("land")

    async def command_rtl(self) -> None:
        """FCU return to launch (``Action.return_to_launch``)."""
        await self._fcu("return_to_launch")

    async def reposition(self, target: GlobalTarget, *, speed: float | None = None) -> None:
        """``Action.goto_location`` (after ``set_current_speed`` for a ``speed``)."""
        checks.reposition(target, speed)
        if speed is not None:
            await self._fcu("set_current_speed", speed)
        yaw = math.nan if target.yaw is None else convert.yaw_enu_to_ned_deg(target.yaw)
        where = (target.latitude, target.longitude, target.altitude_amsl, yaw)
        await self._fcu("goto_location", *where)

    async def set_actuator(self, index: int, value: float) -> None:
        """``Action.set_actuator`` (PX4 only: :attr:`capabilities`)."""
        self.capabilities.require(Feature.ACTUATORS)
        v = require_finite("value", value)
        await self._blocking(f"set_actuator({index})", self._action.set_actuator, int(index), v)

    async def set_gripper(self, grab: bool, *, instance: int = 1) -> None:
        """Gripper plugin grab / release (MAV_CMD_DO_GRIPPER)."""
        self._require_bound()
        verb = "grab" if grab else "release"
        await self._blocking(
            f"gripper {instance} {verb}", getattr(self._gripper, verb), int(instance)
        )

    async def change_speed(self, speed: float, kind: SpeedKind) -> None:
        """``Action.set_current_speed``: the horizontal speed only."""
        if kind != "horizontal":
            raise CapabilityNotSupportedError(
                f"the MAVSDK transport cannot change the {kind!r} speed: Action.set_current_speed "
                "sets the horizontal speed only (set the firmware's climb/descent speed "
                "parameters instead)"
            )
        s = require_finite("speed", speed)
        await self._blocking("set_current_speed", self._action.set_current_speed, s)

    _RATE_SETTERS: Mapping[str, str] = MappingProxyType(
        {
            "local_pose": "set_rate_position_velocity_ned",
            "gps": "set_rate_position",
            "gps_info": "set_rate_raw_gps",
            "attitude": "set_rate_attitude_euler",
            "battery": "set_rate_battery",
            "landed_state": "set_rate_landed_state",
            "home": "set_rate_home",
            "distance_sensors": "set_rate_distance_sensor",
        }
    )

    async def set_stream_rate(self, topic: str, rate_hz: float) -> None:
        """Telemetry ``set_rate_*`` (0: the default rate, negative: stop; none for origin)."""
        if topic not in STREAM_TOPICS:
            raise ValueError(f"no stream rate for topic {topic!r}; one of {sorted(STREAM_TOPICS)}")
        rate = require_finite("rate_hz", rate_hz)
        setter = self._RATE_SETTERS.get(topic)
        if setter is None:
            raise CapabilityNotSupportedError(
                f"the MAVSDK transport cannot set the {topic!r} rate: MAVSDK's Telemetry plugin "
                "has no rate setter for it"
            )
        self._require_bound()
        await self._blocking(
            f"stream rate {topic} {rate:g} Hz",
            getattr(self._telem, setter),
            rate if rate >= 0 else -1.0,
        )
        self._rates[topic] = rate  # asked for again after a reboot or an outage

    async def set_origin(self, latitude: float, longitude: float, altitude_amsl: float) -> None:
        """``Action.set_gps_global_origin`` (MAVSDK waits for the echo)."""
        lat, lon, alt = checks.position(latitude, longitude, altitude_amsl)
        self._require_bound()
        origin = self.telemetry.origin
        what = "set_gps_global_origin"

        def matches(p: GeoPoint) -> bool:
            return (
                abs(p.latitude - lat) <= 1.5e-7
                and abs(p.longitude - lon) <= 1.5e-7
                and p.amsl is not None
                and abs(p.amsl - alt) < 0.01
            )

        timed_out: CommandTimeoutError | None = None
        try:
            await self._blocking(what, self._action.set_gps_global_origin, lat, lon, alt)
        except CommandTimeoutError as exc:
            timed_out = exc
        else:
            with contextlib.suppress(TimeoutError):
                await origin.wait_for(matches, 1.0)
        p = origin.value
        if p is not None and not matches(p):
            raise self._origin_kept(what, p) from None
        if timed_out is not None:
            raise timed_out

    # ================================================================= parameters

    async def _param_call(
        self, what: str, timeout: float | None, fn: Callable[..., T], *args: Any
    ) -> T:
        if timeout is not None:
            require_finite("timeout", timeout)
            if timeout <= 0:
                raise ValueError(f"timeout must be positive, got {timeout}")
        with self._clock.move_on_after(timeout):
            return await self._blocking(
                what,
                fn,
                *args,
                translate=self._translate_param,
                limit=None if timeout is None else max(timeout, self._call_timeout),
            )
        # here only when the scope ran out (the body returned or raised otherwise)
        raise ParameterError(f"{what}: no reply within {timeout:.1f} s")

    @staticmethod
    def _is_wrong_type(exc: ParameterError) -> bool:
        return getattr(getattr(exc.__cause__, "result", None), "name", "") == "WRONG_TYPE"

    async def get_param(self, name: str, *, timeout: float | None = None) -> float:
        """Param plugin; the type is learnt on the first read (float, else WRONG_TYPE: int)."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"parameter name must be a non-empty string, got {name!r}")
        self._require_bound()
        p = self._param
        kinds: list[type] = [self._param_types[name]] if name in self._param_types else [float, int]
        for kind in kinds:
            fn = p.get_param_float if kind is float else p.get_param_int
            try:
                value = await self._param_call(f"get parameter {name}", timeout, fn, name)
            except ParameterError as exc:
                if kind is float and len(kinds) > 1 and self._is_wrong_type(exc):
                    continue
                raise
            self._param_types[name] = kind
            return float(value)
        raise ParameterError(f"get parameter {name}: neither a float nor an int parameter")

    async def set_param(self, name: str, value: float, *, timeout: float | None = None) -> float:
        """With the parameter's own type (read first when unknown); MAVSDK confirms it."""
        v = require_finite(f"parameter {name}", value)
        self._require_bound()
        if name not in self._param_types:
            await self.get_param(name, timeout=timeout)
        p = self._param
        if self._param_types[name] is int:
            if v != round(v):
                raise ParameterError(f"parameter {name} is an integer; cannot set it to {v}")
            await self._param_call(
                f"set parameter {name}", timeout, p.set_param_int, name, round(v)
            )
            return float(round(v))
        await self._param_call(f"set parameter {name}", timeout, p.set_param_float, name, v)
        return v

    async def get_all_params(
        self, *, timeout: float | None = None, progress: ProgressCallback | None = None
    ) -> dict[str, float]:
        """``Param.get_all_params``; no progress but 1.0 at the end."""
        self._require_bound()
        every = await self._param_call(
            "get all parameters", 60.0 if timeout is None else timeout, self._param.get_all_params
        )
        values: dict[str, float] = {}
        for kind, params in ((int, every.int_params), (float, every.float_params)):
            for p in params:
                values[str(p.name)] = float(p.value)
                self._param_types[str(p.name)] = kind
        if progress is not None:
            progress(1.0)
        return values

    # ================================================================= setpoints

    def _yaw_now(self) -> float:
        if self._yaw is None:
            raise NotConnectedError(
                "no attitude from the autopilot yet: MAVSDK's setpoints always carry a yaw, "
                "and the current one is needed to hold it"
            )
        return self._yaw

    def _offboard_call(
        self, what: str, fn: Callable[[Any], Any], arg: Any, stream: bool = True
    ) -> None:
        """A setpoint (re-sent at 20 Hz if it ``stream``s), called on the loop to keep order."""
        try:
            fn(arg)
        except _mavsdk.MavsdkError as exc:
            raise self._translate(what, exc) from exc
        self._sent += 1
        self._streaming = self._streaming or stream

    async def _send_velocity(
        self, velocity: Vec3, frame: TargetFrame, yaw_rate: float | None, yaw: float | None
    ) -> None:
        """Offboard ``set_velocity_ned`` / ``set_velocity_body`` (:mod:`.convert`)."""
        self._require_bound()
        kind, a, b, c, d = convert.velocity_setpoint(
            velocity,
            body=frame is TargetFrame.BODY,
            current_yaw=self._yaw_now(),
            yaw=yaw,
            yaw_rate=yaw_rate,
        )
        method, setpoint = _VELOCITY_SETPOINTS[kind]
        fn = getattr(self._offboard, method)
        self._offboard_call(method, fn, getattr(offboard, setpoint)(a, b, c, d))

    async def send_local_target(self, target: LocalTarget) -> None:
        """Offboard ``set_position_ned`` (a BODY target made absolute first)."""
        checks.local_target(target)
        self._require_bound()
        current = self._yaw_now()
        if target.frame is TargetFrame.BODY:
            pose = self.telemetry.local_pose.value
            if pose is None:
                raise NotConnectedError("a BODY position target needs the local pose; none yet")
            pos, yaw = convert.body_offset_to_world(
                target.position, pose.position, current, target.yaw
            )
        else:
            pos, yaw = target.position, target.yaw if target.yaw is not None else current
        ned = offboard.PositionNedYaw(*convert.position_setpoint(pos, yaw))
        ff = target.velocity
        if ff is None:
            self._offboard_call("set_position_ned", self._offboard.set_position_ned, ned)
            return
        # a moving target: the position and its velocity as feed-forward
        vel = offboard.VelocityNedYaw(ff.y, ff.x, -ff.z, ned.yaw_deg)
        off = self._offboard
        self._offboard_call(
            "set_position_velocity_ned", lambda v: off.set_position_velocity_ned(ned, v), vel
        )

    async def send_global_target(self, target: GlobalTarget) -> None:
        """Offboard ``set_position_global`` with an AMSL altitude."""
        checks.global_target(target)
        self._require_bound()
        yaw = target.yaw if target.yaw is not None else self._yaw_now()
        self._offboard_call(
            "set_position_global",
            self._offboard.set_position_global,
            offboard.PositionGlobalYaw(
                target.latitude,
                target.longitude,
                target.altitude_amsl,
                convert.yaw_enu_to_ned_deg(yaw),
                offboard.PositionGlobalYaw.AltitudeType.AMSL,
            ),
        )

    async def send_vision_pose(self, pose: LocalPose) -> None:
        """Mocap ``set_vision_position_estimate``; also publishes ``vision_pose``."""
        checks.vision_pose(pose)
        self._require_bound()
        now = self._clock.monotonic()
        position_ned, angles_ned = convert.pose_to_ned(pose)
        estimate = mocap.VisionPositionEstimate(
            int(now * 1e6),
            mocap.PositionBody(*position_ned),
            mocap.AngleBody(*angles_ned),
            mocap.Covariance([math.nan]),
            0,
        )
        what = "set_vision_position_estimate"
        self._offboard_call(what, self._mocap.set_vision_position_estimate, estimate, False)
        self._pub(self.telemetry.vision_pose, checks.stamped(pose, now))

    def __repr__(self) -> str:
        return (
            f"MavsdkTransport({self._url!r}, system_id={self._sysid}, "
            f"firmware={self._firmware.value if self._firmware else None})"
        )
