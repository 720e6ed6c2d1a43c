"""Issue #24, the smaller points: values print rounded, ``telemetry --once`` does not say
"(Ctrl-C to quit)", every ``sim --help`` option has help text."""

from __future__ import annotations

import argparse
import math

from nectar_async.sim.cli import build_parser
from nectar_async.tools import telemetry_view
from nectar_async.transport.base import LinkStats, TransportTelemetry
from nectar_async.types import Attitude, GeoPoint, LocalPose, LocalTarget, Vec3


def test_values_print_rounded_and_compare_exactly() -> None:
    v = Vec3(0.1 + 0.2, 1 / 3, -2.0000000001)
    assert repr(v) == "Vec3(x=0.3, y=0.333, z=-2.0)"
    assert v.x == 0.1 + 0.2 and v != Vec3(0.3, 0.333, -2.0)  # only the text is rounded
    assert repr(Vec3(-1e-9, 0.0, 1e6 + 0.12345)) == "Vec3(x=0.0, y=0.0, z=1000000.123)"
    pose = LocalPose(v, math.pi / 2, timestamp=1234.56789)
    assert repr(pose).startswith("LocalPose(position=Vec3(x=0.3, y=0.333, z=-2.0), yaw=1.571,")
    assert "timestamp=1234.568" in repr(pose)
    # degrees keep 7 decimals (1 cm), metres 3
    g = GeoPoint(-35.363262012345, 149.165237312345, 603.4512345)
    assert "latitude=-35.363262, longitude=149.1652373, altitude=603.451" in repr(g)
    assert "nan" in repr(Vec3(math.nan, 0.0, 0.0)) and repr(Attitude(roll=0.123456))
    assert repr(LocalTarget(1.23456, 2.0, 3.0)).startswith("LocalTarget(x=1.235, y=2.0, z=3.0")


class _Fake:
    url = "udpin://0.0.0.0:14540"
    telemetry = TransportTelemetry()

    def link_stats(self) -> LinkStats:
        return LinkStats()


def test_telemetry_once_does_not_say_ctrl_c_but_the_live_view_does() -> None:
    once = telemetry_view._render_all([_Fake()], live=False)  # type: ignore[list-item]
    live = telemetry_view._render_all([_Fake()])  # type: ignore[list-item]
    assert "Ctrl-C" not in "\n".join(once)
    assert "(Ctrl-C to quit)" in live[0]


def test_every_sim_option_has_help_text() -> None:
    parser = build_parser()
    missing = [
        a.option_strings[0]
        for a in parser._actions
        if a.option_strings
        and not isinstance(a, argparse._HelpAction)
        and a.help != argparse.SUPPRESS
        and not (a.help or "").strip()
    ]
    assert missing == []
    text = parser.format_help()
    for option in ("--seed", "--boot-time", "--jitter"):
        assert option in text
