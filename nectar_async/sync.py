"""The synchronous facade: the async drone, blocking, for simple scripts.

::

    import nectar_async.sync

    with nectar_async.sync.connect("tcp:127.0.0.1:5760") as drone:
        drone.takeoff(1.5)
        drone.move_to(x=2.0)
        for pose in drone.telemetry.local_pose(limit=3):
            print(pose.position)
        drone.land()

How it works:

* :func:`connect` takes exactly the arguments of :func:`nectar_async.connect`
  and returns a context manager giving a :class:`SyncDrone`.
* Every public member of the async drone class has a twin on the sync drone,
  generated from the async class (same name, signature, docstring, errors):
  a coroutine method becomes a blocking method, a property reads the same
  value, a telemetry :class:`~nectar_async.telemetry.Topic` becomes a
  :class:`SyncTopic` (``value``, ``get()``, blocking ``next()``/``wait_for()``,
  and sync iteration ``for v in topic(limit=..., timeout=...)``).
* The async core runs on **one** background event-loop thread (anyio's
  blocking portal) owned by a :class:`SyncRuntime`. All sync drones of a
  process share the default runtime; its thread starts with the first drone
  and stops when the last one closes (a reference count).
* **Ctrl-C** during a blocking call cancels the async operation, waits for its
  cleanup (a cancelled motion leaves the vehicle holding position) and then
  raises ``KeyboardInterrupt`` in the script, as it would for any blocking call.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import functools
import inspect
import logging
import signal
import threading
from collections.abc import Awaitable, Callable, Iterator
from contextlib import AbstractAsyncContextManager, AbstractContextManager
from types import TracebackType
from typing import Any, Self, TypeVar, cast, overload

import anyio
from anyio.from_thread import BlockingPortal, start_blocking_portal

from nectar_async.sync_types import SyncDroneAPI
from nectar_async.telemetry import Topic, TopicIterator
from nectar_async.transport.base import ProgressCallback, TransportTelemetry
from nectar_async.vehicle.connect import connect as _async_connect
from nectar_async.vehicle.connect import connect_all as _async_connect_all
from nectar_async.vehicle.drone import VehicleDrone
from nectar_async.vehicle.params import VehicleParams

__all__ = [
    "SyncConnection",
    "SyncDrone",
    "SyncFleetConnection",
    "SyncParams",
    "SyncRuntime",
    "SyncTelemetry",
    "SyncTopic",
    "connect",
    "connect_all",
    "sync_class",
]

logger = logging.getLogger(__name__)

T = TypeVar("T")

POLL_INTERVAL = 0.1
"""How often a blocked caller wakes up to notice Ctrl-C (s)."""
CANCEL_CLEANUP_TIMEOUT = 10.0
"""How long Ctrl-C waits for the cancelled operation to clean up (send its hold) (s)."""
CLOSE_TIMEOUT = 30.0
"""How long closing a drone may take before the facade gives up waiting (s)."""


# =========================================================================== runtime


def _block_sigint_in_this_thread() -> None:
    """Let SIGINT reach the main thread only (threads started from here inherit it)."""
    pthread_sigmask = getattr(signal, "pthread_sigmask", None)
    if pthread_sigmask is not None:
        pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})


class SyncRuntime:
    """One background event-loop thread that runs the async core for sync callers.

    Reference-counted: :meth:`acquire` starts the thread on first use,
    :meth:`release` stops it when the count returns to zero. Thread-safe.
    Most scripts never create one: :func:`connect` uses :meth:`shared`.
    Create your own to isolate a group of drones on their own thread::

        runtime = SyncRuntime()
        with runtime.connect(url) as drone:
            ...
    """

    def __init__(self, *, backend: str = "asyncio") -> None:
        self._backend = backend
        self._lock = threading.Lock()
        self._users = 0
        self._portal_cm: AbstractContextManager[BlockingPortal] | None = None
        self._portal: BlockingPortal | None = None

    @staticmethod
    def shared() -> SyncRuntime:
        """The process-wide runtime used by :func:`connect` (no thread while unused)."""
        return _SHARED_RUNTIME

    @property
    def users(self) -> int:
        """How many drones (or other users) hold the runtime."""
        return self._users

    @property
    def running(self) -> bool:
        """True while the event-loop thread runs."""
        return self._portal is not None

    def acquire(self) -> BlockingPortal:
        """Take a reference; starts the event-loop thread if needed."""
        with self._lock:
            if self._portal is None:
                cm = start_blocking_portal(self._backend, name="nectar-async sync")
                portal = cm.__enter__()
                try:
                    portal.call(_block_sigint_in_this_thread)
                except BaseException:
                    cm.__exit__(None, None, None)
                    raise
                self._portal_cm, self._portal = cm, portal
                logger.debug("sync runtime: event-loop thread started")
            self._users += 1
            return self._portal

    def release(self) -> None:
        """Drop a reference; the thread stops with the last one."""
        with self._lock:
            if self._users <= 0:
                raise RuntimeError("SyncRuntime.release() without a matching acquire()")
            self._users -= 1
            if self._users or self._portal_cm is None:
                return
            cm, self._portal_cm, self._portal = self._portal_cm, None, None
        cm.__exit__(None, None, None)
        logger.debug("sync runtime: event-loop thread stopped")

    @property
    def portal(self) -> BlockingPortal:
        portal = self._portal
        if portal is None:
            raise RuntimeError("the sync runtime is not running (no drone is connected)")
        return portal

    # ------------------------------------------------------------------ blocking calls

    @overload
    def run(self, fn: Callable[..., Awaitable[T]], /, *args: Any, **kwargs: Any) -> T: ...

    @overload
    def run(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> T: ...

    def run(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Any:
        """Run ``fn(*args, **kwargs)`` on the event-loop thread and wait for its result.

        ``fn`` may be a coroutine function or a plain function. Exceptions
        propagate unchanged. On ``KeyboardInterrupt`` while waiting, the
        operation is cancelled, its cleanup awaited (bounded), and the
        ``KeyboardInterrupt`` re-raised.
        """
        _refuse_async_context(fn)
        portal = self.portal
        finished = threading.Event()

        async def runner() -> Any:
            try:
                result = fn(*args, **kwargs)
                if inspect.isawaitable(result):
                    return await result
                return result
            finally:
                finished.set()

        future = portal.start_task_soon(runner, name=getattr(fn, "__qualname__", None))
        try:
            _wait_future(future)
        except KeyboardInterrupt:
            future.cancel()
            if not _wait_event(finished, CANCEL_CLEANUP_TIMEOUT):
                logger.warning(
                    "interrupted %s did not finish its cleanup within %.0f s",
                    getattr(fn, "__qualname__", fn),
                    CANCEL_CLEANUP_TIMEOUT,
                )
            else:
                logger.info("%s interrupted (Ctrl-C)", getattr(fn, "__qualname__", fn))
            raise
        return future.result()

    def connect(self, url: str, **kwargs: Any) -> SyncConnection:
        """:func:`connect` on this runtime (same arguments as :func:`nectar_async.connect`)."""
        return SyncConnection(self, url, kwargs)


_SHARED_RUNTIME = SyncRuntime()


def _refuse_async_context(what: object) -> None:
    """Blocking from async code would freeze its event loop (or deadlock ours): refuse."""
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return
    name = getattr(what, "__qualname__", what)
    raise RuntimeError(
        f"the sync facade was called ({name}) from async code, which it would block; "
        "in async code use the async drone (nectar_async.connect / drone.async_drone)"
    )


def _wait_future(future: concurrent.futures.Future[Any]) -> None:
    """Wait for ``future`` in short slices, so a pending Ctrl-C is noticed promptly."""
    while not future.done():
        concurrent.futures.wait([future], timeout=POLL_INTERVAL)


def _wait_event(event: threading.Event, timeout: float) -> bool:
    deadline = timeout
    while deadline > 0:
        if event.wait(min(POLL_INTERVAL, deadline)):
            return True
        deadline -= POLL_INTERVAL
    return event.is_set()


# =========================================================================== topics


_END = object()


async def _next_value(iterator: TopicIterator[Any], timeout: float | None) -> Any:
    with anyio.fail_after(timeout):
        try:
            return await iterator.__anext__()
        except StopAsyncIteration:
            return _END


def _wrap_result(runtime: SyncRuntime, value: Any) -> Any:
    if isinstance(value, Topic):
        return SyncTopic(value, runtime)
    if isinstance(value, TransportTelemetry):
        return SyncTelemetry(value, runtime)
    if isinstance(value, VehicleParams):
        return SyncParams(value, runtime)
    return value


class SyncParams:
    """``drone.params`` for synchronous code: ``get`` / ``set`` / ``all``, blocking."""

    __slots__ = ("_params", "_runtime")

    def __init__(self, params: VehicleParams, runtime: SyncRuntime) -> None:
        self._params = params
        self._runtime = runtime

    def __repr__(self) -> str:
        return f"Sync{self._params!r}"

    def get(self, name: str, *, timeout: float | None = None) -> float:
        """The value of parameter ``name`` (see :meth:`VehicleParams.get`)."""
        return self._runtime.run(self._params.get, name, timeout=timeout)

    def set(self, name: str, value: float, *, timeout: float | None = None) -> float:
        """Set parameter ``name``; the echoed value (see :meth:`VehicleParams.set`)."""
        return self._runtime.run(self._params.set, name, value, timeout=timeout)

    def all(
        self, *, timeout: float | None = None, progress: ProgressCallback | None = None
    ) -> dict[str, float]:
        """Every parameter (see :meth:`VehicleParams.all`)."""
        return self._runtime.run(self._params.all, timeout=timeout, progress=progress)


class _SyncTopicBase[T]:
    __slots__ = ("_runtime", "_topic")

    def __init__(self, topic: Topic[T], runtime: SyncRuntime) -> None:
        self._topic = topic
        self._runtime = runtime

    @property
    def async_topic(self) -> Topic[T]:
        """The underlying async topic (use it from async code only)."""
        return self._topic

    def __repr__(self) -> str:
        return f"Sync{self._topic!r}"

    def __call__(self, *, limit: int | None = None, timeout: float | None = None) -> Iterator[T]:
        """Iterate the topic synchronously: the current value first, then each newest.

        Conflated like ``async for``: a slow loop skips values, never lags.

        Args:
            limit: Stop after this many values (None: until the topic closes).
            timeout: Longest wait for each next value (s); ``TimeoutError`` after it.
        """
        if limit is not None and limit < 0:
            raise ValueError(f"limit must be >= 0, got {limit}")
        if timeout is not None and not timeout > 0:
            raise ValueError(f"timeout must be > 0 s, got {timeout}")
        return self._iterate(limit, timeout)

    def _iterate(self, limit: int | None, timeout: float | None) -> Iterator[T]:
        iterator = TopicIterator(self._topic)
        count = 0
        while limit is None or count < limit:
            value = self._runtime.run(_next_value, iterator, timeout)
            if value is _END:
                return
            count += 1
            yield cast(T, value)

    def __iter__(self) -> Iterator[T]:
        return self._iterate(None, None)


def _make_sync_topic_class() -> type[_SyncTopicBase[Any]]:
    namespace: dict[str, Any] = {"__slots__": (), "__module__": __name__}
    for name, attr in public_members(Topic):
        if name in _SyncTopicBase.__dict__:
            continue
        if isinstance(attr, property):
            namespace[name] = _forward_property(name, attr, "_topic", wrap=False)
        elif inspect.ismemberdescriptor(attr) or not callable(attr):
            namespace[name] = _forward_data(name, "_topic")
        elif inspect.iscoroutinefunction(attr):
            namespace[name] = _blocking_method(name, attr, "_topic")
        elif callable(attr):
            # reads (age, get) are safe from any thread; publish/close are the
            # event loop's business: run those there.
            on_loop = name in ("publish", "close")
            namespace[name] = _plain_method(name, attr, "_topic", on_loop=on_loop)
    namespace["__doc__"] = (
        "A telemetry topic for sync code: the same members as "
        ":class:`~nectar_async.telemetry.Topic`, blocking where those await; "
        "``for v in topic(limit=..., timeout=...)`` iterates it."
    )
    return type("SyncTopic", (_SyncTopicBase,), namespace)


class SyncTelemetry:
    """Every telemetry topic of a vehicle, as :class:`SyncTopic` s (``telemetry.local_pose``)."""

    __slots__ = ("_cache", "_runtime", "_telemetry")

    def __init__(self, telemetry: TransportTelemetry, runtime: SyncRuntime) -> None:
        self._telemetry = telemetry
        self._runtime = runtime
        self._cache: dict[str, Any] = {}

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        cached = self._cache.get(name)
        if cached is not None:
            return cached
        value = getattr(self._telemetry, name)
        if isinstance(value, Topic):
            wrapped = SyncTopic(value, self._runtime)
            self._cache[name] = wrapped
            return wrapped
        if callable(value):
            raise AttributeError(f"{name} is not a telemetry topic")
        return value

    def __dir__(self) -> list[str]:
        return sorted(set(super().__dir__()) | set(self._telemetry.topics()))

    def topics(self) -> dict[str, Any]:
        """Every topic by name (as :class:`SyncTopic` s)."""
        return {name: getattr(self, name) for name in self._telemetry.topics()}

    def __repr__(self) -> str:
        return f"SyncTelemetry({', '.join(self._telemetry.topics())})"


# =========================================================================== member generation


def public_members(cls: type) -> list[tuple[str, Any]]:
    """Public members of ``cls`` and its bases (the most derived definition wins)."""
    seen: dict[str, Any] = {}
    for klass in cls.__mro__:
        if klass is object:
            continue
        for name, attr in vars(klass).items():
            if name.startswith("_") or name in seen:
                continue
            seen[name] = attr
    return sorted(seen.items())


def _blocking_method(name: str, fn: Callable[..., Any], target: str) -> Callable[..., Any]:
    @functools.wraps(fn)
    def method(self: Any, *args: Any, **kwargs: Any) -> Any:
        bound = getattr(getattr(self, target), name)
        return _wrap_result(self._runtime, self._runtime.run(bound, *args, **kwargs))

    return method


def _plain_method(
    name: str, fn: Callable[..., Any], target: str, *, on_loop: bool
) -> Callable[..., Any]:
    @functools.wraps(fn)
    def method(self: Any, *args: Any, **kwargs: Any) -> Any:
        bound = getattr(getattr(self, target), name)
        result = self._runtime.run(bound, *args, **kwargs) if on_loop else bound(*args, **kwargs)
        return _wrap_result(self._runtime, result)

    return method


def _forward_property(name: str, prop: property, target: str, *, wrap: bool) -> property:
    def fget(self: Any) -> Any:
        value = getattr(getattr(self, target), name)
        return _wrap_result(self._runtime, value) if wrap else value

    fset = None
    if prop.fset is not None:

        def fset(self: Any, value: Any) -> None:
            self._runtime.run(setattr, getattr(self, target), name, value)

    return property(fget, fset, doc=prop.__doc__)


def _forward_data(name: str, target: str) -> property:
    def fget(self: Any) -> Any:
        return _wrap_result(self._runtime, getattr(getattr(self, target), name))

    return property(fget, doc=f"``{name}`` of the async object.")


# =========================================================================== drones


class SyncDrone:
    """A drone for synchronous code: every public member of the async drone, blocking.

    Get one from :func:`connect`. The concrete class is generated per async
    drone class (``SyncArduPilotDrone``, ``SyncPx4Drone``) so its members
    match that class exactly; see :func:`sync_class`. Besides those members:

    * :attr:`async_drone`: the async drone underneath (for async code);
    * :attr:`runtime`: the :class:`SyncRuntime` running it;
    * :meth:`close`: disconnect (``with`` does it for you).
    """

    _OWN = frozenset({"async_drone", "close", "runtime"})
    """Members of the facade itself (not generated from the async class)."""

    def __init__(self, drone: VehicleDrone, runtime: SyncRuntime, connection: SyncConnection):
        self._drone = drone
        self._runtime = runtime
        self._connection = connection

    @property
    def async_drone(self) -> VehicleDrone:
        """The async drone this facade drives (use it from async code only)."""
        return self._drone

    @property
    def runtime(self) -> SyncRuntime:
        return self._runtime

    def close(self) -> None:
        """Disconnect: stop the drone's tasks and the transport (idempotent)."""
        self._connection.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self._drone.url}>"

    def __getattr__(self, name: str) -> Any:
        # Instance attributes of the async drone (``is_indoor``, ``pose_source``,
        # ``clock``...) are not class members, so they are forwarded here.
        if name.startswith("_"):
            raise AttributeError(name)
        return _wrap_result(self._runtime, getattr(self._drone, name))


@functools.cache
def sync_class(async_cls: type[VehicleDrone]) -> type[SyncDrone]:
    """The :class:`SyncDrone` subclass mirroring ``async_cls`` (cached per class)."""
    namespace: dict[str, Any] = {"__module__": __name__}
    for name, attr in public_members(async_cls):
        if name in SyncDrone._OWN:
            logger.warning("%s.%s is shadowed by the sync facade", async_cls.__name__, name)
            continue
        if isinstance(attr, property):
            namespace[name] = _forward_property(name, attr, "_drone", wrap=True)
        elif isinstance(attr, staticmethod | classmethod):
            namespace[name] = attr
        elif inspect.ismemberdescriptor(attr):
            namespace[name] = _forward_data(name, "_drone")
        elif inspect.iscoroutinefunction(attr):
            namespace[name] = _blocking_method(name, attr, "_drone")
        elif callable(attr):
            namespace[name] = _plain_method(name, attr, "_drone", on_loop=True)
        else:
            namespace[name] = _forward_data(name, "_drone")
    doc = async_cls.__doc__ or ""
    namespace["__doc__"] = f"Synchronous facade of :class:`{async_cls.__name__}`.\n\n{doc}"
    return type(f"Sync{async_cls.__name__}", (SyncDrone,), namespace)


class SyncConnection:
    """The context manager returned by :func:`connect`."""

    def __init__(self, runtime: SyncRuntime, url: str, kwargs: dict[str, Any]) -> None:
        # Validate the arguments here, in the caller's thread, before any I/O.
        self._async_cm: AbstractAsyncContextManager[Any] = self._make_async_cm(url, kwargs)
        self._runtime = runtime
        self.url = url
        self._lifecycle: concurrent.futures.Future[None] | None = None
        self._release: Callable[[], None] | None = None
        self._drone: Any = None

    def _make_async_cm(self, url: str, kwargs: dict[str, Any]) -> AbstractAsyncContextManager[Any]:
        return _async_connect(url, **kwargs)

    def _facade(self, entered: Any) -> Any:
        drone: VehicleDrone = entered
        return sync_class(type(drone))(drone, self._runtime, self)

    def open(self) -> SyncDroneAPI:
        """Connect and return the drone (``with`` calls this; pair it with ``close``)."""
        return cast(SyncDroneAPI, self._open())

    def _open(self) -> Any:
        if self._drone is not None:
            return self._drone
        if self._lifecycle is not None:
            raise RuntimeError("this connection was closed; call connect() again")
        _refuse_async_context(self.open)
        portal = self._runtime.acquire()
        entered: concurrent.futures.Future[tuple[Any, Callable[[], None]]]
        entered = concurrent.futures.Future()
        acm = self._async_cm

        async def lifecycle() -> None:
            # One task owns the whole `async with`, so the drone's task group
            # is entered and exited by the same task, as anyio requires.
            async with acm as drone:
                leave = anyio.Event()
                entered.set_result((drone, leave.set))
                await leave.wait()

        future = portal.start_task_soon(lifecycle, name=f"sync drone {self.url}")
        self._lifecycle = future
        try:
            while not entered.done() and not future.done():
                concurrent.futures.wait(
                    [entered, future],  # type: ignore[arg-type]
                    timeout=POLL_INTERVAL,
                    return_when=concurrent.futures.FIRST_COMPLETED,
                )
            if not entered.done():
                future.result()  # raises the connect error
                raise RuntimeError(f"connecting to {self.url} ended without a drone")
        except BaseException:
            future.cancel()
            _wait_done(future, CANCEL_CLEANUP_TIMEOUT)
            self._runtime.release()
            raise
        drone, leave = entered.result()
        self._release = leave
        facade = self._facade(drone)
        self._drone = facade
        return facade

    def close(self) -> None:
        """Leave the async context (stops the drone and the transport) and release the thread."""
        leave, self._release = self._release, None
        if leave is None:
            return
        future = self._lifecycle
        try:
            self._runtime.portal.call(leave)
            if future is not None and not _wait_done(future, CLOSE_TIMEOUT):
                logger.warning("closing %s took longer than %.0f s", self.url, CLOSE_TIMEOUT)
                future.cancel()
            if future is not None and future.done() and not future.cancelled():
                exc = future.exception()
                if exc is not None:
                    raise exc
        finally:
            self._drone = None
            self._runtime.release()

    def __enter__(self) -> SyncDroneAPI:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class SyncFleetConnection(SyncConnection):
    """The context manager returned by :func:`connect_all`: one sync drone per autopilot on
    one shared link. Closing it (or any of its drones) closes them all."""

    def _make_async_cm(self, url: str, kwargs: dict[str, Any]) -> AbstractAsyncContextManager[Any]:
        return _async_connect_all(url, **kwargs)

    def _facade(self, entered: Any) -> Any:
        drones: list[VehicleDrone] = entered
        return [sync_class(type(d))(d, self._runtime, self) for d in drones]

    def open(self) -> list[SyncDroneAPI]:  # type: ignore[override]
        """Connect and return the drones, sorted by system id."""
        return cast(list[SyncDroneAPI], self._open())

    def __enter__(self) -> list[SyncDroneAPI]:  # type: ignore[override]
        return self.open()


def connect_all(url: str, *, count: int, **kwargs: Any) -> SyncFleetConnection:
    """Connect to ``count`` vehicles on one link for synchronous code::

        with nectar_async.sync.connect_all("udpin://0.0.0.0:14540", count=3) as drones:
            for drone in drones:
                drone.takeoff(1.5)    # one after the other: each call blocks

    The arguments are those of :func:`nectar_async.connect_all`. Blocking calls run one at a
    time; fly vehicles *simultaneously* with the async API."""
    return SyncFleetConnection(SyncRuntime.shared(), url, {"count": count, **kwargs})


def _wait_done(future: concurrent.futures.Future[Any], timeout: float) -> bool:
    remaining = timeout
    while not future.done() and remaining > 0:
        concurrent.futures.wait([future], timeout=min(POLL_INTERVAL, remaining))
        remaining -= POLL_INTERVAL
    return future.done()


@functools.wraps(_async_connect)
def connect(*args: Any, **kwargs: Any) -> SyncConnection:
    url, rest = _split_url(args, kwargs)
    return SyncConnection(SyncRuntime.shared(), url, rest)


def _split_url(args: tuple[Any, ...], kwargs: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    bound = inspect.signature(_async_connect).bind(*args, **kwargs)
    arguments = dict(bound.arguments)
    url = arguments.pop("url")
    return url, arguments


connect.__signature__ = inspect.signature(_async_connect).replace(  # type: ignore[attr-defined]
    return_annotation="SyncConnection"
)
connect.__doc__ = (
    "Connect to one vehicle for synchronous code: ``with connect(url) as drone: ...``.\n\n"
    "Takes exactly the arguments of :func:`nectar_async.connect`; the drone's methods "
    "block until done. Ctrl-C during a blocking call cancels it (the vehicle holds) and "
    "raises ``KeyboardInterrupt``.\n\n" + (_async_connect.__doc__ or "")
)

SyncTopic = _make_sync_topic_class()
