"""``nectar-async demo --connect URL``: the demo mission on a vehicle the user names.

The vehicle here is the simulator in a process of its own (as SITL would be), and
the demo runs as the command a user types (a subprocess, stdin not a terminal).
"""

from __future__ import annotations

import argparse
import io
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import closed_tcp_port

from nectar_async.demo import _parser, confirm
from nectar_async.sim.process import SimProcess

DEMO = [sys.executable, "-m", "nectar_async.cli", "demo"]


def _demo(
    *args: str, timeout: float = 60.0, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*DEMO, *args],
        stdin=subprocess.DEVNULL,  # not a TTY, as in CI or a script
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        cwd=cwd,
    )


@pytest.mark.flight
@pytest.mark.timeout(240)
def test_demo_flies_the_vehicle_at_the_url(tmp_path: Path) -> None:
    with SimProcess("ardupilot") as sim:
        (url,) = sim.urls
        assert url.startswith("tcp:127.0.0.1:")
        res = _demo("--connect", url, "--yes", "--quiet", timeout=200, cwd=tmp_path)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    lines = res.stdout.splitlines()
    assert lines[0].endswith(f"] connecting to {url}")
    assert "simulator up" not in res.stdout  # no built-in simulator was started
    steps = ("connected: ArduPilotDrone", "start position", "square side 4", "POSITION_GLOBAL")
    for step in (*steps, "RTL and land"):
        assert step in res.stdout, step
    assert lines[-1].endswith("] demo complete")
    assert "Traceback" not in res.stderr


@pytest.mark.flight
def test_refuses_to_arm_without_yes_when_stdin_is_not_a_terminal() -> None:
    res = _demo("--connect", f"tcp:127.0.0.1:{closed_tcp_port()}")
    assert res.returncode == 1
    assert "not a TTY" in res.stderr and "--yes" in res.stderr
    assert "connecting" not in res.stdout  # refused before opening anything
    assert "Traceback" not in res.stderr


@pytest.mark.flight
@pytest.mark.skipif(sys.platform == "win32", reason="needs a POSIX pseudo-terminal")
def test_on_a_real_terminal_an_answer_other_than_yes_arms_nothing() -> None:
    import os
    import pty

    controller, terminal = pty.openpty()
    try:
        proc = subprocess.Popen(
            [*DEMO, "--connect", f"tcp:127.0.0.1:{closed_tcp_port()}"],
            stdin=terminal,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        os.write(controller, b"no\n")
        out, err = proc.communicate(timeout=60)
    finally:
        os.close(terminal)
        os.close(controller)
    assert proc.returncode == 1
    assert out.rstrip().endswith("Type yes to fly:") and "connecting" not in out
    assert "not confirmed, nothing was armed" in err


@pytest.mark.flight
def test_a_malformed_url_is_a_usage_error() -> None:
    res = _demo("--connect", "tcp://127.0.0.1", "--yes")
    assert res.returncode == 2
    assert "argument --connect: invalid connection string 'tcp://127.0.0.1'" in res.stderr
    assert "has no ':port'" in res.stderr and "for example" in res.stderr
    assert "Traceback" not in res.stderr
    assert not res.stdout


@pytest.mark.flight
def test_no_vehicle_at_the_url_is_one_clear_line() -> None:
    res = _demo("--connect", f"tcp:127.0.0.1:{closed_tcp_port()}", "--yes", "--timeout", "1")
    assert res.returncode == 1
    # a NotConnectedError that says why (issue #24: not "heard nothing at all")
    assert "LinkRefusedError: cannot connect to" in res.stderr
    assert "connection refused" in res.stderr
    assert "Traceback" not in res.stderr


# --------------------------------------------------------------------------- the question


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _args(*argv: str) -> argparse.Namespace:
    return _parser().parse_args(list(argv))


ANSWERS = [("yes\n", True), (" YES \n", True), ("y\n", False), ("\n", False), ("", False)]


@pytest.mark.parametrize(("answer", "flies"), ANSWERS)
def test_on_a_terminal_it_asks_for_yes(answer: str, flies: bool) -> None:
    out, err = io.StringIO(), io.StringIO()
    args = _args("--connect", "udp://:14540", "--altitude", "3")
    assert confirm(args, _Terminal(answer), out, err) is flies
    prompt = out.getvalue()
    assert "take off to 3.0 m" in prompt and "udp://:14540" in prompt
    assert prompt.endswith("Type yes to fly: ")
    assert ("nothing was armed" in err.getvalue()) is not flies


def test_no_question_for_the_simulator_or_with_yes() -> None:
    silent = io.StringIO()
    assert confirm(_args(), io.StringIO(), silent, silent)
    assert confirm(_args("--connect", "tcp:127.0.0.1:5760", "--yes"), io.StringIO(), silent, silent)
    assert not silent.getvalue()


def test_options() -> None:
    args = _args("--connect", "serial:///dev/ttyACM0:921600", "--firmware", "px4")
    assert (args.connect, args.firmware, args.yes, args.timeout) == (
        "serial:///dev/ttyACM0:921600",
        "px4",
        False,
        15.0,
    )
    assert _args().firmware is None  # the simulator's default personality is px4 (run_demo)
    assert _args("--connect", "mavsdk:udpin://0.0.0.0:14540").connect.startswith("mavsdk:")
    bad_args = (
        ["--timeout", "0"],
        ["--timeout", "inf"],
        ["--connect", "http://x:80"],
        ["--connect", "mavsdk:tcp:127.0.0.1:5760"],  # a pymavlink string is no MAVSDK URL
    )
    for bad in bad_args:
        with pytest.raises(SystemExit):
            _args(*bad)
