"""Plans that hold in the air (issue 16), judged from the SITL's truth on the lockstep harness.

The issue's two scenes (a three-station scene, 13 users for 300-420 s, a fleet of 8 at 45 %;
four clusters, 32 users, 12 drones at 45 %; no recharge) were planned as fully lit and went
dark in the air. At 95 % confidence over the SITL's spread the planner now refuses them in
one line; with the fleet the three-station scene needs at that confidence (11 drones, every
leg priced as flown: docs/energy.md#sortie-legs), seeded flights of the SITL's spread keep
every user lit and pass every check of the SITL's verdict. CI flies a few seeds (lockstep runs are
byte-for-byte deterministic, so this is not a sample that can flake); the 200-seed
measurement is ``python bench/plan_holds.py`` (docs/energy.md).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs.sitl.holds import hold_report

HOLDS = Path(__file__).parent / "holds"
CI_SEEDS = range(0, 8)

pytestmark = pytest.mark.core  # the lockstep harness opens no socket


@pytest.mark.parametrize(
    ("scene", "drones"), [("three-stations-45pct", 8), ("four-clusters-45pct", 12)]
)
def test_the_issues_scenes_are_refused_in_one_line(scene: str, drones: int, tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "run", str(HOLDS / f"{scene}.json"),
         "--sim", str(drones), "--no-dash", "--solver", "exact", "-o", str(tmp_path)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert f"fleet.size {drones}: cannot keep every station lit at 0.95 confidence" in lines[0]


def test_a_scene_accepted_at_95_percent_stays_lit_over_seeds_of_the_spread() -> None:
    report = hold_report(HOLDS / "three-stations-45pct-fleet11.json", CI_SEEDS)
    assert report.refused is None and report.margin_s is not None and report.margin_s > 0
    assert len(report.outcomes) == len(CI_SEEDS)
    assert len(report.dark_seeds) <= 0.05 * len(CI_SEEDS), [
        (o.seed, o.users_dark, o.dark_user_s) for o in report.dark_seeds
    ]
    # Judged on every check of the SITL's verdict too: separation, collisions, the 20 % floor.
    assert all(o.passed for o in report.outcomes), [o for o in report.outcomes if not o.passed]


def test_the_same_scene_one_drone_short_is_refused(tmp_path: Path) -> None:
    # Priced as flown (each drone's pad, the hold, the exit lane, settles, land from the
    # layer: docs/energy.md#sortie-legs), the scene needs 11 sorties: 10 drones are refused.
    scene = json.loads((HOLDS / "three-stations-45pct-fleet11.json").read_text())
    scene["fleet"]["size"] = 10
    short = tmp_path / "fleet10.json"
    short.write_text(json.dumps(scene))
    report = hold_report(short, range(0))
    assert report.refused is not None and not report.outcomes
    assert "fleet.size 10: cannot keep every station lit at 0.95 confidence" in report.refused
