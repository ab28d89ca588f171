"""The hand-over's timing against what a fault-ridden link does to a sortie: a relief is on
station ``handover_s`` before the drone it relieves is due off, even where the plan's
deconfliction took its takeoff later (docs/separation.md#the-hand-over).

Sans-I/O: the dispatcher fed telemetry over a real plan (the orchestrator tests' two-sortie
scene); the fuzz seeds that found it are replayed in docs/fuzz.md#findings."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.link.mavlink_ids import Px4Mode
from gcs.link.telemetry import LandedState
from gcs.run.dispatch import (
    POSITION_AGE_S,
    DispatchConfig,
    Dispatcher,
    DutyState,
    Launch,
    plan_duties,
    station_geoms,
    track_from,
    track_time_at,
    vehicle_pads,
)
from planner.build import build_plan
from planner.deconflict import Track, Waypoint
from planner.plan import Plan
from planner.scenario import parse_scenario
from tests.test_dispatch_relief import SCENE, _heard, _landed

pytestmark = pytest.mark.core  # sans-I/O: no socket


@pytest.fixture(scope="module")
def plan() -> Plan:
    p = build_plan(parse_scenario(SCENE), solver="exact")
    assert len(p.stations) == 1 and len(p.stations[0].sorties) >= 2
    return p


def _paths_dispatcher(plan: Plan, fleet: tuple[int, ...]) -> Dispatcher:
    """The dispatcher as the orchestrator builds it: pads, transit layers, the energy model."""
    model = plan.scenario.model
    cfg = DispatchConfig(battery_j=model.energy.battery_j, reserve_pct=model.min_landing_pct,
                         handover_s=model.handover_s, pads=vehicle_pads(plan, list(fleet)),
                         layers_m=plan.layers_m, speed_mps=model.speed_mps,
                         energy=model.energy)  # fmt: skip
    return Dispatcher(station_geoms(plan), plan_duties(plan), fleet, cfg)


def test_a_drone_seen_behind_its_path_on_the_way_out_is_expected_later(plan: Plan) -> None:
    # Lost and late takeoff and climb replies held a relief 3.5 s behind its path by the time
    # a drone lit elsewhere checked its way home against it, 7-8 s by its descent at its hold
    # point: the check (3 s of slack) found them 4 s apart, they flew 0.97 m apart (fuzz
    # three-stations seed 185, seeds 152 and 163 the same crossing).
    fleet = (1, 2, 3, 4, 5)
    disp = _paths_dispatcher(plan, fleet)
    tel = {s: _landed(s) for s in fleet}
    (launch,) = disp.tick(0.0, tel, 0.0)
    assert isinstance(launch, Launch)
    d = launch.duty
    assert d.track is not None and d.geometry is not None
    planned = d.track
    v = tel[launch.vehicle]
    v.landed_state, v.armed, v.mode = LandedState.IN_AIR, True, Px4Mode.MISSION
    top = max(p.z_m for p in planned.points)
    # Its path has it on its layer; it still hovers at the takeoff height over its pad.
    t_climbed = next(p.t_s for p in planned.points if p.z_m == top)
    t = t_climbed + 2.0
    v.up_m = 0.8
    _heard(tel, t)
    disp.tick(t, tel, t)
    assert d.state is DutyState.OUTBOUND
    lag = t - POSITION_AGE_S - next(p.t_s for p in planned.points if p.z_m >= 0.8 - 1e-9)
    assert d.track_lag_s == pytest.approx(lag, abs=0.05)
    # The rest of its path comes that much later (where the others' checks look for it).
    assert d.track.points[-1].t_s == pytest.approx(planned.points[-1].t_s + lag, abs=0.05)
    assert d.track.sample(np.array([t_climbed + lag]))[0][2] == pytest.approx(top, abs=0.01)
    # Where it is on its path, not behind it: nothing moves.
    v.up_m = top
    v.east_m = d.geometry.pad[0] - disp.config.pads[launch.vehicle][0]
    _heard(tel, t_climbed + lag + 0.5)
    disp.tick(t_climbed + lag + POSITION_AGE_S, tel, t_climbed + lag + POSITION_AGE_S)
    assert d.track_lag_s == pytest.approx(lag, abs=0.05)


def test_where_a_drone_is_along_its_path() -> None:
    pts = (
        Waypoint(0.0, 0.0, 0.0, 0.0),
        Waypoint(6.0, 0.0, 0.0, 0.8),
        Waypoint(10.0, 0.0, 0.0, 4.8),
        Waypoint(12.0, 0.0, 0.0, 4.8),  # a hover: seen there, it is at the end of it
        Waypoint(16.0, 4.0, 0.0, 4.8),
    )
    track = Track("x", pts)
    assert track_time_at(track, (0.0, 0.0, 0.8), until_s=16.0) == pytest.approx(6.0)
    assert track_time_at(track, (0.0, 0.0, 4.8), until_s=16.0) == pytest.approx(12.0)
    assert track_time_at(track, (2.0, 0.1, 4.8), until_s=16.0) == pytest.approx(14.0)
    assert track_time_at(track, (1.0, 0.1, 4.8), until_s=13.0) == pytest.approx(13.0)
    assert track_time_at(track, (3.0, 0.1, 4.8), until_s=13.0) is None  # ahead of its path
    assert track_time_at(track, (2.0, 3.0, 4.8), until_s=16.0) is None  # off its path


def test_a_way_home_is_checked_from_now() -> None:
    # A lit drone's way home is its whole path re-timed; its legs already flown (as its path
    # had them, which the catch-up moves later) meet nothing any more (three-stations-45pct-
    # fleet11 seed 4: a conflict at 132 s held a drone lit at 261 s for 17 s).
    track = Track("x", (Waypoint(0.0, 0.0, 0.0, 0.0), Waypoint(10.0, 10.0, 0.0, 0.0),
                        Waypoint(20.0, 10.0, 10.0, 0.0)))  # fmt: skip
    tail = track_from(track, 5.0)
    assert [(p.t_s, p.x_m, p.y_m) for p in tail.points] == [(5.0, 5.0, 0.0), (10.0, 10.0, 0.0),
                                                            (20.0, 10.0, 10.0)]  # fmt: skip
    assert track_from(track, -1.0) == track
