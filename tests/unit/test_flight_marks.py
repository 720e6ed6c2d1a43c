"""The fast lane (``pytest -m "not flight"``) stays fast and hermetic: a test that starts
the simulator, opens a real socket or spawns a process carries the ``flight`` mark, on
itself (``@pytest.mark.flight``, also inside a ``pytest.param(..., marks=...)``) or
through its module's ``pytestmark``.

A static scan of every ``tests/**/test_*.py``: a test is flagged when its body, a fixture
it takes, or a module-level function it names (followed through the module) calls one of
the names below. Tests that the scan flags but that open nothing are listed in
``EXCEPTIONS`` with the reason. Wall-clock waits are not found by a scan: mark them by hand.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]

# calls that start the simulator or a vehicle peer (by name: Simulator(...), sim.Simulator(...))
SIMULATOR_CALLS = {"Simulator", "simulator", "flight", "SimThread", "SimProcess"}
# a socket autopilot, a mavutil client (tests/sim/simhelpers.py), a port found by binding one
# and the simulator's ports, which bind one for a listening client (tests/helpers.py)
SIMULATOR_CALLS |= {"UdpAutopilot", "run_client", "free_udp_port", "sim_ports", "closed_tcp_port"}
# calls that open a real socket or spawn a process: (module name, function)
MODULE_CALLS = {
    ("socket", "socket"),
    ("socket", "create_connection"),
    ("anyio", "create_udp_socket"),
    ("anyio", "create_tcp_listener"),
    ("anyio", "connect_tcp"),
    *(("subprocess", f) for f in ("run", "Popen", "call", "check_call", "check_output")),
}
# fixtures (conftest.py) that start the simulator
SIMULATOR_FIXTURES = {"sim_thread"}

# (path under tests/, test name): why the scan's finding opens nothing
EXCEPTIONS: dict[tuple[str, str], str] = {
    ("docs/test_snippets.py", "test_runner_reports_the_page_line"): (
        "run_snippet starts a simulator only for a snippet that uses URL; this one does not"
    ),
    ("docs/test_snippets.py", "test_runner_modes"): (
        "run_snippet starts a simulator only for a snippet that uses URL; these do not"
    ),
    ("sim/test_px4_rules.py", "test_describe_says_where_each_vehicle_sends"): (
        "constructs Simulator objects to read describe(); never starts them (no socket)"
    ),
    (
        "transport/test_connection_strings_issue24.py",
        "test_the_simulator_prints_the_canonical_px4_string",
    ): "constructs a Simulator to read describe(); never starts it (no socket)",
}


def _is_flight_mark(node: ast.AST) -> bool:
    """``pytest.mark.flight`` anywhere inside ``node`` (a decorator, a pytestmark value)."""
    return any(
        isinstance(n, ast.Attribute)
        and n.attr == "flight"
        and isinstance(n.value, ast.Attribute)
        and n.value.attr == "mark"
        for n in ast.walk(node)
    )


def _real_io_calls(fn: ast.AST) -> set[str]:
    """What ``fn`` calls (itself, not through other functions) that opens real I/O."""
    found: set[str] = set()
    for node in ast.walk(fn):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Name) and f.id in SIMULATOR_CALLS:
            found.add(f"{f.id}(")
        elif isinstance(f, ast.Attribute):
            if f.attr in SIMULATOR_CALLS:
                found.add(f"{f.attr}(")
            elif isinstance(f.value, ast.Name) and (f.value.id, f.attr) in MODULE_CALLS:
                found.add(f"{f.value.id}.{f.attr}(")
    return found


def _names_used(fn: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(fn) if isinstance(n, ast.Name)}


def _params(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> set[str]:
    a = fn.args
    return {p.arg for p in [*a.posonlyargs, *a.args, *a.kwonlyargs]}


def scan(path: Path) -> dict[str, set[str]]:
    """Every unmarked test of one module that reaches real I/O, with what it reaches."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    module_marked = any(
        isinstance(n, ast.Assign | ast.AnnAssign)
        and any(
            isinstance(t, ast.Name) and t.id == "pytestmark"
            for t in (n.targets if isinstance(n, ast.Assign) else [n.target])
        )
        and n.value is not None
        and _is_flight_mark(n.value)
        for n in tree.body
    )
    if module_marked:
        return {}
    functions = {
        n.name: n for n in tree.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
    }
    direct = {name: _real_io_calls(fn) for name, fn in functions.items()}
    edges = {name: _names_used(fn) & functions.keys() for name, fn in functions.items()}
    for name, fn in functions.items():  # a fixture taken by parameter name is used too
        edges[name] |= _params(fn) & functions.keys()
        direct[name] |= {f"fixture {p}" for p in _params(fn) & SIMULATOR_FIXTURES}

    def reach(name: str) -> set[str]:
        seen, todo, found = {name}, [name], set()
        while todo:
            current = todo.pop()
            found |= direct[current]
            for nxt in edges[current] - seen:
                seen.add(nxt)
                todo.append(nxt)
        return found

    flagged: dict[str, set[str]] = {}
    for name, fn in functions.items():
        if not name.startswith("test_") or any(_is_flight_mark(d) for d in fn.decorator_list):
            continue
        found = reach(name)
        if found:
            flagged[name] = found
    return flagged


@functools.cache  # one scan for both tests of the tree
def _all_findings() -> dict[tuple[str, str], set[str]]:
    findings: dict[tuple[str, str], set[str]] = {}
    for path in sorted(TESTS.rglob("test_*.py")):
        rel = path.relative_to(TESTS).as_posix()
        for name, found in scan(path).items():
            findings[(rel, name)] = found
    return findings


def test_every_test_that_opens_real_io_is_marked_flight() -> None:
    findings = _all_findings()
    unmarked = {k: v for k, v in findings.items() if k not in EXCEPTIONS}
    assert not unmarked, "mark these @pytest.mark.flight (or list them in EXCEPTIONS):\n" + (
        "\n".join(f"  tests/{p}::{name}: {sorted(v)}" for (p, name), v in sorted(unmarked.items()))
    )


def test_every_exception_is_still_needed() -> None:
    """An exception the scan no longer flags (the test was marked, renamed or removed) goes."""
    stale = set(EXCEPTIONS) - set(_all_findings())
    assert not stale, f"no longer flagged, drop from EXCEPTIONS: {sorted(stale)}"


def test_the_scan_finds_what_it_should(tmp_path: Path) -> None:
    src = tmp_path / "test_sample.py"
    src.write_text(
        "import socket, subprocess\n"
        "import pytest\n"
        "from nectar_async.sim import Simulator\n"
        "def _helper():\n    return Simulator(firmware='px4')\n"
        "def _twice():\n    return _helper()\n"
        "@pytest.fixture\ndef live():\n    with socket.socket() as s:\n        yield s\n"
        "def test_via_helpers():\n    _twice()\n"
        "def test_via_fixture(live):\n    pass\n"
        "def test_conftest_fixture(sim_thread):\n    pass\n"
        "def test_process():\n    subprocess.run(['true'])\n"
        "@pytest.mark.flight\ndef test_marked():\n    _helper()\n"
        "@pytest.mark.parametrize('x', [pytest.param(1, marks=pytest.mark.flight)])\n"
        "def test_marked_per_case(x):\n    _helper()\n"
        "def test_pure():\n    assert 1 + 1 == 2\n"
    )
    assert scan(src) == {
        "test_via_helpers": {"Simulator("},
        "test_via_fixture": {"socket.socket("},
        "test_conftest_fixture": {"fixture sim_thread"},
        "test_process": {"subprocess.run("},
    }
    src.write_text(src.read_text() + "pytestmark = [pytest.mark.timeout(5), pytest.mark.flight]\n")
    assert scan(src) == {}
