"""The one command-retry machine, sans-I/O (time goes in as ``now``); its rules and who drives
it: docs/transports.md, "The MAVLink protocol rules" (Commands)."""

from __future__ import annotations

import math

from nectar_async.errors import CommandTimeoutError

__all__ = ["CommandRetry"]


class CommandRetry:
    """The sends of one command awaiting its final answer."""

    __slots__ = ("attempts", "attempts_max", "deadline", "in_progress", "in_progress_timeout",
                 "timeout")  # fmt: skip

    def __init__(
        self, timeout: float, attempts_max: int, in_progress_timeout: float = math.inf
    ) -> None:
        self.timeout = timeout
        self.attempts_max = attempts_max
        self.in_progress_timeout = in_progress_timeout
        self.attempts = 0
        """Sends so far that count against ``attempts_max``."""
        self.in_progress = False
        self.deadline = math.inf
        """When :meth:`on_timeout` is due (inf: nothing pending)."""

    def send(self, now: float, *, counted: bool = True) -> int:
        """A send goes out at ``now``: its confirmation number. ``counted=False``: a send
        that does not use up an attempt (the MAVLink core's while the link is silent)."""
        confirmation = min(self.attempts, 255)
        if counted:
            self.attempts += 1
        self.deadline = now + self.timeout
        return confirmation

    def progress(self, now: float) -> None:
        """An IN_PROGRESS answer: no more re-sends, wait ``in_progress_timeout`` more."""
        self.in_progress = True
        self.deadline = now + self.in_progress_timeout

    @property
    def may_resend(self) -> bool:
        """At the deadline: True when a re-send is due, False when the command timed out."""
        return not self.in_progress and self.attempts < self.attempts_max

    @property
    def waited(self) -> float:
        """How long the command was waited for, for its timeout error."""
        return self.in_progress_timeout if self.in_progress else self.timeout * self.attempts

    def timed_out(self, command: str | int) -> CommandTimeoutError:
        return CommandTimeoutError(command, self.waited, self.attempts)

    def finish(self) -> None:
        self.deadline = math.inf
