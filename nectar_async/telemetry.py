"""Latest-value telemetry topics.

A :class:`Topic` holds the newest value of one telemetry kind. Publishing
replaces the whole object (readers never see a half-written value) and costs
O(1) whatever the number of readers. Readers are *conflated*: ``async for``
yields the newest value each time it is resumed, so a slow reader skips
intermediate values instead of building an unbounded backlog.

Rules:

* ``publish`` never blocks and never raises (it is called from the RX path);
* any number of concurrent ``async for`` readers; each sees values in order,
  possibly skipping some, never the same value twice;
* ``wait_for(predicate, timeout)`` returns the first value (current or
  future) that satisfies the predicate or raises ``TimeoutError``;
* ``close()`` ends every reader: iterators stop, waiters get
  :class:`~nectar_async.errors.TransportClosedError`.

A value may be published *unbuilt* (:meth:`Topic.publish_built`): the topic keeps the
function and arguments that build it and builds it when someone reads it, once (a
transport receiving thousands of messages a second builds only what is read). The
sequence, the timestamp and the wake-up of readers are those of a publish; the value a
reader gets is the one the publish would have stored (the builder must not fail and
must depend on its arguments only).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import anyio

from nectar_async.clock import Clock, system_clock
from nectar_async.errors import TransportClosedError

__all__ = ["Topic", "TopicIterator"]

T = TypeVar("T")


class Topic[T]:
    """The latest value of one telemetry kind, readable by any number of tasks."""

    __slots__ = (
        "_args",
        "_build",
        "_clock",
        "_closed",
        "_event",
        "_now",
        "_seq",
        "_stamp",
        "_value",
        "name",
    )

    def __init__(self, name: str, initial: T | None = None, *, clock: Clock = system_clock) -> None:
        self.name = name
        self._clock = clock
        self._now = clock.monotonic
        self._value: T | None = initial
        self._build: Callable[..., T] | None = None
        """Builds the latest value from ``_args`` when it is first read (None: built)."""
        self._args: tuple[Any, ...] = ()
        self._seq = 0 if initial is None else 1
        self._stamp = self._now() if initial is not None else 0.0
        self._event: anyio.Event | None = None
        self._closed = False

    def __repr__(self) -> str:
        return f"Topic({self.name!r}, value={self.value!r}, seq={self._seq})"

    # ------------------------------------------------------------------ writing

    def publish(self, value: T) -> None:
        """Replace the latest value and wake every waiting reader."""
        if self._closed:
            return
        self._value = value
        self._build = None
        # count it, stamp it, wake every waiting reader (inline: once per message received)
        self._seq += 1
        self._stamp = self._now()
        ev = self._event
        if ev is not None:
            self._event = None
            ev.set()

    def publish_built(self, build: Callable[..., T], args: tuple[Any, ...]) -> None:
        """Publish ``build(*args)``, built when it is first read (see the module
        docstring): a publish in every other respect."""
        if self._closed:
            return
        self._build = build
        self._args = args
        self._seq += 1  # (as in publish)
        self._stamp = self._now()
        ev = self._event
        if ev is not None:
            self._event = None
            ev.set()

    def _built(self) -> T | None:
        """Build the latest value now (it was published unbuilt)."""
        build = self._build
        if build is not None:
            self._value = build(*self._args)
            self._build = None
            self._args = ()
        return self._value

    def close(self) -> None:
        """End every reader; later publishes are ignored."""
        self._closed = True
        ev = self._event
        if ev is not None:
            self._event = None
            ev.set()

    # ------------------------------------------------------------------ reading

    @property
    def value(self) -> T | None:
        """The latest value, or None before the first one."""
        if self._build is None:
            return self._value
        return self._built()

    @property
    def sequence(self) -> int:
        """How many values have been published (0 before the first)."""
        return self._seq

    @property
    def timestamp(self) -> float:
        """The clock's ``monotonic()`` at the last publish (0.0 before the first)."""
        return self._stamp

    @property
    def closed(self) -> bool:
        return self._closed

    def age(self) -> float:
        """Seconds since the last publish (infinite before the first)."""
        if self._seq == 0:
            return float("inf")
        return self._now() - self._stamp

    def fresh(self, max_age: float) -> T | None:
        """The latest value if it was published at most ``max_age`` seconds ago, else None
        (``value`` and ``age()`` in one call: the 100 Hz pose readers ask this)."""
        if self._seq == 0 or self._now() - self._stamp > max_age:
            return None
        if self._build is None:
            return self._value
        return self._built()

    def get(self) -> T:
        """The latest value; ``LookupError`` if nothing has been published yet."""
        value = self.value
        if value is None:
            raise LookupError(f"telemetry topic {self.name!r} has no value yet")
        return value

    async def _wait_after(self, seq: int) -> None:
        while self._seq == seq and not self._closed:
            ev = self._event
            if ev is None:
                ev = self._event = anyio.Event()
            await ev.wait()

    async def next(self, timeout: float | None = None) -> T:
        """Wait for the next value published after this call."""
        seq = self._seq
        with self._clock.fail_after(timeout):
            await self._wait_after(seq)
        value = self.value
        if self._seq == seq or value is None:
            raise TransportClosedError(f"telemetry topic {self.name!r} was closed")
        return value

    async def wait_for(self, predicate: Callable[[T], bool], timeout: float | None) -> T:
        """First value (the current one included) for which ``predicate`` is true.

        Raises ``TimeoutError`` after ``timeout`` seconds (None: wait forever),
        :class:`TransportClosedError` if the topic closes first.
        """
        with self._clock.fail_after(timeout):
            while True:
                seq = self._seq
                value = self.value
                if value is not None and predicate(value):
                    return value
                if self._closed:
                    raise TransportClosedError(f"telemetry topic {self.name!r} was closed")
                await self._wait_after(seq)

    async def wait_value(self, timeout: float | None) -> T:
        """The current value, or the first one to arrive within ``timeout``."""
        return await self.wait_for(lambda _v: True, timeout)

    def __aiter__(self) -> TopicIterator[T]:
        return TopicIterator(self)


class TopicIterator[T]:
    """Conflated iterator over a topic: the current value first, then each newest."""

    __slots__ = ("_seen", "_topic")

    def __init__(self, topic: Topic[T]) -> None:
        self._topic = topic
        self._seen = 0

    def __aiter__(self) -> TopicIterator[T]:
        return self

    async def __anext__(self) -> T:
        topic = self._topic
        while True:
            if topic._seq > self._seen:
                value = topic.value
                if value is not None:
                    self._seen = topic._seq
                    return value
            if topic._closed:
                raise StopAsyncIteration
            await topic._wait_after(self._seen)
