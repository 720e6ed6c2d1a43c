"""Issue #24 (6): scripts show what the vehicle does with one documented call.

``nectar_async.log_to_console()`` adds a handler to the library's loggers only, when
called; importing the library installs none (a library logs, the application decides).
The README's and getting-started's first missions call it.
"""

from __future__ import annotations

import io
import logging
import re
import subprocess
import sys
from pathlib import Path

import pytest

import nectar_async
from nectar_async import log_to_console

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.flight
def test_importing_the_library_installs_no_handler() -> None:
    code = (
        "import logging, nectar_async\n"
        "lib = logging.getLogger('nectar_async')\n"
        "print(sorted(type(h).__name__ for h in lib.handlers), logging.getLogger().handlers,"
        " lib.level)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    ).stdout.strip()
    assert out == "['NullHandler'] [] 0"


def test_log_to_console_prints_the_library_and_nothing_else() -> None:
    lib = logging.getLogger("nectar_async")
    before = list(lib.handlers), lib.level
    buf = io.StringIO()
    handler = log_to_console(stream=buf)
    try:
        logging.getLogger("nectar_async.vehicle.sequencer").info("takeoff attempt 1/3")
        logging.getLogger("nectar_async.vehicle.sequencer").debug("not at INFO")
        logging.getLogger("somebody.else").warning("another library")
        text = buf.getvalue()
        assert re.search(r"^\d\d:\d\d:\d\d\.\d{3} INFO +takeoff attempt 1/3$", text, re.M), text
        assert "not at INFO" not in text and "another library" not in text
        # a second call updates the same handler
        assert log_to_console("DEBUG", stream=buf) is handler
        assert sum(h is handler for h in lib.handlers) == 1
        logging.getLogger("nectar_async.transport").debug("now at DEBUG")
        assert "now at DEBUG" in buf.getvalue()
    finally:
        lib.removeHandler(handler)
        lib.setLevel(before[1])
    assert list(lib.handlers) == before[0]


def test_it_is_exported_and_documented() -> None:
    assert nectar_async.log_to_console is log_to_console
    assert "log_to_console" in nectar_async.__all__


def _block_after(text: str, heading: str) -> str:
    section = text.split(heading, 1)[1]
    return section.split("```python", 1)[1].split("```", 1)[0]


def test_the_first_missions_turn_console_progress_on() -> None:
    readme = _block_after(
        (ROOT / "README.md").read_text(encoding="utf-8"), "## Fly your own mission"
    )
    guide = _block_after(
        (ROOT / "docs" / "getting-started.md").read_text(encoding="utf-8"), "## Your first flight"
    )
    for snippet in (readme, guide):
        assert "nectar_async.log_to_console()" in snippet, snippet
