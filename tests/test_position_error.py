"""The placement's position margin: a station keeps its farthest user inside the lit disc by
the Tello's expected position error (planner.position_error, docs/models.md#position-margin)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from planner.build import build_plan
from planner.position_error import PAD_HELD_M, PAD_SEEN_MAX_H_M, PositionError
from planner.preflight import field_warnings
from planner.scenario import parse_scenario

pytestmark = pytest.mark.core

TAN30 = math.tan(math.radians(30.0))


def test_the_margin_is_two_sigmas_of_the_route_error_plus_the_hover_drift() -> None:
    err = PositionError()
    assert err.margin_m(0.0, 0.0) == pytest.approx(2 * 0.05 / math.sqrt(2))
    # 5 m of legs: the along-track error, ±6 % uniform, is sigma 0.06·5/√3 = 0.173 m.
    five = 2 * math.sqrt(0.05**2 / 2 + (0.06 * 5 / math.sqrt(3)) ** 2)
    assert err.margin_m(5.0, 0.0) == pytest.approx(five)
    # A minute's hover adds the 5 cm/min drift whole (it may point at the user).
    assert err.margin_m(5.0, 60.0) == pytest.approx(five + 0.05)
    assert PositionError(z=0.0, hover_drift_m_s=0.0).margin_m(9.0, 600.0) == 0.0


def _one_user(x_m: float, **model: float) -> dict[str, object]:
    return {
        "users": [{"id": "u", "x": x_m, "y": 0.0, "level": 1, "duration_s": 60}],
        "model": dict(model),
    }


def test_a_station_hovers_high_enough_to_keep_its_user_inside_by_the_margin() -> None:
    # One user: the clearance rule puts the hover point 0.5 m from it, so the paper's height
    # (0.866 m) leaves it exactly on the disc's edge, where any error darkens it.
    paper = build_plan(parse_scenario(_one_user(3.0, position_margin_m=0.0))).stations[0]
    assert paper.altitude_m == pytest.approx(0.5 / TAN30) and paper.margin_m == pytest.approx(0)
    sc = parse_scenario(_one_user(3.0))
    (st,) = build_plan(sc).stations
    route = max(math.dist(st.center, p) for p in sc.pads_for(2))
    want = PositionError().margin_m(route, 60.0)
    assert st.margin_wanted_m == pytest.approx(want) and 0.2 < want < 0.4
    assert st.margin_m == pytest.approx(want)
    assert st.altitude_m == pytest.approx((st.farthest_user_m + want) / TAN30)
    assert st.clearance_m >= 0.5 - 1e-9  # the people's clearance is not traded for it
    assert field_warnings(sc, build_plan(sc)) == []
    # A scene's own margin is kept as given.
    fixed = build_plan(parse_scenario(_one_user(3.0, position_margin_m=0.2))).stations[0]
    assert fixed.margin_wanted_m == 0.2 and fixed.margin_m == pytest.approx(0.2)


def test_a_band_that_tops_out_keeps_what_it_can_and_the_plan_says_so() -> None:
    # 9 m out the route's error asks more than the level-1 band (0.8-1.6 m) leaves.
    sc = parse_scenario(_one_user(9.0))
    plan = build_plan(sc)
    (st,) = plan.stations
    assert st.altitude_m == pytest.approx(1.6)
    assert st.margin_m == pytest.approx(1.6 * TAN30 - st.farthest_user_m)
    assert st.margin_wanted_m > st.margin_m + 0.05
    (w,) = field_warnings(sc, plan)
    assert f"station {st.id}" in w and f"{st.margin_m:.2f} m" in w and "short of" in w


def test_a_fleet_the_margin_would_leave_short_is_planned_without_it_and_says_so() -> None:
    # Accepted at 95 % with 18 s in hand on main's placement: the margin's higher hovers (and
    # the transit layers above them) would leave S2 dark, so it is planned as before.
    path = Path(__file__).parent / "holds" / "three-stations-45pct-fleet11.json"
    data = json.loads(path.read_text())
    data.pop("expect", None)
    plan = build_plan(parse_scenario(data))
    assert plan.fully_lit and "planned without the position margin" in plan.margin_note
    assert "fleet.size 11" in plan.margin_note and "dark" in plan.margin_note
    data["model"] = {**data.get("model", {}), "position_margin_m": 0}
    bare = build_plan(parse_scenario(data))
    assert [st.altitude_m for st in plan.stations] == [st.altitude_m for st in bare.stations]
    assert all(st.margin_wanted_m > st.margin_m for st in plan.stations)
    warnings = field_warnings(plan.scenario, plan)
    assert warnings[0] == plan.margin_note and len(warnings) == 1 + len(plan.stations)
    # On full batteries the same fleet keeps its margin.
    del data["model"]["position_margin_m"]
    data["fleet"] = {**data["fleet"], "battery_pct": 100}
    full = build_plan(parse_scenario(data))
    assert full.fully_lit and not full.margin_note
    assert all(st.margin_m >= st.margin_wanted_m - 1e-9 or st.altitude_m == pytest.approx(2.8)
               for st in full.stations)  # fmt: skip


def test_a_station_over_a_mission_pad_is_held_by_it_and_stays_low_enough_to_see_it() -> None:
    # field-station-pad: a 0.55 m group whose station has pad m8 under it. The route's margin
    # would lift it to the band's 1.6 m, above the pad camera's 1.2 m; held by the pad it
    # keeps PAD_HELD_M and stays where the camera sees the pad.
    path = Path(__file__).parent / "regress" / "field-station-pad.json"
    data = json.loads(path.read_text())
    data.pop("expect", None)
    (st,) = build_plan(parse_scenario(data)).stations
    assert st.margin_wanted_m == PAD_HELD_M and st.margin_m == pytest.approx(PAD_HELD_M)
    assert st.altitude_m <= PAD_SEEN_MAX_H_M
    data["site"] = {k: v for k, v in data["site"].items() if k != "pads"}
    (bare,) = build_plan(parse_scenario(data)).stations
    assert bare.altitude_m > PAD_SEEN_MAX_H_M and bare.margin_wanted_m > 0.3
