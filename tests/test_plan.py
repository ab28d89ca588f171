"""build_plan: every plan invariant on every bundled scene, plus the fleet and solver cases."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from planner.build import build_plan
from planner.clearance import MIN_CLEARANCE_M
from planner.outputs import plan_json
from planner.plan import Plan, PlanError
from planner.relief import ReliefError
from planner.scenario import Fleet, Scenario, load_scenario, parse_scenario
from planner.timeline import flight_profile

pytestmark = pytest.mark.core

EXAMPLES = Path(__file__).resolve().parent.parent / "planner" / "examples"
TOL = 1e-6


def check_invariants(plan: Plan) -> None:
    """What must hold for any plan (docs/models.md, issue #2)."""
    sc = plan.scenario
    m = sc.model
    tan_a = math.tan(math.radians(m.half_angle_deg))
    ids = [u for st in plan.stations for u in st.users]
    assert sorted(ids) == sorted(u.id for u in sc.users), "every user in exactly one station"
    for st in plan.stations:
        members = [sc.user(uid) for uid in st.users]
        lo = max(m.levels_m[u.level][0] for u in members)
        hi = min(m.levels_m[u.level][1] for u in members)
        assert lo - TOL <= st.altitude_m <= hi + TOL
        far = 0.0
        for u in members:
            u_lo, u_hi = m.levels_m[u.level]
            assert u_lo - TOL <= st.altitude_m <= u_hi + TOL, (st.id, u.id, st.altitude_m)
            d = math.hypot(u.x_m - st.center[0], u.y_m - st.center[1])
            assert d <= st.altitude_m * tan_a + TOL, (st.id, u.id, d)
            far = max(far, d)
        assert st.radius_m == pytest.approx(st.altitude_m * tan_a)
        assert st.farthest_user_m == pytest.approx(far, abs=1e-9)
        # As low (bright) as the farthest user allows with the position error's margin
        # (planner.position_error), as far as the band allows.
        keep = 0.0 if plan.margin_note else st.margin_wanted_m
        assert st.altitude_m == pytest.approx(min(hi, max(lo, (far + keep) / tan_a)), abs=1e-6)
        assert st.margin_m == pytest.approx(st.altitude_m * tan_a - far)
        assert st.level == min(u.level for u in members)
        duration = max(u.duration_s for u in members)
        lit = 0.0
        prev_off = None
        for k, so in enumerate(st.sorties):
            assert so.takeoff_s <= so.on_station_s <= so.off_station_s <= so.land_s
            # Every sortie is scheduled to land at the floor (plus the leave margin), priced
            # as flown on the lowest layer; as placed it lands under it by no more than the
            # climb to a higher layer deconfliction put it on (docs/energy.md#sortie-legs).
            fl = plan.flight(st.id, k)
            low = dataclasses.replace(fl.geometry, layer_m=plan.layers_m[0])
            dearer_j = max(0.0, (
                flight_profile(fl.geometry, m.speed_mps, m.energy).energy_j(fl.light_s, fl.hold_s)
                - flight_profile(low, m.speed_mps, m.energy).energy_j(fl.light_s, fl.hold_s)
            ))  # fmt: skip
            dearer_pct = 100.0 * dearer_j * plan.drain.factor / m.energy.battery_j
            assert so.battery_end_pct + dearer_pct >= m.min_landing_pct - 1e-6, (st.id, so)
            assert m.min_landing_pct == m.reserve_pct + 10.0
            # Percent drains at the plan's quantile drain factor (planner.confidence).
            assert so.battery_start_pct - so.battery_end_pct == pytest.approx(
                100.0 * so.energy_j * plan.drain.factor / m.energy.battery_j
            )
            start = so.on_station_s if prev_off is None else max(so.on_station_s, prev_off)
            lit += so.off_station_s - start
            if prev_off is not None and not st.dark:
                # The relief is beside the station (lit, at its hold point) before the drone it
                # relieves leaves: handover_s before unless deconfliction had to move its
                # takeoff later (planner.paths); never after.
                assert so.on_station_s <= prev_off + TOL
            prev_off = so.off_station_s
        assert lit == pytest.approx(duration), "every station lit for its longest user"
        if not st.dark:
            assert st.light_until_s - st.light_from_s == pytest.approx(duration)
            assert st.sorties[0].on_station_s == pytest.approx(st.light_from_s)
    # A drone flies one sortie at a time and waits for its recharge in between.
    for uav in plan.uavs:
        mine = plan.sorties_of(uav)
        for (_, a), (_, b) in zip(mine, mine[1:], strict=False):
            assert b.takeoff_s >= a.land_s + sc.fleet.recharge_s - TOL
    if sc.fleet.size is not None:
        assert plan.uavs_required <= sc.fleet.size
    assert plan.uavs == tuple(range(1, plan.uavs_required + 1))
    assert plan.stations_lower_bound <= len(plan.stations)


EXPECTED_STATIONS = {
    "dense.json": 1,
    "sparse-wide-same-level.json": 2,
    "sparse-two-groups.json": 2,
    "relief-demo.json": 2,
    "small-users.csv": 1,
}


@pytest.mark.parametrize("name", sorted(EXPECTED_STATIONS))
def test_bundled_scene_station_count_and_invariants(name: str) -> None:
    plan = build_plan(load_scenario(EXAMPLES / name))
    assert len(plan.stations) == EXPECTED_STATIONS[name]
    assert plan.stations_optimal and plan.stations_lower_bound == EXPECTED_STATIONS[name]
    assert plan.fully_lit
    check_invariants(plan)


def test_two_groups_have_their_levels_and_heights() -> None:
    plan = build_plan(load_scenario(EXAMPLES / "sparse-two-groups.json"))
    by_level = {st.level: st for st in plan.stations}
    assert set(by_level) == {1, 3}
    assert 0.8 <= by_level[1].altitude_m <= 1.6
    assert 2.8 <= by_level[3].altitude_m <= 4.0


def test_relief_demo_needs_a_relief_and_three_drones() -> None:
    plan = build_plan(load_scenario(EXAMPLES / "relief-demo.json"))
    assert max(len(st.sorties) for st in plan.stations) >= 2
    assert plan.uavs_required == 3
    # Every sortie is some drone's first (the SITL swaps no batteries): no drone reused.
    assert all(len(plan.sorties_of(u)) == 1 for u in plan.uavs)
    assert plan.end_s < 600.0  # a short SITL run


def test_sa_solver_flies_the_sa_centre_and_reports_its_gap() -> None:
    sc = load_scenario(EXAMPLES / "sparse-wide-same-level.json")
    exact = build_plan(sc, solver="exact")
    sa = build_plan(sc, solver="sa", seed=3)
    check_invariants(sa)
    assert sa.solver.name == "sa" and exact.solver.name == "exact"
    assert exact.solver.sa_gap_pct is not None and 0.0 <= exact.solver.sa_gap_pct < 1.0
    for e, s in zip(exact.stations, sa.stations, strict=True):
        if s.id in sa.solver.fallback:
            continue
        if s.center != s.sa.center:  # moved off the users (planner.clearance), and only then
            users = {u.id: (u.x_m, u.y_m) for u in sc.users}
            near = min(math.dist(s.sa.center, xy) for xy in users.values())
            assert near < MIN_CLEARANCE_M <= s.clearance_m + 1e-9
        assert s.farthest_user_m >= e.farthest_user_m - 1e-9  # exact is optimal
    # Same seed, same plan.
    assert plan_json(build_plan(sc, solver="sa", seed=3))["stations"] == plan_json(sa)["stations"]


def test_unknown_solver_is_a_user_error() -> None:
    sc = load_scenario(EXAMPLES / "dense.json")
    with pytest.raises(PlanError, match="solver: 'ga'"):
        build_plan(sc, solver="ga")


def _scenario(fleet: Fleet) -> Scenario:
    sc = load_scenario(EXAMPLES / "relief-demo.json")
    return Scenario(sc.name, sc.users, sc.base, sc.origin, fleet, sc.model)


def test_fleet_too_small_reports_dark_time_and_drops_no_user() -> None:
    plan = build_plan(_scenario(Fleet(size=2, recharge_s=60.0, battery_pct=50.0)))
    assert plan.uavs_required == 2
    assert not plan.fully_lit and plan.dark_s > 0.0
    check_invariants(plan)
    data = plan_json(plan)
    assert data["fleet"]["sufficient"] is False
    assert data["fleet"]["dark_s"] == pytest.approx(plan.dark_s, abs=0.01)
    dark = [s for s in data["stations"] if s["dark_s"] > 0]
    assert dark and all(s["dark"] for s in dark)


def test_unlimited_fleet_reuses_recharged_drones() -> None:
    base = load_scenario(EXAMPLES / "relief-demo.json")
    raw = {
        "name": "long",
        "fleet": {"recharge_s": 30},
        "users": [{"id": "a", "x": 1.0, "y": 1.0, "level": 1, "duration_s": 3000}],
    }
    plan = build_plan(parse_scenario(raw))
    check_invariants(plan)
    assert len(plan.stations[0].sorties) >= 4
    assert plan.uavs_required == 2  # a recharged drone takes every other turn
    assert base.users


def test_scene_no_fleet_can_serve_is_an_error() -> None:
    raw = {"users": [{"id": "far", "x": 400.0, "y": 300.0, "level": 1, "duration_s": 60}]}
    with pytest.raises(ReliefError, match=r"station S1: 499\.5 m from base"):
        build_plan(parse_scenario(raw, source="far.json"))


def test_cli_unservable_scene_is_one_line_exit_2(tmp_path: Path) -> None:
    scene = tmp_path / "far.json"
    scene.write_text(
        json.dumps({"users": [{"id": "f", "x": 600.0, "y": 0.0, "level": 2, "duration_s": 60}]})
    )
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "plan",
            str(scene),
            "-o",
            str(tmp_path / "o"),
            "--no-figures",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert "no fleet can serve it" in result.stderr


def test_plan_json_has_the_design_fields_in_a_stable_order() -> None:
    plan = build_plan(load_scenario(EXAMPLES / "sparse-two-groups.json"))
    data = plan_json(plan)
    keys = list(data)
    for k in (
        "scenario",
        "model",
        "stations",
        "uavs_required",
        "stations_lower_bound",
        "stations_optimal",
        "solver",
    ):
        assert k in keys
    assert keys[0] == "scenario" and data["scenario"] == "sparse-two-groups"
    assert data["model"]["levels"] == {"1": [0.8, 1.6], "2": [1.6, 2.8], "3": [2.8, 4.0]}
    assert data["model"]["battery_j"] == 15048.0 and data["model"]["reserve_pct"] == 10.0
    st = data["stations"][0]
    assert list(st)[:12] == [
        "id",
        "center",
        "altitude_m",
        "radius_m",
        "level",
        "users",
        "farthest_user_m",
        "clearance_m",
        "height_range_m",
        "distance_m",
        "geo",
        "light_from_s",
    ]
    assert list(st["sorties"][0]) == [
        "uav",
        "takeoff_s",
        "on_station_s",
        "off_station_s",
        "land_s",
        "energy_j",
        "battery_start_pct",
        "battery_end_pct",
        "pad",
        "layer_m",
        "at_hold_s",
        "move_in_s",
        "takeoff_shift_s",
        "relieves_uav",
        "swap_dark_s",
    ]
    assert set(data["solver"]) >= {"name", "sa_gap_pct", "time_ms"}
    json.dumps(data, allow_nan=False)
    # Deterministic apart from the measured time.
    again = plan_json(build_plan(load_scenario(EXAMPLES / "sparse-two-groups.json")))
    data["solver"].pop("time_ms")
    again["solver"].pop("time_ms")
    data["separation"].pop("time_ms")
    again["separation"].pop("time_ms")
    assert again == data


def test_random_scenes_keep_every_invariant() -> None:
    import random

    rng = random.Random(7)
    for trial in range(6):
        users = [
            {
                "id": f"u{i}",
                "x": rng.uniform(-12, 12),
                "y": rng.uniform(-12, 12),
                "level": rng.choice((1, 2, 3)),
                "duration_s": rng.choice((30, 120, 400, 900)),
            }
            for i in range(rng.randint(1, 25))
        ]
        raw = {"name": f"r{trial}", "users": users, "fleet": {"recharge_s": 45}}
        if trial % 2:
            raw["fleet"] = {"size": 3, "recharge_s": 45}
        plan = build_plan(parse_scenario(copy.deepcopy(raw)), seed=trial)
        check_invariants(plan)


def test_sa_scores_the_largest_stations_with_exact_and_all_with_sa() -> None:
    import random

    from planner.build import SA_SCORED_STATIONS

    rng = random.Random(3)
    users = [
        {
            "id": f"u{i}",
            "x": rng.uniform(-15, 15),
            "y": rng.uniform(-15, 15),
            "level": 1,
            "duration_s": 60,
        }
        for i in range(60)
    ]
    sc = parse_scenario({"name": "many", "users": users})
    exact = build_plan(sc)
    multi = [s for s in exact.stations if len(s.users) >= 2]
    assert len(multi) > SA_SCORED_STATIONS
    ran = [s for s in exact.stations if s.sa.ran]
    assert len(ran) == SA_SCORED_STATIONS
    assert min(len(s.users) for s in ran) >= max(len(s.users) for s in multi if not s.sa.ran)
    assert plan_json(exact)["solver"]["sa_stations"] == [s.id for s in ran]
    sa = build_plan(sc, solver="sa")
    assert {s.id for s in sa.stations if s.sa.ran} == {
        s.id for s in sa.stations if len(s.users) >= 2
    }
    check_invariants(sa)
