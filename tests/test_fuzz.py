"""skylamp fuzz without flying: schedules, their SITL fault plans, expectations, shrinking,
JUnit and the CLI's errors. (Flights under fuzz: tests/test_fuzz_runs.py.)"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import pytest

from gcs.fuzz.engine import FuzzScene, SeedResult, Violation, expectations, replay_command
from gcs.fuzz.junit import write_junit
from gcs.fuzz.schedule import (
    PROFILES,
    Fault,
    FaultKind,
    FaultSchedule,
    draw_schedule,
    fault_plans,
)
from gcs.fuzz.shrink import shrink
from gcs.sitl.regress import Case
from planner.errors import SkylampError

pytestmark = pytest.mark.core

SCENE = FuzzScene(Case("s", Path("s.json"), {}, {"spares": 1, "gap_tolerance_s": 2, "speed": 25}),
                  drones=6, flying=5, duration_s=300.0, max_reach_s=12.0,
                  handover_s=5.0)  # fmt: skip


def _draw(profile: str, seed: int) -> FaultSchedule:
    return draw_schedule(PROFILES[profile], seed, drones=6, flying=5, duration_s=300.0)


def test_a_seed_always_draws_the_same_schedule_within_the_issues_bounds() -> None:
    assert _draw("default", 7) == _draw("default", 7)
    schedules = [_draw("default", s) for s in range(300)]
    assert len({s.faults for s in schedules}) > 250
    kinds = {f.kind for s in schedules for f in s.faults}
    assert kinds == set(FaultKind)  # every kind turns up in 300 seeds
    for s in schedules:
        for f in s.faults:
            assert 0.0 <= f.rate <= 0.30 and f.delay_s <= 3.0
            if f.kind is FaultKind.STATE_GAP:
                assert 0.5 <= f.duration_s <= 5.0
            if f.drone is not None:
                assert 1 <= f.drone <= 6
    assert all(not s.faults for s in (_draw("none", k) for k in range(20)))
    harsh = _draw("harsh", 1)
    assert {f.rate for f in harsh.faults if f.kind is FaultKind.REPLY_LOSS} == {0.30}


def test_keeping_some_faults_leaves_their_numbers_alone() -> None:
    s = _draw("default", 3)
    assert len(s.faults) >= 3
    kept = s.keep([0, 2])
    assert kept.faults == (s.faults[0], s.faults[2]) and kept.clock_start_s == s.clock_start_s
    with pytest.raises(SkylampError, match="--faults: 99"):
        s.keep([99])


def test_fault_plans_per_drone_with_the_clock_offset() -> None:
    s = FaultSchedule(5, "t", (
        Fault(FaultKind.REPLY_LOSS, None, rate=0.2),
        Fault(FaultKind.REPLY_LOSS, 2, rate=0.5),
        Fault(FaultKind.STATE_GAP, 1, at_s=40.0, duration_s=4.0),
        Fault(FaultKind.LINK_OUTAGE, 3, at_s=60.0, duration_s=10.0),
        Fault(FaultKind.WEAK_PACK, 4, battery_pct=20.0),
        Fault(FaultKind.SILENT_DRONE, 5),
    ))  # fmt: skip
    p = fault_plans(s, 6, clock_start_s=1000.0)
    assert p[0] is not None and p[0].drop_reply == 0.2 and p[0].state_gaps == ((1040.0, 4.0),)
    assert p[1] is not None and abs(p[1].drop_reply - 0.6) < 1e-9  # 1 - 0.8 * 0.5
    assert p[2] is not None and (p[2].link_loss_at_s, p[2].link_restore_at_s) == (1060.0, 1070.0)
    assert p[3] is not None and p[3].battery_pct == 20.0
    silent = p[4]
    assert silent is not None and silent.link_loss_at_s is not None
    assert silent.link_loss_at_s < 1000.0 and silent.link_restore_at_s is None
    assert all(q is not None and q.seed == 5 for q in p)


def test_what_the_station_is_held_to() -> None:
    noise = FaultSchedule(1, "t", (Fault(FaultKind.REPLY_DELAY, None, rate=0.3, delay_s=3.0),))
    e = expectations(SCENE, noise)
    assert e.must_light and e.gap_tolerance_s == 2.0 and not e.exempt_home
    one = FaultSchedule(1, "t", (Fault(FaultKind.SILENT_DRONE, 2),))
    assert expectations(SCENE, one).must_light  # one spare covers one silent drone
    two = FaultSchedule(1, "t", (Fault(FaultKind.SILENT_DRONE, 2),
                                 Fault(FaultKind.WEAK_PACK, 3, battery_pct=15)))  # fmt: skip
    e = expectations(SCENE, two)
    assert not e.must_light and e.silent == (2,) and e.taken == (2, 3)
    out = FaultSchedule(1, "t", (Fault(FaultKind.LINK_OUTAGE, 1, at_s=50, duration_s=18.0),))
    e = expectations(SCENE, out)
    assert e.exempt_home == (1,) and e.gap_tolerance_s == 2 + 18 + 25 + 12 + 5
    short = FaultSchedule(1, "t", (Fault(FaultKind.LINK_OUTAGE, 1, at_s=50, duration_s=5.0),))
    assert expectations(SCENE, short).exempt_home == ()


def _result(schedule: FaultSchedule, kept: Sequence[int] | None, fails: bool) -> SeedResult:
    v = (Violation("no move twice", "drone1: 'up 40' twice"),) if fails else ()
    return SeedResult("s.json", schedule.seed, schedule, None if kept is None else tuple(kept),
                      v, 0.1)  # fmt: skip


def test_shrinking_keeps_only_the_faults_that_matter() -> None:
    drawn = _draw("harsh", 11)
    assert len(drawn.faults) >= 5
    culprits = {1, 3}  # the failure needs both of these faults, and no other
    runs: list[tuple[int, ...]] = []

    def run(scene: FuzzScene, seed: int, profile: str, kept: Sequence[int]) -> SeedResult:
        runs.append(tuple(kept))
        return _result(drawn.keep(kept), kept, culprits <= set(kept))

    r = shrink(SCENE, _result(drawn, None, True), "harsh", run=run)
    assert r.shrunk is not None and r.shrunk.kept == (1, 3)
    assert r.shrink_runs == len(runs) and runs[0] == ()  # the empty schedule is tried first
    line = replay_command("s.json", 11, "harsh", r.shrunk.kept)
    assert line.endswith("--seed-start 11 --seeds 1 --faults 1,3")


def test_junit_names_the_invariant_and_the_replay(tmp_path: Path) -> None:
    s = _draw("default", 4)
    results = [_result(s, None, False), dataclasses.replace(_result(s, None, True), seed=5)]
    root = ET.parse(write_junit(results, tmp_path / "j.xml", "default")).getroot()
    assert root.get("tests") == "2" and root.get("failures") == "1"
    fail = root.find("testcase/failure")
    assert fail is not None and fail.get("type") == "no move twice"
    assert "replay: skylamp fuzz s.json --profile default --seed-start 5 --seeds 1" in (
        fail.text or ""
    )


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gcs.cli", "fuzz", *args], capture_output=True,
                          text=True, timeout=120)  # fmt: skip


def test_cli_lists_schedules_and_refuses_bad_input_in_one_line(tmp_path: Path) -> None:
    ok = _cli("--list", "--seeds", "2", "--seed-start", "7")
    assert ok.returncode == 0, ok.stderr
    assert "three-stations seed 7:" in ok.stdout and "three-stations seed 8:" in ok.stdout
    for args, words in (
        (["nope.json"], "nope.json: no such scene file"),
        (["--profile", "bogus"], "invalid choice"),
        (["--seeds", "0"], "must be at least 1"),
    ):
        r = _cli(*args)
        assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr
    refused = tmp_path / "refused.json"
    refused.write_text('{"users": [{"id": "u", "x": 1, "y": 1, "level": 1, "duration_s": 9}],'
                       ' "expect": {"error": "x"}}')  # fmt: skip
    r = _cli(str(refused), "--list")
    assert r.returncode == 2 and "cannot be fuzzed" in r.stderr


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_a_scene_renders_its_plan_files_once_and_a_run_writes_them_as_the_planner_does(
    tmp_path: Path,
) -> None:
    from gcs.fuzz.engine import load_scene, with_firmware
    from gcs.run.pipeline import _write_plan_files
    from planner.outputs import write_outputs

    scene = load_scene(Path(__file__).parent / "fuzz" / "one-station.json")
    for fw in ("edu", "plain"):  # the firmware is in plan.json and flight.txt
        sc = with_firmware(scene, fw)
        write_outputs(sc.plan, tmp_path / fw / "planner", figures=False)
        _write_plan_files(tmp_path / fw / "run", sc.plan_files)
        assert _tree(tmp_path / fw / "run") == _tree(tmp_path / fw / "planner")
        assert {"plan.json", "flight.txt"} <= set(sc.plan_files)
    assert _tree(tmp_path / "edu" / "run") != _tree(tmp_path / "plain" / "run")
