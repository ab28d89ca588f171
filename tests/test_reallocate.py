"""Re-allocating the drones left when the fleet runs short (gcs/run/reallocate.py): the
users' weighted dark time across all stations, not station by station."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.run.reallocate import (
    Allocation,
    FleetDrone,
    Option,
    StationNeed,
    dark_user_s,
    reallocate,
    station_by_station,
)

pytestmark = pytest.mark.core


def test_the_drones_left_go_where_the_users_are() -> None:
    # A (1 user) needs a drone first; B (8 users) a moment later; 200 s of need at each and
    # two drones of 110 s and 100 s: station by station, A takes both.
    needs = [StationNeed("A", 0.0, 200.0, (200.0,)), StationNeed("B", 10.0, 210.0, (210.0,) * 8)]
    drones = [FleetDrone(1, 0.0), FleetDrone(2, 0.0)]
    opts = [Option(v, s, 20.0, light) for v, light in ((1, 110.0), (2, 100.0)) for s in "AB"]
    by_station = station_by_station(needs, drones, opts)
    best = reallocate(needs, drones, opts)
    assert [a.station for a in by_station.assignments] == ["A", "A"]
    assert {a.station for a in best.assignments} == {"B"}
    assert by_station.total_dark_user_s == pytest.approx(20.0 + 8 * 200.0)
    assert best.total_dark_user_s == pytest.approx(200.0 + 8 * 10.0)
    on_b = best.for_station("B")
    assert on_b[0].on_s == 20.0 and on_b[1].on_s == on_b[0].off_s  # one after the other


def test_dark_time_counts_only_users_still_needing_light() -> None:
    need = StationNeed("S", 0.0, 300.0, (100.0, 200.0, 300.0))
    assert dark_user_s(need, 150.0, 300.0) == pytest.approx(0 + 50 + 150)
    assert dark_user_s(need, 300.0, 400.0) == 0.0


def test_a_drone_ready_later_leaves_a_gap_that_is_counted() -> None:
    need = StationNeed("S", 50.0, 300.0, (300.0,) * 2)
    got = reallocate([need], [FleetDrone(1, 100.0)], [Option(1, "S", 20.0, 500.0)])
    (a,) = got.assignments
    assert (a.on_s, a.off_s) == (120.0, 300.0)
    assert got.total_dark_user_s == pytest.approx(2 * 70.0)


def test_a_drone_that_cannot_help_anywhere_is_kept_back() -> None:
    needs = [StationNeed("S", 0.0, 100.0, (100.0,))]
    got = reallocate(needs, [FleetDrone(1, 0.0), FleetDrone(2, 0.0)],
                     [Option(1, "S", 10.0, 0.0), Option(2, "S", 10.0, 200.0)])  # fmt: skip
    assert [a.vehicle for a in got.assignments] == [2]


_need = st.builds(
    lambda lit, span, ends, w: (lit, lit + span, tuple(lit + e for e in ends), w),
    st.floats(0.0, 100.0), st.floats(20.0, 400.0),
    st.lists(st.floats(1.0, 400.0), min_size=1, max_size=6), st.sampled_from([1.0, 2.0]),
)  # fmt: skip


@settings(max_examples=100, deadline=None, derandomize=True)
@given(
    raw_needs=st.lists(_need, min_size=1, max_size=3),
    ready=st.lists(st.sampled_from([0.0, 0.0, 60.0, 200.0]), min_size=1, max_size=5),
    lights=st.lists(st.floats(-10.0, 250.0), min_size=15, max_size=15),
)
def test_never_darker_than_station_by_station_and_the_search_is_consistent(
    raw_needs: list[tuple[float, float, tuple[float, ...], float]],
    ready: list[float],
    lights: list[float],
) -> None:
    needs = [StationNeed(f"S{k}", lit, until, ends, w)
             for k, (lit, until, ends, w) in enumerate(raw_needs)]  # fmt: skip
    drones = [FleetDrone(i + 1, r) for i, r in enumerate(ready)]
    opts = [Option(d.vehicle, n.station, 15.0 + 5 * k, lights[(i * 3 + k) % 15])
            for i, d in enumerate(drones) for k, n in enumerate(needs)]  # fmt: skip
    exact = reallocate(needs, drones, opts)
    searched = reallocate(needs, drones, opts, exhaustive_max=0)
    base = station_by_station(needs, drones, opts)
    assert exact.total_dark_user_s <= searched.total_dark_user_s + 1e-6
    assert searched.total_dark_user_s <= base.total_dark_user_s + 1e-6
    for got in (exact, searched):
        _check_feasible(got, needs, drones, opts)


def _check_feasible(got: Allocation, needs: list[StationNeed], drones: list[FleetDrone],
                    opts: list[Option]) -> None:  # fmt: skip
    vehicles = [a.vehicle for a in got.assignments]
    assert len(vehicles) == len(set(vehicles))  # one sortie per drone
    by_key = {(o.vehicle, o.station): o for o in opts}
    ready = {d.vehicle: d.ready_s for d in drones}
    until = {n.station: n for n in needs}
    for a in got.assignments:
        o = by_key[(a.vehicle, a.station)]
        assert a.on_s >= ready[a.vehicle] + o.reach_s - 1e-9
        assert a.on_s >= until[a.station].lit_until_s - 1e-9
        assert a.off_s - a.on_s <= o.light_s + 1e-9
        assert a.off_s <= until[a.station].until_s + 1e-9
