"""Preflight warnings from the scene (site.floor_lux, station heights) and the site block."""

from __future__ import annotations

import json
import math
import statistics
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


def test_a_dark_floor_is_warned_before_takeoff_and_its_drift_shown_per_drone(
    tmp_path: Path,
) -> None:
    """Issue 12's must-show: a 50 lx floor (under the VPS's 300 lx) is said before anything
    flies, and the estimate-vs-truth figure's data (figures/estimate_vs_truth.png, from the
    SITL's truth) shows each drone's attitude-mode drift rather than the station's belief."""
    from gcs.run.run_outputs import read_sitl_tracks
    from gcs.sitl.embedded import field_realism
    from gcs.views.estimate_figure import drift_series

    seen: list[str] = []
    scene = {"name": "dark", "users": USERS, "site": {"floor_lux": 50}}
    opts = RunOptions(runs_dir=str(tmp_path), figures=False, field=field_realism(),
                      on_warning=seen.append)  # fmt: skip
    report = fly_scenario(scene, opts)
    assert "50 lx" in seen[0] and "No valid imu" in seen[0]
    kinds = [json.loads(x)["event"] for x in report.run_dir.events_path.read_text().splitlines()]
    assert kinds.index("preflight_warning") < kinds.index("launch")
    truth = read_sitl_tracks(report.run_dir.path, (0.0, 0.0))
    assert truth is not None
    series = drift_series(report.result.samples, truth)
    flown = {n for n, tr in truth.items() if any(s.flying for s in tr)}
    assert {s.name for s in series} == {n.replace("vehicle", "drone") for n in flown}
    # A drone whose first move is refused ("No valid imu") lands at once, so its attitude
    # drift (10 cm/s) lasts only that long: the figure shows the few cm it came to.
    for s in series:
        track = truth[s.name.replace("drone", "vehicle")]
        drift = max(math.hypot(p.x_m - track[0].x_m, p.y_m - track[0].y_m) for p in track)
        assert s.worst_m == pytest.approx(drift, abs=0.05) and s.worst_m < 0.3
    assert report.verdict is not None and not report.verdict.passed  # nobody was lit
    # With the floor lit the same flight's estimate stays with the truth (the margin's model:
    # a few cm of move error and drift over a sortie of a few metres).
    lit_opts = RunOptions(runs_dir=str(tmp_path / "lit"), figures=False, field=field_realism())
    lit = fly_scenario({**scene, "site": {}}, lit_opts)
    lit_truth = read_sitl_tracks(lit.run_dir.path, (0.0, 0.0))
    assert lit_truth is not None and lit.verdict is not None and lit.verdict.passed
    # While lit (hovering on station, the moves in and out aside: the station samples its
    # position at 1 Hz, so a moving drone's sample lags the truth by up to a metre).
    for s in drift_series(lit.result.samples, lit_truth):
        on = [e for t, e in zip(s.times_s, s.error_m, strict=True)
              if any(a <= t <= b for a, b in s.lamp_spans_s)]  # fmt: skip
        assert on and statistics.median(on) < 0.1, (s.name, on)
