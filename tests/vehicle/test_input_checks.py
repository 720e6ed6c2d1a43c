"""Issue #24, problem 3: dangerous input is refused before anything moves.

Every public motion call checks its arguments before it looks at the link: a drone that
is not even connected answers a bad argument with ``ValueError`` (naming it) and a good
one with ``NotConnectedError``. So each property below runs the call on an unconnected
drone, and nothing can have been sent.
"""

from __future__ import annotations

import math
from typing import Any

import anyio
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nectar_async.errors import NotConnectedError
from nectar_async.geo.geoid import checked_longitude
from nectar_async.types import Firmware, MoveReference
from nectar_async.vehicle import ArduPilotDrone, Px4Drone, VehicleDrone
from nectar_async.vehicle.limits import DEFAULT_MAX_ALTITUDE

from .kinematic import KinematicFake as FakeTransport

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

NOT_NUMBERS = st.one_of(
    st.text(max_size=5),
    st.booleans(),
    st.binary(max_size=3),
    st.lists(st.floats(allow_nan=False), max_size=2),
    st.just(float("nan")),
    st.just(float("inf")),
    st.just(-float("inf")),
    st.sampled_from(["3", "1.5", "nan", " 2 ", "1e3"]),
)
"""Values no numeric argument may take: strings (also ones float() would parse), bools,
bytes, lists, NaN and infinities."""


def _drone(firmware: Firmware = Firmware.ARDUPILOT) -> VehicleDrone:
    cls = ArduPilotDrone if firmware is Firmware.ARDUPILOT else Px4Drone
    return cls(FakeTransport(firmware))  # never started: nothing can be sent


def _outcome(drone: VehicleDrone, method: str, *args: Any, **kwargs: Any) -> type[BaseException]:
    async def call() -> None:
        await getattr(drone, method)(*args, **kwargs)

    try:
        anyio.run(call)
    except (ValueError, NotConnectedError) as exc:
        return type(exc) if isinstance(exc, NotConnectedError) else ValueError
    raise AssertionError(f"{method}{args}{kwargs} neither refused nor reached the link")


# (method, the good arguments, the numeric parameter names that may be given a bad value)
CALLS: list[tuple[str, dict[str, Any], list[str]]] = [
    ("move_to", {"x": 1.0, "y": 0.5, "z": 0.5, "yaw": 10.0},
     ["x", "y", "z", "yaw", "precision", "timeout"]),
    ("move_to_gps", {"latitude": -35.36, "longitude": 149.16, "altitude": 5.0, "yaw": 90.0},
     ["latitude", "longitude", "altitude", "yaw", "precision", "timeout"]),
    ("move_velocity", {"vx": 0.5, "vy": 0.0, "vz": 0.0, "yaw_rate": 0.1},
     ["vx", "vy", "vz", "yaw_rate", "duration"]),
    ("takeoff", {"altitude": 2.0}, ["altitude", "precision", "timeout", "max_retries"]),
    ("set_speed", {"speed": 2.0}, ["speed"]),
    ("land", {}, ["timeout"]),
    ("rtl", {"altitude": 5.0}, ["altitude", "timeout"]),
]  # fmt: skip


@pytest.mark.parametrize(("method", "good", "params"), CALLS, ids=[c[0] for c in CALLS])
def test_good_arguments_pass_the_checks(
    method: str, good: dict[str, Any], params: list[str]
) -> None:
    assert _outcome(_drone(), method, **good) is NotConnectedError


@pytest.mark.parametrize(("method", "good", "params"), CALLS, ids=[c[0] for c in CALLS])
@SETTINGS
@given(data=st.data())
def test_every_non_number_is_refused_before_anything_is_sent(
    method: str, good: dict[str, Any], params: list[str], data: st.DataObject
) -> None:
    name = data.draw(st.sampled_from(params), label="parameter")
    bad = data.draw(NOT_NUMBERS, label="value")
    if name == "max_retries" and isinstance(bad, float) and not math.isfinite(bad):
        bad = "2"
    fw = data.draw(st.sampled_from(list(Firmware)), label="firmware")
    assert _outcome(_drone(fw), method, **{**good, name: bad}) is ValueError


@SETTINGS
@given(
    longitude=st.one_of(
        st.floats(max_value=-180.0, exclude_max=True, allow_nan=False, allow_infinity=False),
        st.floats(min_value=360.0, allow_nan=False, allow_infinity=False),
    )
)
def test_longitudes_outside_minus_180_to_360_are_refused(longitude: float) -> None:
    out = _outcome(_drone(), "move_to_gps", -35.36, longitude, 5.0)
    assert out is ValueError


@SETTINGS
@given(longitude=st.floats(min_value=-180.0, max_value=360.0, exclude_max=True))
def test_longitudes_in_minus_180_to_360_are_accepted_and_wrapped(longitude: float) -> None:
    lon = checked_longitude("longitude", longitude)
    assert -180.0 <= lon < 180.0
    assert lon == (longitude if longitude < 180.0 else longitude - 360.0)
    assert _outcome(_drone(), "move_to_gps", -35.36, longitude, 5.0) is NotConnectedError


def test_the_issue_examples_are_refused() -> None:
    d = _drone()
    assert _outcome(d, "move_to_gps", -35.36, 400.0, 2.0) is ValueError  # wrapped to 40°
    assert _outcome(d, "move_to", x="3") is ValueError  # flew 3 m
    assert _outcome(d, "takeoff", 10000.0) is ValueError  # accepted
    assert _outcome(d, "takeoff", True) is ValueError  # True is not 1 m


@SETTINGS
@given(
    height=st.floats(min_value=DEFAULT_MAX_ALTITUDE, max_value=1e9, exclude_min=True),
    call=st.sampled_from(["takeoff", "move_to", "move_to_gps", "rtl"]),
)
def test_heights_above_the_ceiling_are_refused(height: float, call: str) -> None:
    d = _drone()
    if call == "takeoff":
        args: dict[str, Any] = {"altitude": height}
    elif call == "move_to":
        args = {"z": height, "reference": MoveReference.TAKEOFF}
    elif call == "move_to_gps":
        args = {"latitude": -35.36, "longitude": 149.16, "altitude": height}
    else:
        args = {"altitude": height}
    assert _outcome(d, call, **args) is ValueError


@SETTINGS
@given(height=st.floats(min_value=0.5, max_value=DEFAULT_MAX_ALTITUDE))
def test_heights_up_to_the_ceiling_pass(height: float) -> None:
    d = _drone()
    assert _outcome(d, "takeoff", height) is NotConnectedError
    assert _outcome(d, "move_to_gps", -35.36, 149.16, height) is NotConnectedError
    assert _outcome(d, "move_to", z=height, reference=MoveReference.TAKEOFF) is NotConnectedError


def test_a_body_move_counts_from_the_current_height_and_the_ceiling_is_configurable() -> None:
    d = _drone()
    d.telemetry.rel_alt.publish(100.0)
    assert _outcome(d, "move_to", z=15.0) is NotConnectedError  # 115 m
    assert _outcome(d, "move_to", z=25.0) is ValueError  # 125 m
    d.MAX_ALTITUDE = 200.0  # what connect(url, max_altitude=200) sets
    assert _outcome(d, "move_to", z=25.0) is NotConnectedError
    assert _outcome(d, "takeoff", 150.0) is NotConnectedError


def test_connect_refuses_a_bad_ceiling_before_any_io() -> None:
    from nectar_async import connect

    for bad in (0.0, -5.0, "120", True, float("nan")):
        with pytest.raises(ValueError, match="max_altitude"):
            connect("tcp:127.0.0.1:9", max_altitude=bad)  # type: ignore[arg-type]
