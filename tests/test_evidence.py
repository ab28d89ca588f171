"""Issue #19: a `skylamp run --sim` killed with -9 keeps the SITL's record and trace, and
`skylamp report RUN_DIR` judges the run from its folder alone."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs.sitl.sitl_evidence import recompute_verdict
from tests.procs import reaped, stop

pytestmark = pytest.mark.loopback

ROOT = Path(__file__).resolve().parents[1]
SCENE = {"name": "kill9", "users": [
    {"id": "u1", "x": 3.0, "y": 4.0, "level": 1, "duration_s": 40},
    {"id": "u2", "x": -4.0, "y": 3.0, "level": 1, "duration_s": 40},
]}  # fmt: skip


def skylamp(*args: str, cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", *args], cwd=cwd, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1"),
    )  # fmt: skip


def flying_rows(run_dir: Path) -> int:
    n = 0
    for trace in (run_dir / "sitl").glob("*_trace.csv"):
        n += sum(
            1 for line in trace.read_text().splitlines()[1:] if line.endswith((",1,0", ",1,1"))
        )
    return n


def test_kill_9_mid_flight_keeps_evidence_and_report_recomputes_the_verdict(
    tmp_path: Path,
) -> None:
    (tmp_path / "scene.json").write_text(json.dumps(SCENE))
    proc = skylamp("run", "scene.json", "--sim", "2", "--speed", "20", "--no-dash", "-o", "runs",
                   cwd=tmp_path)  # fmt: skip
    with reaped(proc):
        deadline = time.monotonic() + 120
        run_dir = None
        while run_dir is None or flying_rows(run_dir) < 20:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no flying sample reached the run folder"
            found = sorted((tmp_path / "runs").glob("*-kill9"))
            run_dir = found[0] if found else None
            time.sleep(0.05)  # polling a file another process writes
        stop(proc, signal.SIGKILL, 30)
    assert proc.returncode == -signal.SIGKILL
    assert not (run_dir / "verdict.json").exists()  # killed before the end
    assert flying_rows(run_dir) >= 20
    assert any(line for line in (run_dir / "sitl" / "drone1_record.jsonl").read_text().splitlines())
    report = skylamp("report", str(run_dir), cwd=tmp_path)
    out, err = report.communicate(timeout=120)
    assert report.returncode in (0, 1), err  # judged (a cut-short run fails), not an error
    assert "verdict:" in out and "Traceback" not in err
    recomputed = json.loads((run_dir / "verdict_recomputed.json").read_text())
    assert {c["name"] for c in recomputed["checks"]} >= {"landed at base"}


def test_a_finished_run_recomputes_to_the_same_light(tmp_path: Path) -> None:
    (tmp_path / "scene.json").write_text(json.dumps(SCENE))
    proc = skylamp("run", "scene.json", "--sim", "2", "--speed", "20", "--no-dash", "-o", "runs",
                   cwd=tmp_path)  # fmt: skip
    out, err = proc.communicate(timeout=300)
    (run_dir,) = sorted((tmp_path / "runs").glob("*-kill9"))
    assert (run_dir / "verdict.json").exists(), err
    original = json.loads((run_dir / "verdict.json").read_text())
    again = recompute_verdict(run_dir).as_dict()
    by_id = {u["id"]: u for u in again["users"]}
    for u in original["users"]:
        assert abs(by_id[u["id"]]["delivered_s"] - u["delivered_s"]) < 0.5, (u, by_id[u["id"]])
    checks = {c["name"]: c["ok"] for c in again["checks"]}
    for c in original["checks"]:
        if c["name"] in checks:
            assert checks[c["name"]] == c["ok"], c
