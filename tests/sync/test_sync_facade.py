"""The sync facade: API parity with the async drone, flights and Ctrl-C on the simulator."""

from __future__ import annotations

import inspect
import math
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

sync = pytest.importorskip("nectar_async.sync", reason="the vehicle core is not available yet")

from nectar_async.errors import CapabilityNotSupportedError, NotConnectedError  # noqa: E402
from nectar_async.telemetry import Topic  # noqa: E402
from nectar_async.types import MoveReference, Vec3  # noqa: E402
from nectar_async.vehicle import ArduPilotDrone, Px4Drone, VehicleDrone  # noqa: E402
from nectar_async.vehicle.connect import connect as async_connect  # noqa: E402

StartSim = Callable[..., Any]  # conftest.SimThread factory

DRONE_CLASSES = [VehicleDrone, ArduPilotDrone, Px4Drone]


# =========================================================================== parity


def _public(cls: type) -> dict[str, Any]:
    members: dict[str, Any] = {}
    for klass in reversed(cls.__mro__):
        for name, attr in vars(klass).items():
            if not name.startswith("_"):
                members[name] = attr
    return members


@pytest.mark.parametrize("cls", DRONE_CLASSES, ids=lambda c: c.__name__)
def test_every_async_member_has_a_sync_twin(cls: type[VehicleDrone]) -> None:
    sync_cls = sync.sync_class(cls)
    assert sync_cls.__name__ == f"Sync{cls.__name__}"
    async_members = _public(cls)
    assert len(async_members) > 20  # the drone API, not an empty class
    coroutines = 0
    for name, attr in async_members.items():
        twin = inspect.getattr_static(sync_cls, name, None)
        assert twin is not None, f"{sync_cls.__name__} has no {name}"
        if isinstance(attr, property):
            assert isinstance(twin, property), name
            assert twin.__doc__ == attr.__doc__, name
            assert (twin.fset is None) == (attr.fset is None), name
        elif inspect.iscoroutinefunction(attr) or callable(attr):
            assert callable(twin), name
            assert not inspect.iscoroutinefunction(twin), f"{name} is still async"
            assert inspect.signature(twin) == inspect.signature(attr), name
            assert twin.__doc__ == attr.__doc__, name
            assert twin.__name__ == name
            coroutines += inspect.iscoroutinefunction(attr)
    assert coroutines >= 10  # takeoff, land, move_to, move_to_gps, move_velocity, rtl, ...
    for name in ("takeoff", "land", "move_to", "move_velocity", "rtl", "hold", "telemetry"):
        assert name in async_members, f"the async drone lost {name}"


def test_sync_topic_mirrors_topic() -> None:
    for name, attr in _public(Topic).items():
        twin = inspect.getattr_static(sync.SyncTopic, name, None)
        assert twin is not None, f"SyncTopic has no {name}"
        if isinstance(attr, property) or inspect.ismemberdescriptor(attr):
            assert isinstance(twin, property), name
        else:
            assert not inspect.iscoroutinefunction(twin), name
            assert inspect.signature(twin) == inspect.signature(attr), name


def test_connect_takes_the_async_arguments() -> None:
    sync_sig = inspect.signature(sync.connect)
    async_sig = inspect.signature(async_connect)
    assert sync_sig.parameters == async_sig.parameters
    assert sync.connect.__doc__ is not None and "KeyboardInterrupt" in sync.connect.__doc__
    with pytest.raises(ValueError, match="timeout"):
        sync.connect("tcp:127.0.0.1:5760", timeout=-1)  # validated before any I/O
    with pytest.raises(TypeError):
        sync.connect("tcp:127.0.0.1:5760", no_such_option=1)


@pytest.mark.flight
def test_connect_failure_raises_and_releases_the_thread() -> None:
    runtime = sync.SyncRuntime()
    with (
        pytest.raises(NotConnectedError, match="no autopilot heartbeat"),
        runtime.connect("udpin://127.0.0.1:0", timeout=0.5),
    ):
        pass
    assert runtime.users == 0 and not runtime.running


def test_runtime_refcount_and_ctrl_c_on_a_plain_wait() -> None:
    runtime = sync.SyncRuntime()
    runtime.acquire()
    runtime.acquire()
    assert runtime.users == 2 and runtime.running
    cleaned = threading.Event()

    async def long_wait() -> None:
        import anyio

        try:
            await anyio.sleep(30)
        finally:
            cleaned.set()

    _interrupt_main_after(0.3)
    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        runtime.run(long_wait)
    assert time.monotonic() - started < 10
    assert cleaned.is_set()  # the async side was cancelled and cleaned up before the raise
    runtime.release()
    assert runtime.running
    runtime.release()
    assert not runtime.running
    with pytest.raises(RuntimeError, match="without a matching acquire"):
        runtime.release()


async def test_the_facade_refuses_to_block_async_code() -> None:
    runtime = sync.SyncRuntime()
    runtime.acquire()
    try:
        with pytest.raises(RuntimeError, match="from async code"):
            runtime.run(time.sleep, 0)
        with pytest.raises(RuntimeError, match="from async code"):
            runtime.connect("tcp:127.0.0.1:5760").open()
    finally:
        runtime.release()
    assert not runtime.running


def _interrupt_main_after(delay: float) -> threading.Timer:
    """Deliver a real SIGINT to the main thread (what Ctrl-C does) after ``delay``.

    The script under test runs with Python's own Ctrl-C handling: in a test process an
    earlier test's event loop runner may have left its SIGINT handler behind (asyncio's
    runner cancels its main task on the first Ctrl-C instead of raising), so the default
    handler is put back first (and named in the failure if it was not in place)."""
    main = threading.main_thread().ident
    assert main is not None and threading.get_ident() == main, "must run in the main thread"
    previous = signal.getsignal(signal.SIGINT)
    if previous is not signal.default_int_handler:
        import warnings

        warnings.warn(f"SIGINT handler was {previous!r}; restored the default", stacklevel=2)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(delay, signal.pthread_kill, args=(main, signal.SIGINT))
    timer.daemon = True
    timer.start()
    return timer


# =========================================================================== flights


@pytest.mark.flight
def test_sync_flight_takeoff_move_land(sim_thread: StartSim) -> None:
    (url,) = sim_thread("ardupilot").urls
    with sync.connect(url, simulator=True, timeout=15) as drone:
        assert type(drone).__name__ == "SyncArduPilotDrone"
        assert drone.is_fcu_connected and drone.is_ready and not drone.is_armed
        assert sync.SyncRuntime.shared().users >= 1
        fixes = list(drone.telemetry.gps(limit=3, timeout=5))
        assert len(fixes) == 3 and fixes[0].latitude == pytest.approx(-35.36, abs=0.01)
        assert drone.gps.wait_for(lambda g: g.latitude < 0, timeout=5).longitude > 0
        with pytest.raises(CapabilityNotSupportedError):
            drone.move_to(x=1.0, reference=MoveReference.WORLD)  # async error, unchanged
        assert drone.takeoff(1.5) is True
        assert drone.is_armed and drone.is_airborne
        start = drone.local_pose.get().position
        assert drone.move_to(x=1.0) is not False
        moved = drone.local_pose.get().position - start
        assert math.hypot(moved.x, moved.y) == pytest.approx(1.0, abs=0.3)
        assert drone.land() is True
        assert not drone.is_airborne


@pytest.mark.flight
def test_ctrl_c_during_motion_leaves_the_vehicle_holding(sim_thread: StartSim) -> None:
    (url,) = sim_thread("px4").urls
    with sync.connect(url, simulator=True, timeout=15) as drone:
        assert drone.takeoff(1.5) is True
        _interrupt_main_after(1.5)
        started = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            drone.move_velocity(vx=1.0, duration=20.0)
        interrupted_after = time.monotonic() - started
        assert interrupted_after < 10.0  # cancelled, not run to its 20 s end
        # The cancelled motion sent its hold: the vehicle stops and stays put.
        time.sleep(1.5)
        # judged on the estimated position, not the reported velocity (PX4's in-flight
        # velocity estimate is off by tenths of m/s while hovering: altitude-in-flight.md)
        before = drone.local_pose.get().position
        time.sleep(0.5)
        pose = drone.local_pose.get()
        moved = pose.position - before
        speed = Vec3(moved.x, moved.y, 0.0).norm() / 0.5
        assert speed < 0.3, f"still moving at {speed:.2f} m/s after Ctrl-C"
        here = pose.position
        time.sleep(1.0)
        drift = (drone.local_pose.get().position - here).norm()
        assert drift < 0.3, f"drifted {drift:.2f} m while holding"
        assert drone.is_airborne  # holding in the air, not landing or falling
        # and the facade is still usable after the interrupt
        assert drone.mode
        assert drone.land() is True


def _loop_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "nectar-async sync"]


@pytest.mark.flight
def test_two_sync_drones_share_one_thread(sim_thread: StartSim) -> None:
    urls = sim_thread("ardupilot", count=2).urls
    shared = sync.SyncRuntime.shared()
    users_before = shared.users
    with sync.connect(urls[0], timeout=15) as a, sync.connect(urls[1], timeout=15) as b:
        assert a.runtime is b.runtime is shared
        assert shared.users == users_before + 2
        assert len(_loop_threads()) == 1  # one event-loop thread for both
        assert a.telemetry.state.wait_for(lambda s: s.connected, timeout=5).system_id == 1
        assert b.telemetry.state.wait_for(lambda s: s.connected, timeout=5).system_id == 2
    assert shared.users == users_before
    if users_before == 0:
        assert not shared.running and _loop_threads() == []  # the thread went away


@pytest.mark.flight
def test_connect_all_gives_sync_drones_on_one_link(sim_thread: StartSim) -> None:
    st = sim_thread("ardupilot", count=2, shared_port=True)
    (url,) = set(st.urls)  # one port for both vehicles
    with sync.connect_all(url, count=2, timeout=15) as drones:
        assert [d.telemetry.state.wait_for(lambda s: s.connected, 5).system_id for d in drones] == [
            1,
            2,
        ]
        drones[1].params.set("WP_SPD", 4.5)
        assert st.sim.vehicles[1].params.get("WP_SPD") == 4.5
        assert drones[0].params.get("WP_SPD") != 4.5
