"""Flight recording: the MAVLink stream as a ``.tlog`` and the drone's own view as JSON Lines.

Two recorders, both async context managers that own one writer task:

:class:`TlogWriter`
    The raw MAVLink stream of a link, both directions, in the standard
    telemetry-log layout that pymavlink, MAVProxy/MAVExplorer and
    QGroundControl read: every record is an 8-byte big-endian unsigned count
    of microseconds since the Unix epoch followed by one raw MAVLink packet.
    It is fed by the transport's raw listener
    (``transport.add_raw_listener(callback(packet, unix_time, incoming))``).

:class:`FlightRecorder`
    What the drone itself saw and decided, one JSON object per line: every
    value of the telemetry topics it subscribes to (``local_pose``, ``gps``,
    ``state``, ...) and every :class:`FlightEvent` of the drone's optional
    ``events`` stream (targets, PID outputs, sequencer phases). Each line has
    ``t`` (Unix seconds), ``kind`` and flat scalar fields, so the file loads
    directly into pandas (``pd.read_json(path, lines=True)``) or a
    spreadsheet. The first line is a ``"meta"`` record describing the file.

:func:`record_flight` starts both for a drone (or a bare transport) and
writes ``DIR/flight.tlog`` and ``DIR/flight.jsonl``::

    async with nectar_async.connect(url) as drone:
        async with record_flight(drone, "runs/today"):
            await drone.takeoff(1.5)
            await drone.land()

Neither recorder ever blocks the receive path: samples are appended to an
in-memory backlog (bounded; overflow is counted and logged, never silent) and
the writer task moves them to disk in a worker thread a few times per second.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import logging
import math
import os
import struct
import time
from collections import deque
from collections.abc import AsyncIterable, AsyncIterator, Callable, Iterable, Mapping
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Protocol, Self, runtime_checkable

import anyio
import anyio.abc

from nectar_async.errors import ConfigError
from nectar_async.events import EventReader, EventStream, FlightEvent
from nectar_async.telemetry import Topic
from nectar_async.types import (
    Attitude,
    BatteryState,
    DistanceReading,
    GeoPoint,
    GpsInfo,
    HomePosition,
    LocalPose,
    StatusText,
    Vec3,
    VehicleState,
)

__all__ = [
    "DEFAULT_TOPICS",
    "FLIGHT_FILE_FORMAT",
    "FLIGHT_FILE_VERSION",
    "EventReader",
    "EventStream",
    "FlightEvent",
    "FlightRecorder",
    "FlightRecording",
    "RawListener",
    "RawPacketSource",
    "TlogWriter",
    "flatten_sample",
    "record_flight",
    "tlog_record",
]

_log = logging.getLogger(__name__)

FLIGHT_FILE_FORMAT = "nectar-async-flight"
"""``format`` field of the ``meta`` line that opens a drone-view file."""
FLIGHT_FILE_VERSION = 1

DEFAULT_TOPICS: tuple[str, ...] = (
    "state",
    "local_pose",
    "vision_pose",
    "gps",
    "rel_alt",
    "rangefinder",
    "attitude",
    "landed_state",
    "battery",
    "home",
    "status_text",
)
"""Telemetry topics :class:`FlightRecorder` records unless told otherwise."""

_FLUSH_INTERVAL = 0.25
"""Seconds between two moves of the backlog to disk."""
_MAX_BACKLOG = 200_000
"""Records kept in memory when the disk falls behind; beyond that they are dropped (and counted)."""

RawListener = Callable[[bytes, float, bool], None]
"""``callback(packet, unix_time, incoming)``: one raw MAVLink packet seen on a link."""


@runtime_checkable
class RawPacketSource(Protocol):
    """Anything that reports every raw MAVLink packet it receives and sends.

    ``add_raw_listener`` may return a zero-argument callable that unregisters
    the listener; otherwise the source should offer ``remove_raw_listener``.
    """

    def add_raw_listener(self, callback: RawListener) -> object: ...


# FlightEvent / EventStream live in nectar_async.events (below the vehicle core).


# =========================================================================== sample flattening


def _scalar(value: object) -> float | int | str | bool | None:
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, enum.Enum):
        return value.name
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return str(value)


def _put_vec(out: dict[str, Any], prefix: str, vec: Vec3) -> None:
    out[f"{prefix}x"] = _scalar(vec.x)
    out[f"{prefix}y"] = _scalar(vec.y)
    out[f"{prefix}z"] = _scalar(vec.z)


def flatten_sample(value: object) -> dict[str, float | int | str | bool | None]:
    """Flat scalar fields of one telemetry value, as written by :class:`FlightRecorder`.

    ``LocalPose`` becomes ``x y z yaw vx vy vz roll pitch``; ``GeoPoint``
    ``lat lon alt amsl rel_alt`` (``alt`` is the ellipsoid height); a plain
    number ``value``; enums their name; a mapping of distance readings one
    ``<orientation>_<id>`` distance per sensor; other dataclasses their fields
    (nested vectors flattened with a prefix).
    """
    out: dict[str, Any] = {}
    if isinstance(value, LocalPose):
        _put_vec(out, "", value.position)
        out["yaw"] = _scalar(value.yaw)
        _put_vec(out, "v", value.velocity)
        out["roll"] = _scalar(value.roll)
        out["pitch"] = _scalar(value.pitch)
    elif isinstance(value, GeoPoint):
        out["lat"] = _scalar(value.latitude)
        out["lon"] = _scalar(value.longitude)
        out["alt"] = _scalar(value.altitude)
        out["amsl"] = _scalar(value.amsl)
        out["rel_alt"] = _scalar(value.relative_altitude)
    elif isinstance(value, HomePosition):
        out["lat"] = _scalar(value.point.latitude)
        out["lon"] = _scalar(value.point.longitude)
        out["alt"] = _scalar(value.point.altitude)
        out["amsl"] = _scalar(value.point.amsl)
        _put_vec(out, "", value.local)
    elif isinstance(value, VehicleState):
        out["connected"] = value.connected
        out["armed"] = value.armed
        out["mode"] = value.mode
        out["system_status"] = _scalar(value.system_status)
        out["firmware"] = _scalar(value.firmware)
        out["system_id"] = value.system_id
    elif isinstance(value, Attitude | BatteryState | GpsInfo | StatusText):
        for f in dataclasses.fields(value):
            if f.name != "timestamp":
                out[f.name] = _scalar(getattr(value, f.name))
    elif isinstance(value, Mapping):
        for key, reading in value.items():
            if isinstance(reading, DistanceReading):
                out[f"{reading.orientation.name.lower()}_{reading.sensor_id}"] = _scalar(
                    reading.distance
                )
            else:
                out[str(key)] = _scalar(reading)
    elif isinstance(value, enum.Enum | bool | int | float | str):
        out["value"] = _scalar(value)
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            if f.name == "timestamp":
                continue
            item = getattr(value, f.name)
            if isinstance(item, Vec3):
                _put_vec(out, f"{f.name}_", item)
            else:
                out[f.name] = _scalar(item)
    else:
        out["value"] = _scalar(value)
    return out


def _sample_monotonic(value: object) -> float | None:
    stamp = getattr(value, "timestamp", None)
    if isinstance(stamp, int | float) and not isinstance(stamp, bool) and stamp > 0:
        return float(stamp)
    return None


# =========================================================================== file sink


def _encode_tlog(items: list[Any]) -> bytes:
    return b"".join(items)


def _encode_jsonl(items: list[Any]) -> str:
    return "".join(json.dumps(row, allow_nan=False, separators=(",", ":")) + "\n" for row in items)


class _BackgroundFile:
    """A file written by one task from an in-memory backlog (never blocks the caller)."""

    def __init__(
        self,
        path: Path,
        *,
        mode: str,
        what: str,
        max_backlog: int,
        encode: Callable[[list[Any]], Any],
    ) -> None:
        if max_backlog < 1:
            raise ValueError(f"max_backlog must be >= 1, got {max_backlog}")
        self.path = path
        self._mode = mode
        self._what = what
        self._max_backlog = max_backlog
        self._encode = encode
        self._backlog: deque[Any] = deque()
        self._file: IO[Any] | None = None
        self._tg: anyio.abc.TaskGroup | None = None
        self._written = 0
        self._dropped = 0
        self._accepting = False
        self._error: OSError | None = None

    @property
    def error(self) -> OSError | None:
        """The write error that stopped the recording (None while it is fine)."""
        return self._error

    @property
    def written(self) -> int:
        return self._written

    @property
    def dropped(self) -> int:
        return self._dropped

    def push(self, item: Any) -> None:
        if not self._accepting:
            if self._error is not None:
                self._dropped += 1  # the file broke: count what it no longer takes
            return
        if len(self._backlog) >= self._max_backlog:
            if self._dropped == 0:
                _log.warning(
                    "%s %s: disk is falling behind, dropping records (backlog %d)",
                    self._what,
                    self.path,
                    self._max_backlog,
                )
            self._dropped += 1
            return
        self._backlog.append(item)

    async def open(self) -> None:
        self._file = await anyio.to_thread.run_sync(self._open_file)
        self._accepting = True
        self._tg = anyio.create_task_group()
        await self._tg.__aenter__()
        self._tg.start_soon(self._drain_loop, name=f"{self._what} writer {self.path.name}")

    def _open_file(self) -> IO[Any]:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        return open(self.path, self._mode)

    async def _drain_loop(self) -> None:
        while self._error is None:
            await anyio.sleep(_FLUSH_INTERVAL)
            await self._flush()

    async def _flush(self) -> None:
        """Move the backlog to the file; a write error stops the recording, never the caller.

        The writer task runs in the recorder's task group, whose scope spans the
        user's ``async with`` body: an exception escaping here would cancel the
        flight code (a full disk must not abort a landing).
        """
        f = self._file
        if not self._backlog or f is None or self._error is not None:
            return
        items = [self._backlog.popleft() for _ in range(len(self._backlog))]
        blob = self._encode(items)
        try:
            await anyio.to_thread.run_sync(f.write, blob)
        except OSError as exc:
            self._dropped += len(items)
            self._fail(exc)
            return
        self._written += len(items)

    def _fail(self, exc: OSError) -> None:
        if self._error is None:
            self._error = exc
            _log.error("%s %s: write failed, recording stopped: %s", self._what, self.path, exc)
        self._accepting = False
        self._dropped += len(self._backlog)
        self._backlog.clear()

    async def close(
        self,
        exc_type: type[BaseException] | None = None,
        exc: BaseException | None = None,
        tb: TracebackType | None = None,
    ) -> None:
        self._accepting = False
        tg, self._tg = self._tg, None
        try:
            if tg is not None:
                tg.cancel_scope.cancel()
                await tg.__aexit__(exc_type, exc, tb)
        finally:
            f = self._file
            if f is not None:
                with anyio.CancelScope(shield=True):
                    try:
                        await self._flush()
                        if self._error is None:
                            await anyio.to_thread.run_sync(f.flush)
                    except OSError as exc:
                        self._fail(exc)
                    finally:
                        self._file = None
                        try:
                            await anyio.to_thread.run_sync(f.close)
                        except OSError as exc:  # the last buffered bytes did not make it
                            self._fail(exc)
                if self._dropped:
                    _log.warning(
                        "%s %s: %d records were dropped", self._what, self.path, self._dropped
                    )
                _log.info("%s %s: %d records written", self._what, self.path, self._written)


# =========================================================================== tlog


_TLOG_STAMP = struct.Struct(">Q")


def tlog_record(packet: bytes, unix_time: float) -> bytes:
    """One ``.tlog`` record: 8-byte big-endian µs since the epoch + the raw packet."""
    if not math.isfinite(unix_time) or unix_time < 0:
        raise ValueError(f"tlog timestamp must be a finite unix time >= 0, got {unix_time!r}")
    return _TLOG_STAMP.pack(round(unix_time * 1e6)) + bytes(packet)


def _resolve_raw_source(source: object) -> RawPacketSource | None:
    if isinstance(source, RawPacketSource):
        return source
    transport = getattr(source, "transport", None)
    if isinstance(transport, RawPacketSource):
        return transport
    return None


def _subscribe_raw(source: RawPacketSource, callback: RawListener) -> Callable[[], None]:
    handle = source.add_raw_listener(callback)
    if callable(handle):
        return lambda: handle()
    remove = getattr(source, "remove_raw_listener", None)
    if callable(remove):
        return lambda: remove(callback)
    raise ConfigError(
        f"{type(source).__name__}.add_raw_listener returned no remover and the source has "
        "no remove_raw_listener(); the tlog writer could not detach cleanly"
    )


class _FileRecorder:
    """What both recorders report about the file they write."""

    _file: _BackgroundFile

    @property
    def path(self) -> Path:
        """The file being written."""
        return self._file.path

    @property
    def records_written(self) -> int:
        """Records (packets, lines) written to disk so far."""
        return self._file.written

    @property
    def dropped(self) -> int:
        """Records lost: the in-memory backlog was full, or the file broke (both logged)."""
        return self._file.dropped

    @property
    def write_error(self) -> OSError | None:
        """The I/O error (disk full, device gone) that stopped the recording, else None.

        A failing disk never disturbs the flight code: the recorder logs the
        error, stops writing and counts what it no longer takes as dropped.
        """
        return self._file.error


class TlogWriter(_FileRecorder):
    """Write every raw MAVLink packet of a link to a standard ``.tlog`` file.

    Args:
        path: Output file (parent directories are created; an existing file is replaced).
        source: A transport (or a drone whose ``transport`` is one) offering
            ``add_raw_listener``. ``None``: feed packets yourself with :meth:`write`.
        incoming: Record packets received from the vehicle.
        outgoing: Record packets this side sent (MAVProxy records both).
        max_backlog: Records buffered in memory while the disk is slow.

    Use as ``async with TlogWriter(path, transport) as tlog:``; leaving the
    block detaches the listener, writes what is buffered and closes the file.

    The log is of the *link*: when several vehicles share one connection (one
    UDP port for a fleet), it holds every vehicle's packets, as MAVProxy's
    would; ``nectar-async plot --system N`` picks one of them.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        source: object | None = None,
        *,
        incoming: bool = True,
        outgoing: bool = True,
        max_backlog: int = _MAX_BACKLOG,
    ) -> None:
        if not (incoming or outgoing):
            raise ValueError("TlogWriter needs at least one of incoming/outgoing")
        raw: RawPacketSource | None = None
        if source is not None:
            raw = _resolve_raw_source(source)
            if raw is None:
                raise ConfigError(
                    f"{type(source).__name__} offers no raw MAVLink stream "
                    "(add_raw_listener); a .tlog needs a MAVLink transport"
                )
        self._source = raw
        self._incoming = incoming
        self._outgoing = outgoing
        self._file = _BackgroundFile(
            Path(path), mode="wb", what="tlog", max_backlog=max_backlog, encode=_encode_tlog
        )
        self._detach: Callable[[], None] | None = None

    def write(self, packet: bytes, unix_time: float, incoming: bool = True) -> None:
        """Queue one packet (the raw-listener callback; never blocks, never raises on I/O)."""
        if incoming and not self._incoming:
            return
        if not incoming and not self._outgoing:
            return
        if not packet:
            return
        try:
            record = tlog_record(packet, unix_time)
        except ValueError:
            _log.debug("tlog: packet with invalid timestamp %r skipped", unix_time)
            return
        self._file.push(record)

    async def __aenter__(self) -> Self:
        await self._file.open()
        if self._source is not None:
            try:
                self._detach = _subscribe_raw(self._source, self.write)
            except BaseException:
                await self._file.close()
                raise
        _log.info("recording MAVLink stream to %s", self.path)
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        detach, self._detach = self._detach, None
        if detach is not None:
            detach()
        await self._file.close(exc_type, exc, tb)


# =========================================================================== drone view


class FlightRecorder(_FileRecorder):
    """Record the drone's own view of a flight to a JSON Lines file.

    Args:
        source: A drone or transport with a ``telemetry`` object whose
            attributes are :class:`~nectar_async.telemetry.Topic` s (as
            :class:`~nectar_async.transport.base.TransportTelemetry`), and
            optionally an ``events`` async iterable of :class:`FlightEvent`.
        path: Output ``.jsonl`` file (parent directories are created).
        topics: Telemetry topic names to record; names the source does not
            have are skipped with a debug log line. An unknown name in an
            explicit list raises ``ConfigError``.
        events: The event stream to record (default: ``source.events`` when
            present; ``False`` disables events). Each ``async for`` over it must
            be an independent reader (a :class:`~nectar_async.telemetry.Topic`
            is; note that a Topic is conflated, so events published within the
            same event-loop tick can be merged).
        meta: Extra fields for the ``meta`` line (url, vehicle name, ...).

    Each line: ``{"t": <unix s>, "kind": <topic name or event kind>, ...fields}``.
    Telemetry kinds are the topic names (``local_pose``, ``gps``, ``state``, ...);
    fields as :func:`flatten_sample` produces them.
    """

    def __init__(
        self,
        source: object,
        path: str | os.PathLike[str],
        *,
        topics: Iterable[str] | None = None,
        events: AsyncIterable[FlightEvent] | bool | None = None,
        meta: Mapping[str, str | float | None] | None = None,
        max_backlog: int = _MAX_BACKLOG,
    ) -> None:
        telemetry = getattr(source, "telemetry", None)
        if telemetry is None:
            raise ConfigError(
                f"{type(source).__name__} has no 'telemetry' attribute; "
                "FlightRecorder needs a drone or a transport"
            )
        explicit = topics is not None
        names = tuple(topics) if topics is not None else DEFAULT_TOPICS
        self._topics: dict[str, Topic[Any]] = {}
        for name in names:
            topic = getattr(telemetry, name, None)
            if isinstance(topic, Topic):
                self._topics[name] = topic
            elif explicit:
                raise ConfigError(f"telemetry has no topic {name!r}; cannot record it")
            else:
                _log.debug("flight recorder: telemetry has no topic %r, skipped", name)
        if events is None or events is True:
            found = getattr(source, "events", None)
            if events is True and found is None:
                raise ConfigError(f"{type(source).__name__} has no 'events' stream to record")
            self._events: AsyncIterable[FlightEvent] | None = found
        elif events is False:
            self._events = None
        else:
            self._events = events
        self._meta: dict[str, Any] = {
            "format": FLIGHT_FILE_FORMAT,
            "version": FLIGHT_FILE_VERSION,
            "topics": list(self._topics),
            "events": self._events is not None,
        }
        url = getattr(source, "url", None)
        if isinstance(url, str):
            self._meta["url"] = url
        if meta:
            self._meta.update({k: _scalar(v) for k, v in meta.items()})
        self._file = _BackgroundFile(
            Path(path),
            mode="w",
            what="flight recorder",
            max_backlog=max_backlog,
            encode=_encode_jsonl,
        )
        self._tg: anyio.abc.TaskGroup | None = None
        # Offset turning monotonic sample stamps into unix time.
        self._wall_offset = time.time() - time.monotonic()

    @property
    def topics(self) -> tuple[str, ...]:
        """Names of the topics being recorded."""
        return tuple(self._topics)

    def record(
        self, kind: str, fields: Mapping[str, Any], *, monotonic: float | None = None
    ) -> None:
        """Add one row (``kind`` plus flat scalar ``fields``); stamped now unless ``monotonic``."""
        if not kind or kind == "meta":
            raise ValueError(f"invalid record kind {kind!r}")
        if monotonic is not None and not math.isfinite(monotonic):
            # a NaN stamp would only fail later, in the writer task (JSON has no NaN)
            raise ValueError(f"record {kind!r}: monotonic stamp must be finite, got {monotonic!r}")
        stamp = time.time() if monotonic is None else monotonic + self._wall_offset
        row: dict[str, Any] = {"t": round(stamp, 6), "kind": kind}
        for key, value in fields.items():
            if key not in row:
                row[key] = _scalar(value)
        self._file.push(row)

    def record_event(self, event: FlightEvent) -> None:
        """Add one :class:`FlightEvent` row."""
        self.record(event.kind, event.data, monotonic=event.timestamp or None)

    async def _follow_topic(self, name: str, topic: Topic[Any]) -> None:
        async for value in topic:
            self.record(name, flatten_sample(value), monotonic=_sample_monotonic(value))

    async def _follow_events(self, events: AsyncIterable[FlightEvent]) -> None:
        async for event in events:
            if isinstance(event, FlightEvent):
                self.record_event(event)
            else:
                _log.debug("flight recorder: ignoring non-FlightEvent %r", event)

    async def __aenter__(self) -> Self:
        await self._file.open()
        self._meta["start"] = time.time()
        self._file.push({"t": round(self._meta["start"], 6), "kind": "meta", **self._meta})
        self._tg = anyio.create_task_group()
        await self._tg.__aenter__()
        for name, topic in self._topics.items():
            self._tg.start_soon(self._follow_topic, name, topic, name=f"record {name}")
        if self._events is not None:
            self._tg.start_soon(self._follow_events, self._events, name="record events")
        _log.info("recording flight view to %s (%s)", self.path, ", ".join(self._topics))
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        tg, self._tg = self._tg, None
        try:
            if tg is not None:
                tg.cancel_scope.cancel()
                await tg.__aexit__(exc_type, exc, tb)
        finally:
            await self._file.close(exc_type, exc, tb)


# =========================================================================== both at once


@dataclass(frozen=True, slots=True)
class FlightRecording:
    """What :func:`record_flight` is writing."""

    directory: Path
    view: FlightRecorder
    tlog: TlogWriter | None

    @property
    def view_path(self) -> Path:
        return self.view.path

    @property
    def tlog_path(self) -> Path | None:
        return None if self.tlog is None else self.tlog.path


@asynccontextmanager
async def record_flight(
    source: object,
    directory: str | os.PathLike[str],
    *,
    tlog: bool | None = None,
    tlog_name: str = "flight.tlog",
    view_name: str = "flight.jsonl",
    topics: Iterable[str] | None = None,
    meta: Mapping[str, str | float | None] | None = None,
) -> AsyncIterator[FlightRecording]:
    """Record a flight to ``directory``: ``flight.tlog`` and ``flight.jsonl``.

    Args:
        source: A connected drone (its ``transport`` provides the raw stream)
            or a transport.
        directory: Created if missing; existing files of the same names are replaced.
        tlog: ``None`` (default) writes the tlog when the transport offers a raw
            MAVLink stream and logs a warning otherwise; ``True`` requires it
            (``ConfigError`` if unavailable); ``False`` skips it.
        tlog_name: File name of the tlog inside ``directory``.
        view_name: File name of the drone-view file inside ``directory``.
        topics: Telemetry topics to record (see :class:`FlightRecorder`).
        meta: Extra fields of the ``meta`` line (see :class:`FlightRecorder`).
    """
    root = Path(directory)
    if await anyio.to_thread.run_sync(lambda: root.exists() and not root.is_dir()):
        raise ConfigError(f"recording directory {root} exists and is not a directory")
    for name in (tlog_name, view_name):
        if not name or Path(name).name != name:
            raise ValueError(f"recording file name must be a plain file name, got {name!r}")
    raw = _resolve_raw_source(source) if tlog is not False else None
    if tlog is True and raw is None:
        raise ConfigError(
            f"{type(source).__name__} offers no raw MAVLink stream; cannot write a .tlog"
        )
    if tlog is None and raw is None:
        _log.warning(
            "%s offers no raw MAVLink stream: recording the drone view only (no .tlog)",
            type(source).__name__,
        )
    recorder = FlightRecorder(source, root / view_name, topics=topics, meta=meta)
    writer = TlogWriter(root / tlog_name, raw) if raw is not None else None
    async with recorder:
        if writer is None:
            yield FlightRecording(root, recorder, None)
        else:
            async with writer:
                yield FlightRecording(root, recorder, writer)
