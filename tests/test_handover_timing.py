"""The hand-over's timing against what a fault-ridden link does to a sortie: a relief is on
station ``handover_s`` before the drone it relieves is due off, even where the plan's
deconfliction took its takeoff later (docs/separation.md#the-hand-over).

Sans-I/O: the dispatcher fed telemetry over a real plan (the orchestrator tests' two-sortie
scene); the fuzz seeds that found it are replayed in docs/fuzz.md#findings."""

from __future__ import annotations

import pytest

from gcs.link.mavlink_ids import Px4Mode
from gcs.link.telemetry import LandedState
from gcs.run.dispatch import (
    DispatchConfig,
    Dispatcher,
    DutyState,
    Launch,
    plan_duties,
    station_geoms,
)
from planner.build import build_plan
from planner.mission import SortieSeq
from planner.plan import Plan
from planner.scenario import parse_scenario
from tests.test_dispatch_relief import SCENE, _heard, _landed

pytestmark = pytest.mark.core  # sans-I/O: no socket


@pytest.fixture(scope="module")
def plan() -> Plan:
    p = build_plan(parse_scenario(SCENE), solver="exact")
    assert len(p.stations) == 1 and len(p.stations[0].sorties) >= 2
    return p


def test_a_relief_the_plan_took_off_late_launches_in_time_for_the_overlap(plan: Plan) -> None:
    # three-stations' S1#3: the plan's deconfliction took its takeoff 6 s later as the last
    # resort (a neighbour's climb beside the hold point), so the plan had it at its hold
    # point 1.2 s before the swap; under command loss a sortie reaches its hold point 3-8 s
    # after its track and the drone it relieved, due home by its battery, left the station
    # dark (fuzz three-stations seeds 105, 163, 167: 3.3-4.1 s).
    notes: list[tuple[str, dict[str, object]]] = []
    model = plan.scenario.model
    cfg = DispatchConfig(battery_j=model.energy.battery_j, reserve_pct=model.min_landing_pct,
                         handover_s=model.handover_s)  # fmt: skip
    fleet = (1, 2, 3, 4, 5)  # one drone a sortie: no fleet short re-plans the times
    disp = Dispatcher(station_geoms(plan), plan_duties(plan), fleet, cfg,
                      on_event=lambda ev: notes.append((ev.kind, ev.fields())))  # fmt: skip
    first, relief = disp.duties[0], disp.duties[1]
    st = disp.stations[first.station_id]
    handover = disp.config.handover_s
    relief.launch_at_s = first.off_at_s - st.reach_s - 1.0  # on station 1 s before the swap
    tel = {s: _landed(s) for s in fleet}
    (launch,) = disp.tick(0.0, tel, 0.0)
    assert isinstance(launch, Launch) and launch.duty is first
    v = tel[launch.vehicle]
    v.landed_state, v.armed, v.mode = LandedState.IN_AIR, True, Px4Mode.MISSION
    v.east_m, v.north_m, v.up_m = st.x_m, st.y_m, st.altitude_m
    v.mission_seq = SortieSeq.LOITER
    t = 1.0
    launched_at = None
    while t < first.off_at_s and launched_at is None:
        _heard(tel, t)
        if any(isinstance(a, Launch) and a.duty is relief for a in disp.tick(t, tel, t)):
            launched_at = t
        t += 0.5
    assert first.state is DutyState.ON_STATION
    assert launched_at is not None
    assert launched_at <= first.off_at_s - st.reach_s - handover + 0.5
    early = [f for kind, f in notes if kind == "relief_early"]
    assert early and early[0]["duty"] == relief.id
