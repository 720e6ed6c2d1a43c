"""The sans-I/O MAVLink protocol core of a ground station talking to one autopilot.

No sockets, no tasks, no sleeping (the style of h11): messages go in through
:meth:`MavlinkEndpoint.receive`, time through :meth:`MavlinkEndpoint.handle_timeout`, and
what to send comes out of :meth:`MavlinkEndpoint.messages_to_send`; commands and parameter
operations are :class:`Operation` objects. The rules: docs/transports.md, section
"The MAVLink protocol rules".
"""

from __future__ import annotations

import logging
import math
import struct
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import astuple, dataclass, field
from enum import Enum
from types import MappingProxyType
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from nectar_async.errors import (
    CommandRejectedError,
    CommandTimeoutError,
    ConnectionLostError,
    NotConnectedError,
    ParameterError,
)
from nectar_async.transport.base import ProgressCallback
from nectar_async.transport.mavids import CommandResult
from nectar_async.transport.retry import CommandRetry

__all__ = [
    "AutopilotDiscovered",
    "CapabilitiesReceived",
    "CommandBusyError",
    "CommandOperation",
    "EndpointEvent",
    "LinkLost",
    "LinkRestored",
    "MavlinkEndpoint",
    "Operation",
    "ParamEncoding",
    "ParamEntry",
    "ParamListOperation",
    "ParamReadOperation",
    "ParamSetOperation",
    "RebootDetected",
    "command_name",
    "decode_param_value",
    "encode_param_value",
    "is_autopilot_heartbeat",
]

logger = logging.getLogger(__name__)

Message = Any
"""A pymavlink message object (pymavlink is untyped)."""

# ---------------------------------------------------------------- constants

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_STATE_BOOT = 1
MAV_STATE_ACTIVE = 4
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
CAP_PARAM_ENCODE_BYTEWISE = 0x10
CAP_PARAM_ENCODE_C_CAST = 0x20000
PARAM_INDEX_NONE = 65535
HASH_CHECK_PARAM = "_HASH_CHECK"
_GCS_HEARTBEAT = (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE, 3)
"""Our HEARTBEAT: type, autopilot, base_mode, custom_mode, system_status, mavlink_version."""

# MAV_TYPEs that are never an autopilot: GCS, antenna tracker, onboard computer,
# gimbal, ADS-B, camera, charging station, FLARM, servo, ODID, battery, parachute,
# log, OSD, IMU, GPS, winch, generic multirotor-less peripherals.
_NON_AUTOPILOT_TYPES = frozenset({5, 6, 18, 26, 27, 30, 31, 32, 36, 37, 38, 39, 40, 41, 42, 43, 44})

HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
_IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
COMMAND_ACK = mavlink.MAVLINK_MSG_ID_COMMAND_ACK
PARAM_VALUE = mavlink.MAVLINK_MSG_ID_PARAM_VALUE
AUTOPILOT_VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
STATUSTEXT = mavlink.MAVLINK_MSG_ID_STATUSTEXT

_INT_FORMATS: dict[int, tuple[str, int, int]] = {
    # MAV_PARAM_TYPE: (struct format, min, max)
    1: ("<B", 0, 0xFF),
    2: ("<b", -0x80, 0x7F),
    3: ("<H", 0, 0xFFFF),
    4: ("<h", -0x8000, 0x7FFF),
    5: ("<I", 0, 0xFFFFFFFF),
    6: ("<i", -0x80000000, 0x7FFFFFFF),
}
PARAM_TYPE_REAL32 = 9


def command_name(command: int) -> str:
    """``MAV_CMD_COMPONENT_ARM_DISARM`` -> ``"COMPONENT_ARM_DISARM(400)"``."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    if entry is None or entry.name.endswith("ENUM_END"):
        return f"MAV_CMD({command})"
    name = str(entry.name)
    return f"{name.removeprefix('MAV_CMD_')}({command})"


def is_autopilot_heartbeat(msg: Message) -> bool:
    """True for a HEARTBEAT sent by a flight controller (not a GCS, camera, ...)."""
    return msg.autopilot != MAV_AUTOPILOT_INVALID and msg.type not in _NON_AUTOPILOT_TYPES


class ParamEncoding(Enum):
    """How integer parameters travel in PARAM_VALUE/PARAM_SET's float field."""

    C_CAST = "c_cast"
    BYTEWISE = "bytewise"


def decode_param_value(
    raw: float, param_type: int, encoding: ParamEncoding, raw_bytes: bytes | None = None
) -> float:
    """The parameter's value from the wire float (``raw_bytes``: the exact 4 bytes)."""
    fmt = _INT_FORMATS.get(param_type)
    if fmt is None:
        return float(raw)
    if encoding is ParamEncoding.C_CAST:
        return float(round(raw)) if math.isfinite(raw) else float(raw)
    data = raw_bytes if raw_bytes is not None and len(raw_bytes) >= 4 else struct.pack("<f", raw)
    size = struct.calcsize(fmt[0])
    return float(struct.unpack(fmt[0], data[:size])[0])


def encode_param_value(value: float, param_type: int, encoding: ParamEncoding) -> float:
    """The wire float for ``value`` of ``param_type``; ``ValueError`` if it does not fit."""
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"parameter value must be finite, got {value!r}")
    fmt = _INT_FORMATS.get(param_type)
    if fmt is None:
        return v
    if v != round(v):
        raise ValueError(f"parameter of integer type {param_type} needs an integer, got {value!r}")
    iv = round(v)
    if not fmt[1] <= iv <= fmt[2]:
        raise ValueError(
            f"value {iv} is out of range {fmt[1]}..{fmt[2]} for parameter type {param_type}"
        )
    if encoding is ParamEncoding.C_CAST:
        return float(iv)
    data = struct.pack(fmt[0], iv).ljust(4, b"\x00")
    return float(struct.unpack("<f", data)[0])


def _param_name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        return raw.split(b"\x00", 1)[0].decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


def _param_value_bytes(msg: Message) -> bytes | None:
    """The exact 4 wire bytes of PARAM_VALUE.param_value (NaN payloads survive)."""
    buf = getattr(msg, "_msgbuf", None)
    if not buf:
        return None
    start = 10 if buf[0] == 0xFD else 6
    plen = buf[1]
    return bytes(buf[start : start + min(4, plen)]).ljust(4, b"\x00")


def _check_param_name(name: str) -> bytes:
    if not isinstance(name, str) or not name:
        raise ValueError(f"parameter name must be a non-empty str, got {name!r}")
    try:
        data = name.encode("ascii")
    except UnicodeEncodeError:
        raise ValueError(f"parameter name {name!r} must be ASCII") from None
    if len(data) > 16:
        raise ValueError(f"parameter name {name!r} is longer than 16 characters")
    return data


def _values_match(a: float, b: float, param_type: int) -> bool:
    if param_type in _INT_FORMATS:
        return round(a) == round(b)
    fa = struct.unpack("<f", struct.pack("<f", a))[0]
    fb = struct.unpack("<f", struct.pack("<f", b))[0]
    return bool(fa == fb or math.isclose(fa, fb, rel_tol=1e-6, abs_tol=1e-9))


def _report(progress: ProgressCallback | None, value: float) -> None:
    """Call a caller's progress callback; a broken one must not break the protocol."""
    if progress is not None:
        try:
            progress(value)
        except Exception:
            logger.exception("progress callback failed")


def _retry(
    timeout: float | None,
    attempts: int | None,
    default_timeout: float,
    default_attempts: int,
    in_progress_timeout: float = math.inf,
) -> CommandRetry:
    """The sends of one request: a caller's per-send timeout and sends, None the defaults."""
    attempts_max = default_attempts if attempts is None else max(1, attempts)
    timeout = default_timeout if timeout is None else timeout
    return CommandRetry(timeout, attempts_max, in_progress_timeout)


# ---------------------------------------------------------------- events


@dataclass(frozen=True, slots=True)
class AutopilotDiscovered:
    system_id: int
    component_id: int
    autopilot: int
    vehicle_type: int


@dataclass(frozen=True, slots=True)
class LinkLost:
    system_id: int
    silent_for: float


@dataclass(frozen=True, slots=True)
class LinkRestored:
    system_id: int


@dataclass(frozen=True, slots=True)
class RebootDetected:
    system_id: int
    reason: str


@dataclass(frozen=True, slots=True)
class CapabilitiesReceived:
    capabilities: int
    flight_sw_version: int


EndpointEvent = (
    AutopilotDiscovered | LinkLost | LinkRestored | RebootDetected | CapabilitiesReceived
)


# ---------------------------------------------------------------- operations


class CommandBusyError(RuntimeError):
    """A command with this id is already outstanding (the I/O layer must queue)."""


@dataclass(eq=False)
class Operation[T]:
    """A pending request; completes once with a result or an exception (``retry``: its sends)."""

    retry: CommandRetry
    done: bool = field(default=False, init=False)
    _result: T | None = field(default=None, init=False)
    _error: BaseException | None = field(default=None, init=False)
    _callbacks: list[Callable[[Operation[T]], None]] = field(default_factory=list, init=False)

    @property
    def attempts(self) -> int:
        return self.retry.attempts

    @property
    def deadline(self) -> float:
        return self.retry.deadline

    def add_done_callback(self, callback: Callable[[Operation[T]], None]) -> None:
        if self.done:
            callback(self)
        else:
            self._callbacks.append(callback)

    def result(self) -> T:
        """The result, or raise the operation's error (``RuntimeError`` if pending)."""
        if not self.done:
            raise RuntimeError("operation is still pending")
        if self._error is not None:
            raise self._error
        assert self._result is not None
        return self._result

    @property
    def error(self) -> BaseException | None:
        return self._error

    def _finish(self, result: T | None, error: BaseException | None) -> None:
        if self.done:
            return
        self.done = True
        self._result = result
        self._error = error
        self.retry.finish()
        callbacks, self._callbacks = self._callbacks, []
        for cb in callbacks:
            try:
                cb(self)
            except Exception:  # a broken callback must not break the protocol
                logger.exception("operation callback failed")


class _Retried[T](Operation[T], ABC):
    """A request sent again until answered (:meth:`message`), its error once unanswered."""

    @abstractmethod
    def message(self, ep: MavlinkEndpoint, confirmation: int) -> Message:
        """The request to send (again)."""

    @abstractmethod
    def exhausted(self, hint: str) -> BaseException:
        """The error to fail with once no answer came."""


@dataclass(eq=False)
class CommandOperation(_Retried[CommandResult]):
    """One COMMAND_LONG / COMMAND_INT awaiting its final ACK."""

    command: int
    params: tuple[float, ...]
    use_int: bool
    frame: int
    target_component: int
    progress: ProgressCallback | None
    started: float
    last_progress: int | None = None

    @property
    def name(self) -> str:
        return command_name(self.command)

    def message(self, ep: MavlinkEndpoint, confirmation: int) -> Message:
        sysid, comp, p = ep.system_id, self.target_component, self.params
        assert sysid is not None
        if confirmation:
            logger.debug("%s: retry %d", self.name, self.attempts)
        if not self.use_int:
            return mavlink.MAVLink_command_long_message(sysid, comp, self.command, confirmation, *p)
        x, y = (int(v) if math.isfinite(v) else 0x7FFFFFFF for v in p[4:6])
        return mavlink.MAVLink_command_int_message(
            sysid, comp, self.frame, self.command, 0, 0, *p[:4], x, y, p[6]
        )

    def exhausted(self, hint: str) -> BaseException:
        return self.retry.timed_out(self.name)


@dataclass(eq=False)
class ParamReadOperation(_Retried["ParamEntry"]):
    """PARAM_REQUEST_READ by name awaiting the PARAM_VALUE of that name."""

    name: str

    def message(self, ep: MavlinkEndpoint, confirmation: int) -> Message:
        sysid, comp = ep._target()
        return mavlink.MAVLink_param_request_read_message(sysid, comp, self.name.encode(), -1)

    def exhausted(self, hint: str) -> BaseException:
        return ParameterError(
            f"parameter {self.name!r}: no such parameter (no reply after {self.attempts} "
            f"request(s) of {self.retry.timeout:.1f} s; or the link is down){hint}"
        )


@dataclass(eq=False)
class ParamSetOperation(_Retried["ParamEntry"]):
    """PARAM_SET awaiting the PARAM_VALUE echo of the requested value."""

    name: str
    value: float
    param_type: int
    last_echo: float | None = None

    def message(self, ep: MavlinkEndpoint, confirmation: int) -> Message:
        sysid, comp = ep._target()
        wire = encode_param_value(self.value, self.param_type, ep.param_encoding)
        return mavlink.MAVLink_param_set_message(
            sysid, comp, self.name.encode(), wire, self.param_type
        )

    def exhausted(self, hint: str) -> BaseException:
        if self.last_echo is None:
            detail = f"no PARAM_VALUE echo{hint}"
        else:
            detail = f"the autopilot kept {self.last_echo!r}"
        return ParameterError(
            f"setting {self.name!r} to {self.value!r} failed after {self.attempts} "
            f"attempt(s): {detail}"
        )


@dataclass(eq=False)
class ParamListOperation(Operation[dict[str, float]]):
    """PARAM_REQUEST_LIST (``retry``: its sends), the values collected by index."""

    gap_timeout: float
    rounds_max: int
    progress: ProgressCallback | None
    overall_deadline: float
    count: int | None = None
    values: dict[int, tuple[str, float]] = field(default_factory=dict)
    rounds: int = 0
    last_missing: int | None = None


@dataclass(frozen=True, slots=True)
class ParamEntry:
    """One parameter as the autopilot reported it."""

    name: str
    value: float
    param_type: int
    index: int
    count: int


@dataclass(slots=True)
class _Peer:
    system_id: int | None = None
    component_id: int | None = None
    autopilot: int | None = None
    vehicle_type: int | None = None
    last_heartbeat: float = -math.inf
    last_seen: float = -math.inf
    connected: bool = False
    system_status: int | None = None
    boot_ms: int | None = None
    capabilities: int | None = None
    flight_sw_version: int | None = None
    texts: deque[tuple[float, str, int]] = field(default_factory=lambda: deque(maxlen=16))
    """Recent STATUSTEXTs as (time, text, chunk id), chunks of one text joined."""


class MavlinkEndpoint:
    """The protocol state of one ground station <-> one autopilot (``now``: monotonic s)."""

    def __init__(
        self,
        *,
        system_id: int | None = None,
        source_system: int = 255,
        source_component: int = 190,
        command_timeout: float = 0.5,
        command_attempts: int = 3,
        in_progress_timeout: float = 5.0,
        param_timeout: float = 0.5,
        param_attempts: int = 3,
        list_gap_timeout: float = 0.5,
        list_rounds: int = 5,
        link_timeout: float = 3.0,
        link_grace: float = 10.0,
        heartbeat_interval: float = 1.0,
        param_encoding: ParamEncoding | None = None,
    ) -> None:
        if system_id is not None and not 1 <= system_id <= 255:
            raise ValueError(f"system_id must be 1..255, got {system_id}")
        if not 1 <= source_system <= 255 or not 0 <= source_component <= 255:
            raise ValueError("source_system must be 1..255 and source_component 0..255")
        if command_timeout <= 0 or param_timeout <= 0 or link_timeout <= 0 or link_grace < 0:
            raise ValueError("timeouts must be positive (link_grace >= 0)")
        if command_attempts < 1 or param_attempts < 1 or list_rounds < 0:
            raise ValueError("command_attempts and param_attempts must be >= 1")
        self.source_system = source_system
        self.source_component = source_component
        self.command_timeout = command_timeout
        self.command_attempts = command_attempts
        self.in_progress_timeout = in_progress_timeout
        self.param_timeout = param_timeout
        self.param_attempts = param_attempts
        self.list_gap_timeout = list_gap_timeout
        self.list_rounds = list_rounds
        self.link_timeout = link_timeout
        self.link_grace = link_grace
        self.heartbeat_interval = heartbeat_interval
        self.forced_encoding = param_encoding
        self._peer = _Peer(system_id=system_id)
        self.peer_signs = False
        """The bound autopilot signs what it sends (it may then drop unsigned requests)."""
        self._outbox: list[Message] = []
        self._events: list[EndpointEvent] = []
        self._commands: dict[int, CommandOperation] = {}
        self._reads: dict[str, list[ParamReadOperation]] = {}
        self._sets: dict[str, ParamSetOperation] = {}
        self._list: ParamListOperation | None = None
        self._next_heartbeat = -math.inf
        self.params: dict[str, ParamEntry] = {}
        self.param_count: int | None = None
        self._handlers: dict[int, Callable[[Message, float], None]] = {
            HEARTBEAT: self._on_heartbeat,
            COMMAND_ACK: self._on_command_ack,
            PARAM_VALUE: self._on_param_value,
            AUTOPILOT_VERSION: self._on_autopilot_version,
            STATUSTEXT: self._on_statustext,
        }

    # ------------------------------------------------------------ properties

    @property
    def system_id(self) -> int | None:
        return self._peer.system_id

    @property
    def component_id(self) -> int | None:
        return self._peer.component_id

    @property
    def autopilot(self) -> int | None:
        return self._peer.autopilot

    @property
    def is_connected(self) -> bool:
        return self._peer.connected

    @property
    def capabilities(self) -> int | None:
        return self._peer.capabilities

    @property
    def param_encoding(self) -> ParamEncoding:
        """The encoding in use (docs/transports.md, "The MAVLink protocol rules")."""
        if self.forced_encoding is not None:
            return self.forced_encoding
        caps = self._peer.capabilities
        if caps is not None:
            if caps & CAP_PARAM_ENCODE_BYTEWISE:
                return ParamEncoding.BYTEWISE
            if caps & CAP_PARAM_ENCODE_C_CAST:
                return ParamEncoding.C_CAST
        if self._peer.autopilot == MAV_AUTOPILOT_PX4:
            return ParamEncoding.BYTEWISE
        return ParamEncoding.C_CAST

    @property
    def handlers(self) -> Mapping[int, Callable[[Message, float], None]]:
        """The message handlers by message id (for an I/O layer that dispatches itself)."""
        return MappingProxyType(self._handlers)

    # ------------------------------------------------------------ I/O surface

    def messages_to_send(self) -> list[Message]:
        """Drain the messages the endpoint wants sent, in order."""
        out, self._outbox = self._outbox, []
        return out

    def events(self) -> list[EndpointEvent]:
        """Drain the events produced since the last call."""
        ev, self._events = self._events, []
        return ev

    def receive(self, msg: Message, now: float) -> None:
        """Feed one decoded message: its handler, then :meth:`note_traffic` if the bound's."""
        hdr = msg._header
        handler = self._handlers.get(hdr.msgId)
        if handler is not None:
            handler(msg, now)
        peer = self._peer
        if hdr.srcSystem == peer.system_id and hdr.srcComponent == peer.component_id:
            self.note_traffic(now)

    def _retried(self) -> list[_Retried[Any]]:
        """The pending commands, reads and sets, in that order."""
        ops: list[_Retried[Any]] = [*self._commands.values()]
        for reads in self._reads.values():
            ops.extend(reads)
        ops.extend(self._sets.values())
        return ops

    def next_deadline(self) -> float:
        """Monotonic time at which :meth:`handle_timeout` next has work (may be inf)."""
        d = self._next_heartbeat
        peer = self._peer
        if peer.connected:
            d = min(d, peer.last_seen + self.link_timeout)
        elif self._has_pending():
            d = min(d, peer.last_seen + self.link_timeout + self.link_grace)
        for op in self._retried():
            d = min(d, op.deadline)
        if self._list is not None:
            d = min(d, self._list.deadline, self._list.overall_deadline)
        return d

    def handle_timeout(self, now: float) -> None:
        """Advance timers to ``now``: heartbeat, link loss, retries, timeouts."""
        if now >= self._next_heartbeat:
            self._outbox.append(mavlink.MAVLink_heartbeat_message(*_GCS_HEARTBEAT))
            if self._next_heartbeat == -math.inf or now - self._next_heartbeat > 1.0:
                self._next_heartbeat = now + self.heartbeat_interval
            else:
                self._next_heartbeat += self.heartbeat_interval
        peer = self._peer
        silent = now - peer.last_seen
        if peer.connected and silent >= self.link_timeout:
            peer.connected = False
            logger.warning(
                "autopilot %s: link lost (nothing received for %.1f s); pending operations "
                "wait up to %.0f s more",
                peer.system_id,
                silent,
                self.link_grace,
            )
            assert peer.system_id is not None
            self._events.append(LinkLost(peer.system_id, silent))
        lost = not peer.connected and peer.system_id is not None
        if lost and silent >= self.link_timeout + self.link_grace and self._has_pending():
            self.close(
                ConnectionLostError(
                    f"link to autopilot {peer.system_id} lost: nothing received for {silent:.1f} s"
                )
            )
        for op in self._retried():
            if now < op.deadline:
                continue
            retry = op.retry
            if (lost or silent >= retry.timeout) and not retry.in_progress:
                self._send(op, now, counted=False)  # the autopilot unheard: keep trying, uncounted
            elif retry.may_resend:
                self._send(op, now)
            else:
                self._forget(op)
                op._finish(None, op.exhausted(self._signing_hint()))
        lop = self._list
        if lop is not None and (now >= lop.deadline or now >= lop.overall_deadline):
            self._list_timeout(lop, now)

    def _send(self, op: _Retried[Any], now: float, *, counted: bool = True) -> None:
        confirmation = op.retry.send(now, counted=counted)
        self._outbox.append(op.message(self, confirmation))

    def _forget(self, op: _Retried[Any]) -> None:
        if isinstance(op, CommandOperation):
            self._commands.pop(op.command, None)
        elif isinstance(op, ParamSetOperation):
            self._sets.pop(op.name, None)
        elif isinstance(op, ParamReadOperation) and op in (reads := self._reads.get(op.name, [])):
            reads.remove(op)
            if not reads:
                del self._reads[op.name]

    def _signing_hint(self) -> str:
        """What to add to an unanswered request's error when the autopilot signs."""
        if not self.peer_signs:
            return ""
        return (
            "; the autopilot signs its packets (MAVLink 2 signing), so it may require signing "
            "and drop unsigned requests: connect with signing_key=... (the autopilot's key, "
            "e.g. signing_key_from_passphrase('...'); docs/transports.md#mavlink-2-signing)"
        )

    # ------------------------------------------------------------ commands

    def start_command(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        now: float,
        use_int: bool = False,
        frame: int = 0,
        target_component: int | None = None,
        timeout: float | None = None,
        attempts: int | None = None,
        progress: ProgressCallback | None = None,
    ) -> CommandOperation:
        """Send a command; the operation completes on its final ACK."""
        if not isinstance(command, int) or not 0 <= command <= 65535:
            raise ValueError(f"command must be an int 0..65535, got {command!r}")
        if len(params) > 7:
            raise ValueError(f"a command takes at most 7 params, got {len(params)}")
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        if use_int:
            for i in (4, 5):
                if math.isfinite(p[i]) and not -(2**31) <= p[i] < 2**31:
                    raise ValueError(f"COMMAND_INT param{i + 1} must fit int32, got {p[i]}")
        self._target()
        if command in self._commands:
            raise CommandBusyError(f"{command_name(command)} is already pending")
        comp = target_component if target_component is not None else self._peer.component_id
        retry = _retry(
            timeout, attempts, self.command_timeout, self.command_attempts, self.in_progress_timeout
        )
        op = CommandOperation(retry, command, p, use_int, frame, comp or 0, progress, now)
        self._commands[command] = op
        self._send(op, now)
        return op

    def _on_command_ack(self, msg: Message, now: float) -> None:
        op = self._commands.get(msg.command)
        if op is None:
            return
        hdr = msg._header
        peer = self._peer
        if hdr.srcSystem != peer.system_id:
            return
        if op.target_component != 0 and hdr.srcComponent != op.target_component:
            return
        tsys = getattr(msg, "target_system", 0)
        tcomp = getattr(msg, "target_component", 0)
        if tsys not in (0, self.source_system) or tcomp not in (0, self.source_component):
            return
        result = int(msg.result)
        progress = int(msg.progress) if msg.progress is not None else None
        if result == MAV_RESULT_IN_PROGRESS:
            op.retry.progress(now)
            op.last_progress = progress
            _report(op.progress, float(progress) if progress not in (None, 255) else math.nan)
            return
        del self._commands[op.command]
        res = CommandResult(
            command=op.command,
            result=result,
            progress=op.last_progress,
            result_param2=int(getattr(msg, "result_param2", 0) or 0),
            attempts=op.attempts,
        )
        if result == MAV_RESULT_ACCEPTED:
            op._finish(res, None)
        else:
            texts = [t.strip() for ts, t, _id in peer.texts if ts >= op.started]
            err = CommandRejectedError(op.name, result, "; ".join(texts))
            err.attempts = op.attempts
            op._finish(None, err)

    def cancel_command(self, command: int) -> None:
        """Forget a pending command (its operation fails with ``CancelledError``-free error)."""
        op = self._commands.pop(command, None)
        if op is not None:
            op._finish(None, CommandTimeoutError(op.name, 0.0, op.attempts))

    # ------------------------------------------------------------ parameters

    def _target(self) -> tuple[int, int]:
        sysid = self._peer.system_id
        if sysid is None:
            raise NotConnectedError("no autopilot discovered yet; wait for a heartbeat first")
        comp = self._peer.component_id
        return sysid, comp if comp is not None else 1

    def start_param_read(
        self, name: str, *, now: float, timeout: float | None = None, attempts: int | None = None
    ) -> ParamReadOperation:
        """Read one parameter by name."""
        _check_param_name(name)
        self._target()
        op = ParamReadOperation(
            _retry(timeout, attempts, self.param_timeout, self.param_attempts), name
        )
        self._reads.setdefault(name, []).append(op)
        self._send(op, now)
        return op

    def start_param_set(
        self,
        name: str,
        value: float,
        param_type: int,
        *,
        now: float,
        timeout: float | None = None,
        attempts: int | None = None,
    ) -> ParamSetOperation:
        """Set a parameter of a known type; completes on the echo with the new value."""
        _check_param_name(name)
        if param_type not in _INT_FORMATS and param_type != PARAM_TYPE_REAL32:
            raise ValueError(f"unsupported parameter type {param_type} for {name!r}")
        encode_param_value(value, param_type, self.param_encoding)  # validates
        self._target()
        if name in self._sets:
            raise CommandBusyError(f"a set of {name!r} is already pending")
        retry = _retry(timeout, attempts, self.param_timeout, self.param_attempts)
        op = ParamSetOperation(retry, name, float(value), param_type)
        self._sets[name] = op
        self._send(op, now)
        return op

    def start_param_list(
        self,
        *,
        now: float,
        timeout: float = 60.0,
        progress: ProgressCallback | None = None,
    ) -> ParamListOperation:
        """Download every parameter; completes with ``{name: value}``."""
        self._target()
        if self._list is not None:
            raise CommandBusyError("a parameter list download is already running")
        retry = CommandRetry(
            max(self.param_timeout, self.list_gap_timeout) * 2, self.param_attempts
        )
        op = ParamListOperation(
            retry, self.list_gap_timeout, self.list_rounds, progress, now + timeout
        )
        self._list = op
        self._send_param_list(op, now)
        return op

    def _send_param_list(self, op: ParamListOperation, now: float) -> None:
        sysid, comp = self._target()
        self._outbox.append(mavlink.MAVLink_param_request_list_message(sysid, comp))
        op.retry.send(now)

    def _list_timeout(self, op: ParamListOperation, now: float) -> None:
        if now >= op.overall_deadline:
            self._finish_list(op, complete=False)
            return
        if op.count is None:
            if op.retry.may_resend:
                self._send_param_list(op, now)
            else:
                self._finish_list(op, complete=False)
            return
        missing = [i for i in range(op.count) if i not in op.values]
        if not missing:
            self._finish_list(op, complete=True)
            return
        # a round that recovered some of the missing values does not count: over a lossy
        # link the list converges round by round (bounded by the overall deadline)
        progressed = op.last_missing is not None and len(missing) < op.last_missing
        op.last_missing = len(missing)
        if not progressed:
            if op.rounds >= op.rounds_max:
                self._finish_list(op, complete=False)
                return
            op.rounds += 1
        sysid, comp = self._target()
        logger.debug("param list: re-requesting %d missing indices", len(missing))
        for index in missing:
            self._outbox.append(mavlink.MAVLink_param_request_read_message(sysid, comp, b"", index))
        op.retry.deadline = now + op.gap_timeout + 0.002 * len(missing)

    def _finish_list(self, op: ParamListOperation, *, complete: bool) -> None:
        self._list = None
        if complete:
            assert op.count is not None
            values = dict(op.values[i] for i in range(op.count))
            values.pop(HASH_CHECK_PARAM, None)  # PX4's list checksum is not a parameter
            op._finish(values, None)
            return
        total = "unknown" if op.count is None else op.count
        error = ParameterError(
            f"parameter list incomplete: got {len(op.values)} of {total} after {op.rounds} "
            "re-request round(s); the link may be lossy or down"
        )
        op._finish(None, error)

    def _on_param_value(self, msg: Message, now: float) -> None:
        hdr = msg._header
        peer = self._peer
        if hdr.srcSystem != peer.system_id or (
            peer.component_id is not None and hdr.srcComponent != peer.component_id
        ):
            return
        name = _param_name(msg.param_id)
        ptype = int(msg.param_type)
        raw_bytes = _param_value_bytes(msg)
        value = decode_param_value(msg.param_value, ptype, self.param_encoding, raw_bytes)
        index = int(msg.param_index)
        count = int(msg.param_count)
        old = self.params.get(name)
        known = old.index if index == PARAM_INDEX_NONE and old is not None else index
        self.params[name] = ParamEntry(name, value, ptype, known, count)
        if index != PARAM_INDEX_NONE:
            self.param_count = count
        reads = self._reads.pop(name, None)
        if reads:
            for rop in reads:
                rop._finish(self.params[name], None)
        sop = self._sets.get(name)
        if sop is not None:
            sop.last_echo = value
            if _values_match(value, sop.value, sop.param_type):
                del self._sets[name]
                sop._finish(self.params[name], None)
        lop = self._list
        if lop is not None and index != PARAM_INDEX_NONE and index < count:
            lop.count = count
            if index not in lop.values:
                lop.values[index] = (name, value)
                _report(lop.progress, len(lop.values) / count)
            lop.retry.deadline = now + lop.gap_timeout
            if len(lop.values) >= count and all(i in lop.values for i in range(count)):
                self._finish_list(lop, complete=True)

    # ------------------------------------------------------------ heartbeat & co

    def _on_heartbeat(self, msg: Message, now: float) -> None:
        hdr = msg._header
        peer = self._peer
        if hdr.incompat_flags & _IFLAG_SIGNED and hdr.srcSystem == peer.system_id:
            self.peer_signs = True
        if peer.component_id is None:
            if not is_autopilot_heartbeat(msg):
                return
            if peer.system_id is not None and hdr.srcSystem != peer.system_id:
                return
            found = AutopilotDiscovered(hdr.srcSystem, hdr.srcComponent, msg.autopilot, msg.type)
            peer.system_id, peer.component_id, peer.autopilot, peer.vehicle_type = astuple(found)
            logger.info(
                "autopilot discovered: system %d component %d (autopilot %d, type %d)",
                *astuple(found),
            )
            self._events.append(found)
        elif hdr.srcSystem != peer.system_id or hdr.srcComponent != peer.component_id:
            return
        status = int(msg.system_status)
        if status == MAV_STATE_BOOT and peer.system_status not in (None, MAV_STATE_BOOT):
            self._reboot("heartbeat status went back to BOOT")
        peer.system_status = status
        peer.autopilot = msg.autopilot
        peer.last_heartbeat = now
        peer.last_seen = now
        if not peer.connected:
            peer.connected = True
            assert peer.system_id is not None
            self._events.append(LinkRestored(peer.system_id))

    def observe_boot_time(self, time_boot_ms: int) -> None:
        """Feed the autopilot's boot clock (ms); a jump backwards means a reboot."""
        last = self._peer.boot_ms
        self._peer.boot_ms = time_boot_ms
        if last is not None and time_boot_ms + 1000 < last:
            self._reboot(f"boot time went back from {last} ms to {time_boot_ms} ms")

    def _reboot(self, reason: str) -> None:
        peer = self._peer
        logger.warning("autopilot %s rebooted (%s)", peer.system_id, reason)
        peer.capabilities = None
        peer.flight_sw_version = None
        self.params.clear()
        self.param_count = None
        assert peer.system_id is not None
        self._events.append(RebootDetected(peer.system_id, reason))

    def _on_autopilot_version(self, msg: Message, now: float) -> None:
        hdr = msg._header
        peer = self._peer
        if hdr.srcSystem != peer.system_id or hdr.srcComponent != peer.component_id:
            return
        peer.capabilities = int(msg.capabilities)
        peer.flight_sw_version = int(msg.flight_sw_version)
        self._events.append(CapabilitiesReceived(peer.capabilities, peer.flight_sw_version))

    def _on_statustext(self, msg: Message, now: float) -> None:
        hdr = msg._header
        if hdr.srcSystem != self._peer.system_id:
            return
        text = msg.text
        if isinstance(text, bytes):
            text = text.decode("utf-8", "replace")
        text = str(text).split("\x00", 1)[0]
        chunk_id = int(getattr(msg, "id", 0) or 0)
        texts = self._peer.texts
        if chunk_id and texts and texts[-1][2] == chunk_id:
            # a continuation chunk of a long text (PX4 splits texts over 50 chars)
            ts, head, _ = texts[-1]
            texts[-1] = (ts, head + text, chunk_id)
        elif text.strip():
            texts.append((now, text, chunk_id))

    def _has_pending(self) -> bool:
        return bool(self._commands or self._sets or self._reads or self._list is not None)

    def note_traffic(self, now: float) -> bool:
        """A message from the bound autopilot arrived; True when it restored a lost link."""
        peer = self._peer
        peer.last_seen = now
        if peer.connected or peer.last_heartbeat == -math.inf:
            return False
        peer.connected = True
        assert peer.system_id is not None
        logger.info("autopilot %s: link restored", peer.system_id)
        self._events.append(LinkRestored(peer.system_id))
        return True

    def silence(self, now: float) -> float:
        """Seconds since the bound autopilot last sent anything (inf: never)."""
        return now - self._peer.last_seen

    def close(self, error: BaseException) -> None:
        """Fail every pending operation with ``error`` (link lost, transport closing)."""
        ops: list[Operation[Any]] = [*self._retried()]
        if self._list is not None:
            ops.append(self._list)
        self._commands.clear()
        self._sets.clear()
        self._reads.clear()
        self._list = None
        for op in ops:
            op._finish(None, error)
