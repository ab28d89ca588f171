"""The lux model against hand-computed values, and its reduction to the disc cover."""

from __future__ import annotations

import json
import math
import random
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.sitl.verdict import DroneEvidence, UserNeed, judge
from planner.build import build_plan
from planner.illuminance import (
    PEAK_REACH_ANGLE_DEG,
    Lamp,
    Source,
    illuminance_grid_lx,
    illuminance_lx,
    max_altitude_m,
    redundant_stations,
    uniformity,
)
from planner.outputs import plan_json
from planner.scenario import LightModel, ScenarioError, parse_scenario
from sim.record import TraceSample

pytestmark = pytest.mark.core


def test_straight_below_is_intensity_over_height_squared() -> None:
    # 1100 cd at 2 m: E = 1100 / 4 = 275 lx.
    assert illuminance_lx(Lamp(1100.0, 30.0), [Source(0.0, 0.0, 2.0)], 0.0, 0.0) == pytest.approx(
        275.0
    )


def test_at_45_degrees_is_cos_cubed() -> None:
    # h = 2, r = 2: θ = 45°, cos³θ = 0.353553; E = 1100 · 0.353553 / 4 = 97.227 lx.
    lamp = Lamp(1100.0, 60.0)
    below = illuminance_lx(lamp, [Source(0.0, 0.0, 2.0)], 2.0, 0.0)
    assert below == pytest.approx(97.227, abs=1e-3)
    # The same point outside a 30° beam is dark.
    assert illuminance_lx(Lamp(1100.0, 30.0), [Source(0.0, 0.0, 2.0)], 2.0, 0.0) == 0.0


def test_two_overlapping_sources_add() -> None:
    # Two lamps 2 m up at x = ±1; the midpoint is at r = 1 from each: tan θ = 0.5,
    # cos θ = 2/√5, E = 1100 · (2/√5)³ / 4 = 196.774 lx each, 393.548 lx together.
    lamp = Lamp(1100.0, 30.0)
    both = [Source(-1.0, 0.0, 2.0), Source(1.0, 0.0, 2.0)]
    assert illuminance_lx(lamp, both, 0.0, 0.0) == pytest.approx(393.548, abs=1e-3)
    grid = illuminance_grid_lx(lamp, both, np.array([0.0, 5.0]), np.array([0.0]))
    assert grid[0, 0] == pytest.approx(393.548, abs=1e-3)
    assert grid[0, 1] == 0.0


def test_max_altitude_is_where_the_disc_edge_meets_the_target() -> None:
    lamp = Lamp(1100.0, 30.0)
    h = max_altitude_m(lamp, 15.0)  # sqrt(1100 · cos³30° / 15) = 6.901 m
    assert h == pytest.approx(6.901, abs=1e-3)
    edge = h * math.tan(math.radians(30.0))
    assert illuminance_lx(lamp, [Source(0.0, 0.0, h)], edge, 0.0) == pytest.approx(15.0)


@pytest.mark.parametrize("beam_deg", [10.0, 30.0, PEAK_REACH_ANGLE_DEG, 50.0, 80.0])
def test_the_disc_model_is_safe_and_reaches_as_far_as_any_height(beam_deg: float) -> None:
    """Inside the disc (h ≤ h_max, r ≤ h·tan α) every point gets its target; and no
    height lights the target farther out than the disc at h_max (brute force over h)."""
    rng = random.Random(7)
    for _ in range(200):
        lamp = Lamp(rng.uniform(50.0, 5000.0), beam_deg)
        target = rng.uniform(0.2, 50.0)
        h_max = max_altitude_m(lamp, target)
        h = rng.uniform(0.05, 1.0) * h_max
        r = rng.uniform(0.0, 1.0) * h * lamp.cover_tan
        assert illuminance_lx(lamp, [Source(0, 0, h)], r, 0) >= target * (1 - 1e-9)
        reach = h_max * lamp.cover_tan
        for hh in np.linspace(0.01, 3 * h_max, 400):
            beyond = reach * 1.001
            assert illuminance_lx(lamp, [Source(0, 0, float(hh))], beyond, 0) < target


def test_uniformity_and_redundant_station() -> None:
    assert uniformity([2.0, 1.0, 0.5]) == 4.0
    assert uniformity([1.0, 0.0]) == math.inf
    # A wide beam: the middle user gets 97.2 lx from each neighbour (45°), 194 lx in all.
    lamp = Lamp(1100.0, 70.0)
    stations = [Source(-2.0, 0.0, 2.0), Source(0.0, 0.0, 2.0), Source(2.0, 0.0, 2.0)]
    users = [(-2.0, 0.0), (0.0, 0.0), (2.0, 0.0)]
    assert redundant_stations(lamp, stations, users, [200.0, 50.0, 200.0]) == [1]
    assert redundant_stations(lamp, stations, users, [200.0, 300.0, 200.0]) == []


def _scene(**model: object) -> dict[str, object]:
    return {
        "name": "lux",
        "model": model,
        "users": [
            {"id": "a", "x": 2.0, "y": 0.0, "level": 1, "duration_s": 60},
            {"id": "b", "x": 2.6, "y": 0.0, "level": 1, "duration_s": 60},
            {"id": "c", "x": 8.0, "y": 0.0, "level": 3, "duration_s": 60},
        ],
    }


def test_lux_scene_plans_per_user_lux_meeting_every_target() -> None:
    sc = parse_scenario(_scene(levels_lx={"1": 15, "3": 0.5}))
    assert sc.model.light is LightModel.LUX
    plan = build_plan(sc)
    doc = json.loads(json.dumps(plan_json(plan)))
    assert doc["model"]["light"] == "lux"
    for u in doc["users"]:
        assert u["illuminance_lx"] >= u["target_lx"]
    for st in doc["stations"]:
        assert st["uniformity"] is not None and st["uniformity"] <= 10.0
    # Level 1 at 15 lx may not hover above sqrt(1100 · cos³30° / 15) = 6.9 m.
    assert all(st["altitude_m"] <= 6.0 + 1e-9 for st in doc["stations"])


def test_paper_scene_keeps_its_bands_and_reports_lux() -> None:
    plan = build_plan(parse_scenario(_scene()))
    assert plan.scenario.model.light is LightModel.PAPER
    doc = plan_json(plan)
    assert all(u["illuminance_lx"] > 0 for u in doc["users"])
    assert all(0.8 <= st["altitude_m"] <= 4.0 for st in doc["stations"])


@pytest.mark.parametrize(
    ("model", "user_lux", "needle"),
    [
        ({"lamp_cd": 0}, None, "model.lamp_cd"),
        ({"lamp_cd": -5}, None, "model.lamp_cd"),
        ({"lamp_beam_deg": 0}, None, "model.lamp_beam_deg"),
        ({"lamp_beam_deg": 89}, None, "model.lamp_beam_deg"),
        ({"light": "candles"}, None, "model.light"),
        ({}, 5000, "at least 4,927 cd"),
    ],
)
def test_bad_lux_input_is_one_line_naming_it(
    model: dict[str, object], user_lux: float | None, needle: str
) -> None:
    scene = _scene(**model)
    if user_lux is not None:
        scene["users"][0]["lux"] = user_lux  # type: ignore[index]
    with pytest.raises(ScenarioError) as err:
        parse_scenario(scene)
    text = str(err.value)
    assert "\n" not in text and needle in text


def _hover(name: str, x_m: float, lamp_on: bool = True, t_end_s: float = 30.0) -> DroneEvidence:
    samples = [
        TraceSample(k / 10.0, x_m, 0.0, 2.0, 0.0, 80.0, True, lamp_on)
        for k in range(int(t_end_s * 10) + 1)
    ]
    return DroneEvidence(name, samples)


def test_verdict_sums_light_from_the_sitl_traces() -> None:
    """Two drones 2 m up at x = ±1 give the midpoint 393.5 lx together, 196.8 lx each: a
    300 lx need is met only while both lamps are on."""
    lamp = Lamp(1100.0, 30.0)
    need = UserNeed("mid", 0.0, 0.0, 0.8, 6.0, 20.0, target_lx=300.0)
    both = judge(
        [need], [_hover("a", -1.0), _hover("b", 1.0)], tan_alpha=0.577, reserve_pct=20, lamp=lamp
    )
    assert both.users[0].lit
    assert both.users[0].lux_min is not None and both.users[0].lux_min > 300.0
    one = judge(
        [need],
        [_hover("a", -1.0), _hover("b", 1.0, lamp_on=False)],
        tan_alpha=0.577,
        reserve_pct=20,
        lamp=lamp,
    )
    assert not one.users[0].lit and one.users[0].first_lit_s is None


def test_dashboard_shows_users_at_their_lux_target(tmp_path: Path) -> None:
    """The live frame of a lux run (lockstep SITL) says how many users are at target."""
    from gcs.run.pipeline import RunOptions, fly_scenario
    from gcs.views.run_view import run_frame

    scene = json.loads((Path(__file__).parent / "regress" / "lux-escape-route.json").read_text())
    scene.pop("expect")
    seen: list[str] = []

    def on_tick(orch: Any) -> None:
        light = run_frame(orch, "t").totals.get("light")
        if light:
            seen.append(light)

    report = fly_scenario(scene, RunOptions(runs_dir=str(tmp_path), figures=False, on_tick=on_tick))
    assert report.verdict is not None and report.verdict.passed
    assert any(s.startswith("5/5 users at target") for s in seen), sorted(set(seen))


def test_run_summary_reports_delivered_lux_per_user(tmp_path: Path) -> None:
    scene = json.loads((Path(__file__).parent / "regress" / "lux-escape-route.json").read_text())
    scene.pop("expect")
    path = tmp_path / "lux.json"
    path.write_text(json.dumps(scene))
    done = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "run", str(path), "--sim", "3", "--no-dash",
         "-o", str(tmp_path / "runs")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "light in lux: least margin user" in done.stdout
    summary = json.loads(next((tmp_path / "runs").glob("*/summary.json")).read_text())
    lux = summary["lux"]
    assert set(lux) == {u["id"] for u in scene["users"]}
    assert all(v["min_lx"] >= v["target_lx"] for v in lux.values())
