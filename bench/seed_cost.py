"""What a fuzz seed costs outside the lockstep components (docs/simulation.md#cost, round 6).

    python bench/seed_cost.py [--seeds 1,4,7] [--scene three-stations]

Flies the seeds one after another in this process after a warm seed 0, with the garbage
collector as ``skylamp fuzz`` runs it (the shared heap frozen, one collection at each seed's
end), and prints the CPU seconds (``time.process_time``) of each part, a seed: the whole
seed; the lockstep loop (every component, the evidence appends included); the evidence
appends (``EvidenceStream.flush``, inside the loop); the verdict (``judge_embedded``); the
seed's one collection; and what is outside the loop (setup, stack build, verdict, the run
folder's files, the collection). Only those few calls are timed, so the figures carry no
per-message harness cost. One run; compare two trees by running it in each, interleaved.
"""

from __future__ import annotations

import argparse
import collections
import gc
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import gcs.link.mavlink_gcs  # noqa: E402
import gcs.run.pipeline  # noqa: E402
import gcs.sitl.sitl_evidence  # noqa: E402
import sim.lockstep.loop  # noqa: E402
from gcs.commands.fuzz import _resolve  # noqa: E402
from gcs.fuzz import engine  # noqa: E402

PARTS = ("lockstep loop", "station link", "evidence appends", "verdict")


def _timed(owner: Any, name: str, into: dict[str, float], label: str) -> None:
    inner: Callable[..., Any] = getattr(owner, name)

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.process_time()
        try:
            return inner(*args, **kwargs)
        finally:
            into[label] += time.process_time() - t0

    setattr(owner, name, timed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,4,7", help="comma-separated seeds (default 1,4,7)")
    ap.add_argument("--scene", default="three-stations", help="bundled name or scene file")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    scene = _resolve(args.scene)
    acc: dict[str, float] = collections.defaultdict(float)
    _timed(sim.lockstep.loop.Lockstep, "run_until", acc, PARTS[0])
    _timed(gcs.link.mavlink_gcs.GcsLink, "step", acc, PARTS[1])
    _timed(gcs.sitl.sitl_evidence.EvidenceStream, "flush", acc, PARTS[2])
    _timed(gcs.run.pipeline, "judge_embedded", acc, PARTS[3])
    with tempfile.TemporaryDirectory(prefix="bench-seed-cost-") as tmp:
        engine.run_seed(scene, 0, "default", runs_dir=tmp)  # imports, first-call caches
        acc.clear()
        gc.collect()
        gc.freeze()
        total = 0.0
        for seed in seeds:
            t0 = time.process_time()
            gc.disable()
            engine.run_seed(scene, seed, "default", runs_dir=tmp)
            t1 = time.process_time()
            gc.collect()
            acc["collection"] += time.process_time() - t1
            gc.enable()
            total += time.process_time() - t0
        gc.unfreeze()
    n = len(seeds)
    print(f"{scene.name}, seeds {args.seeds}: CPU s a seed (batch GC)")
    print(f"  {total / n:.3f} whole seed")
    for label in (*PARTS, "collection"):
        print(f"  {acc[label] / n:.3f} {label}")
    print(f"  {(total - acc[PARTS[0]]) / n:.3f} outside the loop (setup, verdict, files, GC)")


if __name__ == "__main__":
    main()
