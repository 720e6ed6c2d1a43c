"""The exception hierarchy. Every error says what went wrong and what to do."""

from __future__ import annotations

__all__ = [
    "AutopilotRebootedError",
    "CapabilityNotSupportedError",
    "CommandRejectedError",
    "CommandTimeoutError",
    "ConfigError",
    "ConnectionLostError",
    "ControlLostError",
    "DeviceNotFoundError",
    "GeoidUnavailableError",
    "GroundGuardError",
    "LinkOpenError",
    "LinkRefusedError",
    "MessageSetError",
    "NectarError",
    "NotArmedError",
    "NotConnectedError",
    "ParameterError",
    "PortInUseError",
    "TakeoffError",
    "TelemetryNotReadyError",
    "TransportClosedError",
]

# MAV_RESULT names, kept here so the error text is readable without pymavlink.
_MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
    7: "COMMAND_LONG_ONLY",
    8: "COMMAND_INT_ONLY",
    9: "UNSUPPORTED_MAV_FRAME",
}


def mav_result_name(result: int) -> str:
    """Readable name of a MAV_RESULT value."""
    return _MAV_RESULT_NAMES.get(result, f"UNKNOWN({result})")


class NectarError(Exception):
    """Base class of every error raised by nectar-async."""


class CapabilityNotSupportedError(NectarError):
    """The requested combination of method/reference/source is not supported."""


class NotConnectedError(NectarError, ConnectionError):
    """No live autopilot heartbeat: the link is down or was never up."""


class ConnectionLostError(NotConnectedError):
    """The autopilot link was lost while an operation was waiting on it."""


class AutopilotRebootedError(ConnectionLostError):
    """The autopilot rebooted while a call was waiting on it (it comes back disarmed)."""


class ControlLostError(NectarError):
    """The autopilot left the SDK's control mode on its own (a failsafe chose to return or
    land) while a motion was running; the SDK does not override that decision."""


class TransportClosedError(NotConnectedError):
    """The transport was closed; open a new connection to continue."""


class CommandRejectedError(NectarError):
    """The autopilot answered a command with a MAV_RESULT other than ACCEPTED."""

    def __init__(self, command: str | int, result: int, detail: str = "") -> None:
        self.command = command
        self.result = result
        self.attempts = 1
        """How many sends the answer came after (> 1: the rejection may answer a retry
        of a command whose first send worked but whose ACK was lost)."""
        self.result_name = mav_result_name(result)
        self.detail = detail
        msg = f"command {command} was rejected by the autopilot: {self.result_name} ({result})"
        if detail:
            msg += f" - {detail}"
        super().__init__(msg)


class CommandTimeoutError(NectarError, TimeoutError):
    """The autopilot did not answer a command in time (after all retries)."""

    def __init__(self, command: str | int, timeout: float, attempts: int = 1) -> None:
        self.command = command
        self.timeout = timeout
        self.attempts = attempts
        super().__init__(
            f"command {command} got no COMMAND_ACK after {attempts} attempt(s) "
            f"within {timeout:.1f} s; check the link and that the autopilot supports it"
        )


class ParameterError(NectarError):
    """A parameter could not be read or set (unknown name, no echo, wrong value)."""


class ConfigError(NectarError, ValueError):
    """A configuration file, dict or object is invalid (names the key and the file)."""


class GeoidUnavailableError(NectarError):
    """No EGM96 geoid model could be loaded (neither the package grid nor a file)."""


class MotionError(NectarError):
    """A motion call (takeoff, land, move_to, move_to_gps, move_velocity, rtl) did not do
    what it was asked. Every motion call returns when done and raises one of these (or a
    link error) when not: none reports failure through its return value."""


class TakeoffError(MotionError):
    """Takeoff failed after every retry."""


class MotionTimeoutError(MotionError, TimeoutError):
    """A motion was not done within its timeout; the vehicle holds where it is.

    ``operation`` names the call, ``elapsed`` the seconds it ran, ``distance`` what was
    left to go (m, None when the call has no target distance, e.g. a landing)."""

    def __init__(self, operation: str, elapsed: float, distance: float | None = None) -> None:
        self.operation = operation
        self.elapsed = elapsed
        self.distance = distance
        left = "" if distance is None or distance == float("inf") else f", {distance:.2f} m to go"
        super().__init__(
            f"{operation}: not done within {elapsed:.1f} s{left}; the vehicle holds where it is"
        )


class NotArmedError(MotionError):
    """A motion was asked of a vehicle whose motors are not armed: take off first."""


class TelemetryNotReadyError(NectarError, LookupError):
    """The link is up, but a telemetry stream a call needs has not arrived (or has gone
    stale) within the call's timeout: no GPS fix yet, no EKF pose, no home position.

    ``streams`` names the missing topics (``"gps"``, ``"rel_alt"``, ``"local_pose"``,
    ``"home"``, ...). Not a :class:`NotConnectedError`: the autopilot is being heard; wait
    for its estimator (GPS lock, EKF origin) or check that the autopilot sends the stream.
    A ``LookupError``, like ``Topic.get()`` on a topic without a value."""

    def __init__(self, message: str, streams: tuple[str, ...] = ()) -> None:
        self.streams = streams
        super().__init__(message)


class LinkOpenError(NotConnectedError):
    """The link could not be opened: the socket or device refused (docs/transports.md#errors).

    ``cause`` names it in a few words (``"port in use"``, ``"no such device"``,
    ``"connection refused"``, ``"permission denied"``, ...); the message adds what usually
    causes it and what to do. The original ``OSError`` is the ``__cause__``; ``errno`` is
    copied from it. Being a :class:`NotConnectedError` (and so an ``OSError``), it is caught
    by the handlers written for either."""

    def __init__(self, message: str, cause: str, errno: int | None = None) -> None:
        super().__init__(message)
        self.cause = cause
        self.errno = errno


class PortInUseError(LinkOpenError):
    """A listening UDP or TCP port is held by another program (a ground station, another
    script, the simulator)."""


class DeviceNotFoundError(LinkOpenError):
    """The serial device does not exist (unplugged, another name, no permission to see it)."""


class LinkRefusedError(LinkOpenError):
    """Nothing accepted the TCP connection within the timeout (every attempt was refused)."""


class GroundGuardError(MotionError, ValueError):
    """A motion the ground-collision guard reduced to nothing: its only axis, ``z``, would
    have put the target at or below the ground (docs/behaviour.md#ground-guard)."""


class MessageSetError(NotConnectedError):
    """The vehicle is heard, but a topic the SDK needs comes only in message versions it has
    no types for (PX4 over DDS: a PX4 release other than those supported)."""

    def __init__(
        self,
        message: str,
        published: dict[str, tuple[int, ...]] | None = None,
        supported: dict[str, tuple[int, ...]] | None = None,
    ) -> None:
        super().__init__(message)
        self.published = dict(published or {})
        """Topic -> the versions the vehicle publishes (or reads, for an input topic)."""
        self.supported = dict(supported or {})
        """Topic -> the versions this SDK has types for."""
