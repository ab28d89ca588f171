"""Preflight warnings from the scene (site.floor_lux, station heights) and the site block."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs.run.pipeline import RunOptions, fly_scenario
from planner.build import build_plan
from planner.preflight import field_warnings, pad_warnings
from planner.scenario import ScenarioError, Site, parse_scenario

pytestmark = pytest.mark.core

USERS = [{"id": "u1", "x": 2.0, "y": 2.0, "level": 1, "duration_s": 30}]


def test_site_block_is_parsed_and_checked() -> None:
    s = parse_scenario({"users": USERS, "site": {"floor_lux": 5, "pads": [
        {"mid": 1, "x": 0, "y": 0}, {"mid": 3, "x": 2.0, "y": 2.0}]}})  # fmt: skip
    assert s.site == Site(5.0, ((1, 0.0, 0.0), (3, 2.0, 2.0)))
    assert parse_scenario({"users": USERS}).site == Site()
    for bad, word in (({"floor_lux": -1}, "site.floor_lux"), ({"pads": [{"mid": 9, "x": 0,
                      "y": 0}]}, "mid"), ({"lux": 3}, "lux")):  # fmt: skip
        with pytest.raises(ScenarioError, match=word):
            parse_scenario({"users": USERS, "site": bad})


def test_dark_floor_and_high_stations_are_warned_about() -> None:
    lit = parse_scenario({"users": USERS})
    assert field_warnings(lit, build_plan(lit)) == []
    dark = parse_scenario({"users": USERS, "site": {"floor_lux": 5}})
    (w,) = field_warnings(dark, build_plan(dark))
    assert "5 lx" in w and "300 lx" in w and "No valid imu" in w
    high = parse_scenario({"users": USERS, "model": {"levels": {"1": [6.5, 7.5]}}})
    (w,) = field_warnings(high, build_plan(high))
    assert "above 6 m" in w and "automatic landing" in w


def test_launch_pads_without_a_mission_pad_are_warned_about() -> None:
    """A drone whose launch pad has no mission pad lands by dead reckoning
    (docs/sitl.md#field-realism): said before takeoff, for those pads only."""
    bare = parse_scenario({"users": USERS})
    (w,) = pad_warnings(bare, build_plan(bare))
    assert "launch pad 1 of 1 has no mission pad" in w and "within 0.3 m" in w
    marked = parse_scenario({"users": USERS, "site": {"pads": [{"mid": 1, "x": 0.1, "y": 0}]}})
    assert pad_warnings(marked, build_plan(marked)) == []


def test_a_dark_scene_is_warned_about_before_takeoff(tmp_path: Path) -> None:
    seen: list[str] = []
    scene = {"name": "dark", "users": USERS, "site": {"floor_lux": 20}}
    report = fly_scenario(
        scene, RunOptions(runs_dir=str(tmp_path), figures=False, on_warning=seen.append)
    )
    assert seen == report.warnings and len(seen) == 2
    assert "20 lx" in seen[0] and "no mission pad" in seen[1]
    events = [json.loads(line) for line in report.run_dir.events_path.read_text().splitlines()]
    kinds = [e.get("event", e.get("kind")) for e in events]
    first_warning = kinds.index("preflight_warning")
    assert all("takeoff" not in str(k) for k in kinds[:first_warning])
