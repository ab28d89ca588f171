"""Every sortie's path in space and time: pads, hold and exit points, layers, takeoff times.

:func:`plan_flights` runs after the relief schedule (``planner.relief``) and turns each
sortie into a :class:`Flight` that ``planner.deconflict`` has checked against every other:

1. stations too close for two lit drones are refused (:func:`check_station_spacing`);
2. each station gets its hold point and exit point (:func:`planner.deconflict.choose_hold`),
   clear of the other stations and of the points already chosen, with the shortest swap
   darkness for its users;
3. sorties in takeoff order get a transit layer and a takeoff time
   (:func:`planner.deconflict.place`): a first sortie that must wait delays its whole
   station (every later sortie of it moves with it); a relief may leave earlier (it holds
   longer, where its battery allows) or later (it holds less).

A relief arrives at its hold point at the relief schedule's ``on_station_s`` (lit), holds
until the drone it relieves leaves (the incumbent's ``off_station_s``), then moves in while
the incumbent leaves by its exit lane. Pure; the plan stores the flights (``Plan.flights``)
and every output writer (plan.json, flight text, missions, maps) and the dispatcher read
the same ones.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from planner.deconflict import (
    DEFAULT_RULE,
    HOLD_OFFSET_M,
    HOLD_OFFSET_MAX_M,
    PLAN_RULE,
    STAGGER_S,
    HoldChoice,
    Placement,
    SeparationRule,
    SortieGeometry,
    SortieRequest,
    Track,
    choose_hold,
    conflict_kind,
    place,
    time_to_hold_s,
)
from planner.energy import EnergyModel
from planner.errors import SkylampError
from planner.relief import Sortie
from planner.timeline import flight_profile

__all__ = [
    "Flight",
    "transit_height_m",
    "PathError",
    "StationSpot",
    "check_station_spacing",
    "plan_flights",
    "station_holds",
]

PLAN_SLACK_S = 1.0  # timing error the plan's tracks are checked with, either way


class PathError(SkylampError):
    """A scene whose drones cannot fly without breaking the separation rule."""


@dataclass(frozen=True)
class StationSpot:
    """What paths need of a station: where, how high, its lit radius and its users."""

    id: str
    center: tuple[float, float]
    altitude_m: float
    radius_m: float
    users: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Flight:
    """One sortie as flown: drone, pad, layer, hold/exit points and when each part starts."""

    station_id: str
    uav: int
    index: int  # the sortie's place among its station's, 0-based
    geometry: SortieGeometry
    takeoff_s: float
    at_hold_s: float  # at the hold point, lamp on
    move_in_s: float  # leaves the hold point for the station
    on_station_s: float
    off_station_s: float  # leaves the station by its exit lane
    land_s: float
    relieves: int | None  # the drone it takes over from
    swap_dark_s: float | None  # modelled worst darkness of the users at this drone's swap
    shift_s: float  # takeoff moved by deconfliction (negative: earlier)
    track: Track

    @property
    def hold_s(self) -> float:
        return self.move_in_s - self.at_hold_s

    @property
    def light_s(self) -> float:
        return self.off_station_s - self.on_station_s


def check_station_spacing(spots: Sequence[StationSpot], rule: SeparationRule) -> None:
    """Refuse a scene where two lit drones would break the rule: stations within
    ``rule.horizontal_m`` unless ``rule.vertical_m`` apart in height, or one in the other's
    downwash column."""
    for i, a in enumerate(spots):
        for b in spots[i + 1 :]:
            kind = conflict_kind(rule, (*a.center, a.altitude_m), (*b.center, b.altitude_m))
            if kind is not None:
                dh = math.dist(a.center, b.center)
                dz = abs(a.altitude_m - b.altitude_m)
                raise PathError(
                    f"stations {a.id} and {b.id} are {dh:.2f} m apart at "
                    f"{a.altitude_m:.2f}/{b.altitude_m:.2f} m: two lit drones would break the "
                    f"{rule.horizontal_m:g} m separation ({kind.value}, {dz:.2f} m vertically); "
                    f"move the users apart or give them one station"
                )


def station_holds(
    spots: Sequence[StationSpot],
    speed_mps: float,
    toward: tuple[float, float],
    rule: SeparationRule,
) -> dict[str, HoldChoice]:
    """Each station's hold/exit pair, clear (``rule.horizontal_m``) of every other station
    and of the pairs chosen before it (stations in order): out to :data:`HOLD_OFFSET_MAX_M`
    where the users' swap darkness allows (room for drift); where that leaves a later
    station no clear pair, every station at :data:`HOLD_OFFSET_M`, as before."""
    try:
        return _station_holds(spots, speed_mps, toward, rule, HOLD_OFFSET_MAX_M)
    except PathError:
        return _station_holds(spots, speed_mps, toward, rule, HOLD_OFFSET_M)


def _station_holds(
    spots: Sequence[StationSpot],
    speed_mps: float,
    toward: tuple[float, float],
    rule: SeparationRule,
    max_offset_m: float,
) -> dict[str, HoldChoice]:
    out: dict[str, HoldChoice] = {}
    for sp in spots:
        # A hold or exit column runs from the station's height up to the transit layer, so
        # it passes every other station's height: all of them count.
        keep = [o.center for o in spots if o.id != sp.id]
        keep += [pt for h in out.values() for pt in (h.hold, h.exit)]
        choice = None
        # With a margin for drift where the scene allows, else the rule itself.
        for clear in (PLAN_RULE.horizontal_m, rule.horizontal_m):
            choice = choice or choose_hold(
                sp.center, sp.radius_m, sp.users, speed_mps, keep, clear_m=clear,
                toward=toward, max_offset_m=max_offset_m,
            )  # fmt: skip
        if choice is None:
            raise PathError(
                f"station {sp.id}: no hold point {HOLD_OFFSET_M:g} m beside it keeps "
                f"{rule.horizontal_m:g} m from the other stations and their hold points"
            )
        out[sp.id] = choice
    return out


def plan_flights(
    spots: Sequence[StationSpot],
    sorties: dict[str, tuple[Sortie, ...]],
    pads: dict[int, tuple[float, float]],
    layers_m: Sequence[float],
    speed_mps: float,
    min_landing_pct: float,
    battery_j: float,
    light_w: float,
    recharge_s: float,
    handover_s: float = 0.0,
    rule: SeparationRule = DEFAULT_RULE,
    *,
    toward: tuple[float, float] = (0.0, 0.0),
    holds: dict[str, HoldChoice] | None = None,
    energy: EnergyModel | None = None,
) -> tuple[tuple[Flight, ...], dict[str, tuple[Sortie, ...]]]:
    """The flights of every sortie, deconflicted, and the sorties with their times moved
    to match (takeoff, on/off station, landing). ``holds``: the stations' hold points, where
    already chosen. With ``energy``, each sortie's energy and landing battery are those of
    the flight as placed (``planner.timeline.flight_profile``: its pad, layer, hold and
    light; ``battery_j`` is then the battery the schedule was made with)."""
    if holds is None:
        check_station_spacing(spots, rule)
        holds = station_holds(spots, speed_mps, toward, rule)
    plan_rule = PLAN_RULE if rule == DEFAULT_RULE else rule
    spot = {s.id: s for s in spots}
    order = sorted(
        ((sid, k) for sid, ss in sorties.items() for k in range(len(ss))),
        key=lambda p: (sorties[p[0]][p[1]].takeoff_s, p[0], p[1]),
    )
    station_shift = dict.fromkeys(sorties, 0.0)
    new_sorties = {sid: list(ss) for sid, ss in sorties.items()}
    flights: dict[tuple[str, int], Flight] = {}
    placed: list[Placement] = []
    pad_of: dict[str, tuple[float, float]] = {}
    ready: dict[int, float] = {}  # when each drone may take off again
    for sid, k in order:
        orig = sorties[sid][k]
        so = _moved(new_sorties[sid][k], station_shift[sid])
        sp, hc = spot[sid], holds[sid]
        pad = pads[so.uav]
        geom = SortieGeometry(pad, sp.center, sp.altitude_m, hc.hold, hc.exit, layers_m[0])
        to_hold = time_to_hold_s(geom, speed_mps)
        lateral_s = geom.leg_durations_s(speed_mps)["move_in"]  # in, and settled on station
        prev = flights.get((sid, k - 1)) if k > 0 else None
        at_hold = so.takeoff_s + to_hold
        if prev is None:
            # Lit from its arrival on station, for as long as the schedule said.
            kept = orig.off_station_s - orig.on_station_s
            swap = at_hold
            light_s = kept
        else:
            # Lit from the swap on, for as long as the schedule said after the swap.
            kept = orig.off_station_s - max(orig.on_station_s, sorties[sid][k - 1].off_station_s)
            swap = prev.off_station_s
            light_s = max(0.0, kept - lateral_s)
        hold_s = max(0.0, swap - at_hold)
        spare_j = (so.battery_end_pct - min_landing_pct) / 100.0 * battery_j
        earlier = max(0.0, spare_j / light_w) if prev is not None else 0.0
        name = f"{sid}#{k + 1}"
        req = SortieRequest(name, pad, geom, so.takeoff_s, hold_s, light_s, earlier,
                            move_in_s=swap if prev is not None else None)  # fmt: skip
        exact = frozenset({f"{sid}#{k}"}) if prev is not None else frozenset()
        not_before = ready.get(so.uav, -math.inf)
        fits = None
        if energy is not None:
            # Priced as flown on each candidate layer and hold: first one the battery allows
            # within a few seconds of the wanted takeoff; else as before (a sortie that then
            # lands under the floor is forecast live, and sent home in time, by the run).
            budget_j = battery_j * (so.battery_start_pct - min_landing_pct) / 100.0

            def fits(g: SortieGeometry, hold: float, light: float = light_s,
                     budget: float = budget_j) -> bool:  # fmt: skip
                assert energy is not None
                return flight_profile(g, speed_mps, energy).energy_j(light, hold) <= budget + 1e-6

        pl = None
        later = max(0.0, hold_s - handover_s) if prev is not None else None
        tries = ((fits, 2.0 * STAGGER_S), (None, 120.0)) if fits is not None else ((None, 120.0),)
        for afford, within_s in tries:
            pl = pl or place(req, placed, layers_m, speed_mps, plan_rule, pads=pad_of,
                             slack_s=PLAN_SLACK_S, exact_with=exact, max_later_s=later,
                             not_before_s=not_before, fits=afford,
                             max_shift_s=within_s)  # fmt: skip
        if pl is None and prev is not None:
            # Nothing clear in time within its battery: a takeoff up to 3 s earlier (it holds
            # longer, landing under the floor by that hold; the run forecasts it live) is
            # better than a late one.
            early = dataclasses.replace(req, earlier_ok_s=max(earlier, STAGGER_S))
            pl = place(early, placed, layers_m, speed_mps, plan_rule, pads=pad_of,
                       slack_s=PLAN_SLACK_S, exact_with=exact, max_later_s=later,
                       not_before_s=not_before)  # fmt: skip
        if pl is None and prev is not None:
            # Nothing clear before the swap: a late relief (the station is dark until it
            # moves in) is better than two drones in one place.
            pl = place(req, placed, layers_m, speed_mps, plan_rule, pads=pad_of,
                       slack_s=PLAN_SLACK_S, exact_with=exact, not_before_s=not_before)  # fmt: skip
        if pl is None:
            # A crowded scene: the rule itself (no margin), and a longer wait.
            pl = place(req, placed, layers_m, speed_mps, rule, pads=pad_of, slack_s=0.0,
                       exact_with=exact, not_before_s=not_before, max_shift_s=900.0)  # fmt: skip
        if pl is None:
            raise PathError(f"sortie {name} (UAV {so.uav}): no transit layer and takeoff time "
                            "within 900 s keeps it clear of the other drones")  # fmt: skip
        geom = dataclasses.replace(geom, layer_m=pl.layer_m)
        at_hold = pl.takeoff_s + time_to_hold_s(geom, speed_mps)
        move_in = max(at_hold, swap)
        placed.append(pl)
        pad_of[name] = pad
        ready[so.uav] = pl.track.end_s + recharge_s
        on = move_in + lateral_s
        off = on + light_s
        # Everything after this sortie at its station moves with its end.
        station_shift[sid] += off - so.off_station_s
        lit_from = on if prev is None else min(at_hold, off)
        if energy is not None:
            used_j = flight_profile(geom, speed_mps, energy).energy_j(light_s, move_in - at_hold)
            end_pct = so.battery_start_pct - 100.0 * used_j / battery_j
        else:
            extra_j = light_w * max(0.0, -pl.shift_s) if prev is not None else 0.0
            used_j = so.energy_j + extra_j
            end_pct = so.battery_end_pct - 100.0 * extra_j / battery_j
        so = dataclasses.replace(
            so,
            takeoff_s=pl.takeoff_s,
            on_station_s=lit_from,
            off_station_s=off,
            land_s=pl.track.end_s,
            energy_j=used_j,
            battery_end_pct=end_pct,
        )
        new_sorties[sid][k] = so
        flights[(sid, k)] = Flight(
            station_id=sid, uav=so.uav, index=k, geometry=geom, takeoff_s=pl.takeoff_s,
            at_hold_s=at_hold, move_in_s=move_in, on_station_s=on, off_station_s=off,
            land_s=pl.track.end_s, relieves=prev.uav if prev is not None else None,
            swap_dark_s=hc.dark_s if prev is not None else None, shift_s=pl.shift_s,
            track=pl.track,
        )  # fmt: skip
    ordered = tuple(flights[key] for key in sorted(flights, key=lambda p: (p[0], p[1])))
    return ordered, {sid: tuple(ss) for sid, ss in new_sorties.items()}


def _moved(so: Sortie, dt_s: float) -> Sortie:
    if dt_s == 0.0:
        return so
    return dataclasses.replace(
        so,
        takeoff_s=so.takeoff_s + dt_s,
        on_station_s=so.on_station_s + dt_s,
        off_station_s=so.off_station_s + dt_s,
        land_s=so.land_s + dt_s,
    )


def transit_height_m(layers_m: Sequence[float]) -> float:
    """The layer the plan's energy forecast assumes: the lowest, which deconfliction tries
    first (a sortie put higher spends the difference, which the run's measured-battery
    forecast sees)."""
    return layers_m[0]
