"""The regression scenes with the SITL's field realism on, over many seeds, judged from truth.

    python bench/field_regress.py [--seeds 1-10] [-k field-] [-j 2] [--exact]

Flies every case of ``tests/regress`` (or those whose name contains ``-k``) once per seed on
the lockstep embedded stack with field realism forced on (``--exact``: off, the cases' own
``expect.field`` aside), exactly as ``skylamp regress --field --seeds A-B`` does, and prints
one line per run (light delivered / asked from the SITL's true pose, the worst landing offset
of a drone from its own launch pad, the failures) and a summary per scene.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

_HERE = str(Path(__file__).resolve().parent)
sys.path[:] = [p for p in sys.path if str(Path(p or ".").resolve()) != _HERE]
os.environ["MAVLINK20"] = "1"

SUITE = Path(__file__).resolve().parent.parent / "tests" / "regress"


def _landing_m(run_dir: str | None) -> float | None:
    """The worst distance of a flown drone's last true pose from its first (its pad)."""
    if run_dir is None:
        return None
    from gcs.sitl.sitl_evidence import read_sitl_evidence

    worst: float | None = None
    for d in read_sitl_evidence(Path(run_dir) / "sitl", (0.0, 0.0)):
        tr = list(d.trace)
        if tr and any(s.flying for s in tr):
            off = math.hypot(tr[-1].x_m - tr[0].x_m, tr[-1].y_m - tr[0].y_m)
            worst = off if worst is None else max(worst, off)
    return worst


def _one(job: tuple[Any, str]) -> tuple[str, str, bool, float, float | None, str]:
    from gcs.sitl.regress import run_case

    case, runs = job
    r = run_case(case, Path(runs))
    land = _landing_m(r.run_dir)
    why = "; ".join(r.failures) if r.failures else (f"refused: {r.error}" if r.error else "")
    return case.name, case.path.stem, r.passed, r.light_pct, land, why


def main() -> int:
    from gcs.commands.regress import seed_range
    from gcs.sitl.regress import load_suite, reseeded

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=seed_range, default=tuple(range(1, 11)))
    ap.add_argument("-k", default="", help="only cases whose name contains this")
    ap.add_argument("-j", type=int, default=1, help="runs in parallel")
    ap.add_argument("--exact", action="store_true", help="realism only where a case asks")
    args = ap.parse_args()
    cases = [c for c in load_suite(SUITE) if args.k in c.name]
    jobs = reseeded(cases, args.seeds, field=not args.exact)
    with (
        tempfile.TemporaryDirectory(prefix="bench-field-") as tmp,
        multiprocessing.get_context("fork").Pool(args.j) as pool,
    ):
        rows = pool.map(_one, [(c, tmp) for c in jobs], chunksize=1)
    by_scene: dict[str, list[tuple[bool, float, float | None]]] = {}
    for name, scene, ok, pct, land, why in rows:
        land_s = "-" if land is None else f"{land:.2f} m"
        print(
            f"{'PASS' if ok else 'FAIL'} {name:34} lit {pct:5.1f}%  landed {land_s:7}  {why[:110]}"
        )
        by_scene.setdefault(scene, []).append((ok, pct, land))
    print()
    total = 0
    for scene, rs in by_scene.items():
        passed = sum(ok for ok, _, _ in rs)
        total += passed
        lit = [p for _, p, _ in rs]
        lands = [x for _, _, x in rs if x is not None]
        worst = f"{max(lands):.2f} m" if lands else "-"
        print(f"{scene:28} {passed:2}/{len(rs)} passed, lit min {min(lit):5.1f}%, "
              f"landed worst {worst}")  # fmt: skip
    print(f"{total}/{len(rows)} runs passed ({'exact' if args.exact else 'field realism'}, "
          f"seeds {args.seeds[0]}-{args.seeds[-1]})")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
