"""Every Python snippet of ``docs/**/*.md`` runs here (the rules: docs/contributing-docs.md).

Rules, in short:

* every fenced block whose info string is ``python`` or ``py`` is a snippet;
* the line right before the opening fence (blank lines skipped) may be
  ``<!-- no-test -->`` (not run) or ``<!-- test: key=value ... -->`` (options:
  ``firmware=ardupilot|px4``, ``count=N`` vehicles, ``timeout=S`` seconds);
* a snippet that uses the name ``URL`` (or ``URLS``) gets a built-in simulator
  started for it, with ``URL`` the connection string of its first vehicle and
  ``URLS`` the list of all;
* a snippet with top-level ``await`` runs as a coroutine on the test's event
  loop (like ``python -m asyncio``); any other snippet runs in a worker thread,
  so it may call ``asyncio.run(...)`` or use the sync facade.
"""

from __future__ import annotations

import ast
import contextlib
import inspect
import re
import textwrap
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import anyio
import pytest
from helpers import sim_ports

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


_FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})[ \t]*(?P<info>[^`\n]*)$")
_NO_TEST = re.compile(r"^\s*<!--\s*no-test\s*-->\s*$")
_TEST_OPTS = re.compile(r"^\s*<!--\s*test:(?P<opts>[^>]*)-->\s*$")
_PY_INFO = {"python", "py", "python3"}
_OPTION_NAMES = {"firmware", "count", "timeout"}


@dataclass(frozen=True, slots=True)
class Snippet:
    """One Python block of a docs page."""

    page: Path
    line: int
    """1-based line of the first code line in the page."""
    code: str
    skip: bool = False
    options: dict[str, str] = field(default_factory=dict)

    @property
    def id(self) -> str:
        return f"{self.page.as_posix()}:{self.line}"

    @property
    def firmware(self) -> str:
        return self.options.get("firmware", "ardupilot")

    @property
    def count(self) -> int:
        return int(self.options.get("count", "1"))

    @property
    def timeout(self) -> float:
        return float(self.options.get("timeout", "90"))

    def uses_simulator(self) -> bool:
        tree = ast.parse(self.code)
        return any(
            isinstance(node, ast.Name) and node.id in ("URL", "URLS") for node in ast.walk(tree)
        )


def _parse_options(text: str, where: str) -> dict[str, str]:
    opts: dict[str, str] = {}
    for item in text.split():
        key, sep, value = item.partition("=")
        if not sep or key not in _OPTION_NAMES or not value:
            raise ValueError(
                f"{where}: bad snippet option {item!r} "
                f"(expected key=value with key in {sorted(_OPTION_NAMES)})"
            )
        opts[key] = value
    if opts.get("firmware", "ardupilot") not in ("ardupilot", "px4"):
        raise ValueError(f"{where}: firmware must be ardupilot or px4, got {opts['firmware']!r}")
    for key in ("count", "timeout"):
        if key in opts:
            try:
                ok = float(opts[key]) > 0
            except ValueError:
                ok = False
            if not ok:
                raise ValueError(f"{where}: {key} must be a positive number, got {opts[key]!r}")
    return opts


def parse_markdown(text: str, page: Path) -> list[Snippet]:
    """Every Python snippet of one page, with its skip flag and options."""
    lines = text.splitlines()
    snippets: list[Snippet] = []
    i = 0
    last_marker: str | None = None  # the last non-blank line outside fences
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if m is None:
            if lines[i].strip():
                last_marker = lines[i]
            i += 1
            continue
        fence, indent = m.group("fence"), m.group("indent")
        info = m.group("info").strip().split()
        lang = info[0].lower() if info else ""
        start = i + 1
        j = start
        closer = re.compile(rf"^[ \t]*{re.escape(fence[0])}{{{len(fence)},}}[ \t]*$")
        while j < len(lines) and not closer.match(lines[j]):
            j += 1
        if j >= len(lines):
            raise ValueError(f"{page}:{i + 1}: code fence is never closed")
        if lang in _PY_INFO:
            body = "\n".join(
                line[len(indent) :] if line.startswith(indent) else line for line in lines[start:j]
            )
            where = f"{page}:{i + 1}"
            skip = last_marker is not None and bool(_NO_TEST.match(last_marker))
            opts_match = _TEST_OPTS.match(last_marker) if last_marker is not None else None
            opts = _parse_options(opts_match.group("opts"), where) if opts_match else {}
            snippets.append(
                Snippet(page, start + 1, textwrap.dedent(body), skip=skip, options=opts)
            )
        last_marker = None
        i = j + 1
    return snippets


def collect_snippets(docs_dir: Path) -> list[Snippet]:
    """Every snippet of every page under ``docs_dir``, pages in path order."""
    found: list[Snippet] = []
    for page in sorted(docs_dir.rglob("*.md")):
        found += parse_markdown(page.read_text(encoding="utf-8"), page.relative_to(docs_dir))
    return found


def compile_snippet(snippet: Snippet, docs_dir: Path) -> tuple[object, bool]:
    """Compile a snippet so tracebacks name the page and line; returns (code, is_async)."""
    source = "\n" * (snippet.line - 1) + snippet.code
    code = compile(
        source,
        str(docs_dir / snippet.page),
        "exec",
        flags=ast.PyCF_ALLOW_TOP_LEVEL_AWAIT,
        dont_inherit=True,
    )
    return code, bool(code.co_flags & inspect.CO_COROUTINE)


# =========================================================================== running


@contextlib.asynccontextmanager
async def _simulator(firmware: str, count: int) -> AsyncIterator[list[str]]:
    """Start the built-in simulator; yield the connection strings of its vehicles."""
    sim_mod = pytest.importorskip("nectar_async.sim", reason="the simulator is not available")
    simulator = getattr(sim_mod, "Simulator", None)
    if simulator is None:
        pytest.skip("nectar_async.sim.Simulator does not exist yet")
    async with simulator(firmware=firmware, count=count, **sim_ports(firmware)) as sim:
        yield [v.connection_string for v in sim.vehicles]


async def run_snippet(snippet: Snippet, docs_dir: Path = DOCS) -> dict[str, Any]:
    """Run one snippet (starting a simulator when it needs one); return its namespace."""
    code, is_async = compile_snippet(snippet, docs_dir)
    namespace: dict[str, Any] = {"__name__": "__docs_snippet__"}
    async with contextlib.AsyncExitStack() as stack:
        if snippet.uses_simulator():
            urls = await stack.enter_async_context(_simulator(snippet.firmware, snippet.count))
            namespace["URL"] = urls[0]
            namespace["URLS"] = urls
        with anyio.fail_after(snippet.timeout):
            if is_async:
                result = eval(code, namespace)
                if inspect.isawaitable(result):
                    await result
            else:
                await anyio.to_thread.run_sync(
                    lambda: exec(code, namespace),
                    abandon_on_cancel=True,
                )
    return namespace


_ALL = collect_snippets(DOCS) if DOCS.is_dir() else []


def _opens_sockets(s: Snippet) -> bool:
    """A snippet that starts a simulator or opens a link (real sockets, real time)."""
    return s.uses_simulator() or any(w in s.code for w in ("Simulator(", "connect(", "socket"))


@pytest.mark.parametrize(
    "snippet",
    [
        pytest.param(s, marks=[pytest.mark.flight] if _opens_sockets(s) else [])
        for s in _ALL
        if not s.skip
    ],
    ids=lambda s: s.id,
)
async def test_docs_snippet(snippet: Snippet) -> None:
    await run_snippet(snippet)


# =========================================================================== the harness itself


PAGE = """\
# A page

```python
x = 1
```

<!-- no-test -->

```python
raise SystemExit("never run")
```

<!-- test: firmware=px4 count=2 timeout=30 -->
```py
async with connect(URLS[1]) as drone:
    pass
```

````markdown
```python
not python: inside another fence
```
````

!!! note
    ```python
    y = 2
    ```

```console
$ nectar-async demo
```

```python
await anyio.sleep(0)
value = 42
```
"""


def test_parser_rules() -> None:
    snippets = parse_markdown(PAGE, Path("page.md"))
    assert [(s.line, s.skip) for s in snippets] == [
        (4, False),
        (10, True),
        (15, False),
        (27, False),
        (35, False),
    ]
    first, skipped, multi, indented, top_await = snippets
    assert first.code == "x = 1" and not first.uses_simulator()
    assert skipped.skip
    assert multi.options == {"firmware": "px4", "count": "2", "timeout": "30"}
    assert (multi.firmware, multi.count, multi.timeout) == ("px4", 2, 30.0)
    assert multi.uses_simulator()
    assert indented.code == "y = 2"
    assert compile_snippet(top_await, Path("docs"))[1] is True
    assert compile_snippet(first, Path("docs"))[1] is False


def test_parser_errors() -> None:
    with pytest.raises(ValueError, match="never closed"):
        parse_markdown("```python\nx = 1\n", Path("p.md"))
    with pytest.raises(ValueError, match="bad snippet option"):
        parse_markdown("<!-- test: speed=3 -->\n```python\nx = 1\n```\n", Path("p.md"))
    with pytest.raises(ValueError, match="firmware"):
        parse_markdown("<!-- test: firmware=inav -->\n```python\nx\n```\n", Path("p.md"))


async def test_runner_reports_the_page_line(tmp_path: Path) -> None:
    page = tmp_path / "p.md"
    page.write_text("# P\n\n```python\nx = 1\nraise RuntimeError('boom')\n```\n")
    (snippet,) = collect_snippets(tmp_path)
    with pytest.raises(RuntimeError, match="boom") as info:
        await run_snippet(snippet, tmp_path)
    last = info.traceback[-1]
    assert Path(str(last.path)) == page and last.lineno + 1 == 5


async def test_runner_modes(tmp_path: Path) -> None:
    sync_snippet = Snippet(Path("p.md"), 1, "import asyncio\nv = asyncio.run(asyncio.sleep(0, 7))")
    assert (await run_snippet(sync_snippet, tmp_path))["v"] == 7
    async_snippet = Snippet(Path("p.md"), 1, "import anyio\nawait anyio.sleep(0)\nv = 8")
    assert (await run_snippet(async_snippet, tmp_path))["v"] == 8
    slow = Snippet(
        Path("p.md"), 1, "import anyio\nawait anyio.sleep(5)", options={"timeout": "0.1"}
    )
    with pytest.raises(TimeoutError):
        await run_snippet(slow, tmp_path)
