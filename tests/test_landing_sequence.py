"""Landings are sequenced: two drones due home at once to pads closer than the separation
rule's 1.0 m land one after the other, judged from the SITL's own trace (docs/separation.md
#landings)."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import pytest

from gcs.run.dispatch import DutyState
from gcs.run.pipeline import RunOptions, fly_scenario

pytestmark = pytest.mark.loopback


def _scene(gap_m: float) -> dict[str, Any]:
    return {
        "name": "twin-return",
        "fleet": {"pads": [{"x": 0.0, "y": 0.0}, {"x": gap_m, "y": 0.0}]},
        "users": [
            {"id": "a", "x": 3.0, "y": 4.0, "level": 1, "duration_s": 60},
            {"id": "b", "x": -3.0, "y": 4.0, "level": 1, "duration_s": 60},
        ],
    }


@pytest.mark.parametrize(("gap_m", "how"), [(0.8, "stop"), (1.0, "off time")])
def test_two_drones_due_home_at_once_to_neighbouring_pads_land_in_turn(
    tmp_path: Path, gap_m: float, how: str
) -> None:
    """Both lit, both sent home in the same tick (the run stopped, as Ctrl-C does; or both
    users' need ending at once): on one transit layer to pads 0.8-1.0 m apart they would fly
    in side by side and land together (measured without the sequence: one breach of 7.6-7.8 s,
    0.8-1.0 m apart at one height). The second stays lit until its way home is clear."""
    stop = threading.Event()
    due: list[float] = []

    def on_tick(orch: Any) -> None:
        disp = orch.dispatcher
        lit = [] if disp is None else [d for d in disp.duties if d.state is DutyState.ON_STATION]
        if len(lit) < 2 or due:
            return
        due.append(orch.run_s())
        if how == "stop":
            stop.set()
        for d in lit:
            d.off_at_s = min(d.off_at_s, due[0])

    opts = RunOptions(runs_dir=str(tmp_path), sim_drones=2, on_tick=on_tick, figures=False,
                      stop_event=stop if how == "stop" else None)  # fmt: skip
    report = fly_scenario(_scene(gap_m), opts)
    assert report.verdict is not None
    checks = {c.name: c for c in report.verdict.checks}
    assert checks["separation"].ok, checks["separation"].detail
    assert checks["landed at base"].ok and checks["no collision"].ok
    events = (report.run_dir.path / "events.jsonl").read_text()
    assert '"what": "home_held"' in events
    landed = [d.landed_at_s for d in report.result.duties]
    assert all(t is not None for t in landed)
