"""`skylamp plan SCENARIO`: plan a lighting scene and write the plan, flight text and missions."""

from __future__ import annotations

import argparse
import contextlib
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rich.table import Table

    from planner.plan import Plan

PLAN_FILES = ("plan.json", "flight.txt", "missions", "figures")
HELP = "plan a scene: stations, heights, relief sorties; write plan.json, flight.txt, missions"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario JSON or CSV of users (docs/design.md#scenario)")
    parser.add_argument(
        "-o", "--out", metavar="DIR", help="output folder (default: out/<scenario name>)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed for SA and Welzl (default 0)")
    parser.add_argument(
        "--solver",
        choices=("exact", "sa"),
        default="exact",
        help="station centres: exact minimum enclosing circle (default) or the paper's SA",
    )
    parser.add_argument(
        "--model",
        choices=("paper", "lux"),
        help="light model: the paper's height bands or lux targets (docs/lighting.md); "
        "default: the scenario's model.light",
    )
    parser.add_argument(
        "--confidence",
        type=float,
        default=0.95,
        help="plan so every sortie holds with this probability over the fleet's battery "
        "spread (default 0.95; docs/energy.md)",
    )
    parser.add_argument("--no-figures", action="store_true", help="skip DIR/figures/*.png")
    parser.add_argument(
        "--force", action="store_true", help="overwrite a plan already in the output folder"
    )
    parser.add_argument(
        "--no-lamp", action="store_true", help="flight.txt without `EXT led` (Tello EDU, no TT)"
    )


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from planner.errors import SkylampError
    from planner.scenario import LightModel, load_scenario, safe_file_name, with_light_model

    t0 = time.perf_counter()
    scenario = load_scenario(args.scenario)
    if args.model:
        scenario = with_light_model(scenario, LightModel(args.model))
    out = Path(args.out) if args.out else Path("out") / safe_file_name(scenario.name)
    existing = [n for n in PLAN_FILES if out.is_dir() and (out / n).exists()]
    if existing and not args.force:
        raise SkylampError(
            f"{out}: already holds a plan ({', '.join(existing)}); --force to overwrite"
        )
    from planner.build import build_plan  # numpy/scipy only once input is valid
    from planner.outputs import write_outputs

    with _progress(len(scenario.users)) as tell:
        plan = build_plan(scenario, solver=args.solver, seed=args.seed,
                          confidence=args.confidence, progress=tell)  # fmt: skip
        tell("writing", 1.0)
        written = write_outputs(plan, out, figures=not args.no_figures, lamp=not args.no_lamp)
    elapsed_ms = (time.perf_counter() - t0) * 1000.0

    console = Console()
    table = Table(title=f"skylamp plan: {scenario.name}", title_justify="left")
    for col in (
        "station",
        "users",
        "level",
        "alt m",
        "lit r m",
        "far m",
        "min lx",
        "base m",
        "sorties",
        "UAVs",
        "dark s",
        "margin s",
    ):
        table.add_column(col, justify="left" if col == "station" else "right")
    for st in plan.stations:
        table.add_row(
            st.id,
            str(len(st.users)),
            str(st.level),
            f"{st.altitude_m:.2f}",
            f"{st.radius_m:.2f}",
            f"{st.farthest_user_m:.2f}",
            f"{min(plan.illuminance_lx(uid) for uid in st.users):.1f}",
            f"{st.profile.distance_m:.1f}",
            str(len(st.sorties)),
            ",".join(str(u) for u in sorted({so.uav for so in st.sorties})),
            f"{st.dark_s:.0f}" if st.dark else "0",
            f"{st.margin_s:.0f}",
        )
    console.print(table)
    console.print(_power_on_table(plan))
    gap = plan.solver.sa_gap_pct
    optimal = "proven optimal" if plan.stations_optimal else "not proven optimal"
    fleet = scenario.fleet.size
    lines = [
        f"stations {len(plan.stations)} (lower bound {plan.stations_lower_bound}, {optimal}, "
        f"{plan.solver.cover_method})",
        "components decided by: " + ", ".join(f"{how} {n}" for how, n in plan.solver.cover_decided),
        f"UAVs required {plan.uavs_required}"
        + (f" of fleet {fleet}" if fleet is not None else "")
        + f", {_count(sum(len(s.sorties) for s in plan.stations), 'sortie')}, "
        f"mission ends at {plan.end_s:.0f} s",
        f"solver {plan.solver.name}: SA gap to exact "
        + ("n/a (single-user stations)" if gap is None else f"{gap:.4f} %")
        + f", placement {plan.solver.time_ms:.1f} ms, total {elapsed_ms:.0f} ms",
        f"confidence {plan.drain.confidence:g}: drain ×{plan.drain.factor:.3f} "
        f"(σ {scenario.fleet.spread_sigma:g} per drone, {plan.drain.sorties} sorties), "
        f"least margin {plan.margin_s:.0f} s",
    ]
    model = scenario.model
    worst = min(scenario.users, key=lambda u: plan.illuminance_lx(u.id) / model.target_lx(u))
    got, asked = plan.illuminance_lx(worst.id), model.target_lx(worst)
    lines.append(
        f"light ({model.light.value} model, {model.lamp.intensity_cd:g} cd lamp): least margin "
        f"user {worst.id}, {got:.1f} lx planned for {asked:g} lx asked ({got / asked:.1f}×)"
    )
    if plan.solver.fallback:
        lines.append(f"SA circle too large, exact centre kept: {', '.join(plan.solver.fallback)}")
    for line in lines:
        console.print(line, highlight=False)
    from planner.clearance import MIN_CLEARANCE_M
    from planner.preflight import fence_warnings, field_warnings, pad_warnings

    warnings = fence_warnings(plan) + field_warnings(scenario, plan) + pad_warnings(scenario, plan)
    for warning in warnings:
        console.print(f"[bold yellow]warning:[/] {warning}", highlight=False)

    close = [st for st in plan.stations if st.clearance_m < MIN_CLEARANCE_M]
    for st in close[:_MAX_NAMED]:  # a landing in place there could hit someone
        console.print(
            f"[bold yellow]{st.id} hovers {st.clearance_m:.2f} m from the nearest user[/]: "
            f"no point {MIN_CLEARANCE_M:g} m clear of everyone lights its users",
            highlight=False,
        )
    if len(close) > _MAX_NAMED:
        console.print(
            f"[bold yellow]… and {len(close) - _MAX_NAMED} more stations[/] closer than "
            f"{MIN_CLEARANCE_M:g} m to a user (clearance_m in plan.json)",
            highlight=False,
        )
    if not plan.fully_lit:
        dark = ", ".join(f"{s.id} {s.dark_s:.0f} s" for s in plan.stations if s.dark)
        console.print(
            f"[bold red]fleet too small:[/] stations go dark ({dark}); "
            f"{plan.dark_s:.0f} s unlit in total",
            highlight=False,
        )
        from gcs.run.pipeline import refusal_line

        console.print(f"[bold red]{refusal_line(plan)}[/]", highlight=False)
    console.print(f"wrote {_count(len(written), 'file')} to {out}/", highlight=False)
    return 0


_MAX_NAMED = 10  # stations named one by one in a warning; the rest are counted

_STAGES = {
    "cover": "covering users with the fewest stations",
    "placing": "placing stations (centre, height, clearance)",
    "relief": "scheduling reliefs",
    "writing": "writing plan, flight text, missions and figures",
}


@contextlib.contextmanager
def _progress(n_users: int) -> Iterator[Callable[[str, float], None]]:
    """Where a long plan is, on stderr, while it runs; nothing when stderr is not a terminal
    (piped, in a script) or the scene is small."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    err = Console(stderr=True)
    if not err.is_terminal or n_users < 500:
        yield lambda stage, fraction: None
        return
    bar = Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                   console=err, transient=True)  # fmt: skip
    task = bar.add_task(_STAGES["cover"], total=1.0)
    with bar:

        def tell(stage: str, fraction: float) -> None:
            bar.update(task, description=_STAGES.get(stage, stage), completed=fraction)

        yield tell


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def _power_on_table(plan: Plan) -> Table:
    """When the operator switches each drone on (planner.power_on): just before its launch."""
    from rich.table import Table

    from planner.power_on import POWER_ON_LEAD_S, power_on_schedule

    table = Table(
        title=f"switch on: {POWER_ON_LEAD_S:.0f} s before each drone's first launch "
        "(advice; docs/tello-field.md#power-on)",
        title_justify="left",
    )
    for col in ("drone", "first sortie", "switch on s", "launch s"):
        table.add_column(col, justify="right")
    for p in power_on_schedule(plan):
        table.add_row(
            str(p.uav),
            f"{p.station_id} #{p.sortie + 1}",
            "0 (start)" if p.first_wave else f"{p.power_on_s:.0f}",
            f"{p.launch_s:.0f}",
        )
    return table
