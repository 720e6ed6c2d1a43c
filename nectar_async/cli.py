"""The ``nectar-async`` command: ``demo``, ``sim``, ``telemetry``, ``params``, ``plot``.

Each subcommand lives in its own module and exposes ``main(argv) -> int``;
this module only dispatches, so importing it stays cheap.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

__all__ = ["main"]

_COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("nectar_async.demo", "fly the demo mission (built-in simulator, or --connect URL)"),
    "sim": ("nectar_async.sim.cli", "run the built-in MAVLink autopilot simulator"),
    "telemetry": ("nectar_async.tools.telemetry_view", "live terminal view of vehicles"),
    "params": ("nectar_async.tools.params", "read or set autopilot parameters"),
    "plot": ("nectar_async.tools.plot", "plot a recorded flight to a PNG"),
}


def _usage() -> str:
    lines = ["usage: nectar-async COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_mod, help_) in _COMMANDS.items()]
    lines.append("")
    lines.append("Run 'nectar-async COMMAND --help' for the options of a command.")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``nectar-async`` console script."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in {"-h", "--help", "help"}:
        sys.stdout.write(_usage() + "\n")
        return 0
    if args[0] in {"-V", "--version"}:
        from nectar_async import __version__

        sys.stdout.write(f"nectar-async {__version__}\n")
        return 0
    name, rest = args[0], args[1:]
    entry = _COMMANDS.get(name)
    if entry is None:
        sys.stderr.write(f"nectar-async: unknown command {name!r}\n\n{_usage()}\n")
        return 2
    module = importlib.import_module(entry[0])
    result: int = module.main(rest)
    return result


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
