"""From a scenario to a lighting plan (:class:`planner.plan.Plan`).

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
every one of its users' ranges.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from planner.anneal import anneal
from planner.clearance import MIN_CLEARANCE_M, clear_center
from planner.confidence import (
    DEFAULT_CONFIDENCE,
    LEAVE_MARGIN_PCT,
    DrainQuantile,
    drain_quantile,
)
from planner.cover import Cover, CoverUser, cover
from planner.deconflict import (
    DEFAULT_RULE,
    HoldChoice,
    SortieGeometry,
    layer_heights,
)
from planner.illuminance import Source, illuminance_lx, redundant_stations
from planner.mec import farthest_distance_m, minimum_enclosing_circle
from planner.paths import (
    Flight,
    StationSpot,
    check_station_spacing,
    plan_flights,
    station_holds,
    transit_height_m,
)
from planner.plan import Plan, PlanError, SolverReport, Station, StationSA
from planner.position_error import PAD_HELD_M, PAD_SEEN_MAX_H_M, PAD_UNDER_M, PositionError
from planner.relief import (
    Sortie,
    StationSchedule,
    StationTask,
    dark_intervals,
    schedule_relief,
)
from planner.scenario import LightModel, Scenario, User
from planner.timeline import SortieProfile, flight_profile

__all__ = ["SA_SCORED_STATIONS", "SOLVERS", "build_plan"]

SOLVERS = ("exact", "sa")
SA_SCORED_STATIONS = 8
_HEIGHT_TOL_M = 1e-6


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
    clearance_m: float = math.inf  # to the nearest user of the scene (planner.clearance)
    margin_wanted_m: float = 0.0  # how far inside its disc the position error asks


def _height_range(scenario: Scenario, users: list[User]) -> tuple[float, float]:
    lows, highs = zip(*(scenario.model.user_range_m(u) for u in users), strict=True)
    return max(lows), min(highs)


def _station_height(
    d_max_m: float, h_range: tuple[float, float], tan_a: float, *, highest: bool = False
) -> float | None:
    """The paper: as low as the farthest user allows (lower is brighter). Lux (``highest``):
    as high as every user's target allows — the same light target met with the lowest peak
    and the widest, most even disc (EN 1838's max:min), which "lower is brighter" would spoil
    with a glare spot under every drone."""
    h = max(h_range[0], d_max_m / tan_a)
    if h > h_range[1] + _HEIGHT_TOL_M:
        return None
    return h_range[1] if highest else min(h, h_range[1])


def _wanted_margin_m(
    scenario: Scenario,
    pads: tuple[tuple[float, float], ...],
    serves_s: float,
    center: tuple[float, float],
) -> float:
    """How far inside its disc a station at ``center`` should keep its farthest user: the
    scene's ``model.position_margin_m`` if it sets one, else the error model's
    (planner.position_error) for the route from the farthest pad its fleet launches from
    (a sized fleet's, else two a station: each and its relief) and a hover as long as its
    users' longest need or a full battery's, whichever is shorter."""
    model = scenario.model
    if model.position_margin_m is not None:
        return model.position_margin_m
    route_m = max(math.dist(center, p) for p in pads) if pads else 0.0
    usable = 1.0 - model.min_landing_pct / 100.0
    endurance_s = model.energy.battery_j * usable / model.energy.hover_w
    return PositionError().margin_m(route_m, min(serves_s, endurance_s))


def _pad_under(scenario: Scenario, center: tuple[float, float]) -> bool:
    """A mission pad of the scene (``site.pads``) lies under the hover point."""
    return any(math.dist(center, (x, y)) <= PAD_UNDER_M for _, x, y in scenario.site.pads)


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


def _clear_of_people(
    scenario: Scenario,
    members: list[User],
    everyone: list[tuple[float, float]],
    center: tuple[float, float],
    fit: tuple[float, float],
    h_range: tuple[float, float],
    *,
    highest: bool,
    margin_m: float = 0.0,
) -> tuple[tuple[float, float], float, float, float]:
    """Move the hover point at least MIN_CLEARANCE_M from every user where the cover allows
    (planner.clearance), keeping the members ``margin_m`` inside the highest disc where a
    clear point does; returns the centre, farthest member, height and clearance. People
    first: where only the margin stands in the way, the clear point is taken without it."""
    model = scenario.model
    tan_a = model.tan_alpha
    pts = [(u.x_m, u.y_m) for u in members]
    lit_ok = None
    if model.light is LightModel.LUX:
        h_hi = h_range[1]

        def lit_ok(p: tuple[float, float]) -> bool:
            src = (Source(p[0], p[1], h_hi),)
            return all(illuminance_lx(model.lamp, src, u.x_m, u.y_m) >= model.target_lx(u)
                       for u in members)  # fmt: skip

    reach = h_range[1] * tan_a
    inner = max(0.0, reach - margin_m)
    new, clear_m = clear_center(center, pts, everyone, inner, _with_margin(lit_ok, pts, margin_m),
                                toward=scenario.base)  # fmt: skip
    if clear_m < MIN_CLEARANCE_M and margin_m > 0.0:
        plain, plain_clear = clear_center(center, pts, everyone, reach, lit_ok,
                                          toward=scenario.base)  # fmt: skip
        if plain_clear > clear_m:
            new, clear_m = plain, plain_clear
    if new == center:
        return center, fit[0], fit[1], clear_m
    d_max = max(math.hypot(x - new[0], y - new[1]) for x, y in pts)
    h = _station_height(d_max, h_range, tan_a, highest=highest)
    if h is None:  # cannot happen: the point keeps every member within h_hi·tan α
        return center, fit[0], fit[1], min(math.hypot(x - center[0], y - center[1])
                                           for x, y in everyone)  # fmt: skip
    return new, d_max, h, clear_m


def _with_margin(
    lit_ok: Callable[[tuple[float, float]], bool] | None,
    members: list[tuple[float, float]],
    margin_m: float,
) -> Callable[[tuple[float, float]], bool] | None:
    """The lux model's check that the members are lit from a point, asked of the point
    moved ``margin_m`` away from each member (the drone's position error) in turn: the
    farthest, most dimly lit place the drone may be."""
    if lit_ok is None or margin_m <= 0.0:
        return lit_ok
    check = lit_ok

    def ok(p: tuple[float, float]) -> bool:
        for x, y in members:
            d = math.hypot(p[0] - x, p[1] - y)
            ux, uy = ((p[0] - x) / d, (p[1] - y) / d) if d > 0 else (1.0, 0.0)
            if not check((p[0] + ux * margin_m, p[1] + uy * margin_m)):
                return False
        return True

    return ok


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


def build_plan(
    scenario: Scenario,
    solver: str = "exact",
    seed: int = 0,
    confidence: float = DEFAULT_CONFIDENCE,
    progress: Callable[[str, float], None] | None = None,
) -> Plan:
    """Plan ``scenario``: fewest stations, exact or SA placement, relief schedule made at the
    drain factor its sorties survive with probability ``confidence`` (planner.confidence).

    ``progress(stage, fraction)`` (optional) hears where a long plan is: "cover", "placing"
    (fraction of stations placed), "relief"."""
    tell = progress or _silent
    if not 0.0 < confidence < 1.0:
        raise PlanError(f"confidence: {confidence!r} is not between 0 and 1 (e.g. 0.95)")
    if solver not in SOLVERS:
        raise PlanError(f"solver: {solver!r} is not one of {', '.join(SOLVERS)}")
    model = scenario.model
    t0 = time.perf_counter()
    tell("cover", 0.0)
    cov = cover(
        [CoverUser(u.x_m, u.y_m, *model.user_range_m(u)) for u in scenario.users],
        model.tan_alpha,
    )
    plan = _place_and_schedule(scenario, cov, solver, seed, confidence, tell, t0, margin=True)
    if plan.fully_lit or model.position_margin_m is not None:
        return plan
    # The margin's cost: a higher hover climbs higher and lifts the transit layers over it.
    # A fleet it leaves short is planned without it, and the plan says what it would cost.
    bare = _place_and_schedule(scenario, cov, solver, seed, confidence, tell, t0, margin=False)
    if not bare.fully_lit:
        return plan
    worst = min(plan.stations, key=lambda st: st.margin_s)
    note = (
        f"planned without the position margin: with it, {_fleet_text(scenario)} would leave "
        f"{plan.dark_s:.0f} s dark at {confidence:g} confidence (station {worst.id} margin "
        f"{worst.margin_s:.0f} s)"
    )
    return replace(bare, margin_note=note)


def _fleet_text(scenario: Scenario) -> str:
    size = scenario.fleet.size
    return "the fleet" if size is None else f"fleet.size {size}"


def _place_and_schedule(
    scenario: Scenario,
    cov: Cover,
    solver: str,
    seed: int,
    confidence: float,
    tell: Callable[[str, float], None],
    t0: float,
    *,
    margin: bool,
) -> Plan:
    """Place the cover's stations (with the position margin or without it: each station
    still records the margin it would want) and schedule their relief."""
    model = scenario.model
    tan_a = model.tan_alpha
    users = list(scenario.users)
    placed: list[_Placed] = []
    fallback: list[str] = []
    pads = scenario.pads_for(scenario.fleet.size or 2 * len(cov.groups))
    everyone = [(u.x_m, u.y_m) for u in users]
    scored = _sa_scored(cov.groups, solver)
    for g, group in enumerate(cov.groups):
        if g % 25 == 0:
            tell("placing", g / len(cov.groups))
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
        highest = model.light is LightModel.LUX
        h = _station_height(d_max, h_range, tan_a, highest=highest)
        if solver == "sa" and sa.ran:
            h_sa = _station_height(sa.radius_m, h_range, tan_a, highest=highest)
            if h_sa is not None:
                center, d_max, h = sa.center, sa.radius_m, h_sa
            else:
                fallback.append(str(len(placed)))
        if h is None:  # the cover promised a fit; a miss is a bug, not a user error
            raise AssertionError(f"group {group} does not fit {h_range} at r={d_max}")
        serves = max(u.duration_s for u in members)
        wanted = functools.partial(_wanted_margin_m, scenario, pads, serves)
        center, d_max, h, clear_m = _clear_of_people(
            scenario, members, everyone, center, (d_max, h), h_range, highest=highest,
            margin_m=wanted(center) if margin else 0.0,
        )  # fmt: skip
        # Room for the drone's own position error (planner.position_error): the farthest
        # member stays that far inside the lit disc, as high as the band allows.
        want = wanted(center)
        if model.position_margin_m is None and _pad_under(scenario, center):
            # Held by the pad if the pad camera sees it from there (planner.position_error).
            h_pad = max(h_range[0], (d_max + PAD_HELD_M) / tan_a)
            if h_pad <= min(h_range[1], PAD_SEEN_MAX_H_M) and h_pad >= h - _HEIGHT_TOL_M:
                want = PAD_HELD_M
        if margin:
            h = min(h_range[1], max(h, (d_max + want) / tan_a))
        placed.append(_Placed(members, center, d_max, h, h_range, sa, serves, clear_m, want))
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

    layers = layer_heights(p.altitude_m for p in placed)
    spots = _spots(placed, tan_a)
    check_station_spacing(spots, DEFAULT_RULE)
    holds = station_holds(spots, model.speed_mps, scenario.base, DEFAULT_RULE)
    tell("relief", 1.0)
    # Each sortie is priced as its drone flies it (planner.timeline.flight_profile), on the
    # lowest layer; the paths price it again as placed.
    tasks = _tasks(scenario, placed, spots, holds, transit_height_m(layers))
    drain, schedules = _schedule_at_confidence(scenario, tasks, confidence)
    battery_j = model.energy.battery_j / drain.factor
    t_paths = time.perf_counter()
    flights, moved = _flights(scenario, spots, tasks, schedules, layers, holds, battery_j)
    paths_ms = (time.perf_counter() - t_paths) * 1000.0
    stations = []
    for p, task, sched in zip(placed, tasks, schedules, strict=True):
        new = moved[task.station_id]
        dt = new[0].on_station_s - sched.sorties[0].on_station_s if new else 0.0
        end_dt = new[-1].off_station_s - sched.sorties[-1].off_station_s if new else 0.0
        window = (sched.light_from_s + dt, sched.light_until_s + end_dt)
        lit = [(so.on_station_s, so.off_station_s) for so in new]
        sched = replace(
            sched,
            sorties=new,
            light_from_s=window[0],
            light_until_s=window[1],
            dark=dark_intervals(window, lit),
        )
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
                clearance_m=p.clearance_m,
                margin_wanted_m=p.margin_wanted_m,
                margin_s=_margin_s(
                    sched, task, battery_j, model.min_landing_pct + LEAVE_MARGIN_PCT
                ),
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
        cover_decided=cov.decided,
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
        drain=drain,
        flights=flights,
        layers_m=layers,
        paths_ms=paths_ms,
    )
    if model.light is LightModel.LUX:
        _check_uniformity(plan)
    return plan


def _silent(stage: str, fraction: float) -> None:
    """No one is watching."""


def _schedule_at_confidence(
    scenario: Scenario, tasks: list[StationTask], confidence: float
) -> tuple[DrainQuantile, list[StationSchedule]]:
    """The relief schedule at the drain factor its own sorties survive with ``confidence``.

    Draining ``k`` times faster in percent is the same as a battery of ``battery_j / k``
    (the reserve and the idle draw are percentages of it too). The quantile depends on the
    number of sorties, which depends on the quantile: iterate until the count holds (it only
    grows, so this ends).
    """
    model = scenario.model
    sorties = len(tasks)
    for _ in range(20):
        drain = drain_quantile(confidence, scenario.fleet.spread_sigma, sorties)
        schedules = schedule_relief(
            tasks,
            battery_j=model.energy.battery_j / drain.factor,
            reserve_pct=model.min_landing_pct + LEAVE_MARGIN_PCT,
            handover_s=model.handover_s,
            recharge_s=scenario.fleet.recharge_s,
            first_battery_pct=scenario.fleet.battery_pct,
            fleet_size=scenario.fleet.size,
            idle_w=model.energy.avionics_w,
        )
        flown = sum(len(s.sorties) for s in schedules)
        if flown <= sorties:
            return drain, schedules
        sorties = flown
    return drain, schedules


def _margin_s(
    sched: StationSchedule, task: StationTask, battery_j: float, reserve_pct: float
) -> float:
    """Seconds of light in hand at the quantile drain: what the last sortie could still light
    after the station's time is up (``battery_j`` is the drain-scaled battery); a station
    with dark time has that much less than none."""
    if sched.dark:
        return -sched.dark_s
    last = sched.sorties[-1]
    available_j = battery_j * (last.battery_start_pct - reserve_pct) / 100.0
    return max(0.0, (available_j - last.energy_j) / task.profile.light_w)


def _spots(placed: list[_Placed], tan_a: float) -> list[StationSpot]:
    return [
        StationSpot(
            f"S{k + 1}",
            p.center,
            p.altitude_m,
            p.altitude_m * tan_a,
            tuple((u.x_m, u.y_m) for u in p.members),
        )  # fmt: skip
        for k, p in enumerate(placed)
    ]


def _tasks(
    scenario: Scenario,
    placed: list[_Placed],
    spots: list[StationSpot],
    holds: dict[str, HoldChoice],
    layer_m: float,
) -> list[StationTask]:
    """Each station's relief task, a sortie priced from each drone's own pad to the station's
    hold point and back from its exit point, on the station's priced layer."""
    model = scenario.model
    pads: list[tuple[float, float]] = []

    def pad(uav: int) -> tuple[float, float]:
        nonlocal pads
        if uav > len(pads):
            pads = list(scenario.pads_for(max(uav, 2 * len(pads), 16)))
        return pads[uav - 1]

    def pricer(sp: StationSpot, hc: HoldChoice, layer: float) -> Callable[[int], SortieProfile]:
        @functools.cache
        def by_uav(uav: int) -> SortieProfile:
            geom = SortieGeometry(pad(uav), sp.center, sp.altitude_m, hc.hold, hc.exit, layer)
            return flight_profile(geom, model.speed_mps, model.energy)

        return by_uav

    tasks = []
    for p, sp in zip(placed, spots, strict=True):
        hc, layer = holds[sp.id], layer_m
        geom = SortieGeometry(scenario.base, sp.center, sp.altitude_m, hc.hold, hc.exit, layer)
        base = flight_profile(geom, model.speed_mps, model.energy)
        tasks.append(StationTask(sp.id, base, p.serves_s, pricer(sp, hc, layer)))
    return tasks


def _flights(
    scenario: Scenario,
    spots: list[StationSpot],
    tasks: list[StationTask],
    schedules: list[StationSchedule],
    layers: tuple[float, ...],
    holds: dict[str, HoldChoice],
    battery_j: float,
) -> tuple[tuple[Flight, ...], dict[str, tuple[Sortie, ...]]]:
    """Every sortie's deconflicted path (planner.paths) and the sorties moved to match, each
    priced as placed (``battery_j``: the drain-scaled battery the schedule was made with)."""
    model = scenario.model
    sorties = {t.station_id: sc.sorties for t, sc in zip(tasks, schedules, strict=True)}
    uavs = sorted({so.uav for ss in sorties.values() for so in ss})
    pads = scenario.pads_for(max(uavs, default=1))
    return plan_flights(
        spots, sorties, {u: pads[u - 1] for u in uavs}, layers, model.speed_mps,
        model.min_landing_pct + LEAVE_MARGIN_PCT, battery_j,
        tasks[0].profile.light_w if tasks else 1.0,
        scenario.fleet.recharge_s, model.handover_s, toward=scenario.base, holds=holds,
        energy=model.energy,
    )  # fmt: skip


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
