"""Reliability over a bad link, on both simulator personalities.

* Ten seeded vehicles (ten independent link-fault streams: each simulated
  vehicle draws from its own RNG) fly a whole mission at once from one event
  loop over 20 % loss both ways with 20 ± 10 ms of latency: takeoff, BODY
  moves, a yaw turn, a return to the takeoff point, a velocity segment, land.
  The simulator runs in its own process (it is the autopilot, not the client).
* A 5 s total outage in the middle of a move is ridden out: the drone holds,
  the link comes back, the move completes.
* A reboot while hovering is noticed within 3 s.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator

import anyio
import pytest

from nectar_async.errors import AutopilotRebootedError, NotArmedError
from nectar_async.sim.process import SimProcess
from nectar_async.types import MoveReference
from nectar_async.vehicle import VehicleDrone, connect

from .flight_helpers import FIRMWARES, SEQ_FAST, enu, flight

pytestmark = [pytest.mark.flight]

COUNT = 10


FAST = ["--boot-time", "0.3", "--ekf-time", "1.0", "--spool-delay", "0.5", "--spacing", "5"]
LOSSY = [*FAST, "--loss-up", "0.2", "--loss-down", "0.2", "--latency", "0.02", "--jitter", "0.01"]


@pytest.fixture
def lossy_sim(request: pytest.FixtureRequest) -> Iterator[list[str]]:
    firmware, seed = request.param
    with SimProcess(firmware, COUNT, seed=seed, extra=LOSSY) as sim:
        yield sim.urls


async def _mission(drone: VehicleDrone) -> None:
    assert await drone.takeoff(2.0), "takeoff"
    assert await drone.move_to(x=2.0), "move_to(x=2)"
    assert await drone.move_to(y=1.0), "move_to(y=1)"
    assert await drone.move_to(yaw=90.0), "yaw turn"
    assert await drone.move_to(x=0.0, y=0.0, reference=MoveReference.TAKEOFF, precision=0.3), (
        "return"
    )
    await drone.move_velocity(vx=0.5, duration=3.0)
    assert await drone.land(), "land"


@pytest.mark.timeout(360)
@pytest.mark.parametrize("lossy_sim", [(fw, 7) for fw in FIRMWARES], indirect=True, ids=FIRMWARES)
async def test_ten_vehicles_complete_a_mission_over_20_percent_loss(lossy_sim: list[str]) -> None:
    outcomes: dict[int, str] = {}

    async def one(i: int, url: str) -> None:
        try:
            async with connect(url, simulator=True, sequencer_constants=SEQ_FAST,
                               timeout=30.0) as drone:  # fmt: skip
                await _mission(drone)
            outcomes[i] = "ok"
        except Exception as exc:  # every vehicle reports, one failure does not cancel the rest
            outcomes[i] = f"{type(exc).__name__}: {exc}"

    with anyio.fail_after(330):
        async with anyio.create_task_group() as tg:
            for i, url in enumerate(lossy_sim):
                tg.start_soon(one, i, url)
    failed = {i: o for i, o in outcomes.items() if o != "ok"}
    assert len(outcomes) == COUNT and not failed, failed


@pytest.mark.timeout(120)
@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_a_five_second_outage_mid_move_is_ridden_out(firmware: str) -> None:
    # PX4's offboard-loss failsafe takes over after COM_OF_LOSS_T (1 s). With the default
    # COM_OBL_RC_ACT = 0 and no RC it descends (recorded); Hold (5) keeps the vehicle
    # where it is until the SDK retakes control.
    overrides = {"param_overrides": {"COM_OBL_RC_ACT": 5}} if firmware == "px4" else {}
    async with flight(firmware, sim_kwargs=overrides) as (_sim, v, drone):
        assert await drone.takeoff(3.0)
        start = enu(v)
        result: list[bool] = []

        async def move() -> None:
            result.append(await drone.move_to(x=6.0))

        async with anyio.create_task_group() as tg:
            tg.start_soon(move)
            await anyio.sleep(1.5)
            v.outage(5.0)
            await drone.state.wait_for(lambda s: not s.connected, timeout=6)
        assert result == [True]
        assert math.dist(enu(v)[:2], start[:2]) == pytest.approx(6.0, abs=0.7)
        assert abs(enu(v)[2] - start[2]) < 0.8
        assert await drone.land()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_a_reboot_while_hovering_is_reported_within_three_seconds(
    firmware: str, caplog: pytest.LogCaptureFixture
) -> None:
    async with flight(firmware) as (_sim, v, drone):
        assert await drone.takeoff(1.5)
        before = drone.transport.reboot_count  # type: ignore[attr-defined]
        with caplog.at_level(logging.WARNING, logger="nectar_async"):
            t0 = anyio.current_time()
            v.reboot(downtime=1.0)
            with anyio.fail_after(3.0):
                while drone.transport.reboot_count == before:  # type: ignore[attr-defined]  # noqa: ASYNC110 - a counter, no event
                    await anyio.sleep(0.05)
            noticed = anyio.current_time() - t0
        assert noticed < 3.0
        assert any("rebooted" in r.getMessage() for r in caplog.records)
        # telemetry resumes without reconnecting; the rebooted vehicle is on the ground
        await drone.state.wait_for(lambda s: s.connected and not s.armed, timeout=10)
        with pytest.raises(NotArmedError):  # motion refused until it is flying again
            await drone.move_to(x=1.0)


@pytest.mark.timeout(90)
@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_get_all_params_completes_over_20_percent_loss(firmware: str) -> None:
    async with flight(firmware) as (_sim, v, drone):
        v.set_packet_loss(uplink=0.2, downlink=0.2)
        v.set_latency(0.02, 0.01)
        params = await drone.params.all(timeout=60.0)
        expected = {k for k in v.params.as_dict() if k != "_HASH_CHECK"}
        assert set(params) == expected


@pytest.mark.timeout(60)
@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_a_reboot_during_a_move_fails_the_move_with_a_clear_error(firmware: str) -> None:
    async with flight(firmware) as (_sim, v, drone):
        assert await drone.takeoff(1.5)
        caught: list[Exception] = []

        async def move() -> None:
            try:
                await drone.move_to(x=10.0)
            except (AutopilotRebootedError, NotArmedError) as exc:
                caught.append(exc)

        async with anyio.create_task_group() as tg:
            tg.start_soon(move)
            await anyio.sleep(1.0)
            t0 = anyio.current_time()
            v.reboot(downtime=1.0)
        assert anyio.current_time() - t0 < 8.0
        assert len(caught) == 1 and "rebooted" in str(caught[0]), caught
