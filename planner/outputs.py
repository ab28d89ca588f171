"""The plan's files: ``plan.json``, ``flight.txt``, ``missions/`` and ``figures/``.

:func:`plan_json` gives ``plan.json`` with a stable key order (``docs/design.md#plan`` plus
``base``, ``origin``, ``users``, ``fleet`` and per-station details); :func:`write_outputs`
writes every file of a plan into one folder, each by its own writer module.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from planner.flight_text import write_flight_text
from planner.plan import Plan, PlanError, Sortie, Station
from planner.power_on import POWER_ON_LEAD_S, power_on_schedule
from planner.qgc import write_missions
from planner.tello import AUTO_LAND_BATTERY_PCT, TAKEOFF_HEIGHT_M

__all__ = ["plan_json", "write_outputs", "write_plan_json"]


def _r(value: float, digits: int = 3) -> float:
    v = round(float(value), digits)
    return 0.0 if v == 0 else v  # no "-0.0" in the file


def _finite(value: float, digits: int = 3) -> float | None:
    return _r(value, digits) if math.isfinite(value) else None  # JSON has no infinity


def _sortie_json(so: Sortie) -> dict[str, Any]:
    return {
        "uav": so.uav,
        "takeoff_s": _r(so.takeoff_s, 2),
        "on_station_s": _r(so.on_station_s, 2),
        "off_station_s": _r(so.off_station_s, 2),
        "land_s": _r(so.land_s, 2),
        "energy_j": _r(so.energy_j, 1),
        "battery_start_pct": _r(so.battery_start_pct, 2),
        "battery_end_pct": _r(so.battery_end_pct, 2),
    }


def _flight_json(plan: Plan, st: Station, k: int) -> dict[str, Any]:
    try:
        f = plan.flight(st.id, k)
    except KeyError:
        return {}
    return {
        "pad": [_r(f.geometry.pad[0]), _r(f.geometry.pad[1])],
        "layer_m": _r(f.geometry.layer_m),
        "at_hold_s": _r(f.at_hold_s, 2),
        "move_in_s": _r(f.move_in_s, 2),
        "takeoff_shift_s": _r(f.shift_s, 2),
        "relieves_uav": f.relieves,
        "swap_dark_s": None if f.swap_dark_s is None else _r(f.swap_dark_s, 2),
    }


def _hold_json(plan: Plan, st: Station) -> dict[str, Any]:
    f = next((f for f in plan.flights if f.station_id == st.id), None)
    if f is None:
        return {}
    g = f.geometry
    return {"hold": [_r(g.hold[0]), _r(g.hold[1])], "exit": [_r(g.exit[0]), _r(g.exit[1])]}


def _separation_json(plan: Plan) -> dict[str, Any]:
    """The rule, the layers, any conflict left between the planned tracks (none, by
    construction: the list is the check) and the worst modelled swap darkness."""
    from planner.deconflict import DEFAULT_RULE, first_conflict

    rule = DEFAULT_RULE
    tracks = [f.track for f in plan.flights]
    conflicts = [
        c.describe()
        for i, a in enumerate(tracks)
        for b in tracks[i + 1 :]
        if (c := first_conflict(rule, a, b)) is not None
    ]
    swaps = [f.swap_dark_s for f in plan.flights if f.swap_dark_s is not None]
    return {
        "rule": {
            "horizontal_m": rule.horizontal_m,
            "vertical_m": rule.vertical_m,
            "downwash_radius_m": rule.downwash_radius_m,
            "downwash_depth_m": rule.downwash_depth_m,
        },
        "layers_m": [_r(z) for z in plan.layers_m],
        "conflicts": conflicts,
        "max_swap_dark_s": _r(max(swaps), 2) if swaps else None,
        "time_ms": _r(plan.paths_ms, 2),
    }


def _station_json(plan: Plan, st: Station) -> dict[str, Any]:
    lat, lon, alt = plan.geo(st.center[0], st.center[1], st.altitude_m)
    light = st.sorties[0].light_s if st.sorties else 0.0
    cycle = st.profile.cycle(light)
    return {
        "id": st.id,
        "center": [_r(st.center[0]), _r(st.center[1])],
        "altitude_m": _r(st.altitude_m),
        "radius_m": _r(st.radius_m),
        "level": st.level,
        "users": list(st.users),
        "farthest_user_m": _r(st.farthest_user_m),
        "clearance_m": _r(st.clearance_m) if math.isfinite(st.clearance_m) else None,
        "height_range_m": [_r(st.height_range_m[0]), _r(st.height_range_m[1])],
        "distance_m": _r(st.profile.distance_m),
        "geo": {"lat": round(lat, 8), "lon": round(lon, 8), "alt": _r(alt)},
        "light_from_s": _r(st.light_from_s, 2),
        "light_until_s": _r(st.light_until_s, 2),
        "dark_s": _r(st.dark_s, 2),
        "dark": [[_r(a, 2), _r(b, 2)] for a, b in st.dark],
        "margin_s": _r(st.margin_s, 2) if math.isfinite(st.margin_s) else None,
        "position_margin_m": _r(st.margin_m),
        "position_margin_wanted_m": _r(st.margin_wanted_m),
        "cycle_s": {
            "t_off_s": _r(cycle.t_off_s, 2),
            "t_deploy_s": _r(cycle.t_deploy_s, 2),
            "t_light_s": _r(cycle.t_light_s, 2),
            "t_back_s": _r(cycle.t_back_s, 2),
            "t_land_s": _r(cycle.t_land_s, 2),
            "total_s": _r(cycle.total_s, 2),
        },
        "uniformity": _finite(plan.uniformity(st)),
        "sa": {
            "center": [_r(st.sa.center[0], 4), _r(st.sa.center[1], 4)],
            "radius_m": _r(st.sa.radius_m, 5),
            "exact_radius_m": _r(st.sa.exact_radius_m, 5),
            "gap_pct": None if not st.sa.ran or st.sa.gap_pct is None else _r(st.sa.gap_pct, 5),
            "evaluations": st.sa.evaluations,
        },
        **_hold_json(plan, st),
        "sorties": [
            {**_sortie_json(so), **_flight_json(plan, st, k)} for k, so in enumerate(st.sorties)
        ],
    }


def _power_on_json(plan: Plan) -> dict[str, Any]:
    # Added in round 4; readers of older plans find no key and keep switching all on at 0.
    return {
        "lead_s": _r(POWER_ON_LEAD_S, 3),
        "drones": [
            {
                "uav": p.uav,
                "station": p.station_id,
                "sortie": p.sortie,
                "power_on_s": _r(p.power_on_s, 2),
                "launch_s": _r(p.launch_s, 2),
            }
            for p in power_on_schedule(plan)
        ],
    }


def plan_json(plan: Plan) -> dict[str, Any]:
    sc = plan.scenario
    m = sc.model
    lux = {u.id: plan.illuminance_lx(u.id) for u in sc.users}
    return {
        "scenario": sc.name,
        "model": {
            "light": m.light.value,
            "half_angle_deg": _r(m.half_angle_deg, 6),
            "levels": {str(k): [_r(lo), _r(hi)] for k, (lo, hi) in sorted(m.levels_m.items())},
            "battery_j": _r(m.energy.battery_j, 1),
            "reserve_pct": _r(m.reserve_pct, 3),
            "auto_land_pct": AUTO_LAND_BATTERY_PCT,
            "min_landing_pct": _r(m.min_landing_pct, 3),
            "speed_mps": _r(m.speed_mps, 3),
            "handover_s": _r(m.handover_s, 3),
            "lamp_w": _r(m.energy.lamp_w, 3),
            "hover_w": _r(m.energy.hover_w, 3),
            "takeoff_height_m": TAKEOFF_HEIGHT_M,
            "recharge_s": _r(sc.fleet.recharge_s, 3),
            "lamp_cd": _r(m.lamp.intensity_cd, 3),
            "lamp_beam_deg": _r(m.lamp.beam_half_angle_deg, 6),
            "levels_lx": {str(k): _r(v, 4) for k, v in sorted(m.levels_lx.items())},
        },
        "base": [_r(sc.base[0]), _r(sc.base[1])],
        "origin": {"lat": sc.origin.lat_deg, "lon": sc.origin.lon_deg, "alt": sc.origin.alt_m},
        "users": [
            {
                "id": u.id,
                "x": _r(u.x_m),
                "y": _r(u.y_m),
                "level": u.level,
                "duration_s": _r(u.duration_s, 3),
                "station": plan.station_of(u.id).id,
                "target_lx": _r(m.target_lx(u), 4),
                "illuminance_lx": _r(lux[u.id], 4),
            }
            for u in sc.users
        ],
        "stations": [_station_json(plan, st) for st in plan.stations],
        "uavs_required": plan.uavs_required,
        "stations_lower_bound": plan.stations_lower_bound,
        "stations_optimal": plan.stations_optimal,
        "fleet": {
            "size": sc.fleet.size,
            "battery_pct": _r(sc.fleet.battery_pct, 3),
            "firmware": sc.fleet.firmware.value,
            "sufficient": plan.fully_lit,
            "dark_s": _r(plan.dark_s, 2),
            "spread_sigma": _r(sc.fleet.spread_sigma, 4),
        },
        "confidence": {
            "level": plan.drain.confidence,
            "sorties": plan.drain.sorties,
            "per_drone_p": _r(plan.drain.per_drone_p, 5),
            "drain_factor": _r(plan.drain.factor, 4),
            "margin_s": _r(plan.margin_s, 2) if math.isfinite(plan.margin_s) else None,
        },
        "separation": _separation_json(plan),
        "power_on": _power_on_json(plan),
        "solver": {
            "name": plan.solver.name,
            "sa_gap_pct": None if plan.solver.sa_gap_pct is None else _r(plan.solver.sa_gap_pct, 5),
            "sa_excess_m": _r(plan.solver.sa_excess_m, 6),
            "time_ms": _r(plan.solver.time_ms, 2),
            "seed": plan.solver.seed,
            "cover_method": plan.solver.cover_method,
            "cover_decided": dict(plan.solver.cover_decided),
            "sa_stations": [s.id for s in plan.stations if s.sa.ran],
            "fallback": list(plan.solver.fallback),
        },
    }


def write_plan_json(plan: Plan, path: str | Path) -> Path:
    p = Path(path)
    p.write_text(json.dumps(plan_json(plan), indent=2, allow_nan=False) + "\n")
    return p


def write_outputs(
    plan: Plan, out_dir: str | Path, *, figures: bool = True, lamp: bool = True
) -> list[Path]:
    """Write ``plan.json``, ``flight.txt``, ``missions/`` and ``figures/`` into ``out_dir``."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        written = [write_plan_json(plan, out / "plan.json")]
        written.append(write_flight_text(plan, out / "flight.txt", lamp=lamp))
        written += write_missions(plan, out / "missions")
        if figures:
            from planner.figures import write_figures

            written += write_figures(plan, out / "figures")
    except OSError as exc:
        where = exc.filename if exc.filename else str(out)
        raise PlanError(f"-o {str(out)!r}: cannot write {where} ({exc.strerror})") from None
    return written
