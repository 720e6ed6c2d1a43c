"""``nectar_async.connect``: open a link, wait for the autopilot, get a drone.

One idiom everywhere::

    async with nectar_async.connect("tcp:127.0.0.1:5760") as drone:
        await drone.takeoff(1.5)

``connect`` returns an async context manager. Entering it opens the
transport, waits (up to ``timeout``) for a live autopilot heartbeat (docs/behaviour.md#connection),
picks :class:`ArduPilotDrone` or :class:`Px4Drone` from the heartbeat's
autopilot field (unless ``firmware`` says which), loads the PID preset and the
setpoint configuration and starts the drone's tasks. Leaving it stops every
task the drone and the transport started.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator, Callable, Mapping
from contextlib import AsyncExitStack, asynccontextmanager
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

from nectar_async.clock import Clock, system_clock
from nectar_async.errors import MessageSetError, NotConnectedError
from nectar_async.transport.base import VehicleTransport
from nectar_async.types import Firmware, PoseSource
from nectar_async.vehicle.ardupilot import ArduPilotDrone
from nectar_async.vehicle.drone import VehicleDrone
from nectar_async.vehicle.limits import DEFAULT_MAX_ALTITUDE, check_max_altitude
from nectar_async.vehicle.options import DroneOptions, ExitAction, PidSource, SetpointSource
from nectar_async.vehicle.px4 import Px4Drone
from nectar_async.vehicle.readiness import await_connect_telemetry

__all__ = ["Connection", "FirmwareChoice", "connect", "connect_all", "drone_class"]

logger = logging.getLogger(__name__)

FirmwareChoice = Literal["auto", "ardupilot", "px4"] | Firmware


def drone_class(firmware: Firmware) -> type[VehicleDrone]:
    """The drone class of a firmware family."""
    return ArduPilotDrone if firmware is Firmware.ARDUPILOT else Px4Drone


def _firmware_choice(firmware: FirmwareChoice) -> Firmware | None:
    if isinstance(firmware, Firmware):
        return firmware
    if firmware == "auto":
        return None
    try:
        return Firmware(str(firmware).lower())
    except ValueError:
        raise ValueError(
            f"firmware must be 'auto', 'ardupilot' or 'px4', got {firmware!r}"
        ) from None


class Connection:
    """The async context manager returned by :func:`connect`."""

    def __init__(
        self,
        url: str,
        *,
        firmware: FirmwareChoice,
        timeout: float,
        system_id: int | None,
        transport_factory: Callable[[str], VehicleTransport] | None,
        options: DroneOptions,
        transport_kwargs: dict[str, Any] | None = None,
        max_altitude: float = DEFAULT_MAX_ALTITUDE,
    ) -> None:
        self.url = url
        self._firmware = _firmware_choice(firmware)
        if not timeout > 0:
            raise ValueError(f"timeout must be > 0 s, got {timeout}")
        self._timeout = float(timeout)
        self._system_id = system_id
        self._factory = transport_factory
        self._options = options
        self._transport_kwargs = dict(transport_kwargs or {})
        if self._factory is not None and self._transport_kwargs:
            raise ValueError(
                "signing_key / require_signing configure the built-in MAVLink transport; with "
                "transport_factory, give them to the transport you build"
            )
        self._transport: VehicleTransport | None = None
        self._drone: VehicleDrone | None = None
        self._max_altitude = check_max_altitude(max_altitude)

    def _make_transport(self) -> VehicleTransport:
        if self._factory is not None:
            return self._factory(self.url)
        clock = self._options.clock
        transport: VehicleTransport
        if self.url.startswith(MAVSDK_PREFIX):
            if self._transport_kwargs:
                raise ValueError(
                    "signing_key / require_signing configure the built-in MAVLink transport; "
                    "MAVSDK does its own signing setup"
                )
            try:
                from nectar_async.transport.mavsdk import MavsdkTransport
            except ImportError as exc:  # pragma: no cover - the extra is not installed
                raise ImportError(
                    f"{self.url}: the MAVSDK transport needs the mavsdk package: "
                    "pip install 'nectar-async[mavsdk]'"
                ) from exc
            transport = MavsdkTransport(
                self.url, clock=clock, system_id=self._system_id, firmware=self._firmware
            )
            return transport
        if self.url.startswith(PX4DDS_PREFIX):
            if self._transport_kwargs:
                raise ValueError(
                    "signing_key / require_signing configure MAVLink links; PX4's uXRCE-DDS "
                    "bridge has no MAVLink signing"
                )
            try:
                from nectar_async.transport.px4dds import Px4DdsTransport
            except ImportError as exc:  # pragma: no cover - the extra is not installed
                raise ImportError(
                    f"{self.url}: the PX4 uXRCE-DDS transport needs the cyclonedds package: "
                    "pip install 'nectar-async[dds]'"
                ) from exc
            if self._firmware is Firmware.ARDUPILOT:
                raise ValueError(f"{self.url}: the uXRCE-DDS bridge is PX4's, not ArduPilot's")
            transport = Px4DdsTransport(self.url, clock=clock, system_id=self._system_id)
            return transport
        if self.url.startswith(MAVROS_PREFIX):
            if self._transport_kwargs:
                raise ValueError(
                    "signing_key / require_signing configure MAVLink links; MAVROS owns its "
                    "own link to the autopilot"
                )
            try:
                from nectar_async.transport.mavros import MavrosTransport
            except ImportError as exc:  # pragma: no cover - the extra is not installed
                raise ImportError(
                    f"{self.url}: the MAVROS transport needs rclpy: pip install 'nectar-async[ros]'"
                ) from exc
            transport = MavrosTransport(
                self.url, clock=clock, system_id=self._system_id, firmware=self._firmware
            )
            return transport
        from nectar_async.transport.mavlink import PymavlinkTransport

        transport = PymavlinkTransport(
            self.url, system_id=self._system_id, clock=clock, **self._transport_kwargs
        )
        return transport

    async def __aenter__(self) -> VehicleDrone:
        transport = self._make_transport()
        await transport.start()
        self._transport = transport
        try:
            try:
                state = await transport.wait_connected(self._timeout)
            except MessageSetError:
                raise  # heard, but in message versions without types here: it says which
            except (TimeoutError, NotConnectedError) as exc:
                from nectar_async.transport.mavlink import PymavlinkTransport

                if isinstance(transport, PymavlinkTransport):  # refused, unreachable: say so
                    failure = transport.connection.open_failure()
                    if failure is not None:
                        raise failure from exc
                stats = transport.link_stats()
                if isinstance(transport, PymavlinkTransport):
                    heard = (
                        f"received {stats.received} MAVLink message(s) but no autopilot heartbeat"
                        if stats.received
                        else "heard nothing at all"
                    )
                else:  # DDS / ROS: topics, and the transport says which one it waited for
                    got = f"received {stats.received} message(s)" if stats.received else ""
                    heard = f"{got or 'heard nothing'}: {exc}"
                raise NotConnectedError(
                    f"no autopilot heartbeat from {self.url} within {self._timeout:.1f} s "
                    f"({heard}); check the URL, that the vehicle or simulator is running, "
                    "and the system id"
                ) from exc
            fw = self._firmware or transport.firmware or state.firmware
            if fw is None:
                raise NotConnectedError(
                    f"the heartbeat from {self.url} names no known autopilot "
                    "(neither ArduPilot nor PX4); pass firmware='ardupilot' or 'px4'"
                )
            if self._firmware is not None and transport.firmware not in (None, self._firmware):
                logger.warning(
                    "firmware=%s requested but the heartbeat says %s",
                    self._firmware.value,
                    transport.firmware.value if transport.firmware else "?",
                )
            cls = drone_class(fw)
            drone = cls(transport, self._options)
            drone.MAX_ALTITUDE = self._max_altitude
            logger.info(
                "connected to %s: %s system %s, mode %s",
                self.url,
                fw.value,
                transport.system_id,
                state.mode,
            )
            await drone.__aenter__()
            self._drone = drone
            try:  # the streams the default motions need (docs/behaviour.md#connection)
                await await_connect_telemetry(drone, self._timeout)
            except BaseException as exc:
                self._drone = None
                await drone.__aexit__(type(exc), exc, exc.__traceback__)
                raise
            return drone
        except BaseException:
            await transport.stop()
            self._transport = None
            raise

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        drone, transport = self._drone, self._transport
        self._drone = self._transport = None
        try:
            if drone is not None:
                await drone.__aexit__(exc_type, exc, tb)
        finally:
            if transport is not None:
                await transport.stop()


def _signing_options(key: bytes | None, required: bool) -> dict[str, Any]:
    """The MAVLink link's signing arguments (none when signing is off)."""
    if key is None and not required:
        return {}
    return {"signing_key": key, "require_signing": required}


MAVSDK_PREFIX = "mavsdk:"
"""A connection string starting with this (``mavsdk:udpin://0.0.0.0:14540``) flies through
the MAVSDK transport (the ``mavsdk`` extra) instead of the built-in MAVLink one."""

MAVROS_PREFIX = "mavros:"
"""``mavros:///mavros?domain=0`` flies through a running MAVROS node (ROS 2, ``MavrosTransport``,
the ``ros`` extra): the path is the node's namespace."""

PX4DDS_PREFIX = "px4dds:"
"""``px4dds://?domain=0&instance=0`` flies PX4 through its uXRCE-DDS bridge
(``Px4DdsTransport``, the ``dds`` extra)."""


def connect(
    url: str,
    *,
    firmware: FirmwareChoice = "auto",
    timeout: float = 15.0,
    system_id: int | None = None,
    is_indoor: bool = False,
    pose_source: PoseSource | None = None,
    pid_config_file: str | Path | None = None,
    on_exit: ExitAction | None = None,
    pid_config: PidSource | None = None,
    simulator: bool = False,
    setpoint_config: SetpointSource | None = None,
    sequencer_constants: Mapping[str, float] | None = None,
    clock: Clock = system_clock,
    transport_factory: Callable[[str], VehicleTransport] | None = None,
    signing_key: bytes | None = None,
    require_signing: bool = False,
    max_altitude: float = DEFAULT_MAX_ALTITUDE,
) -> Connection:
    """Connect to one vehicle: ``async with connect(url) as drone: ...``.

    * ``url``: a MAVLink connection string (``tcp:127.0.0.1:5760``,
      ``udpin://0.0.0.0:14540``, ``serial:/dev/ttyACM0:921600``, ...) for the built-in MAVLink
      transport, or ``mavsdk:`` and a MAVSDK connection URL
      (``mavsdk:udpin://0.0.0.0:14540``) for the MAVSDK transport, or
      ``px4dds://?domain=0&instance=0`` for PX4's uXRCE-DDS bridge (``Px4DdsTransport``),
      or ``mavros:///mavros?domain=0`` for a running MAVROS node (``MavrosTransport``).
    * ``firmware``: ``"auto"`` (from the heartbeat), ``"ardupilot"`` or ``"px4"``.
    * ``timeout``: seconds to wait for a live heartbeat
      (:class:`~nectar_async.errors.NotConnectedError` after it; a link that cannot be
      opened raises a ``LinkOpenError``: port in use, no such device, connection refused).
      Then up to 3 s of it for the telemetry the default motions need (EKF pose, GPS,
      rel_alt, home; docs/behaviour.md#connection).
    * ``is_indoor``: vision pose source and the indoor PID preset; ``simulator``
      picks the ``position_sim_*`` presets; ``pid_config_file`` replaces the
      preset, ``pid_config`` (dict/path/object) is merged over it.
    * ``setpoint_config``: FCU speed limits to apply at connect (optional).
    * ``sequencer_constants``: sequencer constants overridden for this drone
      (docs/behaviour.md#sequencer-constants).
    * ``signing_key``: MAVLink 2 signing (32 bytes, e.g.
      ``signing_key_from_passphrase("...")``); ``require_signing`` drops unsigned and
      wrongly signed packets from the vehicle side too.
    * ``max_altitude``: the altitude ceiling, metres above home / the takeoff point
      (120 m, the limit of most drone regulations): a ``takeoff``, ``move_to``,
      ``move_to_gps`` or ``rtl`` above it raises ``ValueError`` before anything is sent
      (docs/behaviour.md#input-checks).
    * ``on_exit``: what leaving the block does with a vehicle still armed, however it is
      left (the end, an error, a cancellation, Ctrl-C): ``"land"`` (land and disarm),
      ``"hold"`` (hold in the air: GUIDED / PX4 Hold) or ``"rtl"`` (the autopilot's own
      return and landing); None (default) leaves it to the autopilot
      (docs/behaviour.md#on-exit).
    """
    options = DroneOptions(  # checked here (on_exit too), before any I/O
        is_indoor=is_indoor,
        pose_source=pose_source,
        pid_config_file=pid_config_file,
        pid_config=pid_config,
        simulator=simulator,
        setpoint_config=setpoint_config,
        clock=clock,
        sequencer_constants=sequencer_constants,
        on_exit=on_exit,
    )
    signing = _signing_options(signing_key, require_signing)
    return Connection(
        url,
        firmware=firmware,
        timeout=timeout,
        system_id=system_id,
        transport_factory=transport_factory,
        options=options,
        transport_kwargs=signing,
        max_altitude=check_max_altitude(max_altitude),
    )


@asynccontextmanager
async def connect_all(
    url: str,
    *,
    count: int,
    firmware: FirmwareChoice = "auto",
    timeout: float = 15.0,
    is_indoor: bool = False,
    pose_source: PoseSource | None = None,
    pid_config_file: str | Path | None = None,
    pid_config: PidSource | None = None,
    simulator: bool = False,
    setpoint_config: SetpointSource | None = None,
    sequencer_constants: Mapping[str, float] | None = None,
    clock: Clock = system_clock,
    signing_key: bytes | None = None,
    require_signing: bool = False,
    max_altitude: float = DEFAULT_MAX_ALTITUDE,
) -> AsyncIterator[list[VehicleDrone]]:
    """Connect to ``count`` vehicles sharing one link (a MAVLink router's port, a mesh
    radio, a simulator with ``shared_port=True``)::

        async with nectar_async.connect_all("udpin://0.0.0.0:14540", count=3) as drones:
            async with anyio.create_task_group() as tg:
                for d in drones:
                    tg.start_soon(d.takeoff, 2.0)

    One socket is opened; it waits (up to ``timeout``) until ``count`` autopilots are
    heard and yields one drone per autopilot, sorted by system id, each with its own
    transport on the shared link. Fewer autopilots than ``count`` raise
    ``NotConnectedError`` naming those found. The other arguments are those of
    :func:`connect` and apply to every drone. Leaving the block stops every drone, then
    the link. The MAVLink transport only (``mavsdk:`` URLs are refused).
    """
    if url.startswith(MAVSDK_PREFIX):
        raise ValueError(
            f"{url}: connect_all shares one MAVLink link between drones; the MAVSDK transport "
            "connects one vehicle (use connect())"
        )
    if url.startswith(PX4DDS_PREFIX):
        raise ValueError(
            f"{url}: connect_all shares one MAVLink link between drones; on DDS each PX4 has "
            "its own namespace: connect() once per instance (px4dds://?instance=1, ...)"
        )
    if url.startswith(MAVROS_PREFIX):
        raise ValueError(
            f"{url}: connect_all shares one MAVLink link between drones; each MAVROS node "
            "has its own namespace: connect() once per node (mavros:///uas1/mavros, ...)"
        )
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    if not timeout > 0:
        raise ValueError(f"timeout must be > 0 s, got {timeout}")
    ceiling = check_max_altitude(max_altitude)
    choice = _firmware_choice(firmware)
    options = DroneOptions(
        is_indoor=is_indoor,
        pose_source=pose_source,
        pid_config_file=pid_config_file,
        pid_config=pid_config,
        simulator=simulator,
        setpoint_config=setpoint_config,
        clock=clock,
        sequencer_constants=sequencer_constants,
    )
    link_options = _signing_options(signing_key, require_signing)
    from nectar_async.transport.mavlink import discover_vehicles

    async with (
        discover_vehicles(
            url, count=count, timeout=timeout, clock=clock, **link_options
        ) as transports,
        AsyncExitStack() as stack,
    ):
        drones: list[VehicleDrone] = []
        for transport in transports:
            fw = choice or transport.firmware
            if fw is None:
                raise NotConnectedError(
                    f"system {transport.system_id} on {url} names no known autopilot; "
                    "pass firmware='ardupilot' or 'px4'"
                )
            drone = drone_class(fw)(transport, options)
            drone.MAX_ALTITUDE = ceiling
            await stack.enter_async_context(drone)
            drones.append(drone)
        for drone in drones:  # the streams the default motions need, as connect() waits
            await await_connect_telemetry(drone, timeout)
        logger.info(
            "connected to %d vehicles on %s: systems %s",
            len(drones),
            url,
            ", ".join(str(t.system_id) for t in transports),
        )
        yield drones
