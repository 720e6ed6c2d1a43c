"""The narrow ports the flight state machines run on.

:class:`~nectar_async.vehicle.sequencer.FlightSequencer` (takeoff, landing, the
in-air decision), :class:`~nectar_async.vehicle.navigator.VehicleNavigator` (the
PID loop, setpoint navigation) and :class:`~nectar_async.vehicle.link.LinkWatch`
do not know the drone. They see a :class:`FlightPort`: telemetry readers, a
command sink, a setpoint sink, an event sink, the link's status and a clock.
The drone hands them one (its firmware hooks behind it); a test hands them a
small vehicle model on a :class:`~nectar_async.clock.ManualClock` and runs
minutes of flight logic in milliseconds.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from nectar_async.clock import Clock
from nectar_async.transport.base import TransportTelemetry
from nectar_async.types import GlobalTarget, LocalTarget, TargetFrame, Vec3

__all__ = ["CommandSink", "EventSink", "FlightPort", "LinkPort", "SetpointSink", "VelocityWrite"]


class CommandSink(Protocol):
    """The vehicle commands the sequencer gives (through the firmware's hooks)."""

    async def arm(self) -> None:
        """Arm in the firmware's control mode (GUIDED / OFFBOARD)."""
        ...

    async def disarm(self) -> None:
        """Disarm (after a failed takeoff attempt)."""
        ...

    async def takeoff(self, altitude: float) -> None:
        """The firmware's takeoff command to ``altitude`` m above home."""
        ...

    async def land(self) -> None:
        """The firmware's land command."""
        ...


VelocityWrite = Callable[[float, float, float, float, float], None]
"""``write(now, vx, vy, vz, yaw_rate)``: one velocity setpoint of a PID move at ``now``,
sent without waiting (raises what the send raises)."""


class SetpointSink(Protocol):
    """Where the navigator's setpoints go (the firmware owns the last one: PX4's pump
    re-sends it, ArduPilot's GUIDED keeps it)."""

    async def velocity(
        self,
        velocity: Vec3,
        frame: TargetFrame,
        *,
        yaw_rate: float | None = None,
        yaw: float | None = None,
    ) -> None:
        """A velocity setpoint (BODY FLU or LOCAL ENU m/s, yaw rate ENU rad/s)."""
        ...

    def velocity_writer(self, frame: TargetFrame) -> VelocityWrite | None:
        """The fused path of :meth:`velocity` for a move in ``frame`` with a yaw rate:
        ``write(now, vx, vy, vz, yaw_rate)`` sends without waiting, resolved once per move;
        None where setpoints must be awaited."""
        ...

    async def position(self, target: LocalTarget | GlobalTarget) -> None:
        """A position setpoint."""
        ...

    async def prepare_position(self, precision: float) -> None:
        """Called once before a position-setpoint move (acceptance radius, ...)."""
        ...

    async def hold(self) -> None:
        """Hold where the vehicle is (a position hold, not a zero velocity, on PX4)."""
        ...


class EventSink(Protocol):
    """Flight events (targets, PID commands, phases, progress) for recorders and views."""

    @property
    def wanted(self) -> bool:
        """True when someone listens (building an event is then worth it)."""
        ...

    def emit(self, kind: str, **data: float | str | None) -> None:
        """Publish one event (free when nobody listens)."""
        ...


class LinkPort(Protocol):
    """The link's state, for riding out an outage inside a motion."""

    @property
    def url(self) -> str:
        """The connection string (for messages)."""
        ...

    @property
    def connected(self) -> bool:
        """The autopilot is heard."""
        ...

    @property
    def reboots(self) -> int:
        """Autopilot reboots noticed so far."""
        ...

    @property
    def grace(self) -> float:
        """How long (s) an outage may last before a motion gives up."""
        ...

    def silence(self) -> float:
        """Seconds since the autopilot was last heard."""
        ...

    async def resume(self, operation: str) -> None:
        """The link came back during ``operation``: retake control if a failsafe took it."""
        ...


class FlightPort(Protocol):
    """Everything a flight state machine needs from one vehicle."""

    @property
    def telemetry(self) -> TransportTelemetry:
        """The vehicle's telemetry topics (read only)."""
        ...

    @property
    def clock(self) -> Clock:
        """The time base of every wait and loop."""
        ...

    @property
    def commands(self) -> CommandSink: ...

    @property
    def setpoints(self) -> SetpointSink: ...

    @property
    def events(self) -> EventSink: ...

    @property
    def link(self) -> LinkPort: ...

    @property
    def armed(self) -> bool:
        """The motors are armed (latest heartbeat)."""
        ...

    @property
    def mode(self) -> str:
        """The flight mode name."""
        ...

    @property
    def has_takeoff_pose(self) -> bool:
        """A takeoff reference pose is set."""
        ...

    def capture_takeoff_pose(self) -> None:
        """Take the current pose as the takeoff reference."""
        ...

    def require_ready(self, operation: str) -> None:
        """Raise ``NotConnectedError`` unless the vehicle can be commanded."""
        ...

    def rangefinder(self) -> float | None:
        """A fresh down-facing distance (m), or None."""
        ...

    def yaw(self) -> float | None:
        """A fresh yaw (ENU rad), or None."""
        ...

    def altitude_reader(self, target: float | None) -> Callable[[], float | None]:
        """The altitude source for takeoff / landing detection, chosen once."""
        ...

    async def climb_to(self, altitude: float, precision: float) -> None:
        """Fine-adjust the height above the takeoff point after a takeoff."""
        ...
