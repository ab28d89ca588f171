"""Power-on benchmark: CPU seconds a three-station fuzz seed costs with every drone switched on
from the start against the drones switched on as the plan says (docs/tello-field.md#power-on).

Run: ``python bench/power_on.py [--seeds A-B] [--modes start,plan]``.
One warm process flies every seed once per mode, the order alternating from seed to seed
(A, B, B, A, ...), so the machine's load falls on both alike; a warm-up seed (99) per mode
comes first. CPU is this process's CPU time (the lockstep path is one thread). It prints each
run and the mean per mode; the first mode is the baseline, measured in the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import tempfile
import time
from typing import Any

from gcs.fuzz import engine

SCENE = "gcs/fuzz/scenes/three-stations.json"


def _scene(base: Any, mode: str) -> Any:
    case = dataclasses.replace(base.case, expect={**base.case.expect, "power_on": mode})
    return dataclasses.replace(base, case=case)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-8", help="A-B (default 1-8)")
    ap.add_argument("--modes", default="start,plan", help="power_on modes (default start,plan)")
    args = ap.parse_args()
    lo, _, hi = args.seeds.partition("-")
    seeds = range(int(lo), int(hi or lo) + 1)
    modes = args.modes.split(",")
    base = engine.load_scene(SCENE)
    scenes = {m: _scene(base, m) for m in modes}
    tmp = tempfile.mkdtemp(prefix="bench-power-on-")
    cpu: dict[str, list[float]] = {m: [] for m in modes}
    try:
        for m in modes:
            engine.run_seed(scenes[m], 99, "default", runs_dir=tmp)  # warm-up
        for k, seed in enumerate(seeds):
            for m in modes if k % 2 == 0 else list(reversed(modes)):
                c0 = time.process_time()
                r = engine.run_seed(scenes[m], seed, "default", runs_dir=tmp)
                c = time.process_time() - c0
                cpu[m].append(c)
                verdict = "PASS" if not r.violations else "FAIL"
                print(f"seed {seed:3d} {m:5s} cpu {c:.2f} s {verdict}", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    first = modes[0]
    for m in modes:
        mean = sum(cpu[m]) / len(cpu[m])
        ratio = sum(cpu[m]) / sum(cpu[first])
        print(
            f"{m}: mean {mean:.3f} CPU s a seed over {len(cpu[m])} seeds ({ratio:.3f} of {first})"
        )


if __name__ == "__main__":
    main()
