"""Px4DdsTransport: the contract over PX4's uXRCE-DDS (docs/transports.md, "Px4DdsTransport")."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import anyio

from nectar_async.clock import Clock, system_clock
from nectar_async.errors import (
    CommandRejectedError,
    MessageSetError,
    NotConnectedError,
    TransportClosedError,
)
from nectar_async.frames import enu_yaw_to_ned
from nectar_async.interfaces import px4_dds
from nectar_async.interfaces.threads import LoopInbox
from nectar_async.transport import checks
from nectar_async.transport._shared import CommandActions, TransportBase
from nectar_async.transport.base import (
    Feature,
    Origin,
    Payload,
    ProgressCallback,
    TransportCapabilities,
    VehicleTransport,
)
from nectar_async.transport.common import enum_or
from nectar_async.transport.mavids import (
    ARM_FORCE_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_REPOSITION,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    CommandResult,
)
from nectar_async.transport.mavlink.decode import geoid_height
from nectar_async.transport.mavlink.modes import Px4Modes
from nectar_async.transport.px4dds import convert
from nectar_async.transport.retry import CommandRetry
from nectar_async.types import (
    BatteryState,
    DistanceReading,
    Firmware,
    GeoPoint,
    GlobalTarget,
    GpsFix,
    GpsInfo,
    HomePosition,
    LocalPose,
    LocalTarget,
    NavigationMethod,
    SensorOrientation,
    StatusText,
    TargetFrame,
    Vec3,
    VehicleState,
)

__all__ = ["DDS_PREFIX", "DdsAddress", "Px4DdsTransport", "parse_dds_url"]

logger = logging.getLogger(__name__)

DDS_PREFIX = "px4dds:"
"""``px4dds://?domain=0&instance=0``: PX4 over its uXRCE-DDS bridge."""

CMD_SET_GPS_GLOBAL_ORIGIN = 100000
"""PX4's internal VEHICLE_CMD_SET_GPS_GLOBAL_ORIGIN (what its MAVLink receiver turns
SET_GPS_GLOBAL_ORIGIN into); PX4 sends no ack for it, the EKF origin shows it."""

_OUT: Mapping[str, tuple[str, str]] = {  # topic: (type, what it is to the transport)
    "vehicle_status": ("VehicleStatus", "core"),
    "vehicle_local_position": ("VehicleLocalPosition", "core"),
    "vehicle_attitude": ("VehicleAttitude", "expected"),
    "vehicle_odometry": ("VehicleOdometry", "expected"),
    "vehicle_gps_position": ("SensorGps", "expected"),
    "vehicle_land_detected": ("VehicleLandDetected", "expected"),
    "home_position": ("HomePosition", "core expected"),
    "vehicle_global_position": ("VehicleGlobalPosition", "core expected"),
    "battery_status": ("BatteryStatus", "expected"),
    "distance_sensor": ("DistanceSensor", "optional: not bridged by default"),
    "vehicle_command_ack": ("VehicleCommandAck", "core"),
    "log_message": ("LogMessage", "optional: not bridged by default"),
}
OUT_TOPICS: Mapping[str, str] = MappingProxyType({t: ty for t, (ty, _) in _OUT.items()})
"""The ``fmu/out`` topics read, and their types."""
CORE_TOPICS = tuple(t for t, (_, role) in _OUT.items() if "core" in role)
"""``fmu/out`` topics the core cannot fly without (only in versions without a type here:
:class:`MessageSetError`)."""
EXPECTED_TOPICS = tuple(t for t, (_, role) in _OUT.items() if "expected" in role)
"""Telemetry a stock PX4 publishes: one that delivers no sample is named in a warning."""
SILENT_TOPIC_WARNING = 6.0
"""Seconds after the first heartbeat before an expected topic without a sample is named."""
DISCOVERY_SETTLE = 0.3
"""Seconds without a new endpoint before the discovered topics are taken as complete."""
IN_TOPICS: Mapping[str, str] = MappingProxyType(
    {
        "vehicle_command": "VehicleCommand",
        "offboard_control_mode": "OffboardControlMode",
        "trajectory_setpoint": "TrajectorySetpoint",
        "vehicle_visual_odometry": "VehicleOdometry",
    }
)
"""The ``fmu/in`` topics written."""

UNSUPPORTED_NOTES: Mapping[Feature, str] = MappingProxyType(
    {
        Feature.PARAMETERS: (
            "PX4's uXRCE-DDS bridge has no parameter interface; set parameters over a MAVLink "
            "link alongside (QGroundControl, or PymavlinkTransport on the vehicle's MAVLink "
            "port)"
        ),
        Feature.STREAM_RATES: (
            "the bridge's topic rates are fixed by the firmware's dds_topics.yaml"
        ),
        Feature.GLOBAL_SETPOINT: (
            "trajectory_setpoint is local NED only; use a local target (POSITION) or the "
            "autopilot's own reposition"
        ),
    }
)

# ---------------------------------------------------------------------------- URLs

_URL_HELP = (
    "a PX4 uXRCE-DDS connection string looks like px4dds://, "
    "px4dds://?domain=0&instance=1 (domain 0-232, instance >= 0: rt/px4_<instance>/fmu; "
    "px4=1.15|1.16|main pins PX4's message set instead of discovering it)"
)


@dataclass(frozen=True, slots=True)
class DdsAddress:
    """Where a PX4 is on DDS: domain, instance (namespace), message set (``None``: discovered)."""

    domain: int = px4_dds.DEFAULT_DOMAIN
    instance: int = 0
    message_set: str | None = None

    def __post_init__(self) -> None:
        px4_dds.check_domain(self.domain)
        px4_dds.namespace(self.instance)
        if self.message_set is not None:
            object.__setattr__(self, "message_set", px4_dds.message_set_name(self.message_set))

    @property
    def namespace(self) -> str:
        return px4_dds.namespace(self.instance)

    def __str__(self) -> str:
        pin = f"&px4={self.message_set}" if self.message_set else ""
        return f"px4dds://?domain={self.domain}&instance={self.instance}{pin}"


def parse_dds_url(url: str) -> DdsAddress:
    """The address in ``px4dds://?domain=N&instance=I&px4=SET`` (``ValueError`` else)."""
    if not isinstance(url, str):
        raise ValueError(f"a connection string is text, got {type(url).__name__}; {_URL_HELP}")

    def bad(why: str) -> ValueError:
        return ValueError(f"invalid connection string {url!r}: {why}; {_URL_HELP}")

    if not url.startswith(DDS_PREFIX):
        raise bad(f"it must start with {DDS_PREFIX!r}")
    parts = urlsplit(url)
    if not url[len(DDS_PREFIX) :].startswith("//"):
        raise bad("write px4dds://...")
    if parts.netloc or parts.path not in ("", "/") or parts.fragment:
        raise bad("DDS takes no host or path (participants discover each other on the domain)")
    values: dict[str, int] = {}
    pinned: str | None = None
    seen: set[str] = set()
    for key, text in parse_qsl(parts.query, keep_blank_values=True, strict_parsing=False):
        if key not in ("domain", "instance", "px4"):
            raise bad(f"unknown option {key!r}")
        if key in seen:
            raise bad(f"{key} given twice")
        seen.add(key)
        if key == "px4":
            try:
                pinned = px4_dds.message_set_name(text)
            except ValueError as exc:
                raise ValueError(f"invalid connection string {url!r}: {exc}") from None
            continue
        if not text.isdigit():
            raise bad(f"{key}={text!r} is not an integer")
        high = px4_dds.MAX_DOMAIN if key == "domain" else None
        if high is not None and int(text) > high:
            raise bad(f"{key}={int(text)} is out of range 0-{high}")
        values[key] = int(text)
    if parts.query and not seen:
        raise bad("cannot read the options")
    return DdsAddress(
        values.get("domain", px4_dds.DEFAULT_DOMAIN), values.get("instance", 0), pinned
    )


# ---------------------------------------------------------------------------- transport


IN_PROGRESS_TIMEOUT = 5.0
"""After an IN_PROGRESS ack: how long to wait for the final one (no re-sends meanwhile)."""


@dataclass(slots=True, eq=False)
class _Pending:
    """One command awaiting its final ``vehicle_command_ack``."""

    retry: CommandRetry
    progress: ProgressCallback | None
    done: anyio.Event = field(default_factory=anyio.Event)
    result: CommandResult | None = None
    error: Exception | None = None

    def finish(self, result: CommandResult | None, error: Exception | None = None) -> None:
        if not self.done.is_set():
            self.result, self.error = result, error
            self.retry.finish()
            self.done.set()


class Px4DdsTransport(TransportBase, CommandActions, VehicleTransport, Payload, Origin):
    """One PX4 over its uXRCE-DDS bridge (its options: docs/transports.md, "Px4DdsTransport")."""

    STATE_SOURCE = "vehicle_status"

    def __init__(
        self,
        url: str = "px4dds://",
        *,
        clock: Clock = system_clock,
        config: str | None = None,
        command_timeout: float = 0.5,
        command_retries: int = 5,
        match_timeout: float = 5.0,
        link_timeout: float = 3.0,
        arm_confirm_timeout: float = 2.5,
        source_system: int = 255,
        source_component: int = 190,
        system_id: int | None = None,
        firmware: Firmware | None = None,
    ) -> None:
        self._address = parse_dds_url(url)
        if firmware not in (None, Firmware.PX4):
            raise ValueError("the uXRCE-DDS bridge is PX4's: firmware must be PX4 or None")
        checks.positive(
            command_timeout=command_timeout,
            match_timeout=match_timeout,
            link_timeout=link_timeout,
            arm_confirm_timeout=arm_confirm_timeout,
        )
        if isinstance(command_retries, bool) or command_retries < 1:
            raise ValueError(f"command_retries must be >= 1, got {command_retries!r}")
        checks.ids(source_system=source_system, source_component=source_component)
        if config is not None and not config.lstrip().startswith("<"):
            raise ValueError("config is Cyclone DDS XML text (it starts with '<')")
        super().__init__(str(url), clock, link_timeout=link_timeout,
                         arm_confirm_timeout=arm_confirm_timeout, codec=Px4Modes())  # fmt: skip
        self._config = config
        self.command_timeout = float(command_timeout)
        self.command_retries = int(command_retries)
        self.match_timeout = float(match_timeout)
        self.link_timeout = float(link_timeout)
        self.source_system = source_system
        self.source_component = source_component
        self._want_system = system_id
        self._participant: Any = None
        self._readers: dict[str, Any] = {}
        self._writers: dict[str, Any] = {}
        self._types: dict[str, type[Any]] = {}
        self._builtin: list[Any] = []
        self._listener: Any = None
        self._inbox: LoopInbox[None] = LoopInbox(self._drain)
        # what the vehicle publishes ("out") and reads ("in"): topic -> versions, from discovery
        self._seen: dict[str, dict[str, set[int]]] = {"out": {}, "in": {}}
        self._seen_change = -math.inf
        self._message_set: str | None = None
        self._versions: dict[tuple[str, str], tuple[str, int]] = {}  # -> (set, version)
        self._unsupported: dict[str, set[int]] = {}  # topics only in versions without a type
        self._resolved = False
        self._samples: dict[str, int] = {}
        self._warned_silent = False
        self._first_heard = math.inf
        self._pending: dict[int, _Pending] = {}
        self._command_locks: dict[int, anyio.Lock] = {}
        self._roll = 0.0
        self._pitch = 0.0
        self._rates = (0.0, 0.0, 0.0)
        self._mode = "UNKNOWN"
        self._landed: tuple[bool, bool] | None = None
        self._home_amsl: float | None = None
        self._origin_key: tuple[float, float, float] | None = None
        self._t0 = clock.monotonic()
        self._handlers: dict[str, Callable[[Any, float], None]] = {
            name: getattr(self, "_on_" + name) for name in OUT_TOPICS
        }

    # ------------------------------------------------------------- identity

    @property
    def address(self) -> DdsAddress:
        return self._address

    @property
    def message_set(self) -> str | None:
        """The PX4 message set in use (``1.16``, ...): pinned, or discovered on start."""
        return self._message_set

    @property
    def topic_versions(self) -> Mapping[str, int]:
        """``{"out/home_position": 1, ...}``: the version of every topic read or written."""
        return MappingProxyType({f"{d}/{t}": v for (d, t), (_s, v) in self._versions.items()})

    def vehicle_topics(self, direction: str = "out") -> Mapping[str, frozenset[int]]:
        """What the vehicle publishes (``"out"``) or reads (``"in"``): topic -> versions."""
        return MappingProxyType({t: frozenset(v) for t, v in self._seen[direction].items()})

    @property
    def capabilities(self) -> TransportCapabilities:
        return TransportCapabilities(
            "PX4 uXRCE-DDS",
            frozenset(Feature) - frozenset(UNSUPPORTED_NOTES),
            UNSUPPORTED_NOTES,
            frozenset({NavigationMethod.POSITION_GLOBAL}),
        )

    # ------------------------------------------------------------- lifecycle

    async def start(self) -> None:
        if self._check_startable():
            return
        try:
            from cyclonedds.builtin import (
                BuiltinDataReader,
                BuiltinTopicDcpsPublication,
                BuiltinTopicDcpsSubscription,
            )
            from cyclonedds.core import Listener
            from cyclonedds.domain import DomainParticipant

            for name in px4_dds.MESSAGE_SETS:
                px4_dds.message_set(name)  # the generated types (they import cyclonedds)
        except ImportError as exc:  # pragma: no cover - the extra is not installed
            raise ImportError(
                "the PX4 uXRCE-DDS transport needs cyclonedds: pip install 'nectar-async[dds]'"
            ) from exc
        self._inbox.open()
        domain = px4_dds.domain_for(self._address.domain, self._config)
        dp = DomainParticipant(domain)
        self._participant = dp
        self._listener = Listener(on_data_available=self._on_data_available)  # type: ignore[no-untyped-call]
        self._builtin = [
            BuiltinDataReader(dp, BuiltinTopicDcpsPublication),
            BuiltinDataReader(dp, BuiltinTopicDcpsSubscription),
        ]
        await self._start_tasks(
            (self._watchdog_task, "the link watchdog"), (self._discover, "discovery")
        )
        if self._address.message_set is not None:
            self._resolve(self._address.message_set)
        logger.info(
            "PX4 uXRCE-DDS transport on domain %d under %s (%s)", domain,
            self._address.namespace,
            f"message set {self._message_set} pinned" if self._message_set else
            "discovering the message set",
        )  # fmt: skip

    # ------------------------------------------------------------- discovery

    def _poll_builtin(self) -> bool:
        """Fold newly discovered endpoints into :attr:`_seen`; True when one is new."""
        if not self._builtin:
            return False
        own = self._participant.guid
        prefix = self._address.namespace + "/"
        changed = False
        for reader, direction in zip(self._builtin, ("out", "in"), strict=True):
            for ep in px4_dds.take_all(reader, 256):  # a gone endpoint is an invalid sample
                if ep.participant_key == own:
                    continue
                name = str(ep.topic_name)
                if not name.startswith(prefix + direction + "/"):
                    continue
                base = name[len(prefix) + len(direction) + 1 :]
                if "/" in base:
                    continue
                topic, version = px4_dds.split_version(base)
                versions = self._seen[direction].setdefault(topic, set())
                if version not in versions:
                    versions.add(version)
                    changed = True
        if changed:
            self._seen_change = self.clock.monotonic()
        return changed

    def _choose_set(self) -> str:
        """The newest message set whose topic versions agree with every discovered topic it
        knows (the most agreeing, then the fewest disagreeing, when none agrees with all)."""
        best: tuple[int, int, int] | None = None
        chosen = next(reversed(list(px4_dds.MESSAGE_SETS)))
        for rank, name in enumerate(px4_dds.MESSAGE_SETS):
            module = px4_dds.message_set(name)
            agree = disagree = 0
            for direction, topics in (("out", OUT_TOPICS), ("in", IN_TOPICS)):
                for topic, tname in topics.items():
                    seen = self._seen[direction].get(topic)
                    if not seen:
                        continue
                    if module.MESSAGE_VERSIONS[tname] in seen:
                        agree += 1
                    else:
                        disagree += 1
            score = (-disagree, agree, rank)
            if best is None or score > best:
                best, chosen = score, name
        return chosen

    def _pick(self, direction: str, topic: str, tname: str, primary: str) -> tuple[str, int] | None:
        """(message set, version) for one topic: the primary set's when the vehicle uses it
        (or it is not discovered yet), else another set's the vehicle uses; None: none."""
        seen = self._seen[direction].get(topic)
        version = px4_dds.message_set(primary).MESSAGE_VERSIONS[tname]
        if not seen or version in seen or self._address.message_set is not None:
            return primary, version
        for name in reversed(list(px4_dds.MESSAGE_SETS)):
            v = px4_dds.message_set(name).MESSAGE_VERSIONS[tname]
            if v in seen:
                return name, v
        return None

    def supported_versions(self, topic: str) -> tuple[int, ...]:
        """The versions of an ``fmu/out`` or ``fmu/in`` topic this SDK has types for."""
        tname = OUT_TOPICS.get(topic) or IN_TOPICS[topic]
        return tuple(sorted({px4_dds.message_set(n).MESSAGE_VERSIONS[tname]
                             for n in px4_dds.MESSAGE_SETS}))  # fmt: skip

    def _resolve(self, primary: str) -> None:
        """Create the readers and writers, each topic in the version :meth:`_pick` gives."""
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        dp = self._participant
        inst = self._address.instance
        self._message_set = primary
        for direction, topics in (("out", OUT_TOPICS), ("in", IN_TOPICS)):
            for name, tname in topics.items():
                pick = self._pick(direction, name, tname, primary)
                if pick is None:
                    self._unsupported[name] = set(self._seen[direction].get(name, ()))
                    continue
                set_name, version = pick
                self._versions[(direction, name)] = pick
                cls = px4_dds.message_set(set_name).TYPES[tname]
                topic = Topic(dp, px4_dds.topic_name(inst, direction, name, version), cls)
                if direction == "out":
                    depth = 16 if name in ("vehicle_command_ack", "distance_sensor",
                                           "log_message") else 1  # fmt: skip
                    self._readers[name] = DataReader(
                        dp, topic, qos=px4_dds.reader_qos(depth), listener=self._listener
                    )
                else:
                    self._writers[name] = DataWriter(dp, topic, qos=px4_dds.writer_qos())
                    self._types[name] = cls
        mixed = sorted(f"{d}/{t}_v{v} ({s})" for (d, t), (s, v) in self._versions.items()
                       if s != primary)  # fmt: skip
        logger.info(
            "PX4 message set %s%s%s", primary,
            f"; from other sets: {', '.join(mixed)}" if mixed else "",
            f"; no type here for {', '.join(sorted(self._unsupported))}"
            if self._unsupported else "",
        )  # fmt: skip
        self._resolved = True
        self._inbox.push(None)  # take what arrived before the readers had the listener

    async def _discover(self) -> None:
        """Read the builtin topics until the endpoints settle (:data:`DISCOVERY_SETTLE`),
        resolve, keep reading (for the diagnostics of a topic that does not arrive)."""
        while self._running:
            self._poll_builtin()
            now = self.clock.monotonic()
            if (
                not self._resolved
                and self._seen["out"].get("vehicle_status")
                and now - self._seen_change >= DISCOVERY_SETTLE
            ):
                self._resolve(self._choose_set())
            await self.clock.sleep(0.05 if not self._resolved else 0.25)

    def _describe(self, topic: str) -> str:
        direction = "out" if topic in OUT_TOPICS else "in"

        def named(v: int) -> str:
            return f"{topic}_v{v}" if v else topic

        seen = sorted(self._seen[direction].get(topic, ()))
        published = ", ".join(map(named, seen)) if seen else "nothing"
        verb = "publishes" if direction == "out" else "reads"
        supported = ", ".join(f"v{v}" for v in self.supported_versions(topic))
        text = (
            f"fmu/{direction}/{topic}: the vehicle {verb} {published}; this SDK has "
            f"{supported} (message sets {', '.join(px4_dds.MESSAGE_SETS)})"
        )
        used = self._versions.get((direction, topic))
        if self._address.message_set is not None and used is not None:
            text += f"; the pinned set {self._address.message_set} uses {named(used[1])}"
        return text

    def _core_problems(self) -> dict[str, set[int]]:
        """Core topics, vehicle_command only in versions without a type (pinned: not the set's)."""
        out: dict[str, set[int]] = {}
        for topic in (*CORE_TOPICS, "vehicle_command"):
            direction = "out" if topic in OUT_TOPICS else "in"
            seen = self._seen[direction].get(topic)
            used = self._versions.get((direction, topic))
            if topic in self._unsupported or (seen and (used is None or used[1] not in seen)):
                out[topic] = set(seen or ())
        return out

    def _message_set_error(
        self, problems: Mapping[str, set[int]], timeout: float
    ) -> MessageSetError:
        pinned = self._address.message_set is not None
        pin = f" (message set {self._message_set} pinned by the URL)" if pinned else ""
        advice = (
            "drop px4= from the URL to read the versions the vehicle publishes, or pin its set"
            if pinned
            else "fly a PX4 release with a supported message set "
            "(docs/transports.md#px4-releases-message-sets)"
        )
        lines = "; ".join(self._describe(t) for t in problems)
        return MessageSetError(
            f"PX4 on DDS domain {self._address.domain} under {self._address.namespace} speaks "
            f"a message set this SDK cannot read{pin}: {lines}. Within {timeout:.1f} s no "
            f"supported version of these topics arrived; {advice}",
            {t: tuple(sorted(v)) for t, v in problems.items()},
            {t: self.supported_versions(t) for t in problems},
        )

    async def stop(self) -> None:
        self._inbox.close()
        if not await self._stop_tasks():
            return
        for p in self._pending.values():
            p.finish(None, TransportClosedError("the transport was stopped"))
        self._pending.clear()
        self._readers.clear()
        self._writers.clear()
        self._builtin.clear()
        self._participant = None  # deleting the participant deletes its readers and writers
        self._close_telemetry()

    def _on_data_available(self, _reader: Any) -> None:
        # Cyclone's thread (or the writer's, in-process): one loop wake-up per batch
        self._inbox.push(None)

    def _drain(self, _batch: list[None]) -> None:
        """On the loop: take every reader's samples into its handler."""
        from nectar_async.interfaces.px4_dds import take_all

        if not self._running:
            return
        now = self.clock.monotonic()
        for name, reader in self._readers.items():
            samples = take_all(reader)
            if not samples:
                continue
            handler = self._handlers[name]
            self._samples[name] = self._samples.get(name, 0) + len(samples)
            for sample in samples:
                self._receive(handler, sample, now)

    def _heard(self, now: float) -> None:
        if self._sysid is None:  # an ack for someone else before PX4's first status
            return
        self._last_rx = now
        if not self._connected:
            self._connected = True
            self._first_heard = min(self._first_heard, now)
            logger.info("PX4 system %s heard on DDS", self._sysid)

    def silent_topics(self) -> list[str]:
        """Expected telemetry topics (:data:`EXPECTED_TOPICS`) without a sample so far."""
        return [t for t in EXPECTED_TOPICS if not self._samples.get(t)]

    def _watch(self, now: float) -> None:
        if not self._warned_silent and now - self._first_heard >= SILENT_TOPIC_WARNING:
            self._warned_silent = True
            for topic in self.silent_topics():
                logger.warning("no %s from PX4 in %.0f s after its first vehicle_status (%s): "
                               "the telemetry it carries stays empty", topic,
                               SILENT_TOPIC_WARNING, self._describe(topic))  # fmt: skip
        super()._watch(now)

    # ------------------------------------------------------------- telemetry

    def _on_vehicle_status(self, s: Any, now: float) -> None:
        sysid = int(s.system_id)
        if self._want_system is not None and sysid != self._want_system:
            return
        if self._sysid is None:
            self._sysid, self._firmware = sysid, Firmware.PX4
        armed = int(s.arming_state) == px4_dds.ARMING_STATE_ARMED
        nav = int(s.nav_state)
        mode = px4_dds.NAV_STATE_MODES.get(nav, f"UNKNOWN({nav})")
        self._mode = mode
        status = convert.system_status(armed, bool(s.failsafe), bool(s.pre_flight_checks_pass))
        self._heard(now)
        self._publish_state(VehicleState(True, armed, mode, status, Firmware.PX4, sysid, now))
        if self._landed is not None:
            self._pub(self.telemetry.landed_state, convert.landed_state(*self._landed, mode))

    def _on_vehicle_local_position(self, m: Any, now: float) -> None:
        if m.xy_valid and m.z_valid:
            pose = convert.local_pose(
                (m.x, m.y, m.z), (m.vx, m.vy, m.vz), m.heading, self._roll, self._pitch, now
            )
            self._pub(self.telemetry.local_pose, pose)
        if m.xy_global and m.z_global:
            key = (float(m.ref_lat), float(m.ref_lon), float(m.ref_alt))
            if key != self._origin_key and all(map(math.isfinite, key)):
                self._origin_key = key
                lat, lon, amsl = key
                point = GeoPoint(lat, lon, amsl + geoid_height(lat, lon), amsl, None, now)
                self._pub(self.telemetry.origin, point)

    def _on_vehicle_attitude(self, m: Any, now: float) -> None:
        att, heading = convert.attitude_from_q(m.q, self._rates, now)
        self._roll, self._pitch = att.roll, att.pitch
        self._pub(self.telemetry.attitude, att)
        self._pub(self.telemetry.heading, heading)

    def _on_vehicle_odometry(self, m: Any, now: float) -> None:
        w = m.angular_velocity
        self._rates = (float(w[0]), float(w[1]), float(w[2]))

    def _on_vehicle_global_position(self, m: Any, now: float) -> None:
        # PX4 1.15 has no validity flags: it publishes a global position only when valid
        if not (getattr(m, "lat_lon_valid", True) and getattr(m, "alt_valid", True)):
            return
        lat, lon, amsl = float(m.lat), float(m.lon), float(m.alt)
        ell = float(m.alt_ellipsoid)
        if not math.isfinite(ell) or ell == 0.0:
            ell = amsl + geoid_height(lat, lon)
        rel = amsl - self._home_amsl if self._home_amsl is not None else None
        if rel is not None:
            self._pub(self.telemetry.rel_alt, rel)
        self._pub(self.telemetry.gps, GeoPoint(lat, lon, ell, amsl, rel, now))

    def _on_vehicle_gps_position(self, m: Any, now: float) -> None:
        fix = enum_or(GpsFix, int(m.fix_type), GpsFix.NO_FIX)
        eph = float(m.eph) if math.isfinite(m.eph) and m.eph > 0 else None
        epv = float(m.epv) if math.isfinite(m.epv) and m.epv > 0 else None
        self._pub(self.telemetry.gps_info, GpsInfo(fix, int(m.satellites_used), eph, epv, now))

    def _on_vehicle_land_detected(self, m: Any, now: float) -> None:
        self._landed = (bool(m.landed), bool(m.in_descend))
        self._pub(self.telemetry.landed_state, convert.landed_state(*self._landed, self._mode))

    def _on_home_position(self, m: Any, now: float) -> None:
        if not (m.valid_hpos and m.valid_alt):
            return
        lat, lon, amsl = float(m.lat), float(m.lon), float(m.alt)
        self._home_amsl = amsl
        point = GeoPoint(lat, lon, amsl + geoid_height(lat, lon), amsl, 0.0, now)
        self._pub(self.telemetry.home, HomePosition(point, Vec3(m.y, m.x, -m.z), now))

    def _on_battery_status(self, m: Any, now: float) -> None:
        v, a, r = float(m.voltage_v), float(m.current_a), float(m.remaining)
        self._pub(
            self.telemetry.battery,
            BatteryState(v if v > 0 else None, a if a >= 0 else None, r if r >= 0 else None, now),
        )

    def _on_distance_sensor(self, m: Any, now: float) -> None:
        raw = int(m.orientation)
        self._merge_distance(DistanceReading(
            float(m.current_distance), SensorOrientation.from_raw(raw), float(m.min_distance),
            float(m.max_distance), int(m.device_id), int(m.type), None, raw, now,
        ))  # fmt: skip

    def _on_log_message(self, m: Any, now: float) -> None:
        raw = bytes(int(c) & 0xFF for c in m.text)
        text = raw.split(b"\0", 1)[0].decode("utf-8", "replace").strip()
        if text:
            # PX4's log levels are the Linux kernel's, as MAV_SEVERITY (0 emergency - 7 debug)
            severity = min(max(int(m.severity), 0), 7)
            self._pub(self.telemetry.status_text, StatusText(text, severity, now))

    def _on_vehicle_command_ack(self, m: Any, now: float) -> None:
        if int(m.target_system) not in (0, self.source_system):
            return
        p = self._pending.get(int(m.command))
        if p is None or p.done.is_set():
            return
        result = int(m.result)
        if result == px4_dds.VEHICLE_CMD_RESULT_IN_PROGRESS:
            p.retry.progress(now)
            if p.progress is not None:
                p.progress(float(m.result_param1))
            return
        p.finish(CommandResult(int(m.command), result, int(m.result_param1),
                               int(m.result_param2), p.retry.attempts))  # fmt: skip

    # ------------------------------------------------------------- waiting

    def _not_connected(self, timeout: float) -> Exception:
        self._poll_builtin()
        problems = self._core_problems()
        if not self._resolved and self._seen["out"].get("vehicle_status"):
            problems.setdefault("vehicle_status", set(self._seen["out"]["vehicle_status"]))
        if problems:
            return self._message_set_error(problems, timeout)
        heard = sorted(f"{d}/{t}" for d in ("out", "in") for t in self._seen[d])
        seen = (f"; discovered under it: {', '.join(heard[:8])}"
                f"{' ...' if len(heard) > 8 else ''}") if heard else ""  # fmt: skip
        return NotConnectedError(
            f"no vehicle_status from PX4 on DDS domain {self._address.domain} under "
            f"{self._address.namespace} within {timeout:.1f} s (is the agent running, "
            f"with the same domain and namespace?){seen}"
        )

    async def wait_connected(self, timeout: float) -> VehicleState:
        """The first ``vehicle_status``, the core topics in readable versions (else raises)."""
        deadline = self.clock.monotonic() + timeout
        state = await super().wait_connected(timeout)
        # the core topics' rule: docs/transports.md, "Px4DdsTransport" (wait_connected)
        while True:
            self._poll_builtin()
            problems = self._core_problems()
            if not self._seen["out"].get("vehicle_local_position"):
                problems.setdefault("vehicle_local_position", set())
            if not problems or self.clock.monotonic() >= deadline:
                break
            await self.clock.sleep(0.05)
        if problems:
            raise self._message_set_error(problems, timeout)
        return state

    async def _wait_matched(self) -> None:
        """Until the command writer and the ack reader have both found PX4."""
        writer = self._writer("vehicle_command")
        reader = self._readers.get("vehicle_command_ack")
        if reader is None:
            raise self._message_set_error(
                {"vehicle_command_ack": self._unsupported.get("vehicle_command_ack", set())},
                self.match_timeout,
            )
        deadline = self.clock.monotonic() + self.match_timeout
        while not (writer.get_matched_subscriptions() and reader.get_matched_publications()):
            if self.clock.monotonic() > deadline:
                raise NotConnectedError(
                    f"DDS discovery: fmu/in/vehicle_command and fmu/out/vehicle_command_ack "
                    f"did not both match PX4 within {self.match_timeout:.1f} s ("
                    f"{self._describe('vehicle_command')}; "
                    f"{self._describe('vehicle_command_ack')})"
                )
            await self.clock.sleep(0.02)

    def _writer(self, name: str) -> Any:
        writer = self._writers.get(name)
        if writer is None:
            if name in self._unsupported:
                raise self._message_set_error({name: self._unsupported[name]}, 0.0)
            raise NotConnectedError(
                f"fmu/in/{name}: PX4's message set is not known yet (no vehicle_status "
                "discovered; wait_connected first)"
            )
        return writer

    def _write(self, writer: Any, msg: Any) -> None:
        writer.write(msg)
        self._sent += 1

    # ------------------------------------------------------------- commands

    async def send_command(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        progress: ProgressCallback | None = None,
        expect_ack: bool = True,
    ) -> CommandResult:
        """A VEHICLE_CMD re-sent (:class:`CommandRetry`) until its ``vehicle_command_ack``."""
        if len(params) > 7:
            raise ValueError(f"a vehicle command has 7 parameters, got {len(params)}")
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        sysid = self._require_bound()
        await self._wait_matched()
        msg = self._types["vehicle_command"](
            timestamp=0,
            param1=p[0], param2=p[1], param3=p[2], param4=p[3], param5=p[4], param6=p[5],
            param7=p[6], command=int(command), target_system=sysid, target_component=1,
            source_system=self.source_system, source_component=self.source_component,
            confirmation=0, from_external=True,
        )  # fmt: skip
        writer = self._writer("vehicle_command")
        if not expect_ack:
            self._write(writer, msg)
            return CommandResult(int(command), px4_dds.VEHICLE_CMD_RESULT_ACCEPTED)
        # one command of a kind at a time: acks name the command only
        lock = self._command_locks.setdefault(int(command), anyio.Lock())
        async with lock:
            return await self._send_and_wait(int(command), msg, writer, progress)

    async def _send_and_wait(
        self, command: int, msg: Any, writer: Any, progress: ProgressCallback | None
    ) -> CommandResult:
        clock = self.clock
        retry = CommandRetry(self.command_timeout, self.command_retries, IN_PROGRESS_TIMEOUT)
        pending = self._pending[command] = _Pending(retry, progress)
        try:
            while not pending.done.is_set():
                now = clock.monotonic()
                if now >= retry.deadline or retry.attempts == 0:
                    if not retry.may_resend:
                        raise retry.timed_out(command)
                    msg.confirmation = retry.send(now)
                    self._write(writer, msg)
                with clock.move_on_after(max(0.0, retry.deadline - clock.monotonic())):
                    await pending.done.wait()
        finally:
            self._pending.pop(command, None)
        if pending.error is not None:
            raise pending.error
        result = pending.result
        assert result is not None
        if result.result != px4_dds.VEHICLE_CMD_RESULT_ACCEPTED:
            err = CommandRejectedError(command, result.result)
            err.attempts = result.attempts
            raise err
        return result

    async def _command(self, command: int, params: Sequence[float], what: str) -> None:
        await self.send_command(command, params)

    async def _send_arm(self, arm: bool, force: bool, seq: int) -> str:
        params = (1.0 if arm else 0.0, ARM_FORCE_MAGIC if force else 0.0)
        await self.send_command(MAV_CMD_COMPONENT_ARM_DISARM, params)
        return "arm" if arm else "disarm"

    async def _send_mode(self, name: str, timeout: float) -> None:
        if name not in px4_dds.NAV_STATE_BY_MODE:
            raise ValueError(f"mode {name!r} has no vehicle_status nav_state to confirm it by")
        assert self._codec is not None
        await self.send_command(MAV_CMD_DO_SET_MODE, self._codec.set_mode_params(name))

    def _home_or_origin_amsl(self) -> float:
        home = self.telemetry.home.value
        if home is not None and home.point.amsl is not None:
            return home.point.amsl
        origin = self.telemetry.origin.value
        if origin is not None and origin.amsl is not None:
            return origin.amsl
        raise NotConnectedError("no home position or EKF origin from PX4 yet")

    async def command_takeoff(self, altitude: float) -> None:
        alt = checks.takeoff_altitude(altitude)
        self._require_bound()
        # PX4 reads param7 as AMSL (there is no MIS_TAKEOFF_ALT to set: no parameters here)
        amsl = self._home_or_origin_amsl() + alt
        nan = math.nan
        await self.send_command(MAV_CMD_NAV_TAKEOFF, (nan, 0.0, 0.0, nan, nan, nan, amsl))

    async def command_land(self) -> None:
        nan = math.nan
        await self.send_command(MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, nan, nan, nan, nan))

    async def reposition(self, target: GlobalTarget, *, speed: float | None = None) -> None:
        """VEHICLE_CMD_DO_REPOSITION with the change-mode flag (float64 lat/lon params)."""
        v = checks.reposition(target, speed)
        heading = math.nan if target.yaw is None else math.degrees(enu_yaw_to_ned(target.yaw))
        params = (v, 1.0, 0.0, heading, target.latitude, target.longitude, target.altitude_amsl)
        await self.send_command(MAV_CMD_DO_REPOSITION, params)

    async def set_origin(self, latitude: float, longitude: float, altitude_amsl: float) -> None:
        """VEHICLE_CMD_SET_GPS_GLOBAL_ORIGIN (no ack) until the EKF origin shows it."""
        lat, lon, alt = checks.position(latitude, longitude, altitude_amsl)
        params = (0.0, 0.0, 0.0, math.nan, lat, lon, alt)

        async def send() -> None:
            await self.send_command(CMD_SET_GPS_GLOBAL_ORIGIN, params, expect_ack=False)

        def shows(o: GeoPoint) -> bool:
            return abs(o.latitude - lat) < 1e-6 and abs(o.longitude - lon) < 1e-6

        await self._confirm_origin(send, shows, "SET_GPS_GLOBAL_ORIGIN",
                                   self.command_retries, self.command_timeout * 2)  # fmt: skip

    # ------------------------------------------------------------- setpoints

    def _current(self) -> LocalPose | None:
        return self.telemetry.local_pose.value

    def _send_trajectory(self, tr: convert.Trajectory, *, position: bool) -> None:
        self._require_bound()
        self._writer("trajectory_setpoint")
        ocm = self._types["offboard_control_mode"](
            timestamp=0, position=position, velocity=not position
        )
        pos, vel, yaw, yawspeed = tr
        free = dict.fromkeys(("acceleration", "jerk"), [math.nan] * 3)  # not controlled
        sp = self._types["trajectory_setpoint"](
            timestamp=0, position=list(pos), velocity=list(vel), yaw=yaw, yawspeed=yawspeed, **free
        )
        self._write(self._writer("offboard_control_mode"), ocm)
        self._write(self._writer("trajectory_setpoint"), sp)

    async def _send_velocity(
        self, velocity: Vec3, frame: TargetFrame, yaw_rate: float | None, yaw: float | None
    ) -> None:
        cur = self._current()
        current_yaw = cur.yaw if cur is not None else 0.0
        tr = convert.trajectory_for_velocity(velocity, frame, current_yaw, yaw, yaw_rate)
        self._send_trajectory(tr, position=False)

    async def send_local_target(self, target: LocalTarget) -> None:
        checks.local_target(target)
        cur = self._current()
        tr = convert.trajectory_for_position(
            target,
            cur.position if cur is not None else None,
            cur.yaw if cur is not None else None,
        )
        self._send_trajectory(tr, position=True)

    async def send_global_target(self, target: GlobalTarget) -> None:
        self.capabilities.require(Feature.GLOBAL_SETPOINT)

    async def send_vision_pose(self, pose: LocalPose) -> None:
        checks.vision_pose(pose)
        self._require_running()
        self._writer("vehicle_visual_odometry")
        pos, q, _vel = convert.vision_odometry(pose)
        us = int((self.clock.monotonic() - self._t0) * 1e6)
        unknown = dict.fromkeys(
            ("velocity", "angular_velocity", "velocity_variance"), [math.nan] * 3
        )
        variance = dict.fromkeys(("position_variance", "orientation_variance"), [0.01] * 3)
        msg = self._types["vehicle_visual_odometry"](
            timestamp=0,
            timestamp_sample=us,
            pose_frame=px4_dds.POSE_FRAME_NED,
            position=pos,
            q=q,
            velocity_frame=px4_dds.VELOCITY_FRAME_NED,
            quality=100,
            **unknown,
            **variance,
        )
        self._write(self._writer("vehicle_visual_odometry"), msg)
        self._pub(self.telemetry.vision_pose, checks.stamped(pose, self.clock.monotonic()))

    def __repr__(self) -> str:
        return f"Px4DdsTransport({self._url!r}, system_id={self._sysid})"
