"""One test per row of the SPEC 7 capability matrix (supported and unsupported)."""

from __future__ import annotations

import pytest

from nectar_async.errors import CapabilityNotSupportedError
from nectar_async.types import AltitudeSource, MoveReference, NavigationMethod, PoseSource
from nectar_async.vehicle.capabilities import (
    CAPABILITY_MATRIX,
    Capabilities,
    check,
    supported_rows,
)

V, G = PoseSource.VISION, PoseSource.GPS
PID, EKF = NavigationMethod.PID, NavigationMethod.PID_EKF
POS, GLOB = NavigationMethod.POSITION, NavigationMethod.POSITION_GLOBAL
BODY, WORLD, TKO = MoveReference.BODY, MoveReference.WORLD, MoveReference.TAKEOFF
A = AltitudeSource

SUPPORTED = [
    # (entry, pose, method, references, altitude sources)
    ("move_to", V, PID, [BODY, TKO], [A.AUTO, A.VISION, A.LIDAR]),
    ("move_to", V, EKF, [BODY, TKO], [A.AUTO, A.VISION, A.LIDAR]),
    ("move_to", V, POS, [BODY, TKO], [A.AUTO]),
    ("move_to", G, PID, [BODY, TKO], [A.AUTO, A.LIDAR, A.REL_ALT]),
    ("move_to", G, EKF, [BODY, TKO], [A.AUTO, A.LIDAR, A.REL_ALT]),
    ("move_to", G, POS, [BODY, TKO], [A.AUTO]),
    ("move_to", G, GLOB, [BODY, TKO], [A.AUTO]),
    ("move_to_gps", G, PID, [None], [A.AUTO, A.REL_ALT]),
    ("move_to_gps", G, EKF, [None], [A.AUTO, A.REL_ALT]),
    ("move_to_gps", G, GLOB, [None], [A.AUTO]),
]


@pytest.mark.parametrize(("entry", "pose", "method", "refs", "alts"), SUPPORTED)
def test_supported_rows(
    entry: str,
    pose: PoseSource,
    method: NavigationMethod,
    refs: list[MoveReference | None],
    alts: list[AltitudeSource],
) -> None:
    for ref in refs:
        for alt in alts:
            row = check(entry, pose_source=pose, method=method, reference=ref, altitude_source=alt)
            assert row.supported and row.method is method
        # an altitude source outside the row is refused, naming the allowed ones
        for alt in set(A) - set(alts):
            with pytest.raises(CapabilityNotSupportedError, match="altitude_source must be"):
                check(entry, pose_source=pose, method=method, reference=ref, altitude_source=alt)


def test_move_to_vision_position_global_unsupported() -> None:
    with pytest.raises(CapabilityNotSupportedError) as ei:
        check("move_to", pose_source=V, method=GLOB, reference=BODY)
    msg = str(ei.value)
    assert "move_to(pose_source=VISION, method=POSITION_GLOBAL" in msg
    assert "method=PID" in msg and "method=POSITION " in msg  # alternatives listed


@pytest.mark.parametrize("pose", [V, G])
@pytest.mark.parametrize("method", list(NavigationMethod))
@pytest.mark.parametrize("alt", list(A))
def test_move_to_world_unsupported(
    pose: PoseSource, method: NavigationMethod, alt: AltitudeSource
) -> None:
    with pytest.raises(CapabilityNotSupportedError, match="reference=WORLD"):
        check("move_to", pose_source=pose, method=method, reference=WORLD, altitude_source=alt)


def test_move_to_gps_position_unsupported() -> None:
    with pytest.raises(CapabilityNotSupportedError, match="POSITION_GLOBAL") as ei:
        check("move_to_gps", pose_source=G, method=POS)
    assert "move_to_gps(pose_source=GPS, method=POSITION," in str(ei.value)


@pytest.mark.parametrize("method", list(NavigationMethod))
@pytest.mark.parametrize("alt", list(A))
def test_move_to_gps_vision_unsupported(method: NavigationMethod, alt: AltitudeSource) -> None:
    with pytest.raises(CapabilityNotSupportedError, match="needs GPS"):
        check("move_to_gps", pose_source=V, method=method, altitude_source=alt)


@pytest.mark.parametrize("pose", [V, G])
@pytest.mark.parametrize("ref", [BODY, WORLD, TKO])
def test_move_velocity_any_pose_any_reference(pose: PoseSource, ref: MoveReference) -> None:
    assert check("move_velocity", pose_source=pose, reference=ref).supported


def test_every_row_is_exercised() -> None:
    # 10 supported rows above + 4 unsupported rows + move_velocity = the whole table.
    assert len(CAPABILITY_MATRIX) == 15
    assert sum(r.supported for r in CAPABILITY_MATRIX) == 11


def test_excluded_method_for_px4_dds() -> None:
    caps = Capabilities("px4", excluded_methods=frozenset({GLOB}))
    with pytest.raises(CapabilityNotSupportedError, match="this vehicle/transport"):
        caps.check("move_to", pose_source=G, method=GLOB, reference=BODY)
    assert not caps.supports("move_to_gps", pose_source=G, method=GLOB)
    assert caps.supports("move_to_gps", pose_source=G, method=PID)
    assert Capabilities("px4").supports("move_to", pose_source=G, method=GLOB, reference=TKO)


def test_unknown_entry_point() -> None:
    with pytest.raises(ValueError, match="unknown entry point"):
        check("fly_to", pose_source=G)


def test_supported_rows_filter() -> None:
    assert all(r.pose_source in (V, None) for r in supported_rows("move_to", V))
    assert supported_rows("move_to_gps", V) == []
