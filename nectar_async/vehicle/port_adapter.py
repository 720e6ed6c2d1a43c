"""The drone seen through the ports of :mod:`nectar_async.vehicle.ports`: one small
object per port.

:class:`DroneCommands` (a ``CommandSink``), :class:`DroneSetpoints` (a
``SetpointSink``), :class:`DroneEvents` (an ``EventSink``) and :class:`DroneLink` (a
``LinkPort``) are given the drone's firmware hooks as callables when the drone builds
them, so PX4 and ArduPilot differ behind them; :class:`DronePort` (the ``FlightPort``)
gathers them with the drone's readings. None of them reaches into the drone.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Coroutine
from typing import Any, Protocol

from nectar_async.clock import Clock
from nectar_async.events import EventStream, FlightEvent
from nectar_async.transport.base import TransportTelemetry, VehicleTransport
from nectar_async.types import GlobalTarget, LocalTarget, MoveReference, TargetFrame, Vec3
from nectar_async.vehicle.ports import VelocityWrite
from nectar_async.vehicle.readings import DroneStatus, Readings, require_ready
from nectar_async.vehicle.setpoints import SetpointChannel

__all__ = ["DroneCommands", "DroneEvents", "DroneLink", "DronePort", "DroneSetpoints"]

Hook = Callable[[], Awaitable[None]]


class DroneCommands:
    """The sequencer's commands: the drone's ``arm`` and its firmware's takeoff / land."""

    __slots__ = ("_arm", "_disarm", "_land", "_takeoff")

    def __init__(
        self, *, arm: Hook, disarm: Hook, takeoff: Callable[[float], Awaitable[None]], land: Hook
    ) -> None:
        self._arm, self._disarm, self._takeoff, self._land = arm, disarm, takeoff, land

    async def arm(self) -> None:
        await self._arm()

    async def disarm(self) -> None:
        await self._disarm()

    async def takeoff(self, altitude: float) -> None:
        await self._takeoff(altitude)

    async def land(self) -> None:
        await self._land()


class DroneSetpoints:
    """The navigator's setpoints: the firmware's channel, its position preparation and
    the drone's hold."""

    __slots__ = ("_channel", "_hold", "_prepare")

    def __init__(
        self,
        channel: SetpointChannel,
        *,
        prepare: Callable[[float], Awaitable[None]],
        hold: Hook,
    ) -> None:
        self._channel, self._prepare, self._hold = channel, prepare, hold

    def velocity(
        self,
        velocity: Vec3,
        frame: TargetFrame,
        *,
        yaw_rate: float | None = None,
        yaw: float | None = None,
    ) -> Coroutine[Any, Any, None]:
        # the channel's coroutine itself (no wrapper coroutine per PID tick)
        return self._channel.velocity(velocity, frame, yaw_rate=yaw_rate, yaw=yaw)

    def velocity_writer(self, frame: TargetFrame) -> VelocityWrite | None:
        return self._channel.velocity_writer(frame)

    async def position(self, target: LocalTarget | GlobalTarget) -> None:
        await self._channel.position(target)

    async def prepare_position(self, precision: float) -> None:
        await self._prepare(precision)

    async def hold(self) -> None:
        await self._hold()


class DroneEvents:
    """Flight events into the drone's lossless :class:`EventStream`."""

    __slots__ = ("_clock", "_stream")

    def __init__(self, stream: EventStream, clock: Clock) -> None:
        self._stream, self._clock = stream, clock

    @property
    def wanted(self) -> bool:
        return bool(self._stream.readers)

    def emit(self, kind: str, **data: float | str | None) -> None:
        """Publish a flight event; free when nobody listens (no reader, no object)."""
        stream = self._stream
        if stream.readers:
            stream.publish(FlightEvent(kind, data, self._clock.monotonic()))


class _LinkHost(Protocol):
    @property
    def transport(self) -> VehicleTransport: ...

    @property
    def LINK_GRACE(self) -> float: ...  # the drone's constant


class DroneLink:
    """The link's state from the transport; ``resume`` is the firmware's hook."""

    __slots__ = ("_host", "_resume", "_transport")

    def __init__(self, host: _LinkHost, *, resume: Callable[[str], Awaitable[None]]) -> None:
        self._host, self._transport, self._resume = host, host.transport, resume

    @property
    def url(self) -> str:
        return self._transport.url

    @property
    def connected(self) -> bool:
        return self._transport.is_connected  # the drone's is_fcu_connected (read every tick)

    @property
    def reboots(self) -> int:
        return self._transport.reboots

    @property
    def grace(self) -> float:
        return self._host.LINK_GRACE

    def silence(self) -> float:
        return self._transport.silence()

    async def resume(self, operation: str) -> None:
        await self._resume(operation)


class _FlightHost(DroneStatus, Protocol):
    @property
    def telemetry(self) -> TransportTelemetry: ...

    @property
    def clock(self) -> Clock: ...

    @property
    def mode(self) -> str: ...

    def move_to(
        self, *, z: float, reference: MoveReference, precision: float
    ) -> Awaitable[object]: ...


class DronePort:
    """The drone as the sequencer, navigator and link watch see it (a
    :class:`~nectar_async.vehicle.ports.FlightPort`)."""

    __slots__ = ("_host", "_readings", "commands", "events", "link", "setpoints")

    def __init__(
        self,
        host: _FlightHost,
        readings: Readings,
        *,
        commands: DroneCommands,
        setpoints: DroneSetpoints,
        events: DroneEvents,
        link: DroneLink,
    ) -> None:
        self._host, self._readings = host, readings
        self.commands, self.setpoints, self.events, self.link = commands, setpoints, events, link

    @property
    def telemetry(self) -> TransportTelemetry:
        return self._host.telemetry

    @property
    def clock(self) -> Clock:
        return self._host.clock

    @property
    def armed(self) -> bool:
        return self._host.is_armed

    @property
    def mode(self) -> str:
        return self._host.mode

    @property
    def has_takeoff_pose(self) -> bool:
        return self._readings.takeoff is not None

    def capture_takeoff_pose(self) -> None:
        self._readings.capture_takeoff()

    def require_ready(self, operation: str) -> None:
        require_ready(self._host, operation)

    def rangefinder(self) -> float | None:
        return self._readings.rangefinder()

    def yaw(self) -> float | None:
        return self._readings.yaw()

    def altitude_reader(self, target: float | None) -> Callable[[], float | None]:
        return self._readings.altitude_reader(target)

    async def climb_to(self, altitude: float, precision: float) -> None:
        if self._readings.takeoff is None:  # airborne without a takeoff of ours: home's ground
            self._readings.takeoff_below()
        await self._host.move_to(z=altitude, reference=MoveReference.TAKEOFF, precision=precision)
