"""Issue #17: the live view tells the truth: stations lit never above the stations there
are (a hand-over has two duties on one), no drone "lost" in the final frame of a run that
lost none, plain-mode lines in time order."""

from __future__ import annotations

import io
import re
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

from gcs.run.dispatch import Duty, DutyState
from gcs.run.pipeline import RunOptions, fly_scenario
from gcs.views.dashboard import Dashboard, DashboardFrame, DroneView, EventLine
from gcs.views.run_view import run_frame, stations_lit

pytestmark = pytest.mark.core


def test_relief_run_frames_count_stations_and_end_without_lost(tmp_path: Path) -> None:
    scene = resources.files("planner") / "examples" / "relief-demo.json"
    frames: list[Any] = []
    holder: dict[str, Any] = {}

    def on_tick(orch: Any) -> None:
        holder["orch"] = orch
        frames.append(run_frame(orch, "t"))

    with resources.as_file(scene) as path:
        report = fly_scenario(str(path), RunOptions(runs_dir=str(tmp_path), figures=False,
                                                    on_tick=on_tick))  # fmt: skip
    assert report.result.lost == []
    n_stations = len(report.plan.stations)
    lit = [int(f.totals["stations lit"].split("/")[0]) for f in frames]
    assert max(lit) <= n_stations
    # Time goes on after the run (the bridge has stopped, so have its heartbeats): the final
    # frame must not call that silence a loss.
    orch = holder["orch"]
    orch.link.clock.advance_to(orch.link.clock.now() + 60.0)
    final = run_frame(orch, "t")
    assert all(d.phase != "lost" for d in final.drones), [d.phase for d in final.drones]


def _view(number: int, phase: str) -> DroneView:
    return DroneView(number=number, serial="S", address="a", phase=phase)


def test_plain_lines_go_forward_in_time() -> None:
    stream = io.StringIO()
    frames = [
        DashboardFrame(
            "t", 5.0, [_view(1, "taking off")], [EventLine(6.8, "launch S1#1", "info")], {}
        ),  # fmt: skip
    ]
    dash = Dashboard(lambda: frames[-1], stream=stream, plain=True)
    dash._emit_plain(frames[-1])
    stamps = [float(m) for m in re.findall(r"^\[\s*([\d.]+)\]", stream.getvalue(), re.M)]
    assert stamps == sorted(stamps) and len(stamps) == 2


def test_a_hand_over_lights_one_station_not_two() -> None:
    def duty(ident: str, station: str, state: DutyState) -> Duty:
        return Duty(ident, station, None, 0.0, 60.0, state=state)

    duties = [
        duty("S1#1", "S1", DutyState.ON_STATION),
        duty("S1#2", "S1", DutyState.ON_STATION),  # the relief, overlapping
        duty("S2#1", "S2", DutyState.OUTBOUND),
    ]
    assert stations_lit(duties) == 1
