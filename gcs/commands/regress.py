"""`skylamp regress SUITE_DIR [--junit FILE] [--exact]`: fly every scenario of a suite on the
SITL, with its field realism on unless ``--exact``."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from gcs.sitl.regress import CaseResult

STOPPABLE = True
HELP = "scripted SITL regression: fly each scenario of a folder, judge it, print a table"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("suite", metavar="SUITE_DIR", help="folder of scenario *.json files")
    parser.add_argument("--junit", metavar="FILE", help="also write JUnit XML here")
    parser.add_argument("-o", "--runs-dir", metavar="DIR",
                        help="keep the run folders here (default: a temporary folder)")  # fmt: skip
    parser.add_argument("-k", metavar="TEXT", dest="only",
                        help="only scenarios whose name contains TEXT")  # fmt: skip
    parser.add_argument("--realtime", action="store_true",
                        help="threads and loopback sockets at each case's speed instead of "
                        "the lockstep virtual clock (docs/simulation.md)")  # fmt: skip
    parser.add_argument("--seeds", metavar="A-B", type=seed_range,
                        help="fly every case once per SITL seed A..B (or one seed N) instead "
                        "of its expect.seed")  # fmt: skip
    parser.add_argument("--exact", action="store_true",
                        help="fly without the SITL's field realism (exact moves, no drift) "
                        "except where a case's own expect.field asks for it; realism is on by "
                        "default, seeded by each case's seed (docs/sitl.md)")  # fmt: skip
    parser.add_argument("--field", action="store_true",
                        help="field realism on (the default; for older command lines)")  # fmt: skip


def seed_range(text: str) -> tuple[int, ...]:
    """``N`` or ``A-B`` (inclusive) as the seeds to fly."""
    lo, sep, hi = text.partition("-")
    try:
        a, b = int(lo), int(hi) if sep else int(lo)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a seed N or a range A-B") from None
    if a < 0 or b < a or b - a >= 1000:
        raise argparse.ArgumentTypeError(f"{text!r}: want 0 <= A <= B, at most 1000 seeds")
    return tuple(range(a, b + 1))


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from gcs.sitl.regress import load_suite, reseeded, run_case, write_junit
    from planner.errors import SkylampError

    cases = load_suite(Path(args.suite))
    if args.only:
        cases = [c for c in cases if args.only in c.name]
    if args.exact and args.field:
        raise SkylampError("--exact and --field contradict each other: give one")
    cases = reseeded(cases, args.seeds, field=not args.exact)
    console = Console()
    results: list[CaseResult] = []
    with tempfile.TemporaryDirectory(prefix="skylamp-regress-") as tmp:
        runs_dir = Path(args.runs_dir) if args.runs_dir else Path(tmp)
        for case in cases:
            if args.stop.is_set():
                console.print(f"stopped ({args.stop.reason}): {len(cases) - len(results)} "
                              "scenarios not run")  # fmt: skip
                break
            r = run_case(case, runs_dir, realtime=args.realtime, stop=args.stop)
            mark = "[green]PASS[/]" if r.passed else "[red]FAIL[/]"
            console.print(f"{mark} {case.name} ({r.wall_s:.1f} s)")
            results.append(r)
    table = Table(title=f"skylamp regress {args.suite}", title_justify="left")
    for col in ("scenario", "result", "light min", "asked min", "sorties", "wall s", "why"):
        table.add_column(col, justify="left" if col in ("scenario", "result", "why") else "right")
    for r in results:
        why = "; ".join(r.failures) if r.failures else (f"refused: {r.error}" if r.error else "")
        table.add_row(
            r.case.name,
            "[green]pass[/]" if r.passed else "[red]FAIL[/]",
            f"{r.light_delivered_s / 60:.1f}",
            f"{r.light_asked_s / 60:.1f}",
            str(r.sorties),
            f"{r.wall_s:.1f}",
            why[:90],
        )
    console.print(table)
    failed = sum(1 for r in results if not r.passed)
    console.print(f"{len(results) - failed}/{len(results)} scenarios passed")
    if args.junit:
        write_junit(results, Path(args.junit))
        console.print(f"JUnit XML: {args.junit}")
    if args.stop.is_set():
        return 130
    return 1 if failed else 0
