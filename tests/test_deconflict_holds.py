"""Hold and exit points with room for drift (issue 11): as far out as the users' swap darkness
allows, never darker than the 1.5 m pair, and the 1.5 m pair where nothing farther is clear;
and a launch that keeps the transit layer the plan chose for the sortie."""

from __future__ import annotations

import math

import pytest

from gcs.link.telemetry import LandedState, VehicleTelemetry
from gcs.run.dispatch import DispatchConfig, Dispatcher, Launch, plan_duties, station_geoms
from planner.build import build_plan
from planner.deconflict import (
    HOLD_OFFSET_M,
    HOLD_OFFSET_MAX_M,
    choose_hold,
    layer_heights,
    swap_dark_s,
)
from planner.scenario import parse_scenario

pytestmark = pytest.mark.core

STATION = (2.0, 3.0)


def _offset(h: object) -> float:
    return math.dist(h.hold, STATION)  # type: ignore[attr-defined]


def test_a_wide_disc_holds_the_relief_farther_out_at_no_darkness() -> None:
    # A 1.0 m disc over one user at the station: the 1.5 m pair and a 2.0 m pair both leave
    # no gap at the swap, so the farther one is taken (two drones' drift of 0.2-0.3 m each
    # left 1.05 m of the 1.5 m at field-realism's hand-overs, docs/separation.md).
    h = choose_hold(STATION, 1.0, [STATION], 1.0, max_offset_m=HOLD_OFFSET_MAX_M)
    assert h is not None and h.dark_s == 0.0
    assert _offset(h) == pytest.approx(HOLD_OFFSET_MAX_M)
    assert math.dist(h.exit, STATION) == pytest.approx(HOLD_OFFSET_MAX_M)
    # Without the room it is the 1.5 m pair, as before.
    assert _offset(choose_hold(STATION, 1.0, [STATION], 1.0)) == pytest.approx(HOLD_OFFSET_M)


def test_a_narrow_disc_keeps_the_offset_its_users_can_afford() -> None:
    # A 0.5 m disc: 1.5 m already leaves the user 0.5 s dark; farther out would add to it.
    h = choose_hold(STATION, 0.5, [STATION], 1.0, max_offset_m=HOLD_OFFSET_MAX_M)
    assert h is not None
    assert _offset(h) == pytest.approx(HOLD_OFFSET_M)
    assert h.dark_s == pytest.approx(swap_dark_s(STATION, 0.5, [STATION], (1.0, 0.0), 1.5, 1.0))
    # A 0.8 m disc: out to 1.6 m is free (2 x 0.8), no farther.
    h = choose_hold(STATION, 0.8, [STATION], 1.0, max_offset_m=HOLD_OFFSET_MAX_M)
    assert h is not None and h.dark_s == 0.0
    assert _offset(h) == pytest.approx(1.6)


def test_the_1_5_m_pair_is_kept_where_nothing_farther_is_clear() -> None:
    # Other points ring the station 2.6 m out in every direction: a pair 1.8 m or more out
    # comes within 1.0 m of one of them, 1.5 m does not: crowded stations still plan.
    ring = [
        (STATION[0] + 2.6 * math.cos(a), STATION[1] + 2.6 * math.sin(a))
        for a in (2 * math.pi * k / 24 for k in range(24))
    ]
    h = choose_hold(STATION, 1.0, [STATION], 1.0, ring, max_offset_m=HOLD_OFFSET_MAX_M)
    assert h is not None
    assert HOLD_OFFSET_M - 1e-9 <= _offset(h) < 1.8
    assert all(math.dist(p, c) >= 1.0 for p in (h.hold, h.exit) for c in ring)


SCENE = {
    "name": "two-stations",
    "fleet": {"battery_pct": 35, "recharge_s": 86400},
    "users": [
        {"id": "a", "x": 2.0, "y": 3.0, "level": 1, "duration_s": 120},
        {"id": "b", "x": -2.5, "y": 3.0, "level": 2, "duration_s": 120},
    ],
}


def test_a_launch_flies_the_layer_the_plan_chose_where_it_is_clear() -> None:
    plan = build_plan(parse_scenario(SCENE), solver="exact")
    layers = tuple(sorted({f.geometry.layer_m for f in plan.flights}))
    duties = plan_duties(plan)
    assert all(d.plan_layer_m in layers for d in duties)
    first = min(duties, key=lambda d: d.launch_at_s)
    # The plan put this sortie one layer up (as it does for a return that crosses another's).
    all_layers = layer_heights(s.altitude_m for s in plan.stations)
    first.plan_layer_m = all_layers[1]
    model = plan.scenario.model
    cfg = DispatchConfig(
        battery_j=model.energy.battery_j,
        reserve_pct=model.min_landing_pct,
        handover_s=model.handover_s,
        layers_m=all_layers,
        pads={k: plan.pad(k) for k in (1, 2, 3)},
    )
    disp = Dispatcher(station_geoms(plan), duties, [1, 2, 3], cfg)
    tel = {}
    for s in (1, 2, 3):
        v = VehicleTelemetry(sysid=s, first_seen_s=0.0, last_heartbeat_s=0.0, battery_pct=35.0)
        v.landed_state = LandedState.ON_GROUND
        v.east_m = v.north_m = v.up_m = 0.0
        tel[s] = v
    acts = [
        a for a in disp.tick(first.launch_at_s, tel, first.launch_at_s) if isinstance(a, Launch)
    ]
    assert [a.duty.id for a in acts] == [first.id]
    # Nothing else is in the air: the lowest layer is clear too, but the plan's is flown.
    assert acts[0].duty.layer_m == all_layers[1]
