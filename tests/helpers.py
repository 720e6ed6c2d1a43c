"""Helpers every test folder shares: the simulator's fast timings, free loopback ports,
the DDS domain of this test worker, the simulator's port arguments, and the two steps of a
test on the manual clock (:func:`settle`, :func:`elapse`).

``tests/`` is on ``sys.path`` (``pythonpath`` in ``pyproject.toml``), so every test file,
in a package folder or not, imports them the same way: ``from helpers import SIM_FAST``.
Fixtures built on them live in ``tests/conftest.py``.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
from typing import Any, Final

import anyio.lowlevel

from nectar_async.clock import ManualClock

SIM_FAST: Final[dict[str, Any]] = {"boot_time": 0.3, "ekf_time": 1.0, "takeoff_spool_delay": 0.5}
"""Simulator options for tests: a short boot, EKF convergence and motor spool-up."""


def free_udp_port(run: int = 1) -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (for a client to listen on),
    with the ``run - 1`` ports above it free too: vehicle ``i`` of a simulator with
    ``udp_remote_base_port`` sends to base + ``i``, and a port taken by another worker's
    socket there failed a MAVSDK ``udpin`` with BIND_ERROR."""
    for _ in range(100):
        with contextlib.ExitStack() as held:
            first = held.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
            first.bind(("127.0.0.1", 0))
            base = int(first.getsockname()[1])
            try:
                for port in range(base + 1, base + run):
                    held.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)).bind(
                        ("127.0.0.1", port)
                    )
            except OSError:
                continue
            return base
    raise RuntimeError(f"no run of {run} free UDP ports on 127.0.0.1")


def closed_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on (bound, then released): a connect
    to it is refused."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def dds_domain() -> int:
    """The DDS domain of this xdist worker, configured to look for no other process
    (``PROCESS_LOCAL_CONFIG``: the simulator and the transport share the process), so that
    workers and concurrent test runs never meet; distinct between the workers of a run, in
    1-95 (96: the cross-process test, 97: the docs, 98-101: the ROS tests; the ports of
    these domains stay below the ephemeral range)."""
    from nectar_async.interfaces import px4_dds

    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")
    index = int(worker) if worker.isdigit() else 0
    run = os.getppid() if os.environ.get("PYTEST_XDIST_WORKER") else os.getpid()
    domain = 1 + ((run * 2654435761 >> 8) + index) % 95
    return px4_dds.domain_for(domain, px4_dds.PROCESS_LOCAL_CONFIG)


SIM_PORT_RUN: Final = 16
"""How many vehicles' client ports :func:`sim_ports` finds free (the most a test flies)."""


def sim_ports(
    firmware: str, transport: str = "mavlink", *, client_listens: bool | None = None
) -> dict[str, Any]:
    """Simulator arguments that bind ephemeral loopback ports (parallel-safe).

    ArduPilot serves TCP on an ephemeral port. PX4 binds an ephemeral UDP port and, by
    default, sends nowhere until a client talks (connect with ``udpout:``); with
    ``client_listens`` (the default for MAVSDK, which listens where PX4 sends, as with
    SITL) it sends to a free port the client binds. ``transport="dds"`` adds PX4's
    uXRCE-DDS personality on this worker's domain (:func:`dds_domain`).
    """
    if firmware == "ardupilot":
        return {"tcp_base_port": 0}
    if transport == "dds":  # the DDS personality (the MAVLink side waits for a client)
        return {"udp_local_base_port": 0, "udp_remote_base_port": None, "dds": True,
                "dds_domain": dds_domain()}  # fmt: skip
    if client_listens is None:
        client_listens = transport == "mavsdk"
    return {
        "udp_local_base_port": 0,
        "udp_remote_base_port": free_udp_port(SIM_PORT_RUN) if client_listens else None,
    }


async def settle(max_rounds: int = 1000) -> None:
    """Let every other task of the loop run until it waits on something (an event, a
    lock, a sleep on the manual clock): the step a wall-clock ``sleep(0.01)`` stood for,
    without the wall clock. Fails if some task is still runnable after ``max_rounds``
    turns of the loop (a busy task would make the test's schedule meaningless)."""
    this = asyncio.current_task()
    for _ in range(max_rounds):
        await anyio.lowlevel.checkpoint()
        waiting = (
            task._fut_waiter  # type: ignore[attr-defined]  # what anyio's own check reads
            for task in asyncio.all_tasks()
            if task is not this
        )
        if all(w is not None and not w.done() for w in waiting):
            return
    raise AssertionError(f"tasks still runnable after {max_rounds} turns of the loop")


async def elapse(clock: ManualClock, seconds: float) -> None:
    """Let the other tasks reach their waits (:func:`settle`), then move ``clock`` on by
    ``seconds``: timeouts and sleeps due by then fire, in deadline order."""
    await settle()
    clock.advance(seconds)
    await settle()
