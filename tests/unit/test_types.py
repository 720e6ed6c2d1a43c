"""Core types: targets reject non-finite values naming the field; ranges; frozen."""

from __future__ import annotations

import dataclasses
import inspect
import math

import pytest

from nectar_async.types import (
    Attitude,
    DistanceReading,
    GeoPoint,
    GlobalTarget,
    LocalPose,
    LocalTarget,
    SensorOrientation,
    TargetFrame,
    Vec3,
    VehicleState,
    require_finite,
)

BAD = [math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("bad", BAD)
@pytest.mark.parametrize("field", ["x", "y", "z", "yaw"])
def test_local_target_rejects_non_finite(field: str, bad: float) -> None:
    args = {"x": 1.0, "y": 2.0, "z": 3.0, "yaw": 0.5}
    args[field] = bad
    with pytest.raises(ValueError, match=rf"^{field} must be a finite number"):
        LocalTarget(**args)


@pytest.mark.parametrize("bad", BAD)
@pytest.mark.parametrize("field", ["latitude", "longitude", "altitude_amsl", "yaw"])
def test_global_target_rejects_non_finite(field: str, bad: float) -> None:
    args = {"latitude": 10.0, "longitude": 20.0, "altitude_amsl": 30.0, "yaw": 0.1}
    args[field] = bad
    with pytest.raises(ValueError, match=rf"^{field} must be a finite number"):
        GlobalTarget(**args)


def test_targets_reject_non_numbers() -> None:
    with pytest.raises(ValueError, match=r"^x must be a finite number"):
        LocalTarget(x="abc", y=0.0, z=0.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^latitude"):
        GlobalTarget(latitude=None, longitude=0.0, altitude_amsl=0.0)  # type: ignore[arg-type]


def test_local_target_valid_and_coerced() -> None:
    t = LocalTarget(x=1, y=2, z=3)
    assert (t.x, t.y, t.z, t.yaw) == (1.0, 2.0, 3.0, None)
    assert isinstance(t.x, float)
    assert t.position == Vec3(1.0, 2.0, 3.0)
    assert t.frame is TargetFrame.LOCAL
    assert LocalTarget(0, 0, 0, frame=TargetFrame.BODY).frame is TargetFrame.BODY
    with pytest.raises(ValueError, match="GLOBAL"):
        LocalTarget(0, 0, 0, frame=TargetFrame.GLOBAL)


@pytest.mark.parametrize(
    ("lat", "lon", "field"),
    [
        (90.0001, 0.0, "latitude"),
        (-91.0, 0.0, "latitude"),
        (0.0, 180.01, "longitude"),
        (0.0, -181.0, "longitude"),
    ],
)
def test_lat_lon_ranges(lat: float, lon: float, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        GlobalTarget(latitude=lat, longitude=lon, altitude_amsl=0.0)
    with pytest.raises(ValueError, match=field):
        GeoPoint(latitude=lat, longitude=lon, altitude=0.0)


def test_lat_lon_range_edges_accepted() -> None:
    for lat, lon in ((90.0, 180.0), (-90.0, -180.0), (0.0, 0.0)):
        assert GlobalTarget(lat, lon, 0.0).frame is TargetFrame.GLOBAL
        assert GeoPoint(lat, lon, 0.0).latitude == lat


@pytest.mark.parametrize("bad", BAD)
def test_geopoint_rejects_non_finite(bad: float) -> None:
    for field in ("latitude", "longitude", "altitude"):
        args = {"latitude": 1.0, "longitude": 2.0, "altitude": 3.0}
        args[field] = bad
        with pytest.raises(ValueError, match=field):
            GeoPoint(**args)


@pytest.mark.parametrize(
    "obj",
    [
        Vec3(1, 2, 3),
        LocalPose(),
        GeoPoint(1.0, 2.0, 3.0),
        LocalTarget(1, 2, 3),
        GlobalTarget(1, 2, 3),
        VehicleState(),
        DistanceReading(1.0, SensorOrientation.DOWN, 0.1, 10.0, 0),
    ],
)
def test_frozen_and_slotted(obj: object) -> None:
    field = dataclasses.fields(obj)[0].name  # type: ignore[arg-type]
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(obj, field, 0.0)
    with pytest.raises((AttributeError, TypeError)):
        obj.extra = 1  # type: ignore[attr-defined]
    assert not hasattr(obj, "__dict__")


def test_vec3_math_and_checked() -> None:
    a, b = Vec3(1, 2, 3), Vec3(0.5, -1, 2)
    assert a + b == Vec3(1.5, 1, 5)
    assert a - b == Vec3(0.5, 3, 1)
    assert a * 2 == 2 * a == Vec3(2, 4, 6)
    assert Vec3(3, 4, 12).norm() == pytest.approx(13.0)
    assert a.checked("p") is a
    with pytest.raises(ValueError, match=r"^p\.y"):
        Vec3(0, math.nan, 0).checked("p")
    assert not Vec3(0, 0, math.inf).is_finite()


def test_require_finite() -> None:
    assert require_finite("v", 3) == 3.0
    with pytest.raises(ValueError, match=r"^speed must be a finite number"):
        require_finite("speed", math.nan)


def test_sensor_orientation_from_raw() -> None:
    assert SensorOrientation.from_raw(25) is SensorOrientation.DOWN
    assert SensorOrientation.from_raw(0) is SensorOrientation.FORWARD
    assert SensorOrientation.from_raw(13) is SensorOrientation.OTHER


def test_distance_reading_in_range() -> None:
    r = DistanceReading(5.0, SensorOrientation.FORWARD, 0.2, 4.0, 1)
    assert not r.in_range
    assert DistanceReading(1.0, SensorOrientation.FORWARD, 0.2, 4.0, 1).in_range


def test_slot_stored_values_construct_as_dataclasses() -> None:
    """Vec3, Attitude and LocalPose store their fields through the slots (a faster
    ``__init__``): positional and keyword arguments, defaults and default factories
    behave as the dataclass's own constructor would."""
    assert Vec3() == Vec3(0.0, 0.0, 0.0) and Vec3(1, z=3) == Vec3(1, 0.0, 3)
    with pytest.raises(TypeError):
        Vec3(1, 2, 3, 4)  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        Vec3(w=1)  # type: ignore[call-arg]
    p = LocalPose()
    assert p.position == Vec3() and p.velocity == Vec3() and p.position is not p.velocity
    q = LocalPose(Vec3(1, 2, 3), 0.5, timestamp=7.0)
    assert (q.x, q.yaw, q.velocity, q.roll, q.timestamp) == (1, 0.5, Vec3(), 0.0, 7.0)
    assert dataclasses.replace(q, yaw=1.0) == LocalPose(Vec3(1, 2, 3), 1.0, timestamp=7.0)
    assert hash(q) == hash(LocalPose(Vec3(1, 2, 3), 0.5, Vec3(), 0.0, 0.0, 7.0))
    a = Attitude(0.1, 0.2, 0.3, timestamp=4.0)
    assert (a.roll, a.pitch, a.yaw, a.yaw_rate, a.timestamp) == (0.1, 0.2, 0.3, 0.0, 4.0)
    assert repr(Vec3(1, 2, 3)) == "Vec3(x=1, y=2, z=3)"
    assert (
        str(inspect.signature(Vec3))
        == "(x: 'float' = 0.0, y: 'float' = 0.0, z: 'float' = 0.0) -> None"
    )
