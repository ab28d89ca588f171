"""Warnings before takeoff: what in a scene a real Tello's vision positioning cannot handle.

Pure: a scenario and its plan in, one line per warning out (``skylamp run`` and ``skylamp
plan`` print them; a run logs them as ``preflight_warning`` events). The numbers are the
RoboMaster TT manual's (docs/tello-field.md#positioning): the downward vision positioning
(VPS) needs at least 300 lux on the floor, and above 6 m three seconds without it start an
automatic landing. Without a mission pad on its launch pad a drone lands by dead reckoning
(docs/sitl.md#field-realism): :func:`pad_warnings` says which. A station whose band keeps its
farthest user less far inside the lit disc than the position error model asks
(planner.position_error) is named too.
"""

from __future__ import annotations

import math

from planner.plan import Plan
from planner.scenario import GEOFENCE_HEIGHT_M, GEOFENCE_RADIUS_M, Scenario

__all__ = ["VPS_MIN_LUX", "VPS_SAFE_HEIGHT_M", "fence_warnings", "field_warnings", "pad_warnings"]

VPS_MIN_LUX = 300.0
VPS_SAFE_HEIGHT_M = 6.0
MARGIN_SHORT_M = 0.01  # a position margin this much short of the error model's is said


def field_warnings(scenario: Scenario, plan: Plan) -> list[str]:
    """One line per problem the field will pose to this plan (empty: none known)."""
    out: list[str] = []
    lux = scenario.site.floor_lux
    if lux is not None and lux < VPS_MIN_LUX:
        out.append(
            f"site.floor_lux {lux:g} lx is under the {VPS_MIN_LUX:g} lx a Tello's vision "
            "positioning needs: a drone whose floor no lamp lights drifts (attitude mode) and "
            "answers moves with 'error No valid imu'"
        )
    if plan.margin_note:
        out.append(plan.margin_note)
    for st in plan.stations:
        if st.margin_wanted_m - st.margin_m > MARGIN_SHORT_M:
            top = st.altitude_m >= st.height_range_m[1] - 1e-6
            why = f" (its band tops out at {st.height_range_m[1]:g} m)" if top else ""
            out.append(
                f"station {st.id} keeps its farthest user {st.margin_m:.2f} m inside its lit "
                f"disc, short of the {st.margin_wanted_m:.2f} m a Tello's position error asks "
                f"there{why}: a drone that far off leaves that user dark; a mission pad under a "
                "station at most 1.2 m up lets the bridge hold it "
                "(docs/models.md#position-margin)"
            )
        if st.altitude_m > VPS_SAFE_HEIGHT_M:
            out.append(
                f"station {st.id} hovers at {st.altitude_m:.1f} m, above {VPS_SAFE_HEIGHT_M:g} m:"
                " 3 s without vision positioning there start an automatic landing"
            )
    return out


PAD_MATCH_M = 0.3  # a mission pad this close to a launch pad marks it (bridge.tasks)


def pad_warnings(scenario: Scenario, plan: Plan) -> list[str]:
    """The launch pads of the plan's drones with no mission pad on them (``site.pads``): a
    drone lands there where its dead reckoning puts its pad, off by what it flew."""
    pads = scenario.pads_for(len(plan.uavs))
    bare = [
        k + 1
        for k, xy in enumerate(pads)
        if not any(math.dist(xy, (x, y)) <= PAD_MATCH_M for _, x, y in scenario.site.pads)
    ]
    if not bare:
        return []
    which = ", ".join(str(k) for k in bare[:8]) + (f" (+{len(bare) - 8})" if len(bare) > 8 else "")
    return [
        f"launch pad{'s' if len(bare) > 1 else ''} {which} of {len(pads)} ha"
        f"{'ve' if len(bare) > 1 else 's'} no mission pad (site.pads): a Tello lands there "
        "by dead reckoning, off by about 6 % of what it flew (0.3-1 m after a sortie; pads "
        "are 1.25 m apart); a pad m1-m8 on each lands it within 0.3 m"
    ]


def fence_warnings(
    plan: Plan, max_hor_m: float = GEOFENCE_RADIUS_M, max_ver_m: float = GEOFENCE_HEIGHT_M
) -> list[str]:
    """Stations the bridge's geofence (GF_MAX_HOR_DIST, GF_MAX_VER_DIST; its defaults here)
    will refuse at upload: said when the plan is made, not at takeoff."""
    bx, by = plan.scenario.base
    out: list[str] = []
    for st in plan.stations:
        off = math.hypot(st.center[0] - bx, st.center[1] - by)
        if off > max_hor_m:
            out.append(
                f"station {st.id} is {off:.1f} m from the base, beyond the bridge's geofence "
                f"(GF_MAX_HOR_DIST {max_hor_m:g} m): its mission will be refused unless the "
                f"bridge runs with --param GF_MAX_HOR_DIST={math.ceil(off + 1):d}"
            )
        if st.altitude_m > max_ver_m:
            out.append(
                f"station {st.id} hovers at {st.altitude_m:.1f} m, above the bridge's geofence "
                f"(GF_MAX_VER_DIST {max_ver_m:g} m): its mission will be refused unless the "
                f"bridge runs with --param GF_MAX_VER_DIST={math.ceil(st.altitude_m + 1):d}"
            )
    return out
