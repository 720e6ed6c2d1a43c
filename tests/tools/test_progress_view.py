"""The demo's progress view: a bar per climb, move and landing; the arming wait draws none."""

from __future__ import annotations

import io

from nectar_async.demo import ProgressView


def test_climb_move_and_landing_get_bars_and_arming_does_not() -> None:
    out = io.StringIO()
    view = ProgressView(out)
    view.on_event("progress", {"task": "arming", "waited": 3.0, "reason": "PreArm: ..."})
    assert out.getvalue() == ""
    view.on_event("progress", {"task": "climb", "climb": 0.5, "goal": 1.5})
    view.on_event("phase", {"name": "settled"})
    view.on_event("progress", {"task": "navigate", "distance": 2.0})
    view.on_event("phase", {"name": "target"})
    view.on_event("progress", {"task": "land", "altitude": 1.5, "start": 1.5})
    view.on_event("progress", {"task": "land", "altitude": 0.4, "start": 1.5})
    view.end()
    text = out.getvalue()
    assert "takeoff climb" in text and "distance to go" in text
    assert "landing, height to go" in text and "0.40 m to go" in text
