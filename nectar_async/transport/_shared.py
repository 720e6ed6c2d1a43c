"""What every transport does the same way, written once (ARCHITECTURE.md, "transport/")."""

from __future__ import annotations

import contextlib
import logging
import math
from abc import abstractmethod
from collections.abc import AsyncIterator, Awaitable, Callable, Mapping, Sequence
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import anyio

from nectar_async._tasks import BackgroundTaskGroup
from nectar_async.clock import Clock
from nectar_async.errors import (
    CapabilityNotSupportedError,
    CommandRejectedError,
    CommandTimeoutError,
    NotConnectedError,
    TransportClosedError,
)
from nectar_async.telemetry import Topic
from nectar_async.transport.base import LinkStats, SpeedKind, TransportTelemetry
from nectar_async.transport.common import StreamReader, stream_from
from nectar_async.transport.mavids import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_GRIPPER,
    MAV_CMD_DO_SET_ACTUATOR,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    SPEED_TYPE,
)
from nectar_async.types import (
    DistanceReading,
    Firmware,
    GeoPoint,
    SensorOrientation,
    VehicleState,
    require_finite,
)

if TYPE_CHECKING:  # the mavlink package imports this module
    from nectar_async.transport.mavlink.modes import ModeCodec

__all__ = ["TOPIC_RATES", "CommandActions", "TransportBase", "merge_distance"]

logger = logging.getLogger(__name__)

TOPIC_RATES: Mapping[str, float] = MappingProxyType(
    {
        "attitude": 30.0,
        "local_pose": 30.0,
        "gps": 10.0,
        "gps_info": 5.0,
        "battery": 2.0,
        "landed_state": 5.0,
        "home": 1.0,
        "distance_sensors": 10.0,
    }
)
"""Telemetry rates (Hz) a transport that sets rates by topic asks for on binding (ArduPilot
sends nothing until asked; neither MAVSDK nor MAVROS asks on its own)."""


def merge_distance(
    sensors: dict[int, DistanceReading],
    reading: DistanceReading,
    publish: Callable[[Topic[Any], object], None],
    telemetry: TransportTelemetry,
) -> None:
    """One sensor's reading into the map of all (by id); a downward one feeds ``rangefinder``."""
    sensors[reading.sensor_id] = reading
    publish(telemetry.distance_sensors, MappingProxyType(dict(sensors)))
    if reading.orientation is SensorOrientation.DOWN:
        publish(telemetry.rangefinder, reading.distance)


# ---------------------------------------------------------------------------- the base


class TransportBase:
    """The shared half of a transport (mixed in before the contract's ABC). A subclass opens
    its wire in ``start`` between :meth:`_check_startable` and :meth:`_start_tasks`, closes
    it in ``stop`` after :meth:`_stop_tasks`, then :meth:`_close_telemetry`."""

    STATE_SOURCE = "heartbeat"
    """What shows the vehicle's state on this transport (for log and error texts)."""
    LINK_TIMEOUT: float = 3.0
    """Seconds without anything from the vehicle before the link counts as lost."""
    WATCHDOG_PERIOD: float = 0.25

    def __init__(
        self,
        url: str,
        clock: Clock,
        *,
        link_timeout: float | None = None,
        arm_confirm_timeout: float = 2.5,
        stream_buffer: int = 1024,
        firmware: Firmware | None = None,
        codec: ModeCodec | None = None,
    ) -> None:
        self._url = url
        self._clock = self.clock = clock
        self.telemetry = TransportTelemetry(clock)
        self._sinks: list[StreamReader] = []
        self._stream_buffer = stream_buffer
        self._link_timeout = self.LINK_TIMEOUT if link_timeout is None else float(link_timeout)
        self._arm_confirm_timeout = arm_confirm_timeout
        self._tg: BackgroundTaskGroup | None = None
        self._running = False
        self._closed = False
        self._firmware: Firmware | None = firmware
        self._codec: ModeCodec | None = codec
        self._sysid: int | None = None
        self._connected = False
        self._last_rx = -math.inf
        self._received = 0
        self._sent = 0
        self._rejected = 0
        self._last_state: VehicleState | None = None
        self._sensors: dict[int, DistanceReading] = {}
        self._streams_pending = False
        self._streams_task_running = False
        self._streams_requested = anyio.Event()

    # ------------------------------------------------------------- identity

    @property
    def url(self) -> str:
        return self._url

    @property
    def is_running(self) -> bool:
        return self._running

    @property
    def is_connected(self) -> bool:
        return self._running and self._connected

    def silence(self) -> float:
        """Seconds since the vehicle last sent anything (inf: never)."""
        return max(0.0, self._clock.monotonic() - self._last_rx)

    @property
    def firmware(self) -> Firmware | None:
        return self._firmware

    @property
    def system_id(self) -> int | None:
        return self._sysid

    @property
    def mode_codec(self) -> ModeCodec | None:
        """The mode-name codec of the firmware (None before it is known)."""
        return self._codec

    def link_stats(self) -> LinkStats:
        return LinkStats(received=self._received, sent=self._sent, malformed=self._rejected)

    # ------------------------------------------------------------- telemetry out

    def _pub(self, topic: Topic[Any], value: object) -> None:
        topic.publish(value)
        if self._sinks:
            name = topic.name
            for sink in self._sinks:
                sink.push(name, value)

    def stream(self) -> AsyncIterator[tuple[str, object]]:
        return stream_from(self._sinks, self._stream_buffer, lambda: self._running)

    def _merge_distance(self, reading: DistanceReading) -> None:
        merge_distance(self._sensors, reading, self._pub, self.telemetry)

    def _publish_state(self, state: VehicleState) -> None:
        self._last_state = state
        self._pub(self.telemetry.state, state)

    def _publish_disconnected(self, now: float) -> None:
        """The last state again, not connected (nothing when none was seen)."""
        last = self._last_state
        if last is None:
            return
        self._publish_state(VehicleState(False, last.armed, last.mode, last.system_status,
                                         self._firmware, self._sysid or 0, now))  # fmt: skip

    # ------------------------------------------------------------- lifecycle

    def _check_startable(self) -> bool:
        """True when already running (``start`` returns); raises once stopped."""
        if self._running:
            return True
        if self._closed:
            raise TransportClosedError("a stopped transport cannot be restarted; create a new one")
        return False

    async def _start_tasks(self, *tasks: tuple[Callable[[], Awaitable[Any]], str]) -> None:
        """Open the task group (only :meth:`_stop_tasks` ends it, docs/behaviour.md#on-exit),
        mark the transport running, start ``tasks`` (function, what it does: for the log)."""
        tg = BackgroundTaskGroup()
        await tg.__aenter__()
        self._tg = tg
        self._running = True
        for fn, what in tasks:
            self._spawn(fn, what)

    def _spawn(self, fn: Callable[[], Awaitable[Any]], what: str) -> None:
        if self._tg is not None:
            self._tg.start_soon(self._guarded, fn, what)

    async def _guarded(self, task: Callable[[], Awaitable[Any]], what: str) -> None:
        """A background task whose failure is logged instead of cancelling its siblings."""
        try:
            await task()
        except Exception:
            logger.exception("%r: %s failed", self, what)

    async def _stop_tasks(self) -> bool:
        """Mark the transport stopped and end its tasks; False when it was not running."""
        was_running = self._running
        self._running = False
        self._closed = True
        tg, self._tg = self._tg, None
        if tg is not None:
            tg.cancel()
            with contextlib.suppress(Exception):
                await tg.__aexit__(None, None, None)
        return was_running

    def _close_telemetry(self) -> None:
        """Wake every ``stream()`` reader and close the topics (the last step of stop)."""
        for sink in self._sinks:
            sink.event.set()
        self.telemetry.close()

    def _require_running(self) -> None:
        if not self._running:
            raise TransportClosedError(f"transport {self._url} is not running; use `async with`")

    def _require_bound(self) -> Any:
        """Raise the reason a command cannot go out yet (not running, no vehicle)."""
        self._require_running()
        if self._sysid is None:
            raise NotConnectedError(f"no vehicle on {self._url} yet; await wait_connected() first")
        return self._sysid

    # ------------------------------------------------------------- stream requests

    def _schedule_stream_requests(self) -> None:
        """Ask for the streams (:meth:`_request_streams`) in the background, one round at a
        time (another after it when asked again meanwhile): on binding, reboot, outage."""
        self._streams_pending = True
        if self._tg is not None and not self._streams_task_running:
            self._streams_task_running = True
            self._spawn(self._stream_request_task, "stream requests")

    async def _stream_request_task(self) -> None:
        try:
            while self._streams_pending:
                self._streams_pending = False
                await self._request_streams()
        finally:
            self._streams_task_running = False

    async def _request_streams(self) -> None:
        """One round of stream requests; sets ``_streams_requested`` when answered."""
        self._streams_requested.set()

    async def wait_streams_requested(self, timeout: float) -> None:
        """Wait until the on-connect stream requests were answered (or failed)."""
        with self._clock.fail_after(timeout):
            await self._streams_requested.wait()

    # ------------------------------------------------------------- liveness

    def _heard(self, now: float) -> None:
        self._last_rx = now

    def _receive(self, handler: Callable[[Any, float], None], data: Any, now: float) -> None:
        """One update from the wire into ``handler``: counted, heard; an impossible value
        (a faulty peer) is dropped, logged once as a warning then at debug level."""
        self._received += 1
        self._heard(now)
        try:
            handler(data, now)
        except Exception as exc:
            self._rejected += 1
            (logger.warning if self._rejected == 1 else logger.debug)(
                "%s: dropped a %s update: %s", self._url, getattr(handler, "__name__", "?"), exc
            )

    def _link_lost(self, now: float) -> None:
        """The watchdog's verdict: nothing for ``link_timeout``."""
        self._connected = False
        logger.warning("%s: nothing from the vehicle for %.1f s: link lost", self._url,
                       self._link_timeout)  # fmt: skip
        self._publish_disconnected(now)

    def _watch(self, now: float) -> None:
        """One watchdog tick (a subclass adds its own checks)."""
        if self._connected and now - self._last_rx > self._link_timeout:
            self._link_lost(now)

    async def _watchdog_task(self) -> None:
        while True:
            await self._clock.sleep(self.WATCHDOG_PERIOD)
            self._watch(self._clock.monotonic())

    async def _before_connected(self) -> None:
        """What ``wait_connected`` waits for before a connected state (nothing here)."""

    def _not_connected(self, timeout: float) -> Exception:
        return NotConnectedError(
            f"no autopilot heartbeat on {self._url} within {timeout:.1f} s; check the "
            "connection string, that the autopilot is running, and its system id"
        )

    async def wait_connected(self, timeout: float) -> VehicleState:
        self._require_running()
        try:
            with self._clock.fail_after(timeout):
                await self._before_connected()
                return await self.telemetry.state.wait_for(lambda s: s.connected, None)
        except TimeoutError:
            raise self._not_connected(timeout) from None

    # ------------------------------------------------------------- arm, disarm, mode

    async def arm(self, *, force: bool = False) -> None:
        await self._arm_disarm(True, force)

    async def disarm(self, *, force: bool = False) -> None:
        await self._arm_disarm(False, force)

    @abstractmethod
    async def _send_arm(self, arm: bool, force: bool, seq: int) -> str:
        """Send arm/disarm (``force``: unchecked / in flight); returns what it was, for the log."""

    async def _arm_disarm(self, arm: bool, force: bool) -> None:
        """Send, then wait for a state *newer than the command* that shows it (the latest may
        predate it); not shown within ``arm_confirm_timeout``: a warning."""
        state = self.telemetry.state
        seq = state.sequence
        what = await self._send_arm(arm, force, seq)
        try:
            await state.wait_for(self._arm_shown(arm, seq), self._arm_confirm_timeout)
        except TimeoutError:
            logger.warning("%s accepted, but no %s since the command shows it (the vehicle %s) "
                           "within %.1f s", what, self.STATE_SOURCE,
                           "armed" if arm else "disarmed", self._arm_confirm_timeout)  # fmt: skip

    def _arm_shown(self, arm: bool, seq: int) -> Callable[[VehicleState], bool]:
        state = self.telemetry.state

        def shows(s: VehicleState) -> bool:
            return s.armed == arm and state.sequence > seq

        return shows

    @abstractmethod
    async def _send_mode(self, name: str, timeout: float) -> None:
        """Send the switch to mode ``name`` (normalized); :meth:`set_mode` waits for it."""

    def _mode_codec(self, mode: str) -> ModeCodec:
        codec = self._codec
        if codec is None:
            raise CapabilityNotSupportedError(
                f"set_mode({mode!r}): the firmware is not known yet; pass firmware="
            )
        return codec

    async def set_mode(self, mode: str, *, timeout: float = 5.0) -> None:
        """Switch mode by name, until the state shows it (``CommandTimeoutError`` otherwise)."""
        self._require_bound()
        name = self._mode_codec(mode).normalize(mode)
        deadline = self._clock.monotonic() + timeout
        await self._send_mode(name, timeout)
        remaining = max(0.0, deadline - self._clock.monotonic())
        try:
            await self.telemetry.state.wait_for(lambda s: s.mode == name and s.connected, remaining)
        except TimeoutError:
            current = self.telemetry.state.value
            raise CommandTimeoutError(
                f"mode {name} (accepted, but the {self.STATE_SOURCE} still shows "
                f"{current.mode if current else 'nothing'})",
                timeout,
            ) from None

    # ------------------------------------------------------------- EKF origin

    async def _confirm_origin(
        self,
        send: Callable[[], Awaitable[None]],
        matches: Callable[[GeoPoint], bool],
        what: str,
        attempts: int,
        per_try: float,
    ) -> None:
        """``send()`` until an origin that ``matches`` (a newer one that does not, twice:
        ``CommandRejectedError``); ``CommandTimeoutError`` when no origin came."""
        origin = self.telemetry.origin
        for _ in range(attempts):
            seq = origin.sequence
            await send()

            def newer_or_match(p: GeoPoint, s: int = seq) -> bool:
                return origin.sequence > s or matches(p)

            try:
                p = await origin.wait_for(newer_or_match, per_try)
            except TimeoutError:
                continue
            if matches(p) or matches(await self._settle_origin(p)):
                return
            raise self._origin_kept(what, p)
        raise CommandTimeoutError(what, per_try * attempts, attempts)

    @staticmethod
    def _origin_kept(what: str, p: GeoPoint) -> CommandRejectedError:
        return CommandRejectedError(
            what, 4, f"the autopilot kept origin {p.latitude:.7f}, {p.longitude:.7f}, {p.amsl} m"
        )

    async def _settle_origin(self, p: GeoPoint) -> GeoPoint:
        # a stale origin may arrive just before the new one: give it one more message
        try:
            return await self.telemetry.origin.next(0.5)
        except TimeoutError:
            return p


class CommandActions:
    """RTL, speed, actuators and the gripper as MAVLink commands (MAVROS's ``cmd/command``,
    PX4's ``vehicle_command``), mixed in before the parts; the transport sends them."""

    @abstractmethod
    async def _command(self, command: int, params: Sequence[float], what: str) -> None:
        """Send MAV_CMD ``command`` with ``params`` (the rest 0) until it is accepted."""

    async def command_rtl(self) -> None:
        await self._command(MAV_CMD_NAV_RETURN_TO_LAUNCH, (), "return to launch")

    async def set_actuator(self, index: int, value: float) -> None:
        params = [math.nan] * 7
        params[index - 1] = require_finite("value", value)
        params[6] = 0.0  # actuator group 0 (outputs 1-6)
        await self._command(MAV_CMD_DO_SET_ACTUATOR, params, f"actuator {index}")

    async def set_gripper(self, grab: bool, *, instance: int = 1) -> None:
        await self._command(MAV_CMD_DO_GRIPPER, (float(instance), 1.0 if grab else 0.0), "gripper")

    async def change_speed(self, speed: float, kind: SpeedKind) -> None:
        if kind not in SPEED_TYPE:
            raise ValueError(f"speed kind is one of {sorted(SPEED_TYPE)}, got {kind!r}")
        s = require_finite("speed", speed)
        await self._command(MAV_CMD_DO_CHANGE_SPEED, (SPEED_TYPE[kind], s, -1.0), "change speed")
