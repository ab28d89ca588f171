"""Power-on schedule: a relief is switched on just before its launch, the first wave at 0."""

from __future__ import annotations

from pathlib import Path

import pytest

from planner.build import build_plan
from planner.outputs import plan_json
from planner.power_on import POWER_ON_LEAD_S, power_on_schedule
from planner.scenario import load_scenario

pytestmark = pytest.mark.core

EXAMPLES = Path(__file__).resolve().parent.parent / "planner" / "examples"


def test_relief_switched_on_lead_before_its_launch_first_wave_at_start() -> None:
    plan = build_plan(load_scenario(EXAMPLES / "relief-demo.json"))
    schedule = power_on_schedule(plan)
    assert [p.uav for p in schedule] == list(plan.uavs)
    first_launch = {u: plan.sorties_of(u)[0][1].takeoff_s for u in plan.uavs}
    reliefs = [p for p in schedule if first_launch[p.uav] > POWER_ON_LEAD_S]
    wave = [p for p in schedule if first_launch[p.uav] <= POWER_ON_LEAD_S]
    assert reliefs and wave  # the demo has both: two stations' first drones and a relief
    for p in wave:
        assert p.power_on_s == 0.0 and p.first_wave
    for p in reliefs:
        assert 0.0 < p.power_on_s < p.launch_s
        assert p.power_on_s == pytest.approx(p.launch_s - POWER_ON_LEAD_S)
        assert not p.first_wave
        assert p.sortie > 0  # it relieves the station's first drone


def test_plan_json_carries_the_schedule_beside_the_old_keys() -> None:
    plan = build_plan(load_scenario(EXAMPLES / "relief-demo.json"))
    doc = plan_json(plan)
    assert doc["power_on"]["lead_s"] == POWER_ON_LEAD_S
    rows = {d["uav"]: d for d in doc["power_on"]["drones"]}
    assert set(rows) == set(plan.uavs)
    for p in power_on_schedule(plan):
        assert rows[p.uav]["power_on_s"] == round(p.power_on_s, 2)
        assert rows[p.uav]["launch_s"] == round(p.launch_s, 2)
    # backwards compatible: every sortie keeps its fields
    assert set(doc["stations"][0]["sorties"][0]) >= {"uav", "takeoff_s", "land_s"}
