"""When the fleet runs short: which drone lights which station next, so that the users'
total time in the dark is least across all stations (sans-I/O, pure).

The dispatcher (:mod:`gcs.run.dispatch`) calls :func:`reallocate` when its fleet-short
check finds pending duties no vehicle's battery covers. Without it the shortage falls on
whichever duties come last in launch order, station by station; with it the drones left go
where a second of light keeps the most users out of the dark (docs/energy.md#fleet-short).

Model
-----
A station needs light until ``until_s``; its current lamp lights it until ``lit_until_s``
(the time the drone on it must leave; the current time if it is dark). Each of its users
needs light until that user's own end (``user_ends_s``: its light starts with the station's
and lasts its ``duration_s``), so a dark moment costs one unit per user still needing light
then, times the station's ``weight`` (1: the model's brightness levels say how bright, not
who first, docs/models.md#levels; a caller with priorities sets weights). A drone ``d`` ready
at ``ready_s`` can be on station ``s`` ``reach_s`` after it takes off and light it for
``light_s`` (its charge above the landing floor, less its legs there and home: the
dispatcher prices them, :class:`Option`). The drones given to one station light one after
another, in the order they can be there: each comes on when the one before leaves, or as
soon as it can if later (the gap is dark). A station's dark cost is the weighted
user-seconds not covered between ``lit_until_s`` and ``until_s``.

Choice
------
Each drone goes to at most one station. With few enough choices ((stations + 1) ^ drones
≤ :data:`EXHAUSTIVE_MAX`) every assignment is tried; otherwise a greedy pass gives each drone,
in turn, where it lowers the total most, and single moves and swaps follow while any lowers
it. The station-by-station choice (each station in turn, earliest need first, takes the
strongest drone left) is a starting point too, so the answer is never worse than it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

__all__ = [
    "EXHAUSTIVE_MAX",
    "Allocation",
    "Assignment",
    "FleetDrone",
    "Option",
    "StationNeed",
    "dark_user_s",
    "reallocate",
    "station_by_station",
]

EXHAUSTIVE_MAX = 4096  # assignments tried one by one below this many
_MAX_ROUNDS = 50  # local-search rounds (each a full pass of moves and swaps)


@dataclass(frozen=True)
class StationNeed:
    """What one station still needs, from now."""

    station: str
    lit_until_s: float  # its current lamp's end (now when it is dark)
    until_s: float  # the end of its window
    user_ends_s: tuple[float, ...]  # when each of its users stops needing light
    weight: float = 1.0  # per user-second dark


@dataclass(frozen=True)
class FleetDrone:
    """A drone that can still fly one sortie: when it can take off."""

    vehicle: int
    ready_s: float


@dataclass(frozen=True)
class Option:
    """What one drone can do for one station: on station ``reach_s`` after takeoff, then
    ``light_s`` of light (0 or less: it cannot help there)."""

    vehicle: int
    station: str
    reach_s: float
    light_s: float


@dataclass(frozen=True)
class Assignment:
    """One drone's next sortie: the station, when it is there and when it leaves."""

    vehicle: int
    station: str
    on_s: float
    off_s: float


@dataclass(frozen=True)
class Allocation:
    """The drones' next sorties (per station in lighting order) and the weighted
    user-seconds each station is still dark with them."""

    assignments: tuple[Assignment, ...]
    dark_user_s: Mapping[str, float]

    @property
    def total_dark_user_s(self) -> float:
        return sum(self.dark_user_s.values())

    def for_station(self, station: str) -> list[Assignment]:
        return [a for a in self.assignments if a.station == station]


def dark_user_s(need: StationNeed, t0_s: float, t1_s: float) -> float:
    """Weighted user-seconds of darkness at ``need``'s station over [t0_s, t1_s]."""
    if t1_s <= t0_s:
        return 0.0
    return need.weight * sum(max(0.0, min(t1_s, end) - t0_s) for end in need.user_ends_s)


def _chain(
    need: StationNeed, picks: Sequence[tuple[FleetDrone, Option]]
) -> tuple[float, list[Assignment]]:
    """The station's dark cost and its sorties with ``picks``, lit in the order they can be
    there."""
    cur = need.lit_until_s
    dark = 0.0
    out: list[Assignment] = []
    for drone, opt in sorted(picks, key=lambda p: (p[0].ready_s + p[1].reach_s, p[0].vehicle)):
        if cur >= need.until_s:
            break
        on = max(cur, drone.ready_s + opt.reach_s)
        dark += dark_user_s(need, cur, min(on, need.until_s))
        off = min(need.until_s, on + max(0.0, opt.light_s))
        out.append(Assignment(drone.vehicle, need.station, on, off))
        cur = max(cur, off)
    dark += dark_user_s(need, cur, need.until_s)
    return dark, out


@dataclass(frozen=True)
class _Problem:
    """What every search step reads: the stations' needs, the drones, what each drone can do
    for each station (by (vehicle, station)), and per drone the station indices it may take
    (-1: none)."""

    needs: Sequence[StationNeed]
    drones: Sequence[FleetDrone]
    options: Mapping[tuple[int, str], Option]
    allowed: Sequence[Sequence[int]]


def _picks(p: _Problem, k: int, choice: Sequence[int]) -> list[tuple[FleetDrone, Option]]:
    """The drones ``choice`` gives station ``k``, with what each can do there."""
    need = p.needs[k]
    return [(d, p.options[(d.vehicle, need.station)])
            for d, c in zip(p.drones, choice, strict=True) if c == k]  # fmt: skip


def _cost(p: _Problem, choice: Sequence[int]) -> float:
    """Total dark cost of ``choice`` (per drone: a station index, or -1 for none)."""
    total = 0.0
    for k, need in enumerate(p.needs):
        total += _chain(need, _picks(p, k, choice))[0]
    return total


def _usable(
    needs: Sequence[StationNeed], drones: Sequence[FleetDrone], options: Sequence[Option]
) -> _Problem:
    by_key = {(o.vehicle, o.station): o for o in options}
    allowed: list[list[int]] = []
    for d in drones:
        ok = [-1]
        for k, need in enumerate(needs):
            o = by_key.get((d.vehicle, need.station))
            if o is not None and o.light_s > 0 and d.ready_s + o.reach_s < need.until_s:
                ok.append(k)
        allowed.append(ok)
    return _Problem(needs, drones, by_key, allowed)


def _improve(p: _Problem, choice: list[int]) -> tuple[float, list[int]]:
    """Single moves and pairwise swaps while any lowers the cost."""
    drones, allowed = p.drones, p.allowed
    best = _cost(p, choice)
    for _ in range(_MAX_ROUNDS):
        better = False
        for i in range(len(drones)):
            for k in allowed[i]:
                if k == choice[i]:
                    continue
                trial = [*choice[:i], k, *choice[i + 1 :]]
                c = _cost(p, trial)
                if c < best - 1e-9:
                    best, choice, better = c, trial, True
        for i, j in itertools.combinations(range(len(drones)), 2):
            if choice[i] == choice[j] or choice[j] not in allowed[i] or choice[i] not in allowed[j]:
                continue
            trial = list(choice)
            trial[i], trial[j] = choice[j], choice[i]
            c = _cost(p, trial)
            if c < best - 1e-9:
                best, choice, better = c, trial, True
        if not better:
            break
    return best, choice


def _greedy(p: _Problem) -> list[int]:
    """Repeatedly the (drone, station) that lowers the total most, until none does."""
    drones, allowed = p.drones, p.allowed
    choice = [-1] * len(drones)
    cost = _cost(p, choice)
    while True:
        best: tuple[float, int, int] | None = None
        for i in range(len(drones)):
            if choice[i] != -1:
                continue
            for k in allowed[i]:
                if k == -1:
                    continue
                trial = [*choice[:i], k, *choice[i + 1 :]]
                c = _cost(p, trial)
                if c < cost - 1e-9 and (best is None or c < best[0]):
                    best = (c, i, k)
        if best is None:
            return choice
        cost, i, k = best
        choice[i] = k


def _by_station_choice(p: _Problem) -> list[int]:
    needs, drones, options, allowed = p.needs, p.drones, p.options, p.allowed
    choice = [-1] * len(drones)
    left = set(range(len(drones)))
    for k in sorted(range(len(needs)), key=lambda k: (needs[k].lit_until_s, needs[k].station)):
        need = needs[k]
        while left:
            picks = [(drones[i], options[(drones[i].vehicle, need.station)])
                     for i in range(len(drones)) if choice[i] == k]  # fmt: skip
            dark, _ = _chain(need, picks)
            if dark <= 0:
                break
            fits = [i for i in left if k in allowed[i]]
            if not fits:
                break
            i = max(fits, key=lambda i: (options[(drones[i].vehicle, need.station)].light_s,
                                         -drones[i].vehicle))  # fmt: skip
            choice[i] = k
            left.discard(i)
    return choice


def _allocation(p: _Problem, choice: Sequence[int]) -> Allocation:
    assignments: list[Assignment] = []
    dark: dict[str, float] = {}
    for k, need in enumerate(p.needs):
        cost, sorties = _chain(need, _picks(p, k, choice))
        dark[need.station] = cost
        assignments += sorties
    return Allocation(tuple(assignments), dark)


def station_by_station(
    needs: Sequence[StationNeed], drones: Sequence[FleetDrone], options: Sequence[Option]
) -> Allocation:
    """The choice without re-allocation: each station in turn (the earliest to need a drone
    first) takes the drone that lights it longest, until it is covered or none helps."""
    problem = _usable(needs, drones, options)
    return _allocation(problem, _by_station_choice(problem))


def reallocate(
    needs: Sequence[StationNeed],
    drones: Sequence[FleetDrone],
    options: Sequence[Option],
    *,
    exhaustive_max: int = EXHAUSTIVE_MAX,
) -> Allocation:
    """The drones' next sorties that leave the users least weighted time in the dark (see
    the module docstring). ``options`` lists what each drone can do for each station; a
    missing pair means it cannot fly there."""
    problem = _usable(needs, drones, options)
    if math.prod(len(a) for a in problem.allowed) <= exhaustive_max:
        best_choice = min(
            (list(c) for c in itertools.product(*problem.allowed)),
            key=lambda c: (_cost(problem, c), sum(x != -1 for x in c)),
        )
        return _allocation(problem, best_choice)
    starts = [_greedy(problem), _by_station_choice(problem)]
    results = [_improve(problem, s) for s in starts]
    best_choice = min(results, key=lambda r: r[0])[1]
    return _allocation(problem, best_choice)
