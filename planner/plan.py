"""From a scenario to a lighting plan: stations, heights, sorties, drones.

``build_plan(scenario, solver="exact"|"sa", seed=0)``:

1. **Cover** (``planner.cover``): the fewest stations such that every user is within
   ``h_hi·tan α`` of its station and the station's height fits all its users' level ranges;
   with a proven lower bound and whether the count is optimal.
2. **Place** each station: the exact minimum enclosing circle of its users (``planner.mec``),
   then as low as its farthest user allows, ``h = max(h_lo, D_max / tan α) ≤ h_hi`` (lower is
   brighter). The paper's simulated annealing (``planner.anneal``) runs too, so the plan
   always reports its gap to the exact optimum: on every multi-user station with
   ``solver="sa"``, whose centres are then the ones flown, and on the ``SA_SCORED_STATIONS``
   largest with ``solver="exact"`` (``solver.sa_stations`` lists them). A station where SA's
   circle would not fit the height range keeps the exact centre (``solver.fallback``).
3. **Relief** (``planner.relief``): sorties that keep each station lit for its longest user's
   duration, and the drone numbers that fly them. A sortie lands with at least
   ``model.min_landing_pct`` = the Tello's auto-land level (10 %) + ``reserve_pct``.

A station's ``level`` is the brightest (lowest) level among its users; its height lies in
every one of its users' ranges. :meth:`Plan.to_json` gives ``plan.json`` with a stable key order
(``docs/design.md#plan`` plus ``base``, ``origin``, ``users``, ``fleet`` and per-station details).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from planner.anneal import anneal
from planner.cover import CoverUser, cover
from planner.errors import SkylampError
from planner.geo import enu_to_geo
from planner.illuminance import Source, illuminance_lx, redundant_stations, uniformity
from planner.mec import farthest_distance_m, minimum_enclosing_circle
from planner.relief import Sortie, StationTask, schedule_relief
from planner.scenario import LightModel, Scenario, User
from planner.tello import AUTO_LAND_BATTERY_PCT, TAKEOFF_HEIGHT_M
from planner.timeline import SortieProfile, sortie_profile

__all__ = [
    "Plan",
    "PlanError",
    "SolverReport",
    "Sortie",
    "Station",
    "StationSA",
    "battery_trace",
    "build_plan",
    "write_outputs",
]

SOLVERS = ("exact", "sa")
SA_SCORED_STATIONS = 8
_HEIGHT_TOL_M = 1e-6


class PlanError(SkylampError):
    """A plan that cannot be made from this scenario (bad solver, unservable station)."""


@dataclass(frozen=True)
class StationSA:
    """The simulated annealing result for one station, scored against the exact circle."""

    center: tuple[float, float]
    radius_m: float
    exact_radius_m: float
    evaluations: int
    trace: tuple[tuple[float, float, float], ...]  # (T, current f, best f) per temperature

    @property
    def ran(self) -> bool:
        """False where SA was not run (a single user, or not among the stations scored)."""
        return self.evaluations > 0

    @property
    def excess_m(self) -> float:
        return max(0.0, self.radius_m - self.exact_radius_m)

    @property
    def gap_pct(self) -> float | None:
        """SA's radius above the exact one, in percent; None for a single-user station."""
        if self.exact_radius_m <= 0.0:
            return None
        return 100.0 * self.excess_m / self.exact_radius_m


@dataclass(frozen=True)
class Station:
    """One hover point and the sorties that keep it lit."""

    id: str
    center: tuple[float, float]
    altitude_m: float
    radius_m: float  # lit radius h·tan α
    level: int
    users: tuple[str, ...]
    farthest_user_m: float
    height_range_m: tuple[float, float]
    light_from_s: float
    light_until_s: float
    sorties: tuple[Sortie, ...]
    dark: tuple[tuple[float, float], ...]
    profile: SortieProfile
    sa: StationSA

    @property
    def dark_s(self) -> float:
        return sum(b - a for a, b in self.dark)


@dataclass(frozen=True)
class SolverReport:
    """Which placement was flown, SA's worst gap to the exact optimum and the time spent."""

    name: str
    sa_gap_pct: float | None
    sa_excess_m: float
    time_ms: float
    seed: int
    cover_method: str
    fallback: tuple[str, ...] = ()


@dataclass(frozen=True)
class Plan:
    """The whole lighting plan; ``scenario`` is kept so outputs can draw and geolocate."""

    scenario: Scenario
    stations: tuple[Station, ...]
    uavs_required: int
    stations_lower_bound: int
    stations_optimal: bool
    solver: SolverReport

    @property
    def dark_s(self) -> float:
        return sum(s.dark_s for s in self.stations)

    @property
    def fully_lit(self) -> bool:
        return all(not s.dark for s in self.stations)

    @property
    def uavs(self) -> tuple[int, ...]:
        return tuple(sorted({so.uav for st in self.stations for so in st.sorties}))

    @property
    def end_s(self) -> float:
        return max((so.land_s for st in self.stations for so in st.sorties), default=0.0)

    def sorties_of(self, uav: int) -> list[tuple[Station, Sortie]]:
        """The sorties drone ``uav`` flies, in takeoff order, with their stations."""
        found = [(st, so) for st in self.stations for so in st.sorties if so.uav == uav]
        return sorted(found, key=lambda p: p[1].takeoff_s)

    def geo(self, x_m: float, y_m: float, up_m: float = 0.0) -> tuple[float, float, float]:
        """Latitude, longitude, altitude AMSL of a scene point: ``origin`` is the base's."""
        bx, by = self.scenario.base
        return enu_to_geo(self.scenario.origin, x_m - bx, y_m - by, up_m)

    def station_of(self, user_id: str) -> Station:
        for st in self.stations:
            if user_id in st.users:
                return st
        raise KeyError(user_id)

    def sources(self) -> list[Source]:
        """Every station's lamp as planned: centre and hover height."""
        return [Source(st.center[0], st.center[1], st.altitude_m) for st in self.stations]

    def illuminance_lx(self, user_id: str) -> float:
        """The light the plan gives ``user_id`` (lux) with every station lit at once."""
        u = self.scenario.user(user_id)
        return illuminance_lx(self.scenario.model.lamp, self.sources(), u.x_m, u.y_m)

    def uniformity(self, station: Station) -> float:
        """EN 1838's max:min ratio of the planned light over the station's users."""
        return uniformity([self.illuminance_lx(uid) for uid in station.users])

    def to_json(self) -> dict[str, Any]:
        return _plan_json(self)

    def write_json(self, path: str | Path) -> Path:
        p = Path(path)
        p.write_text(json.dumps(self.to_json(), indent=2, allow_nan=False) + "\n")
        return p


@dataclass(frozen=True)
class _Placed:
    """A station before numbering and relief: its users, centre and height."""

    members: list[User]
    center: tuple[float, float]
    farthest_user_m: float
    altitude_m: float
    height_range_m: tuple[float, float]
    sa: StationSA
    # Longest need this station's light serves: its members', and, in the lux model, users
    # of dropped stations whose light it helps add up (planner.illuminance).
    serves_s: float = 0.0


def _height_range(scenario: Scenario, users: list[User]) -> tuple[float, float]:
    lows, highs = zip(*(scenario.model.user_range_m(u) for u in users), strict=True)
    return max(lows), min(highs)


def _station_height(d_max_m: float, h_range: tuple[float, float], tan_a: float) -> float | None:
    h = max(h_range[0], d_max_m / tan_a)
    if h > h_range[1] + _HEIGHT_TOL_M:
        return None
    return min(h, h_range[1])


def _drop_overlapping(placed: list[_Placed], scenario: Scenario) -> list[_Placed]:
    """Lux model: drop stations whose users the others' summed light already reaches.

    A dropped station's users join the station that gives each of them the most light, and
    every station that adds to such a user's light stays lit for that user's duration.
    """
    model = scenario.model
    sources = [Source(p.center[0], p.center[1], p.altitude_m) for p in placed]
    users = [u for p in placed for u in p.members]
    targets = [model.target_lx(u) for u in users]
    gone = set(redundant_stations(model.lamp, sources, [(u.x_m, u.y_m) for u in users], targets))
    if not gone:
        return placed
    kept = [k for k in range(len(placed)) if k not in gone]
    members = {k: list(placed[k].members) for k in kept}
    serves = {k: placed[k].serves_s for k in kept}
    for k in sorted(gone):
        for u in placed[k].members:
            light = {j: illuminance_lx(model.lamp, (sources[j],), u.x_m, u.y_m) for j in kept}
            members[max(kept, key=lambda j: (light[j], -j))].append(u)
            for j in kept:
                if light[j] > 0.0:
                    serves[j] = max(serves[j], u.duration_s)
    out = []
    for k in kept:
        p = placed[k]
        far = max(math.hypot(u.x_m - p.center[0], u.y_m - p.center[1]) for u in members[k])
        out.append(replace(p, members=members[k], farthest_user_m=far, serves_s=serves[k]))
    return out


def _sa_scored(groups: tuple[tuple[int, ...], ...], solver: str) -> set[int]:
    """Which stations SA runs on: all of them for ``solver="sa"``; else the largest few.

    A single-user station has nothing to anneal (its circle has radius 0). With the exact
    solver SA only scores the placement, and at ~0.1 s a station (the paper's fixed 91,700
    evaluations) it runs on the :data:`SA_SCORED_STATIONS` stations with the most users.
    """
    multi = [g for g, grp in enumerate(groups) if len(grp) >= 2]
    if solver == "sa":
        return set(multi)
    multi.sort(key=lambda g: (-len(groups[g]), g))
    return set(multi[:SA_SCORED_STATIONS])


def build_plan(scenario: Scenario, solver: str = "exact", seed: int = 0) -> Plan:
    """Plan ``scenario``: fewest stations, exact or SA placement, relief schedule."""
    if solver not in SOLVERS:
        raise PlanError(f"solver: {solver!r} is not one of {', '.join(SOLVERS)}")
    model = scenario.model
    tan_a = model.tan_alpha
    users = list(scenario.users)
    t0 = time.perf_counter()
    cov = cover(
        [CoverUser(u.x_m, u.y_m, *model.user_range_m(u)) for u in users],
        tan_a,
    )

    placed: list[_Placed] = []
    fallback: list[str] = []
    scored = _sa_scored(cov.groups, solver)
    for g, group in enumerate(cov.groups):
        members = [users[i] for i in sorted(group)]
        pts = np.array([(u.x_m, u.y_m) for u in members], dtype=np.float64)
        h_range = _height_range(scenario, members)
        mec = minimum_enclosing_circle(pts, seed=seed)
        center = (float(mec.center[0]), float(mec.center[1]))
        if g in scored:
            sa_run = anneal(pts, seed=seed)
            sa = StationSA(
                center=(float(sa_run.center[0]), float(sa_run.center[1])),
                radius_m=farthest_distance_m(sa_run.center, pts),
                exact_radius_m=mec.radius_m,
                evaluations=sa_run.evaluations,
                trace=tuple(tuple(map(float, row)) for row in sa_run.trace),  # type: ignore[misc]
            )
        else:
            sa = StationSA(center, mec.radius_m, mec.radius_m, 0, ())
        d_max = farthest_distance_m(center, pts)
        h = _station_height(d_max, h_range, tan_a)
        if solver == "sa" and sa.ran:
            h_sa = _station_height(sa.radius_m, h_range, tan_a)
            if h_sa is not None:
                center, d_max, h = sa.center, sa.radius_m, h_sa
            else:
                fallback.append(str(len(placed)))
        if h is None:  # the cover promised a fit; a miss is a bug, not a user error
            raise AssertionError(f"group {group} does not fit {h_range} at r={d_max}")
        serves = max(u.duration_s for u in members)
        placed.append(_Placed(members, center, d_max, h, h_range, sa, serves))
    if model.light is LightModel.LUX and len(placed) > 1:
        placed = _drop_overlapping(placed, scenario)
    time_ms = (time.perf_counter() - t0) * 1000.0

    # Stable station numbering: nearest the base first, then by position.
    bx, by = scenario.base
    order = sorted(
        range(len(placed)),
        key=lambda k: (
            round(math.hypot(placed[k].center[0] - bx, placed[k].center[1] - by), 6),
            round(placed[k].center[0], 6),
            round(placed[k].center[1], 6),
        ),
    )
    placed = [placed[k] for k in order]
    fallback_ids = tuple(f"S{order.index(int(k)) + 1}" for k in fallback)

    tasks = []
    for k, p in enumerate(placed):
        profile = sortie_profile(
            scenario.base, p.center, p.altitude_m, model.speed_mps, model.energy
        )
        tasks.append(StationTask(f"S{k + 1}", profile, p.serves_s))
    schedules = schedule_relief(
        tasks,
        battery_j=model.energy.battery_j,
        reserve_pct=model.min_landing_pct,
        handover_s=model.handover_s,
        recharge_s=scenario.fleet.recharge_s,
        first_battery_pct=scenario.fleet.battery_pct,
        fleet_size=scenario.fleet.size,
        idle_w=model.energy.avionics_w,
    )

    stations = []
    for p, task, sched in zip(placed, tasks, schedules, strict=True):
        stations.append(
            Station(
                id=task.station_id,
                center=p.center,
                altitude_m=p.altitude_m,
                radius_m=p.altitude_m * tan_a,
                level=min(u.level for u in p.members),
                users=tuple(u.id for u in p.members),
                farthest_user_m=p.farthest_user_m,
                height_range_m=p.height_range_m,
                light_from_s=sched.light_from_s,
                light_until_s=sched.light_until_s,
                sorties=sched.sorties,
                dark=sched.dark,
                profile=task.profile,
                sa=p.sa,
            )
        )
    gaps = [s.sa.gap_pct for s in stations if s.sa.ran and s.sa.gap_pct is not None]
    report = SolverReport(
        name=solver,
        sa_gap_pct=max(gaps) if gaps else None,
        sa_excess_m=max(s.sa.excess_m for s in stations),
        time_ms=time_ms,
        seed=seed,
        cover_method=cov.method,
        fallback=fallback_ids,
    )
    uavs = {so.uav for st in stations for so in st.sorties}
    plan = Plan(
        scenario=scenario,
        stations=tuple(stations),
        uavs_required=len(uavs),
        stations_lower_bound=int(cov.lower_bound),
        stations_optimal=bool(cov.optimal),
        solver=report,
    )
    if model.light is LightModel.LUX:
        _check_uniformity(plan)
    return plan


def _check_uniformity(plan: Plan) -> None:
    """EN 1838's max:min limit over each station's users: 10:1 where a user's task is
    high-risk (level 1), else 40:1 (docs/lighting.md)."""
    for st in plan.stations:
        limit = 10.0 if st.level == 1 else 40.0
        ratio = plan.uniformity(st)
        if ratio > limit:
            raise PlanError(
                f"station {st.id}: light uniformity {ratio:.1f}:1 exceeds EN 1838's {limit:g}:1"
            )


# --- plan.json --------------------------------------------------------------------------------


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
        "height_range_m": [_r(st.height_range_m[0]), _r(st.height_range_m[1])],
        "distance_m": _r(st.profile.distance_m),
        "geo": {"lat": round(lat, 8), "lon": round(lon, 8), "alt": _r(alt)},
        "light_from_s": _r(st.light_from_s, 2),
        "light_until_s": _r(st.light_until_s, 2),
        "dark_s": _r(st.dark_s, 2),
        "dark": [[_r(a, 2), _r(b, 2)] for a, b in st.dark],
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
        "sorties": [_sortie_json(so) for so in st.sorties],
    }


def _plan_json(plan: Plan) -> dict[str, Any]:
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
            "sufficient": plan.fully_lit,
            "dark_s": _r(plan.dark_s, 2),
        },
        "solver": {
            "name": plan.solver.name,
            "sa_gap_pct": None if plan.solver.sa_gap_pct is None else _r(plan.solver.sa_gap_pct, 5),
            "sa_excess_m": _r(plan.solver.sa_excess_m, 6),
            "time_ms": _r(plan.solver.time_ms, 2),
            "seed": plan.solver.seed,
            "cover_method": plan.solver.cover_method,
            "sa_stations": [s.id for s in plan.stations if s.sa.ran],
            "fallback": list(plan.solver.fallback),
        },
    }


def write_outputs(
    plan: Plan, out_dir: str | Path, *, figures: bool = True, lamp: bool = True
) -> list[Path]:
    """Write ``plan.json``, ``flight.txt``, ``missions/`` and ``figures/`` into ``out_dir``."""
    from planner.flight_text import write_flight_text
    from planner.qgc import write_missions

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        written = [plan.write_json(out / "plan.json")]
        written.append(write_flight_text(plan, out / "flight.txt", lamp=lamp))
        written += write_missions(plan, out / "missions")
        if figures:
            from planner.figures import write_figures

            written += write_figures(plan, out / "figures")
    except OSError as exc:
        where = exc.filename if exc.filename else str(out)
        raise PlanError(f"-o {str(out)!r}: cannot write {where} ({exc.strerror})") from None
    return written


def battery_trace(plan: Plan, uav: int) -> list[tuple[float, float]]:
    """Forecast battery (time s, percent) of drone ``uav`` at every phase boundary.

    On the ground it drains slowly (avionics, powered on) from 0 s, or from 100 % at the end
    of a recharge, to its ``battery_start_pct`` at takeoff.
    """
    from planner.timeline import phase_energy_j

    sc = plan.scenario
    energy = sc.model.energy
    points: list[tuple[float, float]] = []
    ready_s, ready_pct = 0.0, sc.fleet.battery_pct
    for station, so in plan.sorties_of(uav):
        points.append((ready_s, ready_pct))
        t, pct = so.takeoff_s, so.battery_start_pct
        points.append((t, pct))
        for phase in station.profile.phases(so.light_s):
            t += phase.duration_s
            pct -= 100.0 * phase_energy_j(phase, energy) / energy.battery_j
            points.append((t, pct))
        ready_s, ready_pct = so.land_s + sc.fleet.recharge_s, 100.0
    return points
