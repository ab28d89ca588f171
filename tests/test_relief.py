"""Service cycle, sortie energy and the relief schedule, on hand-checkable numbers."""

from __future__ import annotations

import math
from typing import Any

import pytest

from planner.energy import TELLO_TT
from planner.relief import (
    ReliefError,
    StationSchedule,
    StationTask,
    dark_intervals,
    schedule_relief,
)
from planner.tello import LAND_DURATION_S, TAKEOFF_DURATION_S, TAKEOFF_HEIGHT_M
from planner.timeline import sortie_profile

pytestmark = pytest.mark.core

G = 9.81


def _relief(tasks: list[StationTask], **kw: Any) -> list[StationSchedule]:
    """schedule_relief with a Tello TT battery (15048 J) and a 5 s hand-over."""
    return schedule_relief(tasks, battery_j=15048.0, handover_s=5.0, **kw)


def test_sortie_profile_phases_and_energy_by_hand() -> None:
    # Station 3-4-5 m from the base at 2.0 m, 1 m/s.
    prof = sortie_profile((0.0, 0.0), (3.0, 4.0), 2.0, 1.0, TELLO_TT)
    assert prof.distance_m == pytest.approx(5.0)
    assert prof.reach_s == pytest.approx(TAKEOFF_DURATION_S + 1.2 + 5.0)
    assert prof.home_s == pytest.approx(5.0 + 1.2 + LAND_DURATION_S)
    hover = TELLO_TT.hover_w
    cruise = TELLO_TT.power_w(1.0)
    climb_w = TELLO_TT.mass_kg * G / TELLO_TT.efficiency  # per m/s
    takeoff_j = TAKEOFF_DURATION_S * hover + climb_w * TAKEOFF_HEIGHT_M
    climb_j = 1.2 * hover + climb_w * 1.2
    out_j = takeoff_j + climb_j + 5.0 * cruise
    in_j = 5.0 * cruise + 1.2 * hover + LAND_DURATION_S * hover
    assert prof.outbound_j == pytest.approx(out_j)
    assert prof.inbound_j == pytest.approx(in_j)
    assert prof.energy_j(100.0) == pytest.approx(out_j + in_j + 100.0 * (hover + 0.2))
    cycle = prof.cycle(100.0)
    assert cycle.t_off_s == TAKEOFF_DURATION_S
    assert cycle.t_deploy_s == pytest.approx(6.2)
    assert cycle.t_back_s == pytest.approx(5.0)
    assert cycle.t_land_s == pytest.approx(1.2 + LAND_DURATION_S)
    assert cycle.total_s == pytest.approx(prof.reach_s + 100.0 + prof.home_s)


def _task(light_s: float, station: tuple[float, float] = (3.0, 4.0)) -> StationTask:
    return StationTask("S1", sortie_profile((0.0, 0.0), station, 1.2, 1.0, TELLO_TT), light_s)


def test_one_battery_is_one_sortie_ending_above_the_reserve() -> None:
    [sched] = _relief([_task(300.0)], reserve_pct=10.0, recharge_s=60.0)
    [so] = sched.sorties
    assert so.uav == 1 and so.takeoff_s == 0.0
    assert so.off_station_s - so.on_station_s == pytest.approx(300.0)
    assert so.battery_end_pct > 10.0
    assert not sched.dark


def test_long_station_is_relieved_with_overlap_and_reserve_exactly_kept() -> None:
    prof = _task(2000.0).profile
    usable = 15048.0 * 0.9
    max_light = prof.max_light_s(usable)
    [sched] = _relief([_task(2000.0)], reserve_pct=10.0, recharge_s=60.0)
    assert len(sched.sorties) == math.ceil((2000.0 - 5.0) / (max_light - 5.0))
    for a, b in zip(sched.sorties, sched.sorties[1:], strict=False):
        assert b.on_station_s == pytest.approx(a.off_station_s - 5.0)  # relief already there
        assert a.off_station_s - a.on_station_s == pytest.approx(max_light)
        assert a.battery_end_pct == pytest.approx(10.0)  # left with exactly the reserve
        assert b.takeoff_s < b.on_station_s < b.off_station_s < b.land_s
    assert sched.sorties[-1].off_station_s == pytest.approx(sched.light_until_s)
    assert not sched.dark
    # Unlimited fleet: a landed drone flies again once recharged, so 2000 s needs 2 drones.
    assert {s.uav for s in sched.sorties} == {1, 2}
    for uav in (1, 2):
        mine = [s for s in sched.sorties if s.uav == uav]
        for a, b in zip(mine, mine[1:], strict=False):
            assert b.takeoff_s >= a.land_s + 60.0


def test_fleet_of_one_reports_the_dark_gap_it_cannot_avoid() -> None:
    task = _task(1500.0)
    [sched] = _relief([task], reserve_pct=10.0, recharge_s=60.0, fleet_size=1)
    first, second = sched.sorties[0], sched.sorties[1]
    assert first.uav == second.uav == 1
    assert second.takeoff_s == pytest.approx(first.land_s + 60.0)
    gap = second.on_station_s - first.off_station_s
    assert gap == pytest.approx(task.profile.home_s + 60.0 + task.profile.reach_s)
    assert sched.dark[0] == pytest.approx((first.off_station_s, second.on_station_s))
    assert sched.dark_s == pytest.approx(sum(b - a for a, b in sched.dark))


def test_two_stations_one_drone_second_station_is_lit_late_not_dropped() -> None:
    a, b = _task(100.0), StationTask("S2", _task(100.0, (-3.0, 4.0)).profile, 100.0)
    s1, s2 = _relief([a, b], reserve_pct=10.0, recharge_s=30.0, fleet_size=1)
    assert not s1.dark
    [late] = s2.sorties
    assert late.uav == 1
    assert late.takeoff_s == pytest.approx(s1.sorties[0].land_s + 30.0)
    assert late.light_s == pytest.approx(100.0)  # its users still get their full duration
    assert s2.dark == ((s2.light_from_s, late.on_station_s),)
    assert s2.light_until_s == pytest.approx(s2.light_from_s + 100.0 + s2.dark_s)


def test_first_sortie_uses_the_fleet_charge_then_full_after_recharge() -> None:
    [sched] = _relief([_task(1500.0)], reserve_pct=10.0, recharge_s=0.0, first_battery_pct=50.0)
    assert sched.sorties[0].battery_start_pct == 50.0
    assert sched.sorties[0].battery_end_pct == pytest.approx(10.0)
    assert any(s.battery_start_pct == 100.0 for s in sched.sorties[1:])


def test_station_out_of_reach_is_a_one_line_error() -> None:
    far = _task(60.0, (300.0, 400.0))  # 500 m at 1 m/s: 1000 s of transit
    with pytest.raises(ReliefError) as info:
        _relief([far], reserve_pct=10.0, recharge_s=60.0)
    assert "S1" in str(info.value) and "500.0 m" in str(info.value)
    assert "\n" not in str(info.value)


def test_dark_intervals() -> None:
    assert dark_intervals((0.0, 10.0), [(0.0, 4.0), (3.0, 10.0)]) == ()
    assert dark_intervals((0.0, 10.0), [(1.0, 4.0), (6.0, 8.0)]) == (
        (0.0, 1.0),
        (4.0, 6.0),
        (8.0, 10.0),
    )
    assert dark_intervals((0.0, 10.0), []) == ((0.0, 10.0),)


def test_a_relief_waiting_powered_on_takes_off_with_less() -> None:
    [sched] = _relief([_task(1500.0)], reserve_pct=20.0, recharge_s=60.0, idle_w=2.0)
    first, second = sched.sorties[0], sched.sorties[1]
    assert first.battery_start_pct == 100.0  # took off at 0 s: no wait
    expected = 100.0 - 100.0 * 2.0 * second.takeoff_s / 15048.0
    assert second.battery_start_pct == pytest.approx(expected)
    assert second.battery_end_pct >= 20.0 - 1e-9


def test_a_relief_drained_by_waiting_is_an_error() -> None:
    with pytest.raises(ReliefError, match="after waiting powered on"):
        _relief(
            [_task(3000.0)],
            reserve_pct=20.0,
            recharge_s=0.0,
            first_battery_pct=30.0,
            idle_w=20.0,  # an absurd idle draw: the relief is flat before it is needed
        )


def _used_j_one_loop(prof: Any, flown_s: float, hold_s: float) -> float:
    """SortieProfile.used_j as first written (one loop over every leg and the hold)."""
    at = len(prof.outbound) if prof.hold_at is None else prof.hold_at
    legs = [(p.duration_s, e) for p, e in zip(prof.outbound, prof.outbound_phase_j, strict=True)]
    legs.insert(at, (hold_s, prof.light_w * hold_s))
    used, left = 0.0, flown_s
    for dur_s, e_j in legs:
        if left <= 0.0:
            return used
        used += e_j * min(1.0, left / dur_s) if dur_s > 0 else e_j
        left -= dur_s
    return used + prof.light_w * max(0.0, left)


def test_used_j_is_the_one_loop_sum_to_the_bit() -> None:
    import random

    from planner.deconflict import SortieGeometry
    from planner.timeline import flight_profile

    geom = SortieGeometry((0.0, 0.0), (3.0, 4.0), 1.2, (2.0, 4.5), (4.0, 4.5), 2.5)
    profiles = [
        flight_profile(geom, 1.0, TELLO_TT),
        sortie_profile((0.0, 0.0), (3.0, 4.0), 2.0, 1.0, TELLO_TT),
        sortie_profile((0.0, 0.0), (3.0, 4.0), 1.2, 0.8, TELLO_TT, layer_m=2.5, lateral_m=1.5),
    ]
    rng = random.Random(9)
    for prof in profiles:
        edges = [0.0, -1.0, prof.to_hold_s, prof.reach_s, 1e6]
        for flown in edges + [rng.uniform(0.0, 2.0 * prof.reach_s) for _ in range(2000)]:
            for hold in (0.0, -2.0, rng.uniform(0.0, 30.0)):
                assert prof.used_j(flown, hold) == _used_j_one_loop(prof, flown, hold)
