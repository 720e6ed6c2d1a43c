"""Progress reporting for long operations (parameter download, climbs, navigation).

One small class, two sinks:

* **logging** (the library default): one ``INFO`` line at most every
  ``interval`` seconds (1 s by default), plus a final line on
  :meth:`Progress.finish`;
* **a text stream** (the CLI): on a terminal a bar redrawn in place with
  ``\\r`` (at most ~10 redraws per second); on a pipe or file plain lines at
  the logging rate, so captured output stays readable.

A :class:`Progress` is also a ``ProgressCallback`` (``Callable[[float], None]``
taking a completion fraction 0..1), so it can be handed straight to a parameter
download (``drone.params.all(progress=...)``, or a transport's parameter part)::

    with Progress("parameters", stream=sys.stderr) as bar:
        params = await drone.params.all(progress=bar)

Distance-to-go style work uses :meth:`Progress.update_remaining`::

    progress = Progress("move_to", total=distance, unit="m", logger=log)
    progress.update_remaining(remaining)  # "move_to: 40% (1.20 m to go)"
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from types import TracebackType
from typing import Self, TextIO

__all__ = ["Progress"]

_log = logging.getLogger(__name__)

_TTY_REDRAW_INTERVAL = 0.1
"""Fastest redraw of a terminal bar (s)."""


def _is_tty(stream: TextIO) -> bool:
    isatty = getattr(stream, "isatty", None)
    if isatty is None:
        return False
    try:
        return bool(isatty())
    except (ValueError, OSError):  # closed or detached stream
        return False


class Progress:
    """Progress of one operation, reported to a logger or drawn on a stream.

    Args:
        label: What is progressing (``"parameters"``, ``"takeoff climb"``).
        total: The amount that means "done" (1.0 for fractions, metres for a
            distance, a count of items). Must be finite and > 0.
        unit: Unit of ``total`` shown next to the numbers (``"m"``, ``"params"``);
            empty for plain fractions.
        logger: Logger of the logging sink (default: this module's logger).
        stream: When given, report on this text stream instead of logging
            (a bar on a terminal, plain lines otherwise).
        interval: Seconds between two log lines (or plain stream lines).
        width: Width of the terminal bar in characters.
        clock: Monotonic time source (injectable for tests).
    """

    __slots__ = (
        "_bar",
        "_clock",
        "_detail",
        "_done",
        "_finished",
        "_interval",
        "_last_emit",
        "_logger",
        "_started",
        "_stream",
        "_width",
        "label",
        "total",
        "unit",
    )

    def __init__(
        self,
        label: str,
        *,
        total: float = 1.0,
        unit: str = "",
        logger: logging.Logger | None = None,
        stream: TextIO | None = None,
        interval: float = 1.0,
        width: int = 30,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not label:
            raise ValueError("Progress label must not be empty")
        if not math.isfinite(total) or total <= 0:
            raise ValueError(f"Progress total must be a finite number > 0, got {total!r}")
        if not math.isfinite(interval) or interval < 0:
            raise ValueError(f"Progress interval must be a finite number >= 0, got {interval!r}")
        if width < 5:
            raise ValueError(f"Progress width must be at least 5 characters, got {width}")
        self.label = label
        self.total = float(total)
        self.unit = unit
        self._logger = logger if logger is not None else _log
        self._stream = stream
        self._bar = stream is not None and _is_tty(stream)
        self._interval = interval
        self._width = width
        self._clock = clock
        self._done = 0.0
        self._detail = ""
        self._started = clock()
        self._last_emit: float | None = None
        self._finished = False

    # ------------------------------------------------------------------ state

    @property
    def done(self) -> float:
        """Amount done so far (0..total)."""
        return self._done

    @property
    def fraction(self) -> float:
        """Completion 0..1."""
        return self._done / self.total

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def elapsed(self) -> float:
        """Seconds since the reporter was created."""
        return self._clock() - self._started

    # ------------------------------------------------------------------ updates

    def update(self, done: float, *, detail: str = "") -> None:
        """Set the amount done (clamped to 0..total) and report if it is time to.

        Non-finite values are ignored (progress reporting must never break the
        work it reports on).
        """
        if self._finished or not math.isfinite(done):
            return
        self._done = min(max(float(done), 0.0), self.total)
        self._detail = detail
        self._maybe_emit()

    def update_remaining(self, remaining: float, *, detail: str | None = None) -> None:
        """Report work as "amount still to go" (distance-to-go, metres to climb)."""
        if not math.isfinite(remaining):
            return
        text = detail if detail is not None else f"{max(remaining, 0.0):.2f} {self.unit} to go"
        self.update(self.total - remaining, detail=text.strip())

    def __call__(self, fraction: float) -> None:
        """``ProgressCallback`` form: ``fraction`` is 0..1 of ``total``."""
        if not math.isfinite(fraction):
            return
        self.update(fraction * self.total)

    def finish(self, detail: str = "") -> None:
        """Report the final state once (idempotent); ends a terminal bar with a newline."""
        if self._finished:
            return
        if detail:
            self._detail = detail
        self._finished = True
        self._emit(final=True)

    # ------------------------------------------------------------------ rendering

    def render(self) -> str:
        """The current progress as one line (without the bar)."""
        pct = 100.0 * self.fraction
        parts = [f"{self.label}: {pct:3.0f}%"]
        if self.unit:
            parts.append(f"({_fmt(self._done)}/{_fmt(self.total)} {self.unit})")
        if self._detail:
            parts.append(self._detail)
        return " ".join(parts)

    def render_bar(self) -> str:
        """The current progress as a bar line: ``label [#####.....]  50% detail``."""
        filled = round(self._width * self.fraction)
        bar = "#" * filled + "." * (self._width - filled)
        tail = f" {self._detail}" if self._detail else ""
        units = f" {_fmt(self._done)}/{_fmt(self.total)} {self.unit}" if self.unit else ""
        return f"{self.label} [{bar}] {100.0 * self.fraction:3.0f}%{units}{tail}"

    def _maybe_emit(self) -> None:
        now = self._clock()
        period = _TTY_REDRAW_INTERVAL if self._bar else self._interval
        if self._last_emit is None:
            # The very first update: a bar draws at once, a log waits one interval
            # (short operations then stay silent until finish()).
            if self._bar:
                self._emit(final=False)
            else:
                self._last_emit = self._started
                if now - self._started >= period:
                    self._emit(final=False)
            return
        if now - self._last_emit >= period:
            self._emit(final=False)

    def _emit(self, *, final: bool) -> None:
        self._last_emit = self._clock()
        stream = self._stream
        if stream is None:
            self._logger.info("%s", self.render())
            return
        try:
            if self._bar:
                stream.write("\r\x1b[K" + self.render_bar() + ("\n" if final else ""))
            else:
                stream.write(self.render() + "\n")
            stream.flush()
        except (OSError, ValueError) as exc:  # closed pipe: stop drawing, keep working
            self._logger.debug("progress stream unusable (%s); switching to logging", exc)
            self._stream = None
            self._bar = False

    # ------------------------------------------------------------------ context manager

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is None:
            self.finish()
        else:
            self.finish(detail=f"aborted ({type(exc).__name__})")


def _fmt(value: float) -> str:
    if float(value).is_integer():
        return str(int(value))
    return f"{value:.2f}"
