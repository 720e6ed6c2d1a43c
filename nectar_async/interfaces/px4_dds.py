"""What PX4's uXRCE-DDS bridge looks like on DDS, shared by the transport and the simulator.

PX4 (``uxrce_dds_client``) and a Micro XRCE-DDS agent put uORB topics on a DDS domain
(0 by default) as

* ``rt/fmu/out/<topic>`` (published by PX4) and ``rt/fmu/in/<topic>`` (read by PX4);
  instance *i* > 0 (``UXRCE_DDS_NS_IDX``, multi-vehicle SITL) under ``rt/px4_<i>/fmu/...``;
* a message with ``MESSAGE_VERSION`` > 0 carries a ``_v<N>`` suffix
  (``rt/fmu/out/vehicle_status_v1``);
* best-effort, volatile, keep-last QoS (depth 1 for PX4's writers), XCDR1 data, DDS type
  ``px4_msgs::msg::dds_::<Name>_``; no type information travels on the wire, so the layout
  of each type comes from the PX4 release's ``msg/`` folder: one generated module per
  supported release (:data:`MESSAGE_SETS`), and the topic names (their ``_v<N>`` suffixes)
  tell the releases apart.

This module imports cyclonedds lazily (the ``dds`` extra): importing it is free.
"""

from __future__ import annotations

import hashlib
import importlib
import re
import threading
import typing
from collections.abc import Mapping
from types import MappingProxyType, ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from cyclonedds.domain import Domain
    from cyclonedds.qos import Qos

__all__ = [
    "DEFAULT_DOMAIN",
    "LOOPBACK_CONFIG",
    "MESSAGE_SETS",
    "NAV_STATE_BY_MODE",
    "NAV_STATE_MODES",
    "PROCESS_LOCAL_CONFIG",
    "check_domain",
    "domain_for",
    "layout",
    "layout_fingerprint",
    "message_set",
    "message_set_name",
    "namespace",
    "reader_qos",
    "split_version",
    "take_all",
    "topic_name",
    "writer_qos",
]

DEFAULT_DOMAIN = 0
"""PX4's default ``UXRCE_DDS_DOM_ID``."""

LOOPBACK_CONFIG = """<?xml version="1.0" encoding="UTF-8" ?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
"""
"""Cyclone DDS configuration of the default: loopback only, unicast discovery of the
participants on this machine (a SITL and its agent), nothing on any other interface."""

PROCESS_LOCAL_CONFIG = """<?xml version="1.0" encoding="UTF-8" ?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery><ParticipantIndex>none</ParticipantIndex></Discovery>
  </Domain>
</CycloneDDS>
"""
"""A configuration that looks for no other process: participants of this process (a
simulator and the transports flying it, as in tests) still meet, two processes configured
so never do (parallel test runs on the same domain id stay apart)."""

MAX_DOMAIN = 232
"""The largest domain id whose ports fit the RTPS port mapping (DDS: 0-232)."""


def namespace(instance: int) -> str:
    """``rt/fmu`` for instance 0, ``rt/px4_<i>/fmu`` for instance *i* (PX4 multi-vehicle)."""
    if isinstance(instance, bool) or not isinstance(instance, int) or instance < 0:
        raise ValueError(f"a PX4 instance is an integer >= 0, got {instance!r}")
    return "rt/fmu" if instance == 0 else f"rt/px4_{instance}/fmu"


_TOPIC_RE = re.compile(r"^[a-z][a-z0-9_]*$")


def topic_name(instance: int, direction: str, topic: str, version: int = 0) -> str:
    """The DDS topic of a bridge topic: ``topic_name(1, "out", "vehicle_status", 1)`` is
    ``rt/px4_1/fmu/out/vehicle_status_v1``."""
    if direction not in ("in", "out"):
        raise ValueError(f"direction is 'in' or 'out', got {direction!r}")
    if not _TOPIC_RE.match(topic):
        raise ValueError(f"not a uORB topic name: {topic!r}")
    suffix = f"_v{version}" if version > 0 else ""
    return f"{namespace(instance)}/{direction}/{topic}{suffix}"


_VERSION_RE = re.compile(r"^(?P<topic>[a-z][a-z0-9_]*?)_v(?P<v>[0-9]+)$")


def split_version(name: str) -> tuple[str, int]:
    """``("home_position", 1)`` of ``home_position_v1``; ``(name, 0)`` without a suffix."""
    m = _VERSION_RE.match(name)
    return (m["topic"], int(m["v"])) if m else (name, 0)


MESSAGE_SETS: Mapping[str, str] = MappingProxyType(
    {
        "1.15": "px4_msgs_v1_15",
        "1.16": "px4_msgs_v1_16",
        "main": "px4_msgs_main",
    }
)
"""The PX4 message sets this SDK has types for, oldest first -> their generated module
(``nectar_async.interfaces.<module>``; each records its PX4 release and source commit):
``1.15`` (PX4 v1.15.0-v1.15.4: no message versions, no topic suffix), ``1.16`` (v1.16.0-
v1.16.2: ``vehicle_status_v1``), ``main`` (PX4 main of July 2025: ``home_position_v1``,
``battery_status_v1`` with new layouts)."""

_SET_ALIASES: Mapping[str, str] = MappingProxyType(
    {
        **{a: "1.15" for a in ("v1.15", *(f"{p}1.15.{i}" for p in ("", "v") for i in range(5)))},
        **{a: "1.16" for a in ("v1.16", *(f"{p}1.16.{i}" for p in ("", "v") for i in range(3)))},
        "main-2025-07": "main",
    }
)


def message_set_name(text: str) -> str:
    """The message set ``text`` names (``1.15``, ``v1.16.0``, ``main`` ...); anything else
    raises ``ValueError`` listing the supported sets."""
    name = str(text).strip().lower()
    name = _SET_ALIASES.get(name, name)
    if name not in MESSAGE_SETS:
        raise ValueError(
            f"unknown PX4 message set {text!r}: this SDK has types for "
            f"{', '.join(MESSAGE_SETS)} (e.g. px4=1.15, px4=v1.16.0, px4=main)"
        )
    return name


def message_set(name: str) -> ModuleType:
    """The generated module of a message set (imports cyclonedds)."""
    return importlib.import_module(
        f"nectar_async.interfaces.{MESSAGE_SETS[message_set_name(name)]}"
    )


def layout(cls: type[Any]) -> str:
    """A generated type's fields in wire order, ``"uint64 timestamp; float32[3] position;
    ..."`` (nested types inline): what must match the firmware byte for byte."""
    parts: list[str] = []
    for name, ann in typing.get_type_hints(cls, include_extras=True).items():
        if typing.get_origin(ann) is typing.Annotated:
            token = str(typing.get_args(ann)[1])
            token = re.sub(r"^array\[(\w+), (\d+)\]$", r"\1[\2]", token)
        elif ann is bool:
            token = "bool"
        elif isinstance(ann, type):
            token = f"{ann.__name__}{{{layout(ann)}}}"
        else:  # pragma: no cover - the generator writes none other
            token = repr(ann)
        parts.append(f"{token} {name}")
    return "; ".join(parts)


def layout_fingerprint(cls: type[Any]) -> str:
    """12 hex digits of :func:`layout`'s SHA-256: checked in per type and message set."""
    return hashlib.sha256(layout(cls).encode()).hexdigest()[:12]


def check_domain(domain: int) -> int:
    if isinstance(domain, bool) or not isinstance(domain, int) or not 0 <= domain <= MAX_DOMAIN:
        raise ValueError(f"a DDS domain id is an integer 0-{MAX_DOMAIN}, got {domain!r}")
    return domain


_domains: dict[int, tuple[str, Domain]] = {}
_lock = threading.Lock()


def domain_for(domain_id: int, config: str | None = None) -> int:
    """Make sure this process has DDS domain ``domain_id`` configured with ``config``,
    passed in-process: no file, no environment variable. ``None`` takes the configuration
    the process already gave the domain, and :data:`LOOPBACK_CONFIG` for a new one.

    A process has one configuration per domain (Cyclone's rule): every participant of the
    domain in this process (the simulator's and the transport's alike) shares it, and a
    second, different configuration for the same domain raises ``ValueError``. Returns
    the domain id.
    """
    from cyclonedds.domain import Domain

    check_domain(domain_id)
    with _lock:
        known = _domains.get(domain_id)
        cfg = config if config is not None else known[0] if known else LOOPBACK_CONFIG
        if known is not None:
            if known[0] != cfg:
                raise ValueError(
                    f"DDS domain {domain_id} is already configured differently in this "
                    "process (one Cyclone DDS configuration per domain and process)"
                )
            return domain_id
        # kept for the life of the process: deleting a Domain deletes its participants
        _domains[domain_id] = (cfg, Domain(domain_id, cfg))
    return domain_id


def _qos(depth: int) -> Qos:
    from cyclonedds.qos import Policy, Qos

    return Qos(
        Policy.Reliability.BestEffort,
        Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def writer_qos() -> Qos:
    """The bridge's writer QoS: best effort, volatile, keep last 1, XCDR1."""
    return _qos(1)


def reader_qos(depth: int = 1) -> Qos:
    """A reader matching the bridge (``depth`` > 1 for topics where every sample counts:
    commands and their acks)."""
    return _qos(depth)


def take_all(reader: Any, limit: int = 64) -> list[Any]:
    """Every sample waiting in ``reader`` (oldest first), without blocking; the invalid
    samples Cyclone hands over when a writer goes away (an instance disposed or
    unregistered: no data) are left out."""
    return [s for s in reader.take(N=limit)
            if s is not None and type(s).__name__ != "InvalidSample"]  # fmt: skip


NAV_STATE_MODES: dict[int, str] = {
    0: "MANUAL",
    1: "ALTCTL",
    2: "POSCTL",
    3: "AUTO.MISSION",
    4: "AUTO.LOITER",
    5: "AUTO.RTL",
    10: "ACRO",
    12: "DESCEND",
    13: "TERMINATION",
    14: "OFFBOARD",
    15: "STABILIZED",
    17: "AUTO.TAKEOFF",
    18: "AUTO.LAND",
    19: "AUTO.FOLLOW_TARGET",
    20: "AUTO.PRECLAND",
    21: "ORBIT",
}
"""``vehicle_status.nav_state`` -> the mode name nectar uses on MAVLink (PX4's
``NAVIGATION_STATE_*``)."""

NAV_STATE_BY_MODE: dict[str, int] = {v: k for k, v in NAV_STATE_MODES.items()}

ARMING_STATE_DISARMED = 1
ARMING_STATE_ARMED = 2

VEHICLE_CMD_RESULT_ACCEPTED = 0
VEHICLE_CMD_RESULT_IN_PROGRESS = 5

POSE_FRAME_NED = 1
VELOCITY_FRAME_NED = 1
