"""The sync facade is typed: mypy sees the blocking drone's members and signatures.

The facade's classes are built at run time; ``nectar_async/sync_types.py`` declares them
(generated from ``VehicleDrone`` by ``nectar_async._gen_sync_types``). These tests keep the
declaration current and prove mypy uses it.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from nectar_async import _gen_sync_types as gen
from nectar_async.sync import sync_class
from nectar_async.sync_types import SyncDroneAPI
from nectar_async.vehicle import ArduPilotDrone, Px4Drone


def test_the_checked_in_declaration_is_current() -> None:
    text = gen.TARGET.read_text(encoding="utf-8")
    assert gen.updated(text) == text, (
        "nectar_async/sync_types.py is stale: run `python -m nectar_async._gen_sync_types`"
    )


@pytest.mark.parametrize("cls", [ArduPilotDrone, Px4Drone])
def test_every_declared_member_exists_on_the_runtime_facade(cls: type) -> None:
    runtime = sync_class(cls)
    declared = {
        name
        for klass in SyncDroneAPI.__mro__
        if klass.__module__ == "nectar_async.sync_types"
        for name in vars(klass)
        if not name.startswith("_")
    } | set(SyncDroneAPI.__annotations__)
    instance_attrs = set(gen.EXTRA_ATTRIBUTES)  # forwarded by SyncDrone.__getattr__
    missing = {n for n in declared - instance_attrs if not hasattr(runtime, n)}
    assert not missing


def _mypy(tmp_path: Path, source: str) -> subprocess.CompletedProcess[str]:
    script = tmp_path / "mission.py"
    script.write_text(textwrap.dedent(source), encoding="utf-8")
    return subprocess.run(
        [sys.executable, "-m", "mypy", "--strict", "--no-error-summary", str(script)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        check=False,
    )


@pytest.mark.flight
@pytest.mark.timeout(600)
def test_mypy_reports_a_wrong_argument_type_to_a_sync_drone_method(tmp_path: Path) -> None:
    bad = _mypy(
        tmp_path,
        """
        import nectar_async.sync

        with nectar_async.sync.connect("tcp:127.0.0.1:5760") as drone:
            drone.takeoff("high")
            drone.params.set("MPC_XY_VEL_MAX", "fast")
        """,
    )
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert 'Argument 1 to "takeoff" of "SyncDroneAPI" has incompatible type "str"' in bad.stdout
    assert 'Argument 2 to "set" of "SyncParamsView" has incompatible type "str"' in bad.stdout
    good = _mypy(
        tmp_path,
        """
        import nectar_async.sync
        from nectar_async.types import MoveReference

        with nectar_async.sync.connect("tcp:127.0.0.1:5760") as drone:
            drone.takeoff(1.5)
            drone.move_to(x=1.0, reference=MoveReference.TAKEOFF, precision=0.2)
            z: float = drone.local_pose.get().position.z
            speed: float = drone.params.get("MPC_XY_VEL_MAX")
            done: bool = drone.land()
        """,
    )
    assert good.returncode == 0, good.stdout + good.stderr
