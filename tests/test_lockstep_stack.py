"""The whole stack on the lockstep path: one faulty scene replayed byte for byte, and nothing
on the path reading the wall clock or sleeping."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path
from typing import Any

import pytest

from gcs.link.mavlink_gcs import GcsLink
from gcs.link.telemetry import LandedState
from gcs.run.orchestrator import Orchestrator
from gcs.run.pipeline import RunOptions, default_sim_drones, fly_scenario
from gcs.sitl.lockstep import LockstepStack
from planner.build import build_plan
from planner.scenario import parse_scenario
from sim.faults import FaultPlan
from sim.lockstep.network import LinkProfile

pytestmark = pytest.mark.core

SCENE: dict[str, Any] = {
    "name": "replay",
    "fleet": {"size": 2},
    "users": [
        {"id": "u1", "x": 2.0, "y": 2.5, "level": 1, "duration_s": 20},
        {"id": "u2", "x": 2.3, "y": 2.8, "level": 1, "duration_s": 20},
    ],
}
# The scene that passed 3 runs of 6 on threads: 30 % of replies 2 s late, 30 % of
# replies doubled, 30 % of state packets lost; plus a jittery, reordering, lossy Wi-Fi.
FAULTS = FaultPlan(seed=5, delay_reply=0.3, delay_s=2.0, duplicate_reply=0.3, drop_state=0.3)
WIFI = LinkProfile(latency_s=0.002, jitter_s=0.01, loss=0.02, duplicate=0.02, reorder=0.05)


def _fly(tmp: Path, k: int, seed: int = 5) -> tuple[dict[str, str], Any]:
    opts = RunOptions(
        runs_dir=str(tmp / f"run{k}"),
        sim_drones=3,
        speed=25.0,
        sim_seed=seed,
        faults=FAULTS.with_(seed=seed),
        figures=False,
        network=WIFI,
        clock_start_s=86_400.0 + 0.123,  # a clock far from 0 (issue 18)
    )
    report = fly_scenario(dict(SCENE), opts)
    folder = report.run_dir.path
    files = [
        folder / "events.jsonl",
        folder / "telemetry.tlog",
        *sorted((folder / "sitl").iterdir()),
    ]
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}, report


def test_a_faulty_scene_replays_byte_for_byte_twenty_times(tmp_path: Path) -> None:
    first, report = _fly(tmp_path, 0)
    assert report.verdict is not None
    # The faults really acted on this run (else identical replays would prove nothing).
    replies = [r for d in report.evidence for r in d.replies]
    assert any(r.duplicate for r in replies)
    assert any(r.dropped for r in replies) or any(d.record for d in report.evidence)
    assert report.result.sorties_flown >= 1
    assert {"events.jsonl", "telemetry.tlog", "drone1_record.jsonl", "drone1_trace.csv"} <= set(
        first
    )
    for k in range(1, 20):
        again, _ = _fly(tmp_path, k)
        assert again == first, f"run {k} differs from run 0"
    other, _ = _fly(tmp_path, 99, seed=6)
    assert other["telemetry.tlog"] != first["telemetry.tlog"]  # the seed matters


def test_nothing_on_the_lockstep_path_reads_the_wall_clock_or_sleeps(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    plan = build_plan(parse_scenario(dict(SCENE), source="test"), solver="exact")
    with LockstepStack(default_sim_drones(plan), speed=25.0, faults=FAULTS) as stack:
        link = stack.gcs_link()
        orch = Orchestrator(plan, link, expect_vehicles=stack.n)

        def forbidden(*_a: object, **_k: object) -> float:
            raise AssertionError("the lockstep path read the wall clock or slept")

        for name in ("time", "monotonic", "sleep", "time_ns", "monotonic_ns"):
            monkeypatch.setattr(time, name, forbidden)
        vehicles = stack.run(orch.connect_steps())
        result = stack.run(orch.run_steps(vehicles))
        monkeypatch.undo()
    assert result.sorties_flown >= 1 and not result.interrupted
    lit = [s for d in stack.evidence() for s in d.trace if s.lamp_on]
    assert lit, "the SITL's own trace shows the lamp lit"


def test_the_realtime_edges_fly_the_scene_as_the_lockstep_path_does(tmp_path: Path) -> None:
    # --realtime keeps threads, loopback sockets and a scaled clock; the per-step logic is
    # shared, so a fault-free scene flies the same duties on the same vehicles either way.
    # Which vehicles the station admits is the realtime run's one input that depends on the
    # machine: it admits the first vehicle heard plus those heard within 3 simulated s after
    # it (0.12 s of wall at 25x), so on a loaded machine drone 1 can miss it and the duty goes
    # to drone 2. The realtime station starts once the link shows every drone ready (an
    # observed event, as a crew waits for every drone to be on), so both runs choose from the
    # same three.
    n = 3

    def every_drone_ready(link: GcsLink) -> None:
        def ready() -> bool:
            vs = dict(link.telemetry.vehicles)
            return len(vs) == n and all(
                v.battery_pct is not None and v.landed_state is not LandedState.UNDEFINED
                for v in vs.values()
            )

        # The bound only ends a hang (a drone that never answers): simulated s, not a race.
        assert link.wait_for(ready, 3600.0), f"not every one of {n} drones ready on the link"

    reports = [
        fly_scenario(
            dict(SCENE),
            RunOptions(
                runs_dir=str(tmp_path / name),
                sim_drones=n,
                speed=25.0,
                figures=False,
                realtime=realtime,
                on_link=every_drone_ready if realtime else None,
            ),
        )  # fmt: skip
        for name, realtime in (("lockstep", False), ("realtime", True))
    ]
    duties = [[(d.id, d.vehicle, d.state) for d in r.result.duties] for r in reports]
    assert duties[0] == duties[1]
    assert all(r.verdict is not None and r.verdict.passed for r in reports)


def test_a_regress_case_far_from_clock_zero_keeps_its_fault_times(tmp_path: Path) -> None:
    # expect.clock_start_s moves the clock; the case's link-loss time moves with it, so the
    # drone is still lost mid-service (not before it ever answered) and the case still holds.
    import json

    from gcs.sitl.regress import load_case, run_case

    data = json.loads((Path(__file__).parent / "regress" / "lost-mid-service.json").read_text())
    data["expect"]["clock_start_s"] = 1_000_000.25
    path = tmp_path / "lost-mid-service-offset.json"
    path.write_text(json.dumps(data))
    result = run_case(load_case(path), tmp_path / "runs")
    assert result.passed, result.failures
    lines = (Path(str(result.run_dir)) / "events.jsonl").read_text().splitlines()
    events = [json.loads(line) for line in lines]
    assert events[0]["wall"] >= 1_000_000  # the virtual epoch plus the offset clock
    lost = [e for e in events if e["event"] == "vehicle_lost"]
    assert [e["state"] for e in lost] == ["on_station"]  # lost mid-service, as at clock 0
