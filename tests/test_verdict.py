"""The verdict reads the SITL's evidence: built here as the SITL's own record types."""

from __future__ import annotations

import math
from typing import Any

import pytest

from gcs.sitl.verdict import DroneEvidence, UserNeed, judge, merge_intervals, separation
from sim.record import CommandRecord, ReplyRecord, TraceSample

pytestmark = pytest.mark.core

TAN = math.tan(math.radians(30))


def _trace(
    t0: float, t1: float, x: float, y: float, h: float, batt0: float = 100, rate: float = 0.1
) -> list[TraceSample]:
    """Ground at base, then hovering lit at (x, y, h) from t0 to t1, then landed at base."""
    out = [TraceSample(t / 10, 0, 0, 0, 0, batt0, False, False) for t in range(int(t0 * 10))]
    for k in range(int(t0 * 10), int(t1 * 10)):
        t = k / 10
        out.append(TraceSample(t, x, y, h, 0, batt0 - rate * (t - t0), True, True))
    end_b = out[-1].battery_pct
    out += [TraceSample(t1 + k / 10, 0, 0, 0, 0, end_b, False, False) for k in range(1, 20)]
    return out


def _user(uid: str, x: float, y: float, dur: float) -> UserNeed:
    return UserNeed(uid, x, y, 0.8, 1.6, dur)


def test_relay_of_two_drones_lights_user_without_gap() -> None:
    a = DroneEvidence("d1", _trace(5, 40, 3, 4, 1.2))
    b = DroneEvidence("d2", _trace(40.5, 70, 3, 4, 1.2))  # in as the other has left
    v = judge([_user("u1", 3.2, 4.1, 60)], [a, b], tan_alpha=TAN, reserve_pct=10)
    assert v.passed, v.failures()
    assert abs(v.light_delivered_s - 59.5) < 0.2 and v.users_lit == 1


def test_two_drones_in_one_place_break_the_separation_from_the_truth() -> None:
    # The old hand-over: the relief flies to the very hover point while the other is there.
    a = DroneEvidence("d1", _trace(5, 40, 3, 4, 1.2))
    b = DroneEvidence("d2", _trace(39, 70, 3, 4, 1.2))
    v = judge([_user("u1", 3.2, 4.1, 60)], [a, b], tan_alpha=TAN, reserve_pct=10)
    assert [c.name for c in v.checks if not c.ok] == ["separation"]
    assert v.separation["min_close_horizontal_m"] == 0.0 and v.separation["violations"] == 1
    # beside it, 1.5 m off, both lit: clear
    c = DroneEvidence("d2", _trace(39, 70, 4.5, 4, 1.2))
    assert separation([a, c]).ok
    assert separation([a, c]).min_close_horizontal_m == pytest.approx(1.5)


def test_collisions_and_swaps_are_judged() -> None:
    from gcs.sitl.verdict import Swap
    from sim.bodies import Contact

    a = DroneEvidence("d1", _trace(5, 40, 3, 4, 1.2))
    b = DroneEvidence("d2", _trace(43, 70, 3, 4, 1.2))  # 3 s dark at the swap
    hit = Contact(50.0, "collision", "d1", "d2", 0.1, 0.0)
    v = judge([_user("u1", 3.2, 4.1, 60)], [a, b], tan_alpha=TAN, reserve_pct=10,
              contacts=[hit], swaps=[Swap("S1", "S1#2", 43.0, ("u1",))])  # fmt: skip
    failed = {c.name: c.detail for c in v.checks if not c.ok}
    assert "d1 and d2 at 50.0 s" in failed["no collision"]
    assert "S1#2 3.0s" in failed["swap darkness"]
    assert v.swaps[0]["max_user_dark_s"] == pytest.approx(3.0, abs=0.11)


def test_gap_between_relays_fails_and_is_named() -> None:
    a = DroneEvidence("d1", _trace(5, 30, 3, 4, 1.2))
    b = DroneEvidence("d2", _trace(36, 70, 3, 4, 1.2))
    v = judge([_user("u1", 3, 4, 60)], [a, b], tan_alpha=TAN, reserve_pct=10, gap_tolerance_s=2)
    assert not v.passed
    assert any("u1" in f and "gap 6.0" in f for f in v.failures())


def test_wrong_height_or_outside_disc_is_dark() -> None:
    high = DroneEvidence("d1", _trace(5, 70, 3, 4, 2.0))  # level 1 wants 0.8..1.6 m
    v = judge([_user("u1", 3, 4, 60)], [high], tan_alpha=TAN, reserve_pct=10)
    assert "u1 never lit" in v.failures()[0]
    far = DroneEvidence("d1", _trace(5, 70, 3, 4, 1.0))  # disc radius 0.58 m; user 1 m away
    v = judge([_user("u1", 4, 4, 60)], [far], tan_alpha=TAN, reserve_pct=10)
    assert not v.passed


def test_low_battery_and_not_landed_at_base_fail() -> None:
    d = DroneEvidence("d1", _trace(1, 70, 3, 4, 1.2, batt0=15))
    v = judge([_user("u1", 3, 4, 60)], [d], tan_alpha=TAN, reserve_pct=10)
    assert [c.name for c in v.checks if not c.ok] == ["battery reserve"]
    stuck = _trace(1, 70, 3, 4, 1.2)[:-19]  # ends in the air
    v = judge([_user("u1", 3, 4, 60)], [DroneEvidence("d1", stuck)], tan_alpha=TAN,
              reserve_pct=10)  # fmt: skip
    assert any(f.startswith("landed at base: d1 still flying") for f in v.failures())


def test_double_move_after_lost_reply_is_caught_from_the_record() -> None:
    def cmd(i: int, text: str, executed: bool = True) -> CommandRecord:
        return CommandRecord(i, float(i), text, ("127.0.0.1", 8889), "motion", True, executed,
                             True, "ok")  # fmt: skip

    record = [cmd(0, "takeoff"), cmd(1, "forward 100"), cmd(2, "forward 100")]
    replies = [ReplyRecord(0.5, "ok", ("127.0.0.1", 8889), 0), ReplyRecord(1.5, "ok", ("", 0), 1,
               dropped=True)]  # fmt: skip
    d = DroneEvidence("d1", _trace(1, 70, 3, 4, 1.2), record, replies)
    v = judge([_user("u1", 3, 4, 60)], [d], tan_alpha=TAN, reserve_pct=10)
    assert v.double_moves and "forward 100" in v.double_moves[0]
    # The same two moves with the first reply delivered are two intended moves.
    replies[1] = ReplyRecord(1.5, "ok", ("127.0.0.1", 8889), 1)
    d = DroneEvidence("d1", _trace(1, 70, 3, 4, 1.2), record, replies)
    assert judge([_user("u1", 3, 4, 60)], [d], tan_alpha=TAN, reserve_pct=10).passed


def test_merge_intervals() -> None:
    assert merge_intervals([(3, 4), (0, 1), (0.5, 2)]) == [(0, 2), (3, 4)]


def test_a_hole_in_the_trace_between_lit_samples_is_not_darkness() -> None:
    # A stalled SITL thread skips samples; hovering lit on both sides means lit throughout.
    trace = [s for s in _trace(5, 70, 3, 4, 1.2) if not 30 < s.time_s < 35]
    v = judge([_user("u1", 3, 4, 60)], [DroneEvidence("d1", trace)], tan_alpha=TAN,
              reserve_pct=10)  # fmt: skip
    assert v.passed, v.failures()


def _motion(i: int, text: str, before: tuple[float, ...], after: tuple[float, ...]) -> Any:
    from sim.record import Pose

    return CommandRecord(i, float(i), text, None, "motion", executed=True, reply="ok",
                         pose_before=Pose(*before), pose_after=Pose(*after))  # fmt: skip


def _sortie(legs: list[tuple[str, tuple[float, ...]]]) -> list[Any]:
    """Executed motions from the base on the ground through each leg's end pose."""
    out: list[Any] = []
    pose: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    for i, (text, after) in enumerate(legs):
        out.append(_motion(i, text, pose, after))
        pose = after
    return out


def test_physics_catches_a_replanned_copy_of_a_leg_with_a_different_text() -> None:
    from gcs.sitl.verdict import route_motion

    need = route_motion([(0, 0, 0), (0, 0, 0.8), (0, 0, 1.2), (0.6, -2.58, 1.2), (0, 0, 1.2),
                         (0, 0, 0)])  # fmt: skip
    once = _sortie([("takeoff", (0, 0, 0.8, 0)), ("up 40", (0, 0, 1.2, 0)),
                    ("go 60 -258 0 100", (0.6, -2.58, 1.2, 0)),
                    ("go -60 258 0 100", (0, 0, 1.2, 0)), ("land", (0, 0, 0, 0))])  # fmt: skip
    v = judge([], [DroneEvidence("d1", _trace(0, 1, 0, 0, 0), once)], tan_alpha=TAN,
              reserve_pct=10, motion_budgets={"d1": need})  # fmt: skip
    assert v.passed, v.failures()
    # The reply of the outbound leg came late; a copy was planned from the stale position and
    # flown too (texts differ by a centimetre, so the record rule cannot see it).
    twice = once[:3] + _sortie([("go 60 -257 0 100", (1.2, -5.15, 1.2, 0))])[0:1]
    twice[-1].pose_before = once[2].pose_after
    twice += [_motion(4, "go -120 515 0 100", (1.2, -5.15, 1.2, 0), (0, 0, 1.2, 0)),
              _motion(5, "land", (0, 0, 1.2, 0), (0, 0, 0, 0))]  # fmt: skip
    v = judge([], [DroneEvidence("d1", _trace(0, 1, 0, 0, 0), twice)], tan_alpha=TAN,
              reserve_pct=10, motion_budgets={"d1": need})  # fmt: skip
    assert [c.name for c in v.checks if not c.ok] == ["no move twice"]
    assert "m horizontally flown" in v.failures()[0]
    # A climb run twice is caught on the vertical axis, a turn nobody planned on the third.
    climb = _sortie([("takeoff", (0, 0, 0.8, 0)), ("up 40", (0, 0, 1.2, 0)),
                     ("up 40", (0, 0, 1.6, 0)), ("go 60 -258 0 100", (0.6, -2.58, 1.6, 0)),
                     ("go -60 258 0 100", (0, 0, 1.6, 0)), ("land", (0, 0, 0, 0))])  # fmt: skip
    turned = once + [_motion(5, "cw 90", (0, 0, 0, 0), (0, 0, 0, 90))]
    for record, axis in ((climb, "vertically"), (turned, "turned")):
        v = judge([], [DroneEvidence("d1", _trace(0, 1, 0, 0, 0), record)], tan_alpha=TAN,
                  reserve_pct=10, motion_budgets={"d1": need})  # fmt: skip
        assert axis in v.failures()[0]


def test_mission_route_follows_the_uploaded_items() -> None:
    from gcs.run.dispatch import duty_mission
    from gcs.sitl.sitl_evidence import mission_route
    from gcs.sitl.verdict import route_motion
    from planner.build import build_plan
    from planner.scenario import parse_scenario

    scene = {"name": "r", "fleet": {"size": 2},
             "users": [{"id": "u", "x": 3.0, "y": 4.0, "level": 1, "duration_s": 30}]}  # fmt: skip
    plan = build_plan(parse_scenario(scene, source="t"), solver="exact")
    st = plan.stations[0]
    route = mission_route(plan, duty_mission(plan, st.id, 30.0), plan.scenario.base)
    need = route_motion(route)
    legs = plan.flight(st.id, 0).geometry.leg_lengths_m()  # pad → layer → hold → S → exit → pad
    horizontal = legs["transit"] + legs["move_in"] + legs["exit"] + legs["return"]
    vertical = 2 * plan.flight(st.id, 0).geometry.layer_m + 2 * (
        plan.flight(st.id, 0).geometry.layer_m - st.altitude_m
    )
    assert abs(need.horizontal_m - horizontal) < 0.01
    assert abs(need.vertical_m - vertical) < 0.01 and need.rotation_deg == 0


def test_a_drone_in_its_last_centimetres_of_landing_has_landed() -> None:
    base = _trace(1, 70, 3, 4, 1.2)[:-19]
    touching = [*base, TraceSample(70.0, 0, 0, 0.012, 0, 90, True, False)]
    aloft = [*base, TraceSample(70.0, 0, 0, 0.3, 0, 90, True, False)]
    for trace, ok in ((touching, True), (aloft, False)):
        v = judge([], [DroneEvidence("d1", trace)], tan_alpha=TAN, reserve_pct=10)
        assert next(c for c in v.checks if c.name == "landed at base").ok is ok


def test_physics_catches_an_outbound_leg_flown_twice_and_never_flown_back() -> None:
    from gcs.sitl.verdict import route_motion

    need = route_motion([(0, 0, 0), (0, 0, 0.8), (0, 3.4, 0.8), (0, 0, 0.8), (0, 0, 0)])
    # The outbound `go` ran twice (its ok was lost and it was re-sent blindly) and the return
    # was never flown: the same metres as the plan's, but twice as far out.
    record = _sortie([("takeoff", (0, 0, 0.8, 0)), ("go 0 340 0 100", (0, 3.4, 0.8, 0)),
                      ("go 0 340 0 100", (0, 6.8, 0.8, 0)), ("land", (0, 6.8, 0, 0))])  # fmt: skip
    v = judge([], [DroneEvidence("d1", _trace(0, 1, 0, 0, 0), record)], tan_alpha=TAN,
              reserve_pct=10, motion_budgets={"d1": need})  # fmt: skip
    failed = {c.name: c.detail for c in v.checks if not c.ok}
    assert "6.80 m from its start reached, plan goes 3.40" in failed["no move twice"]


def test_a_pad_guided_recentre_is_not_a_leg_flown_twice() -> None:
    """``go 0 0 h speed mN`` flies to a point in the pad's frame: sent twice it moves nothing
    the second time, so the drift it cancels (here 0.6 m, more than the 0.3 m slack) is not
    counted against the plan; the same correction as a plain relative ``go`` is."""
    from gcs.sitl.verdict import route_motion

    need = route_motion([(0, 0, 0), (0, 0, 1.0), (0, 3.0, 1.0), (0, 0, 1.0), (0, 0, 0)])
    flown = [("takeoff", (0, 0, 1.0, 0)), ("go 300 0 0 100", (0, 3.0, 1.0, 0)),
             ("go -300 0 0 100", (0.6, 0, 1.0, 0))]  # fmt: skip
    for fix, ok in (("go 0 0 100 100 m1", True), ("go 0 60 0 100", False)):
        record = _sortie([*flown, (fix, (0, 0, 1.0, 0)), ("land", (0, 0, 0, 0))])
        v = judge([], [DroneEvidence("d1", _trace(0, 1, 0, 0, 0), record)], tan_alpha=TAN,
                  reserve_pct=10, motion_budgets={"d1": need})  # fmt: skip
        assert v.passed is ok, (fix, v.failures())


def _landed_at(x: float, flying_s: float = 60.0) -> list[TraceSample]:
    """On the ground at the base, flying for ``flying_s``, down again ``x`` m east of it."""
    n = int(flying_s * 10)
    return [TraceSample(0.0, 0, 0, 0, 0, 90, False, False),
            *(TraceSample(0.1 + k / 10, x * k / n, 0, 1.0, 0, 90, True, False) for k in range(n)),
            TraceSample(0.2 + flying_s, x, 0, 0, 0, 80, False, False)]  # fmt: skip


def test_under_field_realism_a_landing_may_be_off_by_what_dead_reckoning_errs() -> None:
    """Without a pad a drone lands where its dead reckoning puts the pad: after two 5 m legs
    (±6 % along, ±2° across each, docs/sitl.md#field-realism) and a minute in the air, three
    standard deviations plus the drift allow 0.90 m; over a mission pad 0.3 m."""
    from gcs.sitl.verdict import LandingModel

    record = _sortie([("takeoff", (0, 0, 1.0, 0)), ("go 0 500 0 100", (0, 5.0, 1.0, 0)),
                      ("go 0 -500 0 100", (0, 0.0, 1.0, 0))])  # fmt: skip
    model, padded = LandingModel(), LandingModel(pads_m=((0.0, 0.0),))
    want = 3 * math.sqrt(50 * (0.06**2 + math.radians(2) ** 2) / 3) + 0.05
    d = DroneEvidence("d1", _landed_at(0.7), record)
    assert model.tolerance_m(d, 0.5) == pytest.approx(want, abs=0.01)
    for x, landing, ok in ((0.7, None, False), (0.7, model, True), (1.0, model, False),
                           (0.25, padded, True), (0.35, padded, False)):  # fmt: skip
        v = judge([], [DroneEvidence("d1", _landed_at(x), record)], tan_alpha=TAN,
                  reserve_pct=10, landing=landing)  # fmt: skip
        assert next(c for c in v.checks if c.name == "landed at base").ok is ok, (x, landing)
        assert v.landings["d1"]["off_m"] == pytest.approx(x, abs=1e-3)


def test_a_pad_search_is_not_a_leg_flown_twice_but_a_leg_flown_again_at_the_layer_is() -> None:
    """The landing's search for its pad (bridge.tasks.Recentre: level moves at 1.0 m round
    where the pad should be) re-anchors on the floor, and is left out of the motion budget
    when the run knows the pad; the same metres flown at the transit layer are a double."""
    from gcs.sitl.verdict import LandingModel, route_motion

    need = route_motion([(0, 0, 0), (0, 0, 2.0), (0, 3.0, 2.0), (0, 0, 2.0), (0, 0, 1.0),
                         (0, 0, 0)])  # fmt: skip
    out = [
        ("takeoff", (0, 0, 0.8, 0)),
        ("up 120", (0, 0, 2.0, 0)),
        ("go 300 0 0 100", (0, 3.0, 2.0, 0)),
        ("go -300 0 0 100", (0.5, 0, 2.0, 0)),
    ]
    ring = [
        ("go 0 -45 0 100", (0.95, 0, 1.0, 0)),
        ("go 40 0 0 100", (0.95, 0.4, 1.0, 0)),
        ("go 0 45 0 100", (0.5, 0.45, 1.0, 0)),
        ("go -40 0 0 100", (0.1, 0.4, 1.0, 0)),
        ("go 0 -45 0 100", (0.05, 0.0, 1.0, 0)),
        ("go 0 0 100 100 m1", (0, 0, 1.0, 0)),
    ]
    searched = _sortie([*out, ("down 100", (0.5, 0, 1.0, 0)), *ring, ("land", (0, 0, 0, 0))])
    high = [(t, (x, y, 2.0, yaw)) for t, (x, y, _, yaw) in ring]
    again = _sortie([*out, *high, ("down 100", (0, 0, 1.0, 0)), ("land", (0, 0, 0, 0))])
    pads = LandingModel(pads_m=((0.0, 0.0),))
    for record, landing, ok in ((searched, pads, True), (searched, None, False),
                                (again, pads, False)):  # fmt: skip
        v = judge([], [DroneEvidence("d1", _trace(0, 1, 0, 0, 0), record)], tan_alpha=TAN,
                  reserve_pct=10, motion_budgets={"d1": need}, landing=landing)  # fmt: skip
        twice = next(c for c in v.checks if c.name == "no move twice")
        assert twice.ok is ok, (landing, twice.detail)
