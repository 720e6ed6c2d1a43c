"""Issue #24 (7): yaw has three meanings, and the docs say which is which.

One page (docs/yaw.md, in the site's navigation) draws each meaning and the order of turn
and translation; its flight snippet (run by test_snippets) checks the order on the
simulator. The README's comment no longer says the 1 m comes after the turn in the new
direction, and the docstrings say relative / absolute and the unit.
"""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import yaml

from nectar_async.vehicle import VehicleDrone

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "yaw.md"


def _nav_pages(node: object) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, list):
        return [p for item in node for p in _nav_pages(item)]
    if isinstance(node, dict):
        return [p for value in node.values() for p in _nav_pages(value)]
    return []


def test_one_page_draws_the_three_meanings() -> None:
    text = PAGE.read_text(encoding="utf-8")
    nav = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))["nav"]
    assert "yaw.md" in _nav_pages(nav)
    images = re.findall(r"!\[[^\]]+\]\(([^)]+)\)", text)
    assert images and all((PAGE.parent / src).is_file() for src in images)
    svg = (PAGE.parent / images[0]).read_text(encoding="utf-8")
    for call in ("move_to(x=1.0, yaw=90)", "move_to_gps(lat, lon, alt, yaw=90)",
                 "move_velocity(yaw_rate=0.5)"):  # fmt: skip
        assert call in svg
    for meaning in ("relative", "absolute", "radians per second", "before"):
        assert meaning in text
    # the order is checked in flight by the page's own snippet
    assert "assert abs(along - 1.0) < 0.3" in text


def test_the_readme_comment_says_where_the_metre_goes() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "turn 90° first, then 1 m" not in readme
    assert "along the old heading" in readme


def test_the_docstrings_say_relative_or_absolute_and_the_unit() -> None:
    move_to = inspect.getdoc(VehicleDrone.move_to) or ""
    gps = inspect.getdoc(VehicleDrone.move_to_gps) or ""
    velocity = inspect.getdoc(VehicleDrone.move_velocity) or ""
    assert "relative" in move_to and "degrees" in move_to and "before" in move_to
    assert "absolute" in gps and "degrees" in gps and "North" in gps
    assert "rad/s" in velocity and "counter-clockwise" in velocity
