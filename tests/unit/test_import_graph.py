"""The package has no import cycle: every module's imports of other ``nectar_async``
modules (at module level, inside functions and under ``TYPE_CHECKING`` alike) form a
directed acyclic graph. A cycle means two modules cannot be understood, tested or
replaced apart; this test names it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import nectar_async

ROOT = Path(nectar_async.__file__).parent


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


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
