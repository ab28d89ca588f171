"""Issue #19: a station's hover point keeps 0.5 m from every user where the cover allows (a
drone that lands where it hovers must not land on anyone), and says where it cannot."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from planner.build import build_plan
from planner.clearance import MIN_CLEARANCE_M, clear_center
from planner.scenario import load_scenario, parse_scenario

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "planner" / "examples"


def nearest_user_m(plan, center) -> float:  # noqa: ANN001
    return min(math.dist(center, (u.x_m, u.y_m)) for u in plan.scenario.users)


def test_a_single_user_station_no_longer_hovers_over_its_user() -> None:
    plan = build_plan(parse_scenario(
        {"users": [{"id": "u", "x": 3.0, "y": 4.0, "level": 1, "duration_s": 60}]}))  # fmt: skip
    (st,) = plan.stations
    assert nearest_user_m(plan, st.center) >= MIN_CLEARANCE_M - 1e-9
    assert math.isclose(st.clearance_m, nearest_user_m(plan, st.center))
    assert st.farthest_user_m <= st.radius_m + 1e-9  # still lit
    lo, hi = st.height_range_m
    assert lo - 1e-9 <= st.altitude_m <= hi + 1e-9


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.json")), ids=lambda p: p.name)
def test_every_station_is_clear_or_no_clear_point_lights_it(path: Path) -> None:
    plan = build_plan(load_scenario(path))
    tan_a = plan.scenario.model.tan_alpha
    for st in plan.stations:
        members = [(u.x_m, u.y_m) for u in plan.scenario.users if u.id in st.users]
        assert max(math.dist(st.center, m) for m in members) <= st.radius_m + 1e-6
        assert math.isclose(st.clearance_m, nearest_user_m(plan, st.center), abs_tol=1e-9)
        if st.clearance_m < MIN_CLEARANCE_M:
            # Then no point of a fine grid around it keeps 0.5 m and lights the members.
            reach = st.height_range_m[1] * tan_a
            for r in [k * 0.02 for k in range(1, 60)]:
                for a in range(0, 360, 5):
                    p = (st.center[0] + r * math.cos(math.radians(a)),
                         st.center[1] + r * math.sin(math.radians(a)))  # fmt: skip
                    if max(math.dist(p, m) for m in members) <= reach * (1 - 1e-6):
                        assert nearest_user_m(plan, p) < MIN_CLEARANCE_M + 0.03, (st.id, p)


def test_clear_center_reports_when_the_cover_leaves_no_clear_point() -> None:
    # Two users 1.0 m apart whose disc is exactly 0.5 m: only the midpoint lights both.
    center, clear = clear_center((0.0, 0.0), [(-0.5, 0.0), (0.5, 0.0)],
                                 [(-0.5, 0.0), (0.5, 0.0)], 0.5)  # fmt: skip
    assert center == (0.0, 0.0) and math.isclose(clear, 0.5)
    center, clear = clear_center((0.0, 0.0), [(-0.3, 0.0), (0.3, 0.0)],
                                 [(-0.3, 0.0), (0.3, 0.0)], 0.3)  # fmt: skip
    assert clear < MIN_CLEARANCE_M  # reported, not hidden


def test_skylamp_plan_names_a_station_it_could_not_keep_clear(tmp_path: Path) -> None:
    scene = tmp_path / "tight.json"
    # Level-1 users 0.6 m apart under a 0.6 m ceiling: the lit radius is 0.34 m, so every
    # point that lights both is closer than 0.5 m to one of them.
    scene.write_text(json.dumps({
        "name": "tight",
        "model": {"levels": {"1": [0.5, 0.6]}},
        "users": [{"id": "a", "x": 0.0, "y": 0.0, "level": 1, "duration_s": 60},
                  {"id": "b", "x": 0.6, "y": 0.0, "level": 1, "duration_s": 60}],
    }))  # fmt: skip
    result = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "plan", str(scene), "-o", str(tmp_path / "o"),
         "--no-figures"], capture_output=True, text=True, timeout=120,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    plan = json.loads((tmp_path / "o" / "plan.json").read_text())
    (st,) = plan["stations"]
    assert st["clearance_m"] < MIN_CLEARANCE_M
    assert f"{st['id']} hovers" in result.stdout and "from the nearest user" in result.stdout
