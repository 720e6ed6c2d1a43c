"""The package's import graph: no cycle, and the layering rules.

Every module's imports of other ``nectar_async`` modules (at module level, inside functions
and under ``TYPE_CHECKING`` alike) form a directed acyclic graph. A cycle means two modules
cannot be understood, tested or replaced apart; this test names it.

The layers, bottom up, and what each may import from the package:

* **pure modules** (:data:`BELOW_VEHICLE` minus the transports, the interfaces and the
  simulator: ``types``, ``errors``, ``clock``, ``frames``, ``geo``, ``control``, ...) and
  ``mavcodec``, ``interfaces.*``: nothing above them;
* **the simulator** (``sim.*``) imports only ``nectar_async.mavcodec`` and
  ``nectar_async.interfaces.*`` besides itself: a client bug must not be mirrored by its
  simulator (see ``sim/__init__.py``), and what both sides share (the wire codec, the
  generated DDS types, the thread bridge, the rclpy runner) lives in those two;
* **transports** (``transport.*``) never import the vehicle core or the sync facade;
* **the vehicle core** (``vehicle.*``) never imports a concrete transport
  (``transport.<impl>``) — only the contract, ``transport.base`` — except the connection
  factory ``vehicle.connect``, whose job is to pick one;
* **the sequencer and the navigator** import, from ``vehicle``, only ``vehicle.ports`` and
  port-level helpers (vehicle modules that themselves import only ports, pure modules and
  other port-level helpers), plus pure modules: they fly on the ports, never the drone;
* nothing below the vehicle core imports ``vehicle`` or ``sync``.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2] / "nectar_async"  # read as text, never imported


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@functools.cache
def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        is_pkg = path.name == "__init__.py"
        package = name if is_pkg else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")
                    anchor = anchor[: len(anchor) - (node.level - 1)]
                    base = ".".join([*anchor, base]) if base else ".".join(anchor)
                targets = [base]
                # `from pkg import submodule` imports the submodule
                targets += [f"{base}.{alias.name}" for alias in node.names]
            for target in targets:
                if target in modules and target != name:
                    graph[name].add(target)
    return graph


def _find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    white, grey, black = 0, 1, 2
    colour = dict.fromkeys(graph, white)
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        colour[node] = grey
        stack.append(node)
        for nxt in sorted(graph[node]):
            if colour[nxt] == grey:
                return [*stack[stack.index(nxt) :], nxt]
            if colour[nxt] == white and (found := visit(nxt)):
                return found
        stack.pop()
        colour[node] = black
        return None

    for node in sorted(graph):
        if colour[node] == white and (found := visit(node)):
            return found
    return None


def _without_package_inits(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    # A package's __init__ re-exports its modules; a module importing a *sibling* module
    # through its full name is not a cycle through the __init__ (Python imports the
    # package first, but the __init__ does not depend on the module's content).
    inits = {name for name in graph if (ROOT.parent / name.replace(".", "/")).is_dir()}
    return {
        name: {t for t in targets if t not in inits or name in inits}
        for name, targets in graph.items()
    }


def test_no_import_cycle() -> None:
    graph = _without_package_inits(_graph())
    cycle = _find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_checker_finds_a_cycle() -> None:
    assert _find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": {"b"}, "b": set()}) is None


def test_the_graph_sees_type_checking_and_local_imports() -> None:
    graph = _graph()
    # the drone imports the sequencer at module level: the graph must contain real edges
    assert "nectar_async.vehicle.sequencer" in graph["nectar_async.vehicle.drone"]
    assert "nectar_async.clock" in graph["nectar_async.vehicle.drone"]


# ------------------------------------------------------------------------- layering
PKG = "nectar_async"
SIM_MAY_IMPORT = ("nectar_async.mavcodec", "nectar_async.interfaces")
ABOVE_VEHICLE = ("nectar_async.vehicle", "nectar_async.sync", "nectar_async.sync_types")
BELOW_VEHICLE = (
    "nectar_async._tasks", "nectar_async.clock", "nectar_async.config_files",
    "nectar_async.control", "nectar_async.errors", "nectar_async.events", "nectar_async.frames",
    "nectar_async.geo", "nectar_async.interfaces", "nectar_async.mavcodec",
    "nectar_async.recording", "nectar_async.sim", "nectar_async.telemetry",
    "nectar_async.transport", "nectar_async.types",
)  # fmt: skip
"""Everything the vehicle core stands on."""
NOT_PURE = ("nectar_async.transport", "nectar_async.sim", *ABOVE_VEHICLE)
CONCRETE_TRANSPORT_FACTORY = "nectar_async.vehicle.connect"
PORT_USERS = ("nectar_async.vehicle.sequencer", "nectar_async.vehicle.navigator")
PORTS = "nectar_async.vehicle.ports"


def _in(name: str, prefixes: tuple[str, ...] | str) -> bool:
    prefixes = (prefixes,) if isinstance(prefixes, str) else prefixes
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _closure(graph: dict[str, set[str]], start: str) -> set[str]:
    seen: set[str] = set()
    todo = [start]
    while todo:
        for nxt in graph[todo.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def _is_pure(graph: dict[str, set[str]], name: str) -> bool:
    """Below the vehicle core, not a transport or the simulator, and so is all it imports."""
    return (
        _in(name, BELOW_VEHICLE)
        and not _in(name, NOT_PURE)
        and not any(_in(t, NOT_PURE) for t in _closure(graph, name))
    )


def _edges(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    # ``from nectar_async import x`` names the root too: the edge that counts is to ``x``
    return [(a, b) for a, targets in graph.items() for b in sorted(targets) if b != PKG]


def sim_violations(graph: dict[str, set[str]]) -> list[str]:
    return [
        f"{a} imports {b}"
        for a, b in _edges(graph)
        if _in(a, "nectar_async.sim") and not _in(b, ("nectar_async.sim", *SIM_MAY_IMPORT))
    ]


def shared_with_sim_violations(graph: dict[str, set[str]]) -> list[str]:
    """What the simulator may import must itself import nothing else of the package."""
    return [
        f"{a} imports {b}"
        for a, b in _edges(graph)
        if _in(a, SIM_MAY_IMPORT) and not _in(b, SIM_MAY_IMPORT)
    ]


def below_vehicle_violations(graph: dict[str, set[str]]) -> list[str]:
    return [
        f"{a} imports {b}"
        for a, b in _edges(graph)
        if _in(a, BELOW_VEHICLE) and _in(b, ABOVE_VEHICLE)
    ]


def concrete_transport_violations(graph: dict[str, set[str]]) -> list[str]:
    return [
        f"{a} imports {b}"
        for a, b in _edges(graph)
        if _in(a, "nectar_async.vehicle")
        and a != CONCRETE_TRANSPORT_FACTORY
        and _in(b, "nectar_async.transport")
        and not _in(b, "nectar_async.transport.base")
        and b != "nectar_async.transport"
    ]


def _port_level(graph: dict[str, set[str]], name: str, seen: frozenset[str] = frozenset()) -> bool:
    """``vehicle.ports``, or a vehicle module importing only ports, pure modules and other
    port-level modules."""
    if name == PORTS:
        return True
    if not _in(name, "nectar_async.vehicle") or name in seen or name in PORT_USERS:
        return False
    return all(
        _is_pure(graph, t) or _port_level(graph, t, seen | {name}) for t in graph[name] if t != PKG
    )


def port_user_violations(graph: dict[str, set[str]]) -> list[str]:
    return [
        f"{a} imports {b}"
        for a in PORT_USERS
        if a in graph
        for b in sorted(graph[a])
        if b != PKG and not (_is_pure(graph, b) or _port_level(graph, b))
    ]


def test_the_simulator_imports_only_mavcodec_and_interfaces() -> None:
    graph = _graph()
    assert sim_violations(graph) == []
    assert shared_with_sim_violations(graph) == []


def test_nothing_below_the_vehicle_core_imports_it_or_the_sync_facade() -> None:
    assert below_vehicle_violations(_graph()) == []


def test_the_vehicle_core_imports_no_concrete_transport() -> None:
    assert concrete_transport_violations(_graph()) == []


def test_the_sequencer_and_the_navigator_fly_on_the_ports() -> None:
    graph = _graph()
    assert all(name in graph for name in PORT_USERS)
    assert port_user_violations(graph) == []


def test_the_layering_checks_find_violations() -> None:
    graph: dict[str, set[str]] = {
        PKG: set(),
        "nectar_async.types": set(),
        "nectar_async.mavcodec": set(),
        "nectar_async.sim.core": {"nectar_async.mavcodec", "nectar_async.types"},
        "nectar_async.transport.base": {"nectar_async.types"},
        "nectar_async.transport.mavlink": {"nectar_async.vehicle.drone"},
        PORTS: {"nectar_async.transport.base"},
        "nectar_async.vehicle.drone": {"nectar_async.transport.mavlink"},
        CONCRETE_TRANSPORT_FACTORY: {"nectar_async.transport.mavlink"},
        "nectar_async.vehicle.helper": {PORTS, "nectar_async.types"},
        "nectar_async.vehicle.sequencer": {"nectar_async.vehicle.helper", PORTS},
        "nectar_async.vehicle.navigator": {"nectar_async.vehicle.drone"},
    }
    assert sim_violations(graph) == ["nectar_async.sim.core imports nectar_async.types"]
    assert below_vehicle_violations(graph) == [
        "nectar_async.transport.mavlink imports nectar_async.vehicle.drone"
    ]
    assert concrete_transport_violations(graph) == [
        "nectar_async.vehicle.drone imports nectar_async.transport.mavlink"
    ]
    assert port_user_violations(graph) == [
        "nectar_async.vehicle.navigator imports nectar_async.vehicle.drone"
    ]
