"""Issue #24, problem 10: ``nectar-async params URL --get NOPE_PARAM`` and
``drone.params.get("NOPE_PARAM")`` share one parameter timeout and one answer: "no such
parameter", in about 2.5 s (it was "no answer within 30 s" after 32 s from the CLI)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import anyio
import pytest

from nectar_async import connect
from nectar_async.errors import ParameterError
from nectar_async.tools import params

pytestmark = [pytest.mark.flight]

StartSim = Callable[..., Any]  # conftest.SimThread factory


@pytest.mark.timeout(90)
@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_cli_and_api_answer_an_unknown_name_alike(
    firmware: str, sim_thread: StartSim, capsys: pytest.CaptureFixture[str]
) -> None:
    (url,) = sim_thread(firmware).urls
    started = time.monotonic()
    assert params.main([url, "--get", "NOPE_PARAM"]) == 1  # the default --timeout (30 s)
    cli_elapsed = time.monotonic() - started
    cli = capsys.readouterr().err

    async def api() -> tuple[str, float]:
        async with connect(url, timeout=10.0) as drone:
            t0 = time.monotonic()
            with pytest.raises(ParameterError) as info:
                await drone.params.get("NOPE_PARAM")
            return str(info.value), time.monotonic() - t0

    api_text, api_elapsed = anyio.run(api)
    assert "no such parameter" in api_text
    assert f"cannot read NOPE_PARAM: {api_text}" in cli, (cli, api_text)
    assert api_elapsed < 5.0
    assert cli_elapsed < 10.0  # heartbeat + the same 2.5 s, not the 30 s of --timeout
