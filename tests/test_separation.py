"""Drones have bodies: pads, the separation rule, hold points, deconfliction (pure parts)."""

from __future__ import annotations

import math

import pytest

from planner.deconflict import (
    ConflictKind,
    SeparationRule,
    SortieGeometry,
    SortieRequest,
    choose_hold,
    conflict_kind,
    deconflict,
    first_conflict,
    layer_heights,
    separation_report,
    sortie_track,
    swap_dark_s,
)
from planner.scenario import ScenarioError, parse_scenario

pytestmark = pytest.mark.core

RULE = SeparationRule()
USERS = [{"id": "a", "x": 2.0, "y": 3.0, "level": 1, "duration_s": 60}]


def test_default_pads_are_a_grid_1_25_m_apart_starting_at_the_base() -> None:
    sc = parse_scenario({"base": {"x": 1.0, "y": 2.0}, "users": USERS})
    pads = sc.pads_for(7)
    assert pads[0] == (1.0, 2.0)
    assert all(math.dist(p, q) >= 1.25 - 1e-9 for i, p in enumerate(pads) for q in pads[i + 1 :])
    assert sc.pads_for(3) == pads[:3]  # a pad's place never depends on the fleet size


def test_given_pads_are_kept_and_extended_clear_of_them() -> None:
    sc = parse_scenario({"fleet": {"pads": [{"x": 0.5, "y": 0.0}, {"x": -1, "y": 0}]},
                         "users": USERS})  # fmt: skip
    pads = sc.pads_for(4)
    assert pads[:2] == ((0.5, 0.0), (-1.0, 0.0))
    assert all(math.dist(p, q) >= 1.0 - 1e-9 for i, p in enumerate(pads) for q in pads[i + 1 :])


@pytest.mark.parametrize(
    ("pads", "text"),
    [
        ([{"x": 0, "y": 0}, {"x": 0.3, "y": 0.1}], "fleet.pads[1]: (0.3, 0.1) is 0.32 m from"),
        ([{"x": 40, "y": 0}], "fleet.pads[0]: (40, 0) is 40.0 m from the base, outside"),
        ([{"x": 0}], "fleet.pads[0].y: missing"),
        ([], "fleet.pads: [] is not a non-empty list"),
    ],
)
def test_bad_pads_are_one_line_errors(pads: list[dict[str, float]], text: str) -> None:
    with pytest.raises(ScenarioError, match=None) as exc:
        parse_scenario({"fleet": {"pads": pads}, "users": USERS})
    assert text in str(exc.value)
    assert "\n" not in str(exc.value)


def test_rule_separation_and_downwash() -> None:
    assert conflict_kind(RULE, (0, 0, 1), (0.9, 0, 1.5)) is ConflictKind.SEPARATION
    assert conflict_kind(RULE, (0, 0, 1), (0.9, 0, 2.0)) is None  # 1.0 m vertically
    assert conflict_kind(RULE, (0, 0, 1), (1.0, 0, 1)) is None  # 1.0 m horizontally
    assert conflict_kind(RULE, (0, 0, 1), (0.4, 0, 2.4)) is ConflictKind.DOWNWASH
    assert conflict_kind(RULE, (0, 0, 1), (0.4, 0, 2.6)) is None  # below the column


def test_layers_clear_the_highest_station_by_more_than_the_downwash_depth() -> None:
    layers = layer_heights([0.8, 1.6])
    assert layers[0] - 1.6 > RULE.downwash_depth_m
    assert all(b - a > RULE.downwash_depth_m for a, b in zip(layers, layers[1:], strict=False))


def test_hold_point_beside_the_station_keeps_the_swap_dark_short() -> None:
    # users spread east-west: the relief should come along that line, not across it
    users = [(1.6, 3.0), (2.4, 3.0)]
    h = choose_hold((2.0, 3.0), 0.6, users, 1.0)
    assert h is not None
    assert math.dist(h.hold, (2.0, 3.0)) >= 1.5 - 1e-9
    assert abs(h.hold[1] - 3.0) < 1e-6  # along the users' line
    across = swap_dark_s((2.0, 3.0), 0.6, users, (0.0, 1.0), 1.5, 1.0)
    assert h.dark_s < across


def test_hold_point_keeps_clear_of_another_station() -> None:
    other = (3.2, 3.0)
    h = choose_hold((2.0, 3.0), 0.46, [(2.0, 3.0)], 1.0, keep_clear=[other])
    assert h is not None
    assert math.dist(h.hold, other) >= 1.0 and math.dist(h.exit, other) >= 1.0


def _req(name: str, pad: tuple[float, float], station: tuple[float, float]) -> SortieRequest:
    h = choose_hold(station, 0.46, [station], 1.0)
    assert h is not None
    g = SortieGeometry(pad, station, 0.8, h.hold, h.exit, 0.0)
    return SortieRequest(name, pad, g, 0.0, 0.0, 30.0)


def test_two_drones_from_the_same_moment_are_separated_in_space_and_time() -> None:
    reqs = [_req("u1", (0.0, 0.0), (3.0, 3.0)), _req("u2", (1.0, 0.0), (-3.0, 3.0))]
    placed = deconflict(reqs, layer_heights([0.8]), 1.0, slack_s=1.0)
    assert placed[1].takeoff_s - placed[0].takeoff_s >= 3.0  # neighbouring pads stagger
    assert first_conflict(RULE, placed[0].track, placed[1].track) is None
    flown = {
        pl.name: [(t, *pl.track.sample(__import__("numpy").array([t]))[0], True)
                  for t in [x * 0.1 for x in range(0, 900)]]
        for pl in placed
    }  # fmt: skip
    flown = {k: [(t, x, y, z, not math.isnan(z)) for t, x, y, z, _ in v] for k, v in flown.items()}
    rep = separation_report(RULE, flown)
    assert rep.ok and rep.min_close_horizontal_m >= 1.0


def test_the_same_paths_at_once_conflict_and_the_check_says_where() -> None:
    g = _req("u1", (0.0, 0.0), (3.0, 3.0)).geometry
    g = SortieGeometry(g.pad, g.station, g.altitude_m, g.hold, g.exit, 3.0)
    a = sortie_track("a", g, 1.0, 0.0, 0.0, 20.0)
    b = sortie_track("b", g, 1.0, 0.0, 0.0, 20.0)
    c = first_conflict(RULE, a, b)
    assert c is not None and c.horizontal_m == 0.0
    assert "a and b at" in c.describe()


def test_separation_report_from_traces_counts_a_pass_through() -> None:
    # two drones at 1 m height, one flying through the other's spot at t = 5 s
    a = [(t / 10, 0.0, 0.0, 1.0, True) for t in range(100)]
    b = [(t / 10, -5.0 + t / 10, 0.0, 1.0, True) for t in range(100)]
    rep = separation_report(RULE, {"d1": a, "d2": b})
    assert not rep.ok
    assert rep.min_close_horizontal_m < 0.05
    assert rep.violations[0].t_s == pytest.approx(4.1, abs=0.11)
    on_ground = [(t, x, y, 0.0, False) for t, x, y, _, _ in b]
    assert separation_report(RULE, {"d1": a, "d2": on_ground}).ok


def test_two_stations_1_2_m_apart_fly_without_conflict() -> None:
    """Two lit stations 1.2 m apart at one height: clear by the rule, so the plan flies them,
    with hold and exit points clear of the other station and no conflict between any tracks;
    0.8 m apart they are refused, with the reason."""
    from planner.deconflict import DEFAULT_RULE
    from planner.paths import PathError, StationSpot, plan_flights
    from planner.relief import Sortie

    a = StationSpot("S1", (0.0, 4.0), 0.8, 0.46, ((0.0, 4.0),))
    b = StationSpot("S2", (1.2, 4.0), 0.8, 0.46, ((1.2, 4.0),))
    so: dict[str, tuple[Sortie, ...]] = {
        "S1": (Sortie(1, 0.0, 20.0, 80.0, 100.0, 2000.0, 100.0, 80.0),),
        "S2": (Sortie(2, 0.0, 20.0, 80.0, 100.0, 2000.0, 100.0, 80.0),),
    }
    pads = {1: (0.0, 0.0), 2: (1.25, 0.0)}
    flights, _ = plan_flights([a, b], so, pads, layer_heights([0.8]), 1.0, 20.0, 15048.0,
                              19.5, 60.0, 5.0)  # fmt: skip
    assert len(flights) == 2
    f1, f2 = flights
    assert first_conflict(DEFAULT_RULE, f1.track, f2.track) is None
    for f, other in ((f1, b), (f2, a)):
        for pt in (f.geometry.hold, f.geometry.exit):
            assert math.dist(pt, other.center) >= 1.0
    near = StationSpot("S2", (0.8, 4.0), 0.8, 0.46, ((0.8, 4.0),))
    with pytest.raises(PathError, match="stations S1 and S2 are 0.80 m apart"):
        plan_flights([a, near], so, pads, layer_heights([0.8]), 1.0, 20.0, 15048.0, 19.5,
                     60.0, 5.0)  # fmt: skip


def test_sitl_two_drones_closer_than_0_3_m_collide_and_fall() -> None:
    from sim.bodies import Bodies

    class _M:
        def __init__(self, x: float, h: float) -> None:
            self.x_m, self.y_m, self.height_m, self.flying = x, 0.0, h, True
            self.crashes: list[str] = []

        def crash(self, now: float, why: str) -> None:
            self.flying = False
            self.crashes.append(why)

        def sink(self, dz: float) -> bool:
            self.height_m -= dz
            return True

    bodies = Bodies()
    a, b, c = _M(0.0, 1.0), _M(0.2, 1.1), _M(5.0, 1.0)
    bodies.after_tick("a", a, [("a", a), ("b", b), ("c", c)], 10.0)
    assert [x.kind for x in bodies.contacts] == ["collision"]
    assert a.crashes and b.crashes and not c.crashes
    # downwash: c hovers 1 m under d, 0.2 m aside: it sinks, once recorded
    d = _M(5.2, 2.0)
    bodies.after_tick("c", c, [("c", c), ("d", d)], 10.0)
    bodies.after_tick("c", c, [("c", c), ("d", d)], 11.0)
    assert c.height_m == pytest.approx(1.0 - 0.3)
    assert [x.kind for x in bodies.contacts] == ["collision", "downwash"]


def test_leg_durations_are_worked_out_once_per_speed_and_each_caller_gets_its_own() -> None:
    g = _req("u1", (0.0, 0.0), (3.0, 3.0)).geometry
    fresh = SortieGeometry(g.pad, g.station, g.altitude_m, g.hold, g.exit, g.layer_m)
    first = g.leg_durations_s(1.0)
    first["climb"] = -1.0  # a caller's change stays its own
    assert g.leg_durations_s(1.0) == fresh.leg_durations_s(1.0)
    assert g.leg_durations_s(0.5) == fresh.leg_durations_s(0.5) != g.leg_durations_s(1.0)
    assert g == fresh and hash(g) == hash(fresh) and repr(g) == repr(fresh)
