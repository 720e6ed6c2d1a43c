"""The README's "fly your own mission" snippet, run as a user runs it: a script in its own
process against the built-in simulator (both personalities). It prints its progress
(``log_to_console``, issue #24 (6)), flies, and leaves the vehicle landed and disarmed."""

from __future__ import annotations

import sys
from pathlib import Path

import anyio
import pytest
from vehicle.flight_helpers import FIRMWARES, simulator

pytestmark = [pytest.mark.flight, pytest.mark.timeout(180)]

ROOT = Path(__file__).resolve().parents[2]
README_URL = "tcp:127.0.0.1:5760"


def readme_mission() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Fly your own mission", 1)[1]
    code = section.split("```python", 1)[1].split("```", 1)[0]
    assert README_URL in code
    return code


@pytest.mark.parametrize("firmware", FIRMWARES)
async def test_the_readme_mission_prints_its_progress_and_flies(
    firmware: str, tmp_path: Path
) -> None:
    async with simulator(firmware) as sim:
        v = sim.vehicles[0]
        script = tmp_path / "mission.py"
        script.write_text(readme_mission().replace(README_URL, v.connection_string))
        with anyio.fail_after(150):
            result = await anyio.run_process([sys.executable, str(script)], check=False)
        err = result.stderr.decode()
        assert result.returncode == 0, err
        for step in ("takeoff complete", "move_to", "distance to go", "landed", "disarmed"):
            assert step in err, (step, err)
        assert v.landed and not v.armed
        assert max(abs(c) for c in v.position[:2]) > 1.5  # it went somewhere
