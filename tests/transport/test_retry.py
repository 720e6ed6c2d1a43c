"""The transport-neutral command-retry machine (transport/retry.py), sans-I/O."""

from __future__ import annotations

import math

from nectar_async.errors import CommandTimeoutError
from nectar_async.transport.retry import CommandRetry


def test_sends_count_confirmations_and_time_out() -> None:
    r = CommandRetry(0.5, 3)
    assert r.deadline == math.inf and r.may_resend
    assert [r.send(t) for t in (0.0, 0.5, 1.0)] == [0, 1, 2]  # confirmation per send
    assert r.deadline == 1.5 and r.attempts == 3 and not r.may_resend
    err = r.timed_out("NAV_TAKEOFF")
    assert isinstance(err, CommandTimeoutError)
    assert (err.command, err.timeout, err.attempts) == ("NAV_TAKEOFF", 1.5, 3)


def test_an_uncounted_send_keeps_the_attempts() -> None:
    r = CommandRetry(0.5, 2)
    r.send(0.0)
    assert r.send(0.5, counted=False) == 1 and r.attempts == 1 and r.deadline == 1.0
    assert r.may_resend


def test_in_progress_stops_resends_and_extends_the_wait() -> None:
    r = CommandRetry(0.5, 5, in_progress_timeout=2.0)
    r.send(0.0)
    r.progress(0.3)
    assert r.in_progress and r.deadline == 2.3 and not r.may_resend
    assert r.waited == 2.0
    r.finish()
    assert r.deadline == math.inf
