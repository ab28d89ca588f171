"""Do accepted plans hold in the air? Issue 16's measurement, over many seeds of the SITL's
battery spread, judged from the SITL's truth (docs/energy.md#does-the-plan-hold).

Run: ``python bench/plans_hold.py [-j 2] [--seeds 200] [SCENE ...]`` (default: every scene
in ``tests/holds``). Every figure comes from this one run on this machine.

Each scene is planned at the confidence (95 %). A refused scene prints its refusal line and
flies nothing. An accepted scene is flown once per seed on the lockstep harness with exactly
``fleet.size`` SITL drones (:func:`gcs.sitl.holds.fly_seed`); a seed is *dark* when a user
was dark beyond the 2 s tolerance or got less than its time. The claim: at most 5 % of the
seeds are dark. Printed per scene: the seeds flown, the dark seeds (count, share, and the
bound), the mean missing light in those seeds (user-seconds), the worst seed, the seeds whose
verdict failed on any check, and the CPU and wall time per seed. With ``--out FILE`` every
seed's outcome is appended to FILE (JSON lines) as it finishes, so a cut-short run keeps
what it measured; ``--resume`` skips the seeds FILE already holds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict
from pathlib import Path

sys.path[0] = str(Path(__file__).resolve().parents[1])

from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from gcs.sitl.holds import SeedOutcome, fly_seed  # noqa: E402

HOLDS = Path(__file__).resolve().parents[1] / "tests" / "holds"
BOUND = 0.05  # the issue's: users dark beyond tolerance in at most 5 % of the seeds


def _timed(scene: str, seed: int, confidence: float) -> tuple[SeedOutcome, float]:
    c0 = time.process_time()
    out = fly_seed(scene, seed, confidence)
    return out, time.process_time() - c0


def _refusal(scene: str, confidence: float) -> tuple[str | None, float | None]:
    from gcs.run.pipeline import check_servable
    from planner.build import build_plan
    from planner.errors import SkylampError
    from planner.scenario import load_scenario

    plan = build_plan(load_scenario(scene), solver="exact", confidence=confidence)
    try:
        check_servable(plan)
    except SkylampError as exc:
        return str(exc), plan.margin_s
    return None, plan.margin_s


def _load(out: Path | None, scene: str) -> dict[int, SeedOutcome]:
    if out is None or not out.exists():
        return {}
    done: dict[int, SeedOutcome] = {}
    for line in out.read_text().splitlines():
        row = json.loads(line)
        if row.pop("scene") == scene:
            row.pop("cpu_s", None)
            done[row["seed"]] = SeedOutcome(**row)
    return done


def fly_scene(
    scene: str, seeds: range, confidence: float, jobs: int, out: Path | None, resume: bool,
    console: Console,
) -> tuple[list[SeedOutcome], list[float], float]:  # fmt: skip
    done = _load(out, scene) if resume else {}
    todo = [s for s in seeds if s not in done]
    cpu: list[float] = []
    t0 = time.perf_counter()
    with ProcessPoolExecutor(jobs) as pool:
        running: set[Future[tuple[SeedOutcome, float]]] = set()
        queue = list(todo)
        while queue or running:
            while queue and len(running) < jobs:
                running.add(pool.submit(_timed, scene, queue.pop(0), confidence))
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                outcome, cpu_s = fut.result()
                done[outcome.seed] = outcome
                cpu.append(cpu_s)
                if out is not None:
                    with out.open("a") as f:
                        row = {"scene": scene, **asdict(outcome), "cpu_s": round(cpu_s, 2)}
                        f.write(json.dumps(row) + "\n")
                mark = "dark" if outcome.users_dark else "lit"
                verdict = "pass" if outcome.passed else "FAIL"
                console.print(
                    f"  seed {outcome.seed}: {mark}, {outcome.users_dark} users, "
                    f"{outcome.dark_user_s:.1f} user-s, verdict {verdict}",
                    highlight=False,
                )
    wall = time.perf_counter() - t0
    return [done[s] for s in seeds if s in done], cpu, wall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", help="scene files (default: tests/holds/*.json)")
    parser.add_argument("--seeds", type=int, default=200, help="seeds 0..N-1 (default 200)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("-j", "--jobs", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--confidence", type=float, default=0.95)
    parser.add_argument("--out", type=Path, help="append each seed's outcome here (JSON lines)")
    parser.add_argument("--resume", action="store_true", help="skip seeds --out already has")
    args = parser.parse_args()
    console = Console(width=120)
    scenes = args.scenes or sorted(str(p) for p in HOLDS.glob("*.json"))
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    table = Table(title=f"plans that hold at {args.confidence:.0%} confidence, one run")
    for col in ("scene", "plan", "seeds", "dark seeds", f"≤ {BOUND:.0%}?",
                "mean dark user-s (dark seeds)", "worst seed", "verdict failed",
                "CPU s / seed", "wall s"):  # fmt: skip
        table.add_column(col, justify="right" if col != "scene" else "left")
    refusals: list[tuple[str, str]] = []
    for scene in scenes:
        name = Path(scene).stem
        refused, margin = _refusal(scene, args.confidence)
        if refused is not None:
            refusals.append((name, refused))
            table.add_row(name, "refused", "—", "—", "—", "—", "—", "—", "—", "—")
            continue
        console.print(f"{name}: accepted, margin {margin:.0f} s; flying {len(seeds)} seeds")
        outcomes, cpu, wall = fly_scene(scene, seeds, args.confidence, args.jobs, args.out,
                                        args.resume, console)  # fmt: skip
        dark = [o for o in outcomes if o.users_dark]
        n = len(outcomes)
        share = len(dark) / n if n else 0.0
        mean = sum(o.dark_user_s for o in dark) / len(dark) if dark else 0.0
        worst = max(outcomes, key=lambda o: o.dark_user_s, default=None)
        table.add_row(
            name, f"accepted, margin {margin:.0f} s", str(n), f"{len(dark)} ({share:.1%})",
            "yes" if share <= BOUND else "NO", f"{mean:.1f}" if dark else "none",
            f"{worst.seed}: {worst.users_dark} users, {worst.dark_user_s:.1f}"
            if worst is not None and worst.users_dark else "none",
            str(sum(1 for o in outcomes if not o.passed)),
            f"{sum(cpu) / len(cpu):.1f}" if cpu else "—", f"{wall:.0f}",
        )  # fmt: skip
    console.print(table)
    for name, line in refusals:
        console.print(f"{name}: {line}", highlight=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
