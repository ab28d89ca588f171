"""When the fleet runs short in the air (issue 16), end to end on the lockstep harness and
judged from the SITL's truth: the station says so at once on every channel, and the drones
left are re-allocated across stations (gcs/run/reallocate.py), which leaves the users less
dark than letting the shortage fall station by station.

The scene (tests/fleet_short/two-stations.json): one user at S1, six at S2, 300 s each; the
plan's 4 sorties of a 6-drone fleet at 50 % keep both lit with 7 s in hand, but the drones
fly at 40 %, so not all the light can be given. Lockstep runs are deterministic: one seed.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs.run.pipeline import RunOptions, RunReport, fly_scenario
from planner.build import build_plan
from planner.scenario import load_scenario

pytestmark = pytest.mark.core  # the lockstep harness opens no socket

SCENE = Path(__file__).parent / "fleet_short" / "two-stations.json"
FLOWN_AT_PCT = 40.0


def _fly(tmp: Path, reallocate: bool) -> RunReport:
    plan = build_plan(load_scenario(str(SCENE)), solver="exact", confidence=0.95)
    n = plan.scenario.fleet.size
    assert n is not None
    return fly_scenario(
        str(SCENE),
        RunOptions(runs_dir=str(tmp), figures=False, solver="exact", plan=plan, sim_drones=n,
                   battery_pct=(FLOWN_AT_PCT,) * n, reallocate=reallocate),
    )  # fmt: skip


def _dark_user_s(report: RunReport) -> float:
    assert report.verdict is not None
    return sum(max(0.0, u.asked_s - u.delivered_s) for u in report.verdict.users)


def _events(report: RunReport) -> list[dict[str, object]]:
    lines = report.run_dir.events_path.read_text().splitlines()
    return [json.loads(line) for line in lines]


def test_a_short_fleet_is_said_at_once_and_reallocated_darker_for_fewer(tmp_path: Path) -> None:
    plain = _fly(tmp_path / "station-by-station", reallocate=False)
    best = _fly(tmp_path / "reallocated", reallocate=True)
    # Less dark, from the SITL's truth (the users' missing light, user-seconds).
    assert _dark_user_s(best) < 0.9 * _dark_user_s(plain), (_dark_user_s(best), _dark_user_s(plain))
    events = _events(best)
    kinds = [e["event"] for e in events]
    assert "fleet_short" in kinds and "reallocated" in kinds
    assert "reallocated" not in [e["event"] for e in _events(plain)]
    # Said at once: the station's STATUSTEXT (WARNING) went out in the same tick as the event.
    first = next(e for e in events if e["event"] == "fleet_short")
    log = mavutil.mavlink_connection(str(best.run_dir.tlog_path))
    said = []
    while (msg := log.recv_match(type="STATUSTEXT")) is not None:
        if msg.get_srcSystem() == 255:
            said.append(msg)
    log.close()
    assert said and said[0].severity == mavutil.mavlink.MAV_SEVERITY_WARNING
    assert said[0].text.startswith("Fleet short: no battery for")
    assert str(first["duties"]).split(",")[0] in said[0].text
