"""`skylamp fuzz [SCENE ...] --seeds N`: fly scenes under seeded fault schedules, judge each
run from the SITL's truth, print one line per failing seed with its replay command."""

from __future__ import annotations

import argparse
import time
from collections import Counter
from importlib import resources
from pathlib import Path
from typing import Any

from planner.errors import SkylampError

STOPPABLE = True
HELP = "fly scenes under seeded random faults, judge every run from the SITL, shrink failures"
BUNDLED = ("three-stations",)


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _faults(text: str) -> tuple[int, ...]:
    if text.strip().lower() == "none":
        return ()
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a list of fault numbers: {text!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gcs.fuzz.schedule import PROFILES

    parser.add_argument("scenes", nargs="*", metavar="SCENE",
                        help="scene JSON (a regression case) or a bundled name "
                        f"({', '.join(BUNDLED)}; the default)")  # fmt: skip
    parser.add_argument("--seeds", type=_count, default=100, metavar="N",
                        help="seeds per scene (default 100)")  # fmt: skip
    parser.add_argument("--seed-start", type=int, default=0, metavar="K",
                        help="first seed (default 0)")  # fmt: skip
    parser.add_argument("--profile", default="default", choices=sorted(PROFILES),
                        help="which faults to draw (default: every kind)")  # fmt: skip
    parser.add_argument("-j", "--jobs", type=_count, default=1, metavar="JOBS",
                        help="runs side by side in worker processes (default 1)")  # fmt: skip
    parser.add_argument("--firmware", choices=("edu", "plain"),
                        help="fly every scene's fleet on this firmware: edu speaks the "
                        "\"Re\" framing, plain does not (default: each scene's "
                        "fleet.firmware)")  # fmt: skip
    parser.add_argument("--junit", metavar="FILE", help="also write JUnit XML here")
    parser.add_argument("--json", metavar="FILE", help="also write one JSON line per seed here")
    parser.add_argument("--faults", type=_faults, metavar="I,J|none",
                        help="keep only these drawn faults (as in replay lines)")  # fmt: skip
    parser.add_argument("--shrink", type=int, default=3, metavar="N",
                        help="shrink the first N failing seeds to their fewest faults "
                        "(default 3; 0: none)")  # fmt: skip
    parser.add_argument("--keep-runs", metavar="DIR",
                        help="keep failing seeds' run folders under DIR")  # fmt: skip
    parser.add_argument("--list", action="store_true",
                        help="print each seed's drawn faults and exit (nothing flies)")  # fmt: skip


def _scene_path(text: str) -> str:
    if text in BUNDLED:
        return text
    if not Path(text).is_file():
        raise SkylampError(f"{text}: no such scene file (bundled: {', '.join(BUNDLED)})")
    return text


def _resolve(name: str) -> Any:
    """A bundled name resolves inside the package; files load as they are."""
    from gcs.fuzz.engine import load_scene

    if name in BUNDLED:
        ref = resources.files("gcs") / "fuzz" / "scenes" / f"{name}.json"
        with resources.as_file(ref) as p:
            scene = load_scene(p)
        from dataclasses import replace

        return replace(scene, case=replace(scene.case, path=Path(name)))
    return load_scene(name)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from gcs.fuzz.engine import (
        BatchOptions,
        SeedResult,
        replay_command,
        result_json,
        run_batch,
        with_firmware,
    )
    from gcs.fuzz.schedule import draw_schedule, profile_named

    names = [_scene_path(s) for s in args.scenes] or [BUNDLED[0]]
    profile_named(args.profile)
    scenes = [_resolve(n) for n in names]
    firmware = args.firmware
    if firmware is not None:
        scenes = [with_firmware(sc, firmware) for sc in scenes]
    console = Console(highlight=False)
    if args.list:
        prof = profile_named(args.profile)
        for sc in scenes:
            for seed in range(args.seed_start, args.seed_start + args.seeds):
                s = draw_schedule(prof, seed, drones=sc.drones, flying=sc.flying,
                                  duration_s=sc.duration_s)  # fmt: skip
                listed = "; ".join(f"[{i}] {f.describe()}" for i, f in enumerate(s.faults))
                console.print(f"{sc.path} seed {seed}: {listed or 'no faults'}", soft_wrap=True)
        return 0
    total = len(scenes) * args.seeds
    done = {"n": 0}
    t0 = time.perf_counter()

    log = open(args.json, "w", encoding="utf-8") if args.json else None  # noqa: SIM115

    def on_result(r: SeedResult) -> None:
        done["n"] += 1
        if log is not None:  # as each seed ends: a long batch stopped half-way keeps its half
            log.write(result_json(r, args.profile, firmware) + "\n")
            log.flush()
        if r.passed:
            return
        v = r.violations[0]
        more = f" (+{len(r.violations) - 1} more)" if len(r.violations) > 1 else ""
        console.print(
            f"[red]FAIL[/] {r.scene} seed {r.seed} [bold]{v.invariant}[/]: {v.detail}{more}"
            f" — replay: {replay_command(r.scene, r.seed, args.profile, r.kept, firmware)}",
            soft_wrap=True,
        )

    fw = f", firmware {firmware}" if firmware else ""
    console.print(f"skylamp fuzz: {total} runs ({len(scenes)} scene(s) × {args.seeds} seeds, "
                  f"profile {args.profile}{fw}, {args.jobs} job(s))")  # fmt: skip
    try:
        results = run_batch(
            scenes,
            BatchOptions(
                seeds=args.seeds, seed_start=args.seed_start, profile=args.profile,
                jobs=args.jobs, kept=args.faults, runs_dir=args.keep_runs,
                keep_runs=bool(args.keep_runs), shrink=max(0, args.shrink),
                on_result=on_result, stop=args.stop, own_gc=True,
            ),
        )  # fmt: skip
    finally:
        if log is not None:
            log.close()
    wall = time.perf_counter() - t0
    if args.stop.is_set():
        console.print(f"stopped ({args.stop.reason}) after {len(results)} of {total} runs")
    for r in results:
        small = r.shrunk
        if small is None or small.kept is None:
            continue
        console.print(
            f"[yellow]shrunk[/] {r.scene} seed {r.seed}: {len(small.kept)} of {r.kept_all} "
            f"faults still break {r.violations[0].invariant} ({small.schedule.describe()}) — "
            f"replay: {replay_command(r.scene, r.seed, args.profile, small.kept, firmware)}",
            soft_wrap=True,
        )
    _summary(console, results, args.profile, wall)
    if args.junit:
        from gcs.fuzz.junit import write_junit

        write_junit(results, Path(args.junit), args.profile)
        console.print(f"JUnit XML: {args.junit}")
    if args.json:
        console.print(f"results: {args.json}")
    if args.stop.is_set():
        return 130
    return 1 if any(not r.passed for r in results) else 0


def _summary(console: Any, results: list[Any], profile: str, wall_s: float) -> None:
    from rich.table import Table

    table = Table(title=f"skylamp fuzz — profile {profile}", title_justify="left")
    for col in ("scene", "seeds", "passed", "failed", "invariants broken", "sim s / wall s"):
        table.add_column(col, justify="left" if col in ("scene", "invariants broken") else "right")
    by_scene: dict[str, list[Any]] = {}
    for r in results:
        by_scene.setdefault(r.scene, []).append(r)
    for scene, rs in by_scene.items():
        failed = [r for r in rs if not r.passed]
        kinds = Counter(v.invariant for r in failed for v in r.violations)
        broken = ", ".join(f"{k} ×{n}" for k, n in kinds.most_common()) or "—"
        run_wall = sum(r.wall_s for r in rs)
        rate = sum(r.sim_s for r in rs) / run_wall if run_wall else 0.0
        bad = f"[red]{len(failed)}[/]" if failed else "0"
        ok = f"[green]{len(rs) - len(failed)}[/]"
        table.add_row(scene, str(len(rs)), ok, bad, broken, f"{rate:.0f}×")
    console.print(table)
    n = len(results)
    n_failed = sum(1 for r in results if not r.passed)
    per_min = 60.0 * n / wall_s if wall_s else 0.0
    console.print(
        f"{n - n_failed}/{n} seeds passed in {wall_s:.1f} s wall ({per_min:.1f} seeds/min)"
    )
