"""The capability matrix as data, and the one check that enforces it.

See docs/behaviour.md#capability-matrix.

Every motion call asks :func:`check` (through :class:`Capabilities`) *before*
anything is sent to the vehicle. A combination that is not a supported row
raises :class:`~nectar_async.errors.CapabilityNotSupportedError` naming the
combination and the supported alternatives.

Rows whose altitude-source column is "n/a" accept only ``AltitudeSource.AUTO``
(the default): passing another source there would be silently ignored, so it
is refused instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from nectar_async.errors import CapabilityNotSupportedError
from nectar_async.types import AltitudeSource, MoveReference, NavigationMethod, PoseSource

__all__ = [
    "CAPABILITY_MATRIX",
    "ENTRY_POINTS",
    "Capabilities",
    "CapabilityRow",
    "check",
    "supported_rows",
]

ENTRY_POINTS = ("move_to", "move_to_gps", "move_velocity")

_ALL_REFS = frozenset(MoveReference)
_BODY_TAKEOFF = frozenset({MoveReference.BODY, MoveReference.TAKEOFF})
_AUTO_ONLY = frozenset({AltitudeSource.AUTO})


@dataclass(frozen=True, slots=True)
class CapabilityRow:
    """One row of the matrix. ``None`` in a column means "any"."""

    entry: str
    pose_source: PoseSource | None
    method: NavigationMethod | None
    references: frozenset[MoveReference]
    altitude_sources: frozenset[AltitudeSource]
    supported: bool
    note: str

    def matches(
        self,
        entry: str,
        pose_source: PoseSource,
        method: NavigationMethod | None,
        reference: MoveReference | None,
    ) -> bool:
        """True if this row covers the entry/pose/method/reference (altitude not considered)."""
        if self.entry != entry:
            return False
        if self.pose_source is not None and self.pose_source is not pose_source:
            return False
        if self.method is not None and self.method is not method:
            return False
        return reference is None or reference in self.references


def _row(
    entry: str,
    pose: PoseSource | None,
    method: NavigationMethod | None,
    refs: frozenset[MoveReference],
    alts: frozenset[AltitudeSource] | None,
    supported: bool,
    note: str,
) -> CapabilityRow:
    return CapabilityRow(
        entry, pose, method, refs, _AUTO_ONLY if alts is None else alts, supported, note
    )


_V, _G = PoseSource.VISION, PoseSource.GPS
_PID, _EKF = NavigationMethod.PID, NavigationMethod.PID_EKF
_POS, _GLOB = NavigationMethod.POSITION, NavigationMethod.POSITION_GLOBAL
_A = AltitudeSource

CAPABILITY_MATRIX: tuple[CapabilityRow, ...] = (
    # move_to ---------------------------------------------------------------------------
    _row("move_to", None, None, frozenset({MoveReference.WORLD}), frozenset(_A), False,
         "move_to(reference=WORLD) is not supported; use BODY or TAKEOFF"),
    _row("move_to", _V, _PID, _BODY_TAKEOFF, frozenset({_A.AUTO, _A.VISION, _A.LIDAR}), True,
         "default indoors: raw vision pose, SDK velocity PID"),
    _row("move_to", _V, _EKF, _BODY_TAKEOFF, frozenset({_A.AUTO, _A.VISION, _A.LIDAR}), True,
         "EKF local pose, SDK velocity PID"),
    _row("move_to", _V, _POS, _BODY_TAKEOFF, None, True, "local position setpoint"),
    _row("move_to", _V, _GLOB, _BODY_TAKEOFF, frozenset(_A), False,
         "POSITION_GLOBAL needs GPS; indoors (vision) use PID, PID_EKF or POSITION"),
    _row("move_to", _G, _PID, _BODY_TAKEOFF, frozenset({_A.AUTO, _A.LIDAR, _A.REL_ALT}), True,
         "default outdoors: raw GPS, SDK velocity PID"),
    _row("move_to", _G, _EKF, _BODY_TAKEOFF, frozenset({_A.AUTO, _A.LIDAR, _A.REL_ALT}), True,
         "EKF local pose, SDK velocity PID"),
    _row("move_to", _G, _POS, _BODY_TAKEOFF, None, True, "local position setpoint"),
    _row("move_to", _G, _GLOB, _BODY_TAKEOFF, None, True,
         "GPS setpoint with AMSL altitude (long range)"),
    # move_to_gps -----------------------------------------------------------------------
    _row("move_to_gps", _G, _PID, _ALL_REFS, frozenset({_A.AUTO, _A.REL_ALT}), True,
         "GPS waypoint, raw-GPS PID (default)"),
    _row("move_to_gps", _G, _EKF, _ALL_REFS, frozenset({_A.AUTO, _A.REL_ALT}), True,
         "GPS waypoint, EKF local PID"),
    _row("move_to_gps", _G, _POS, _ALL_REFS, frozenset(_A), False,
         "move_to_gps(method=POSITION) is not supported: GPS input needs a global output; "
         "use POSITION_GLOBAL, PID or PID_EKF"),
    _row("move_to_gps", _G, _GLOB, _ALL_REFS, None, True, "GPS setpoint to the FCU"),
    _row("move_to_gps", _V, None, _ALL_REFS, frozenset(_A), False,
         "move_to_gps needs GPS; with a vision pose source use move_to"),
    # move_velocity ---------------------------------------------------------------------
    _row("move_velocity", None, None, _ALL_REFS, None, True, "direct velocity command"),
)  # fmt: skip


def supported_rows(entry: str, pose_source: PoseSource | None = None) -> list[CapabilityRow]:
    """Supported rows of ``entry`` (optionally only those valid for ``pose_source``)."""
    return [
        r
        for r in CAPABILITY_MATRIX
        if r.entry == entry
        and r.supported
        and (pose_source is None or r.pose_source is None or r.pose_source is pose_source)
    ]


def _describe(
    entry: str,
    pose_source: PoseSource,
    method: NavigationMethod | None,
    reference: MoveReference | None,
    altitude_source: AltitudeSource,
) -> str:
    parts = [f"pose_source={pose_source.name}"]
    if method is not None:
        parts.append(f"method={method.name}")
    if reference is not None:
        parts.append(f"reference={reference.name}")
    parts.append(f"altitude_source={altitude_source.name}")
    return f"{entry}({', '.join(parts)})"


def _alternatives(entry: str, pose_source: PoseSource) -> str:
    out = []
    for r in supported_rows(entry, pose_source):
        m = r.method.name if r.method is not None else "-"
        refs = "/".join(sorted(x.name for x in r.references))
        alts = "/".join(sorted(a.name for a in r.altitude_sources))
        out.append(f"method={m} reference={refs} altitude_source={alts}")
    return "; ".join(out) if out else "none"


def check(
    entry: str,
    *,
    pose_source: PoseSource,
    method: NavigationMethod | None = None,
    reference: MoveReference | None = None,
    altitude_source: AltitudeSource = AltitudeSource.AUTO,
    excluded_methods: frozenset[NavigationMethod] = frozenset(),
) -> CapabilityRow:
    """Return the supported row for the combination, or raise ``CapabilityNotSupportedError``.

    ``excluded_methods`` removes methods a particular firmware/transport cannot
    do (PX4 over uXRCE-DDS: POSITION_GLOBAL).
    """
    if entry not in ENTRY_POINTS:
        raise ValueError(f"unknown entry point {entry!r}; expected one of {ENTRY_POINTS}")
    desc = _describe(entry, pose_source, method, reference, altitude_source)
    if method is not None and method in excluded_methods:
        raise CapabilityNotSupportedError(
            f"{desc} is not supported by this vehicle/transport; supported alternatives: "
            f"{_alternatives(entry, pose_source)} (except {method.name})"
        )
    for row in CAPABILITY_MATRIX:
        if not row.matches(entry, pose_source, method, reference):
            continue
        if not row.supported:
            raise CapabilityNotSupportedError(
                f"{desc} is not supported: {row.note}. Supported alternatives: "
                f"{_alternatives(entry, pose_source)}"
            )
        if altitude_source not in row.altitude_sources:
            allowed = "/".join(sorted(a.name for a in row.altitude_sources))
            raise CapabilityNotSupportedError(
                f"{desc} is not supported: altitude_source must be one of {allowed} for this "
                f"method. Supported alternatives: {_alternatives(entry, pose_source)}"
            )
        return row
    raise CapabilityNotSupportedError(
        f"{desc} is not supported. Supported alternatives: {_alternatives(entry, pose_source)}"
    )


@dataclass(frozen=True, slots=True)
class Capabilities:
    """What one drone can do: the shared matrix minus firmware/transport exclusions."""

    firmware: str
    excluded_methods: frozenset[NavigationMethod] = field(default_factory=frozenset)

    def check(
        self,
        entry: str,
        *,
        pose_source: PoseSource,
        method: NavigationMethod | None = None,
        reference: MoveReference | None = None,
        altitude_source: AltitudeSource = AltitudeSource.AUTO,
    ) -> CapabilityRow:
        """:func:`check` with this drone's exclusions."""
        return check(
            entry,
            pose_source=pose_source,
            method=method,
            reference=reference,
            altitude_source=altitude_source,
            excluded_methods=self.excluded_methods,
        )

    def supports(
        self,
        entry: str,
        *,
        pose_source: PoseSource,
        method: NavigationMethod | None = None,
        reference: MoveReference | None = None,
        altitude_source: AltitudeSource = AltitudeSource.AUTO,
    ) -> bool:
        """True if :meth:`check` would pass."""
        try:
            self.check(
                entry,
                pose_source=pose_source,
                method=method,
                reference=reference,
                altitude_source=altitude_source,
            )
        except CapabilityNotSupportedError:
            return False
        return True
