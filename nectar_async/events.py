"""Flight events: what the drone decided or did, for recorders and plots.

The vehicle core publishes :class:`FlightEvent` s on ``drone.events``, an
:class:`EventStream` (lossless per-reader fan-out). This module sits below the
vehicle core (it imports only the standard library and anyio), so the core can
publish without knowing about recorders; :mod:`nectar_async.recording`
consumes the stream.
"""

from __future__ import annotations

import logging
import time
import weakref
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import anyio

__all__ = ["EventReader", "EventStream", "FlightEvent"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class FlightEvent:
    """One thing the drone decided or did, for the flight recorder.

    Published by the vehicle core on ``drone.events`` (an :class:`EventStream`,
    so no event is lost; a Topic works too, conflated). Suggested kinds and
    fields (ENU metres, radians, m/s, like the rest of the core):

    * ``"target"``: ``x``, ``y``, ``z``, ``yaw`` (world ENU target of a move),
      ``method``, ``reference``;
    * ``"pid"``: ``vx``, ``vy``, ``vz``, ``yaw_rate`` (velocity command) and
      ``ex``, ``ey``, ``ez``, ``eyaw`` (errors);
    * ``"phase"``: ``name`` (``"arming"``, ``"climb"``, ``"settled"``,
      ``"landing"``, ``"landed"``, ...);
    * ``"setpoint"``: a position setpoint sent to the FCU.

    Args:
        kind: Short lowercase name of the event kind.
        data: Flat mapping of scalar fields (float, str or None).
        timestamp: ``time.monotonic()`` when it happened (see :meth:`now`).
    """

    kind: str
    data: Mapping[str, float | str | None] = field(default_factory=lambda: MappingProxyType({}))
    timestamp: float = 0.0

    def __post_init__(self) -> None:
        if not self.kind or not isinstance(self.kind, str):
            raise ValueError(f"FlightEvent.kind must be a non-empty string, got {self.kind!r}")
        if self.kind in ("meta",):
            raise ValueError("FlightEvent.kind 'meta' is reserved for the file header")
        for key, value in self.data.items():
            if not isinstance(key, str):
                raise ValueError(f"FlightEvent.data keys must be strings, got {key!r}")
            if key in ("t", "kind"):
                raise ValueError(f"FlightEvent.data key {key!r} is reserved")
            if value is not None and not isinstance(value, str | int | float):
                raise ValueError(
                    f"FlightEvent.data[{key!r}] must be a float, str or None, got {value!r}"
                )
        # Freeze the mapping so a published event cannot change under a reader.
        object.__setattr__(self, "data", MappingProxyType(dict(self.data)))

    @classmethod
    def now(cls, kind: str, **data: float | str | None) -> FlightEvent:
        """An event stamped with the current monotonic time."""
        return cls(kind=kind, data=data, timestamp=time.monotonic())


class EventStream:
    """A lossless fan-out of :class:`FlightEvent` s for the drone's ``events``.

    Unlike a :class:`~nectar_async.telemetry.Topic` (latest value, conflated),
    every reader sees every event, in order: two events published in the same
    event-loop tick (a target and a phase change) both reach the recorder.
    Each ``async for`` over the stream is an independent reader with its own
    bounded buffer (``maxlen``); a reader that falls behind loses its oldest
    events and counts them in ``dropped`` (logged once), it never blocks
    :meth:`publish`. Readers are held weakly: an abandoned iterator costs nothing.
    """

    __slots__ = ("_closed", "_maxlen", "_readers", "name")

    def __init__(self, name: str = "events", *, maxlen: int = 4096) -> None:
        if maxlen < 1:
            raise ValueError(f"maxlen must be >= 1, got {maxlen}")
        self.name = name
        self._maxlen = maxlen
        self._readers: weakref.WeakSet[EventReader] = weakref.WeakSet()
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def readers(self) -> int:
        """How many readers are subscribed."""
        return len(self._readers)

    def publish(self, event: FlightEvent) -> None:
        """Deliver ``event`` to every reader (never blocks, never raises)."""
        if self._closed:
            return
        for reader in list(self._readers):
            reader._push(event)

    def close(self) -> None:
        """End every reader once it has drained its buffer; later publishes are ignored."""
        self._closed = True
        for reader in list(self._readers):
            reader._wake()

    def __aiter__(self) -> EventReader:
        reader = EventReader(self, self._maxlen)
        if not self._closed:
            self._readers.add(reader)
        return reader


class EventReader:
    """One reader of an :class:`EventStream` (what ``async for`` iterates)."""

    __slots__ = ("__weakref__", "_buffer", "_dropped", "_event", "_stream")

    def __init__(self, stream: EventStream, maxlen: int) -> None:
        self._stream = stream
        self._buffer: deque[FlightEvent] = deque(maxlen=maxlen)
        self._event: anyio.Event | None = None
        self._dropped = 0

    @property
    def dropped(self) -> int:
        """Events this reader lost because it fell more than ``maxlen`` behind."""
        return self._dropped

    def _push(self, event: FlightEvent) -> None:
        buf = self._buffer
        if len(buf) == buf.maxlen:
            if self._dropped == 0:
                _log.warning("%s reader fell behind: dropping oldest events", self._stream.name)
            self._dropped += 1
        buf.append(event)
        self._wake()

    def _wake(self) -> None:
        ev = self._event
        if ev is not None:
            self._event = None
            ev.set()

    def __aiter__(self) -> EventReader:
        return self

    async def __anext__(self) -> FlightEvent:
        while not self._buffer:
            if self._stream.closed:
                raise StopAsyncIteration
            ev = self._event
            if ev is None:
                ev = self._event = anyio.Event()
            await ev.wait()
        return self._buffer.popleft()
