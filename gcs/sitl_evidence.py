"""What the embedded SITL recorded of a run: the verdict judged from it, its per-drone traces
and command records written to the run folder, and its counters."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import TYPE_CHECKING, Any

from gcs.dispatch import landing_floor_pct
from gcs.orchestrator import RunResult

if TYPE_CHECKING:
    from pathlib import Path

    from gcs.embedded import EmbeddedStack
    from gcs.pipeline import RunOptions
    from gcs.verdict import UserNeed, Verdict
    from planner.plan import Plan


def user_needs(plan: Plan) -> list[UserNeed]:
    from gcs.verdict import UserNeed

    model = plan.scenario.model
    return [
        UserNeed(u.id, u.x_m, u.y_m, *model.level_range_m(u.level), u.duration_s)
        for u in plan.scenario.users
    ]


def judge_embedded(
    plan: Plan, stack: EmbeddedStack, result: RunResult, options: RunOptions
) -> Verdict:
    from gcs.verdict import judge

    model = plan.scenario.model
    drones = stack.evidence(scene_offset_m=plan.scenario.base)
    judged = [d for d in drones if d.name not in options.allow_not_home]
    verdict = judge(
        user_needs(plan),
        drones,
        tan_alpha=model.tan_alpha,
        reserve_pct=landing_floor_pct(plan),
        gap_tolerance_s=options.gap_tolerance_s,
        start_s=result.t0_s - 1.0,
    )
    if options.allow_not_home:
        # Lost drones land where the link died: judge "landed at base" on the others only.
        home = judge([], judged, tan_alpha=model.tan_alpha, reserve_pct=landing_floor_pct(plan),
                     start_s=result.t0_s - 1.0)  # fmt: skip
        checks = tuple(
            next(c for c in home.checks if c.name == "landed at base")
            if c.name == "landed at base"
            else c
            for c in verdict.checks
        )
        verdict = dataclasses.replace(verdict, checks=checks)
    return verdict


def write_sitl_evidence(folder: Path, stack: EmbeddedStack) -> None:
    """The SITL's own record and trace per drone, so a verdict can be re-checked later."""
    folder.mkdir(exist_ok=True)
    for d in stack.evidence():
        with open(folder / f"{d.name}_trace.csv", "w", encoding="utf-8") as f:
            f.write("time_s,x_m,y_m,height_m,yaw_deg,battery_pct,flying,lamp_on\n")
            for t in d.trace:
                row = (f"{t.time_s:.2f}", f"{t.x_m:.3f}", f"{t.y_m:.3f}", f"{t.height_m:.3f}",
                       f"{t.yaw_deg:.1f}", f"{t.battery_pct:.2f}", str(int(t.flying)),
                       str(int(t.lamp_on)))  # fmt: skip
                f.write(",".join(row) + "\n")
        with open(folder / f"{d.name}_record.jsonl", "w", encoding="utf-8") as f:
            for c in d.record:
                f.write(json.dumps({"time_s": round(c.time_s, 3), "text": c.text,
                                    "delivered": c.delivered, "executed": c.executed,
                                    "reply": c.reply}) + "\n")  # fmt: skip


def sitl_stats(stack: EmbeddedStack) -> dict[str, Any]:
    """What the SITL saw per drone: datagrams received, lost by faults, motions run."""
    out: dict[str, Any] = {}
    for d in stack.evidence():
        out[d.name] = {
            "commands": len(d.record),
            "commands_dropped": sum(1 for c in d.record if not c.delivered),
            "replies_dropped": sum(1 for r in d.replies if r.dropped),
            "motions": sum(1 for c in d.record if c.executed),
        }
    return out


def sitl_track_samples(
    stack: EmbeddedStack, base: tuple[float, float], t0_s: float, period_s: float = 0.5
) -> dict[str, list[Any]]:
    """The SITL's own pose traces (with lamp and flying), in run seconds, thinned."""
    from gcs.rundir import TrackSample

    out: dict[str, list[Any]] = {}
    for i, d in enumerate(stack.evidence()):
        rows: list[Any] = []
        last = -math.inf
        for t in d.trace:
            if t.time_s < t0_s - 1.0 or t.time_s - last < period_s:
                continue
            last = t.time_s
            rows.append(TrackSample(t.time_s - t0_s, t.x_m + base[0], t.y_m + base[1],
                                    t.height_m, t.battery_pct, t.lamp_on, t.flying))  # fmt: skip
        out[f"vehicle{i + 1}"] = rows
    return out
