"""The short version of the soak benchmark (``benchmarks/soak.py``) runs in CI.

Two vehicles fly missions for 40 s over a link with 10 % loss each way; every
motion must complete and the report must show the memory and task lines.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.flight, pytest.mark.timeout(150)]

SOAK = Path(__file__).resolve().parents[2] / "benchmarks" / "soak.py"


def test_soak_smoke_every_motion_completes() -> None:
    argv = [sys.executable, str(SOAK), "--vehicles", "2", "--minutes", "0.67", "--report", "10",
            "--loss", "0.1", "--firmware", "ardupilot"]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=140)
    out = done.stdout + done.stderr
    assert done.returncode == 0, out
    assert "failed 0" in out and "memory" in out and "RSS MB" in out
    completed = int(out.split("missions completed")[1].split(",")[0])
    assert completed >= 2, out
