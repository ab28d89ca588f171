"""What the embedded SITL recorded of a run: the verdict judged from it, its per-drone traces
and command records written to the run folder, and its counters."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from gcs.dispatch import landing_floor_pct
from gcs.orchestrator import RunResult

if TYPE_CHECKING:
    from pathlib import Path

    from gcs.embedded import EmbeddedStack
    from gcs.verdict import DroneEvidence, MotionTotals, UserNeed, Verdict
    from planner.mission import MissionItem
    from planner.plan import Plan


def user_needs(plan: Plan) -> list[UserNeed]:
    from gcs.verdict import UserNeed
    from planner.scenario import LightModel

    model = plan.scenario.model
    lux = model.light is LightModel.LUX
    return [
        UserNeed(
            u.id,
            u.x_m,
            u.y_m,
            *model.user_range_m(u),
            u.duration_s,
            target_lx=model.target_lx(u) if lux else None,
        )  # fmt: skip
        for u in plan.scenario.users
    ]


def mission_route(
    plan: Plan, items: Sequence[MissionItem], pad_xy_m: tuple[float, float]
) -> list[tuple[float, float, float]]:
    """The points (scene metres, height above the base) a mission flies through, from a drone
    on the ground at ``pad_xy_m``: the takeoff's own climb, each positional item, the return
    to launch at the height it is flown, the landing."""
    from planner.geo import geo_to_enu
    from planner.mission import (
        MAV_CMD_NAV_LAND,
        MAV_CMD_NAV_LOITER_TIME,
        MAV_CMD_NAV_RETURN_TO_LAUNCH,
        MAV_CMD_NAV_TAKEOFF,
        MAV_CMD_NAV_WAYPOINT,
    )
    from planner.tello import TAKEOFF_HEIGHT_M

    bx, by = plan.scenario.base
    px, py = pad_xy_m
    points = [(px, py, 0.0)]

    def scene_xy(item: MissionItem) -> tuple[float, float]:
        e, n, _ = geo_to_enu(plan.scenario.origin, item.x_lat, item.y_lon)
        return e + bx, n + by

    for item in items:
        x, y, h = points[-1]
        if item.command == MAV_CMD_NAV_TAKEOFF:
            points += [(px, py, TAKEOFF_HEIGHT_M), (px, py, item.z_alt)]
        elif item.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME):
            points.append((*scene_xy(item), item.z_alt))
        elif item.command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            points.append((px, py, h))
        elif item.command == MAV_CMD_NAV_LAND:
            where = scene_xy(item) if item.x_lat or item.y_lon else (x, y)
            points += [(*where, h), (*where, 0.0)]
    return points


def motion_budgets(
    plan: Plan, result: RunResult, drones: Sequence[DroneEvidence]
) -> dict[str, MotionTotals]:
    """What each drone's launched duties need it to fly (:func:`gcs.verdict.route_motion`),
    keyed like the evidence (``drone<sysid>``)."""
    from gcs.dispatch import duty_mission
    from gcs.verdict import MotionTotals, route_motion

    pads = {}
    for d in drones:
        x0, y0 = (d.trace[0].x_m, d.trace[0].y_m) if d.trace else (0.0, 0.0)
        pads[d.name] = (x0 + d.scene_offset_m[0], y0 + d.scene_offset_m[1])
    out: dict[str, MotionTotals] = {d.name: MotionTotals() for d in drones}
    for duty in result.duties:
        if duty.vehicle is None or duty.launched_at_s is None:
            continue
        name = f"drone{duty.vehicle}"
        items = duty_mission(plan, duty.station_id, duty.light_s)
        route = mission_route(plan, items, pads.get(name, plan.scenario.base))
        out[name] = out.get(name, MotionTotals()) + route_motion(route)
    return out


def judge_embedded(
    plan: Plan,
    stack: EmbeddedStack,
    result: RunResult,
    *,
    gap_tolerance_s: float,
    allow_not_home: tuple[str, ...] = (),
) -> Verdict:
    from gcs.verdict import judge

    model = plan.scenario.model
    drones = stack.evidence(scene_offset_m=plan.scenario.base)
    judged = [d for d in drones if d.name not in allow_not_home]
    verdict = judge(
        user_needs(plan),
        drones,
        tan_alpha=model.tan_alpha,
        reserve_pct=landing_floor_pct(plan),
        gap_tolerance_s=gap_tolerance_s,
        start_s=result.t0_s - 1.0,
        motion_budgets=motion_budgets(plan, result, drones),
        lamp=model.lamp,
    )
    if allow_not_home:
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
