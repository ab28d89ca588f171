"""`skylamp report RUN_DIR`: battery, height and command-timeline figures from a flight log."""

from __future__ import annotations

import argparse

from rich.console import Console
from rich.table import Table

from gcs.report import write_report

HELP = "figures (battery per drone, height, command timeline) and a summary from a run's log"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run folder with flight.jsonl")


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{value:.0f}"


def run(args: argparse.Namespace) -> int:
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
        console.print(f"wrote {path}")
    return 0
