"""For scripts run from a console: :func:`log_to_console` (progress) and :func:`run`
(Ctrl-C ends a mission with one line, not a traceback).

The library logs and never prints; by itself it installs no handler (only the
standard ``NullHandler`` idiom on the ``nectar_async`` logger), so a script that
sets up no logging is silent. One call shows what the vehicle does::

    import nectar_async

    nectar_async.log_to_console()  # takeoff, climb, moves, landing, the autopilot's refusals

It adds one handler, to the ``nectar_async`` logger only (the root logger and other
libraries are left alone), and sets that logger's level. Calling it again updates
the same handler instead of adding another. An application that configures logging
itself (``logging.basicConfig(level=logging.INFO)``) already sees these lines and
does not need it (both together print every line twice).
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Awaitable, Callable
from typing import Any, TextIO

import anyio

__all__ = ["INTERRUPTED", "log_to_console", "run"]

INTERRUPTED = "interrupted (Ctrl-C): the mission was cancelled"
"""The one line :func:`run` ends the program with on Ctrl-C."""

_LIBRARY_LOGGER = "nectar_async"
_FORMAT = "%(asctime)s.%(msecs)03d %(levelname)-7s %(message)s"
_DATE_FORMAT = "%H:%M:%S"


class _ConsoleHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """The handler :func:`log_to_console` installs (recognised when called again)."""


def log_to_console(
    level: int | str = logging.INFO, *, stream: TextIO | None = None
) -> logging.Handler:
    """Print the library's progress (``INFO``: phases, 1 Hz climb / descent / distance
    lines, the autopilot's STATUSTEXTs and refusals; ``DEBUG``: more) on ``stream``
    (default ``sys.stderr``), one timestamped line per message.

    Only the ``nectar_async`` loggers are affected. Returns the handler (remove it with
    ``logging.getLogger("nectar_async").removeHandler(handler)``). Idempotent: a second
    call changes the level and stream of the handler the first one added.
    """
    lib = logging.getLogger(_LIBRARY_LOGGER)
    if isinstance(level, str):
        resolved = logging.getLevelName(level.upper())
        if not isinstance(resolved, int):
            raise ValueError(f"unknown logging level {level!r}")
        level = resolved
    target = stream if stream is not None else sys.stderr
    handler = next((h for h in lib.handlers if isinstance(h, _ConsoleHandler)), None)
    if handler is None:
        handler = _ConsoleHandler(target)
        handler.setFormatter(logging.Formatter(_FORMAT, _DATE_FORMAT))
        lib.addHandler(handler)
    else:
        handler.setStream(target)
    handler.setLevel(level)
    lib.setLevel(level)
    return handler


def run[T](main: Callable[..., Awaitable[T]], *args: Any, backend: str = "asyncio") -> T:
    """Run the async mission ``main(*args)`` to completion and return its result, like
    ``anyio.run(main, *args)``, for scripts::

        async def main() -> None:
            async with nectar_async.connect(url, on_exit="land") as drone:
                ...

        nectar_async.run(main)

    Ctrl-C cancels ``main`` (the first one; a cancelled motion holds, and
    ``connect(on_exit=...)`` then lands, holds or returns the vehicle), waits for that
    cleanup, and ends the program with one line on stderr (:data:`INTERRUPTED`, exit
    status 1) instead of the double traceback (``CancelledError`` then
    ``KeyboardInterrupt``) of ``asyncio.run`` and ``anyio.run``. A second Ctrl-C stops
    waiting for the cleanup (the autopilot carries on with a landing or return already
    commanded). Any other exception propagates unchanged.
    """
    try:
        return anyio.run(main, *args, backend=backend)
    except KeyboardInterrupt:
        raise SystemExit(INTERRUPTED) from None
