"""A mission pad on every launch pad (the scene's ``site.pads``): the bridge knows where each
lies, fixes its estimate over them and re-centres over its own before landing, so with the
SITL's field realism on (±6 % moves, drift) every drone lands on its pad. Judged from the
SITL's truth; the lockstep embedded stack (one thread, a virtual clock)."""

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
        if any(s.flying for s in trace):  # from its own pad, where its trace starts
            offsets.append(math.hypot(trace[-1].x_m - trace[0].x_m, trace[-1].y_m - trace[0].y_m))
        recentres += sum(c.text.startswith("go 0 0 ") and c.reply == "ok" for c in ev.record)
    assert report.verdict is not None
    return offsets, recentres, report.verdict.passed


def test_every_drone_lands_on_its_pad_despite_move_error(tmp_path: Path) -> None:
    offsets, recentres, passed = _landings(json.loads(SCENE.read_text()), tmp_path / "pad")
    assert passed and offsets and max(offsets) <= 0.3
    assert recentres == len(offsets)  # each landing was re-centred over the pad
    # The same scene without the pads: the move error shows where each one lands.
    bare = json.loads(SCENE.read_text())
    bare["site"].pop("pads")
    offsets, recentres, _ = _landings(bare, tmp_path / "bare")
    assert recentres == 0 and max(offsets) > 0.1
