"""`skylamp run SCENARIO [--sim N | --mavlink URL]`: plan, fly over MAVLink, keep everyone lit."""

from __future__ import annotations

import argparse
from typing import Any

from gcs import argtypes

STOPPABLE = True
HELP = "plan a scene and fly it over MAVLink: upload missions, start, relieve, land, report"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario JSON or CSV of users (docs/design.md#scenario)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--sim",
        type=argtypes.count(1, 100),
        metavar="N",
        help="start N SITL Tellos and the bridge in-process (default: one per planned sortie)",
    )
    where.add_argument(
        "--mavlink",
        type=argtypes.link_url,
        metavar="URL",
        help="fly the vehicles on this link (pymavlink URL, e.g. udpin:127.0.0.1:14550)",
    )
    add_common(parser, speed_default=None)


_RUN_SPEED_HELP = (
    "clock speed: simulated seconds per wall second (embedded SITL default 20, the pace you "
    "watch it at; with --mavlink it must match the vehicles' clock, default 1)"
)


def add_common(
    parser: argparse.ArgumentParser, *, speed_default: float | None, speed_help: str = ""
) -> None:
    parser.add_argument(
        "--speed",
        type=argtypes.speed,
        default=speed_default,
        metavar="X",
        help=speed_help or _RUN_SPEED_HELP,
    )
    parser.add_argument("-o", "--runs-dir", default="runs", metavar="DIR",
                        help="where run folders go (default runs/)")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="planner seed (default 0)")
    parser.add_argument("--solver", choices=("sa", "exact"), default="sa",
                        help="station centres: the paper's SA (default) or exact")  # fmt: skip
    parser.add_argument("--confidence", type=float, default=0.95,
                        help="plan and forecast batteries at this confidence over the "
                        "fleet's spread (default 0.95; docs/energy.md)")  # fmt: skip
    parser.add_argument("--no-dash", action="store_true", help="plain log lines, no live view")
    parser.add_argument("--timeout", type=argtypes.positive_seconds, default=20.0, metavar="S",
                        help="simulated seconds to wait for the vehicles (default 20)")  # fmt: skip
    parser.add_argument("--realtime", action="store_true",
                        help="embedded SITL on threads and loopback sockets instead of the "
                        "lockstep virtual clock paced to --speed (docs/simulation.md)")  # fmt: skip
    parser.add_argument("--exact", action="store_true",
                        help="embedded SITL without its field realism (move error, drift, "
                        "vision positioning from site.floor_lux, heat, pads), which is on by "
                        "default with the SITL's seed 0 (docs/sitl.md#field-realism)")  # fmt: skip
    parser.add_argument("--field", action="store_true",
                        help="field realism on (the default; for older command lines)")  # fmt: skip
    parser.add_argument("--power-on", choices=("plan", "start"), default="plan",
                        help="when the drones are switched on: plan (the default: first wave "
                        "and spares at the start, each relief when the station cues 'switch "
                        "on drone N', its plan time; the embedded SITL's crew follows the "
                        "cue) or start (all at the start: the station waits for every one); "
                        "docs/tello-field.md#power-on")  # fmt: skip


def _warn(text: str) -> None:
    """A preflight warning, on stderr before anything flies (the run goes on)."""
    import sys

    print(f"skylamp: warning: {text}", file=sys.stderr, flush=True)


def fly(args: argparse.Namespace, scenario: Any, *, mavlink_url: str | None,
        sim_drones: int | None, speed: float, title: str) -> Any:  # fmt: skip
    """Run ``fly_scenario`` with the live dashboard until done or ``args.stop`` is set (the
    run then lands everyone); returns the report."""
    from gcs.run.pipeline import RunOptions, fly_scenario
    from gcs.views.dashboard import Dashboard
    from gcs.views.run_view import run_frame

    holder: dict[str, Any] = {}

    def on_tick(orch: Any) -> None:
        holder["orch"] = orch

    def source() -> Any:
        from gcs.views.dashboard import DashboardFrame

        orch = holder.get("orch")
        if orch is None:
            return DashboardFrame(title, 0.0, [], [], {"status": "connecting"})
        return run_frame(orch, title, orch.events)

    opts = RunOptions(
        runs_dir=args.runs_dir,
        mavlink_url=mavlink_url,
        sim_drones=sim_drones,
        speed=speed,
        seed=args.seed,
        solver=args.solver,
        vehicles_timeout_s=args.timeout,
        on_tick=on_tick,
        stop_event=args.stop,
        realtime=args.realtime,
        # The lockstep run is held to --speed so a person can watch; pacing moves wall
        # time only, the run is the same as an unpaced one.
        pace=None if args.realtime or mavlink_url else speed,
        on_warning=_warn,
        confidence=getattr(args, "confidence", 0.95),
        power_on=getattr(args, "power_on", "plan"),
    )
    if getattr(args, "exact", False) and getattr(args, "field", False):
        from planner.errors import SkylampError

        raise SkylampError("--exact and --field contradict each other: give one")
    if not getattr(args, "exact", False):
        from gcs.sitl.embedded import field_realism

        opts.field = field_realism()
    with Dashboard(source, plain=True if args.no_dash else None):
        report = fly_scenario(scenario, opts)
    return report


def print_summary(report: Any) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    s = report.summary
    table = Table(title=f"skylamp run: {s['scenario']}", title_justify="left")
    for col in ("duty", "station", "vehicle", "state", "launched s", "landed s", "battery %"):
        table.add_column(col, justify="left" if col in ("duty", "state") else "right")
    for d in s["duties"]:
        bat = "—"
        if d["battery_start_pct"] is not None:
            end = "—" if d["battery_end_pct"] is None else f"{d['battery_end_pct']:.0f}"
            bat = f"{d['battery_start_pct']:.0f} → {end}"
        table.add_row(
            d["id"], d["station"], "—" if d["vehicle"] is None else str(d["vehicle"]),
            d["state"], "—" if d["launched_s"] is None else f"{d['launched_s']:.0f}",
            "—" if d["landed_s"] is None else f"{d['landed_s']:.0f}", bat,
        )  # fmt: skip
    console.print(table)
    lines = [f"run folder: {report.run_dir.path}",
             f"report (open in a browser): {report.run_dir.path / 'report.html'}"]  # fmt: skip
    if "users_lit" in s:
        lines.append(
            f"users lit {s['users_lit']}/{s['users']}; light delivered "
            f"{s['light_delivered_min']:.1f} of {s['light_asked_min']:.1f} user-minutes asked"
        )
    else:
        lines.append(f"light asked {s['light_asked_min']:.1f} user-minutes (not judged: no SITL)")
    if s.get("lux"):

        def margin(item: tuple[str, dict[str, Any]]) -> float:
            got = item[1]["min_lx"]
            return -1.0 if got is None else got / item[1]["target_lx"]

        uid, lx = min(s["lux"].items(), key=margin)
        got = "never lit" if lx["min_lx"] is None else f"{lx['min_lx']:.1f} lx at least"
        lines.append(f"light in lux: least margin user {uid}, {got} for {lx['target_lx']:g} lx "
                     "asked (per user in summary.json)")  # fmt: skip
    lines.append(f"sorties flown {s['sorties_flown']} (planned {s['sorties_planned']}); "
                 f"vehicles lost {len(s['lost'])}")  # fmt: skip
    landing = ", ".join(
        f"{k} {v:.0f}%" for k, v in s["battery_at_landing_pct"].items() if v is not None
    )
    lines.append(f"battery at landing: {landing or '—'}")
    if "passed" in s:
        verdict = "PASS" if s["passed"] else "FAIL: " + "; ".join(s["failures"])
        lines.append(f"verdict (from the SITL's record): {verdict}")
    for line in lines:
        console.print(line, soft_wrap=True, highlight=False)


def run(args: argparse.Namespace) -> int:
    speed = args.speed if args.speed is not None else (1.0 if args.mavlink else 20.0)
    report = fly(args, args.scenario, mavlink_url=args.mavlink, sim_drones=args.sim,
                 speed=speed, title=f"skylamp run {args.scenario}")  # fmt: skip
    print_summary(report)
    if report.result.interrupted:
        return 130
    if report.verdict is not None and not report.verdict.passed:
        return 1
    return 0
