"""How far the station's position estimate is from the truth with the SITL's field realism.

    python bench/field_estimate.py [--seeds 1-10] [-j 1] [--scene SCENE.json ...] [--exact]

Flies each field scene (default: ``tests/regress/field-realism.json``, no pads;
``field-pad-home.json``, a mission pad under every launch pad; ``field-station-pad.json``,
launch pads and one under its low station) once per seed on the lockstep embedded stack with
field realism on (``--exact``: off), and each scene that declares ``site.pads`` once more with
them taken away, so the same flights are compared with and without pads. For every
LOCAL_POSITION_NED the bridge sent while its drone hovered at least 0.5 m up, the bridge's
estimate is compared with the SITL's true pose at that simulated instant (its 10 Hz trace,
from the drone's own pad). Prints one row per scene and pads: runs, hover samples, the median,
p95 and worst horizontal error over every seed, how far from its pad the worst drone landed,
and how many runs the verdict (judged from the truth) passed.
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import multiprocessing
import os
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

_HERE = str(Path(__file__).resolve().parent)
sys.path[:] = [p for p in sys.path if str(Path(p or ".").resolve()) != _HERE]
os.environ["MAVLINK20"] = "1"

SUITE = Path(__file__).resolve().parent.parent / "tests" / "regress"
SCENES = ("field-realism.json", "field-pad-home.json", "field-station-pad.json")

Job = tuple[str, bool, dict[str, Any], int, bool, str]
Row = tuple[str, bool, list[float], list[float], bool]


def hover_errors(run_dir: Path) -> tuple[list[float], list[float]]:
    """The horizontal error of every hover sample of LOCAL_POSITION_NED in a run folder's
    telemetry against the SITL's truth (its ``sitl/`` trace), and each flown drone's landing
    distance from its pad (both metres)."""
    from pymavlink import mavutil

    from gcs.sitl.lockstep import LOCKSTEP_EPOCH_S
    from gcs.sitl.sitl_evidence import read_sitl_evidence

    evidence = read_sitl_evidence(run_dir / "sitl", (0.0, 0.0))
    traces = {int(d.name.removeprefix("drone")): list(d.trace) for d in evidence}
    times = {k: [s.time_s for s in tr] for k, tr in traces.items()}
    tlog = mavutil.mavlink_connection(str(run_dir / "telemetry.tlog"), dialect="all")
    errs: list[float] = []
    while (msg := tlog.recv_match(type="LOCAL_POSITION_NED")) is not None:
        tr = traces.get(msg.get_srcSystem())
        if not tr:
            continue
        k = bisect.bisect_left(times[msg.get_srcSystem()], msg._timestamp - LOCKSTEP_EPOCH_S)
        if not 0 < k < len(tr):
            continue
        s, p = tr[k], tr[k - 1]
        if not s.flying or s.height_m < 0.5 or math.hypot(s.x_m - p.x_m, s.y_m - p.y_m) > 0.02:
            continue  # hovering only: a moving drone's sample is skewed by the stamp's timing
        # NED north/east from the drone's home (its pad, where its trace starts) vs x east.
        errs.append(math.hypot(msg.y - (s.x_m - tr[0].x_m), msg.x - (s.y_m - tr[0].y_m)))
    landed = [
        math.hypot(t[-1].x_m - t[0].x_m, t[-1].y_m - t[0].y_m)
        for t in traces.values()
        if any(s.flying for s in t)
    ]
    return errs, landed


def _one(job: Job) -> Row:
    from gcs.sitl.regress import Case, reseeded, run_case

    name, pads, scene, seed, exact, runs = job
    exp = dict(scene["expect"])
    data = {k: v for k, v in scene.items() if k != "expect"}
    (case,) = reseeded([Case(name, SUITE / f"{name}.json", data, exp)], (seed,), field=not exact)
    # Flown as `skylamp regress` flies it (its expect block: speed, drones, tolerances).
    result = run_case(case, Path(runs) / ("pads" if pads else "bare"))
    if result.run_dir is None:
        return name, pads, [], [], False
    errs, landed = hover_errors(Path(result.run_dir))
    return name, pads, errs, landed, result.passed


def _jobs(paths: list[Path], seeds: tuple[int, ...], exact: bool, runs: str) -> list[Job]:
    jobs: list[Job] = []
    for path in paths:
        scene = json.loads(path.read_text())
        variants = [(True, scene)] if scene.get("site", {}).get("pads") else []
        bare = json.loads(json.dumps(scene))
        bare.get("site", {}).pop("pads", None)
        variants.append((False, bare))
        for pads, sc in variants:
            jobs += [(path.stem, pads, sc, seed, exact, runs) for seed in seeds]
    return jobs


def main() -> int:
    from gcs.commands.regress import seed_range

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=seed_range, default=tuple(range(1, 11)))
    ap.add_argument("-j", type=int, default=1, help="runs in parallel")
    ap.add_argument("--scene", type=Path, action="append", help="a scene with an expect block")
    ap.add_argument("--exact", action="store_true", help="the exact SITL model instead")
    args = ap.parse_args()
    paths = args.scene or [SUITE / s for s in SCENES]
    with (
        tempfile.TemporaryDirectory(prefix="bench-field-estimate-") as tmp,
        multiprocessing.get_context("fork").Pool(args.j) as pool,
    ):
        rows = pool.map(_one, _jobs(paths, args.seeds, args.exact, tmp), chunksize=1)
    table: dict[tuple[str, bool], list[Row]] = {}
    for row in rows:
        table.setdefault((row[0], row[1]), []).append(row)
    kind = "exact" if args.exact else "field realism"
    print(f"estimate vs SITL truth, hover samples ({kind}, seeds {args.seeds[0]}-{args.seeds[-1]})")
    print(f"{'scene':20} {'pads':5} {'runs':>4} {'samples':>7} {'median':>8} {'p95':>8} "
          f"{'worst':>8} {'landed worst':>12} {'passed':>6}")  # fmt: skip
    for (name, pads), rs in table.items():
        errs = sorted(e for r in rs for e in r[2])
        landed = max((x for r in rs for x in r[3]), default=math.nan)
        passed = sum(r[4] for r in rs)
        if not errs:
            print(f"{name:20} {'yes' if pads else 'no':5} {len(rs):4} no hover samples")
            continue
        print(f"{name:20} {'yes' if pads else 'no':5} {len(rs):4} {len(errs):7} "
              f"{statistics.median(errs):6.3f} m {errs[int(0.95 * len(errs))]:6.3f} m "
              f"{errs[-1]:6.3f} m {landed:10.3f} m {passed:3}/{len(rs)}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
