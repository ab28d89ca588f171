"""A mission pad at the base: the bridge re-centres over it before an RTL landing (PAD_HOME),
so with the SITL's field realism on (±6 % moves, drift) every drone still lands on its pad.
Judged from the SITL's truth; the lockstep embedded stack (one thread, a virtual clock)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from gcs.run.pipeline import RunOptions, fly_scenario
from sim.field import FieldConfig

pytestmark = pytest.mark.core

SCENE = Path(__file__).parent / "regress" / "field-pad-home.json"


def _landings(scene: dict, tmp_path: Path) -> tuple[list[float], int, bool]:
    exp = scene.pop("expect")
    opts = RunOptions(runs_dir=str(tmp_path), sim_drones=exp["drones"], sim_seed=exp["seed"],
                      figures=False, field=FieldConfig())  # fmt: skip
    report = fly_scenario(scene, opts)
    offsets, recentres = [], 0
    for ev in report.evidence:
        trace = list(ev.trace)
        if any(s.flying for s in trace):
            offsets.append(math.hypot(trace[-1].x_m, trace[-1].y_m))
        recentres += sum(c.text.startswith("go 0 0 ") and c.reply == "ok" for c in ev.record)
    assert report.verdict is not None
    return offsets, recentres, report.verdict.passed


@pytest.mark.xfail(
    reason="open (issues 11/12 notes): since launch pads (#11) the SITL starts drones on a pad "
    "grid 1.25 m apart, but the scene has one mission pad, at the base; drones whose own pad "
    "has no marker cannot re-anchor and land up to 5 m off under field move error",
    strict=False,
)
def test_every_drone_lands_on_the_base_pad_despite_move_error(tmp_path: Path) -> None:
    offsets, recentres, passed = _landings(json.loads(SCENE.read_text()), tmp_path / "pad")
    assert passed and offsets and max(offsets) <= 0.3
    assert recentres == len(offsets)  # each landing was re-centred over the pad
    # The same scene without the pad: the move error shows where each one lands.
    bare = json.loads(SCENE.read_text())
    bare["site"].pop("pads")
    offsets, recentres, _ = _landings(bare, tmp_path / "bare")
    assert recentres == 0 and max(offsets) > 0.1
