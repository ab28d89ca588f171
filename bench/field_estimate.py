"""How far the station's position estimate is from the truth with the SITL's field realism.

    python bench/field_estimate.py [--exact] [--scene tests/regress/field-pad-home.json]

Flies ``tests/regress/field-realism.json`` (or ``--scene``: ``field-pad-home.json`` has a
mission pad at the base, where the bridge re-centres before landing) on the lockstep
embedded stack (field realism on, or ``--exact``) and compares, for every
LOCAL_POSITION_NED the bridge sent while its drone hovered at least 0.5 m up, the bridge's
estimate with the SITL's true pose at that simulated instant (its 10 Hz trace). Prints the
sample count, the median, p95 and worst horizontal error, how far from the base the drones
landed, and the run's verdict (judged from the truth).
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import os
import statistics
import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
sys.path[:] = [p for p in sys.path if str(Path(p or ".").resolve()) != _HERE]
os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402

from gcs.run.pipeline import RunOptions, fly_scenario  # noqa: E402
from gcs.sitl.lockstep import LOCKSTEP_EPOCH_S  # noqa: E402
from sim.field import FieldConfig  # noqa: E402

SCENE = Path(__file__).resolve().parent.parent / "tests" / "regress" / "field-realism.json"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--exact", action="store_true", help="the exact SITL model instead")
    ap.add_argument("-o", default="out/bench-field-estimate", help="runs folder")
    ap.add_argument("--scene", type=Path, default=SCENE, help="a scene with an expect block")
    args = ap.parse_args()
    scene = json.loads(args.scene.read_text())
    exp = scene.pop("expect")
    field = None if args.exact else FieldConfig()
    opts = RunOptions(runs_dir=args.o, sim_drones=exp["drones"], sim_seed=exp["seed"],
                      figures=False, field=field)  # fmt: skip
    report = fly_scenario(scene, opts)
    traces = {i + 1: list(ev.trace) for i, ev in enumerate(report.evidence)}
    tlog = mavutil.mavlink_connection(str(report.run_dir.tlog_path), dialect="all")
    errs: list[float] = []
    while (msg := tlog.recv_match(type="LOCAL_POSITION_NED")) is not None:
        tr = traces.get(msg.get_srcSystem())
        if not tr:
            continue
        k = bisect.bisect_left([s.time_s for s in tr], msg._timestamp - LOCKSTEP_EPOCH_S)
        if not 0 < k < len(tr):
            continue
        s, p = tr[k], tr[k - 1]
        if not s.flying or s.height_m < 0.5 or math.hypot(s.x_m - p.x_m, s.y_m - p.y_m) > 0.02:
            continue  # hovering only: a moving drone's sample is skewed by the stamp's timing
        # NED north/east from the drone's home (its pad, where its trace starts) vs x east.
        errs.append(math.hypot(msg.y - (s.x_m - tr[0].x_m), msg.x - (s.y_m - tr[0].y_m)))
    errs.sort()
    # From its own launch pad (where its trace starts), the base's pad or a grid pad.
    landed = [
        math.hypot(t[-1].x_m - t[0].x_m, t[-1].y_m - t[0].y_m)
        for t in traces.values()
        if any(s.flying for s in t)
    ]
    kind = "exact" if args.exact else "field realism"
    print(f"{args.scene.name}, {kind}: {len(errs)} hover samples, "
          f"median {statistics.median(errs):.3f} m, p95 {errs[int(0.95 * len(errs))]:.3f} m, "
          f"worst {errs[-1]:.3f} m; landed {max(landed):.3f} m from its pad at worst; "
          f"verdict passed: {report.verdict is not None and report.verdict.passed}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
