"""`skylamp report RUN_DIR`: a run's verdict recomputed from its folder, or battery, height and
command-timeline figures from a flight log; either way ``report.html`` written again."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rich.console import Console
from rich.table import Table

from gcs.views.html_report import write_html_report
from gcs.views.report import write_report

HELP = (
    "a run's verdict recomputed from its folder (skylamp run --sim), or figures and a summary "
    "from a flight log (skylamp fly)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "run_dir",
        metavar="RUN_DIR",
        help="a run folder: verdict_inputs.json and sitl/, or flight.jsonl",
    )


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{value:.0f}"


def _verdict(run_dir: Path) -> int:
    """Judge a simulated run from its folder alone (a killed run too); exit 1 if it fails."""
    from gcs.sitl.sitl_evidence import recompute_verdict

    verdict = recompute_verdict(run_dir)
    console = Console()
    table = Table(title=f"{run_dir}: verdict recomputed from the SITL evidence")
    table.add_column("check")
    table.add_column("ok")
    table.add_column("detail")
    for c in verdict.checks:
        table.add_row(c.name, "yes" if c.ok else "NO", c.detail)
    console.print(table)
    out = run_dir / "verdict_recomputed.json"
    out.write_text(json.dumps(verdict.as_dict(), indent=2) + "\n", encoding="utf-8")
    # soft_wrap: a path is printed whole, however narrow the terminal, so it can be copied.
    console.print(f"verdict: {'PASS' if verdict.passed else 'FAIL'} "
                  f"({verdict.users_lit}/{len(verdict.users)} users lit); wrote {out}",
                  soft_wrap=True)  # fmt: skip
    console.print(f"wrote {write_html_report(run_dir)}", soft_wrap=True)
    return 0 if verdict.passed else 1


def run(args: argparse.Namespace) -> int:
    from gcs.sitl.sitl_evidence import VERDICT_INPUTS

    run_dir = Path(args.run_dir)
    if (run_dir / VERDICT_INPUTS).is_file() and not (run_dir / "flight.jsonl").is_file():
        return _verdict(run_dir)
    summary, written = write_report(args.run_dir)
    console = Console()
    table = Table(title=f"{args.run_dir}: {summary.duration_s:.1f} s")
    for col in ("drone", "serial", "commands", "errors", "retries", "inferred",
                "battery start→end (min) %", "max h m"):  # fmt: skip
        table.add_column(col)
    for d in summary.drones.values():
        h = "—" if d.max_height_cm is None else f"{d.max_height_cm / 100:.2f}"
        table.add_row(
            str(d.drone), d.serial, str(d.commands), str(d.errors), str(d.retries),
            str(d.inferred),
            f"{_pct(d.battery_start_pct)}→{_pct(d.battery_end_pct)} ({_pct(d.battery_min_pct)})",
            h,
        )  # fmt: skip
    console.print(table)
    for e in summary.warnings:
        console.print(f"[{e.get('t_s', 0):8.1f}] {e.get('level')}: {e.get('text', e.get('event'))}")
    for path in written:
        console.print(f"wrote {path}", soft_wrap=True)
    console.print(f"wrote {write_html_report(args.run_dir)}", soft_wrap=True)
    return 0
