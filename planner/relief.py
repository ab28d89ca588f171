"""Relief schedule: the sorties that keep every station lit, and which drone flies each.

Theory of operation
-------------------
A station must be lit for its longest user's duration, from the moment a drone that took
off at 0 would arrive (``light_from_s``). A drone on station leaves when its energy
falls to what it needs to fly home and land plus the reserve; by then its relief must already
be on station, ``handover_s`` early (the overlap). So for a sortie that arrives at ``on`` with
a battery that allows ``L`` seconds of lighting, it leaves at ``off = min(on + L, until)``
and the next sortie must take off at ``off − handover_s − reach_s``.

Requests for sorties are served in order of their wanted takeoff time across all stations
(a discrete-event loop over a heap). Each goes to a drone that has landed and finished its
recharge/battery swap (``recharge_s``); with an unlimited fleet the lowest-numbered free drone,
else a new one. Serving interval jobs in start order with any free machine uses the fewest
machines, so ``uavs_required`` is the minimum for this timetable. With a fixed fleet a request
that finds no free drone waits for the first one to become free; the station then goes dark
between its incumbent's departure (which energy forces) and the late relief's arrival (or,
for a station whose first drone is late, from ``light_from_s``). Its users still get their
full duration of light, later: the schedule runs on until the lit time adds up, so
``light_until_s`` moves out by the dark time, which is reported — users are never dropped.

A drone's first sortie starts at the fleet's ``battery_pct``; after a recharge it starts at
100 %; either way less what it drew waiting powered on on the ground until its takeoff
(``idle_w``, the avionics power: DJI's swarm script scans every drone at the start).
Pure functions, no clock: times are seconds from the first takeoff.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from dataclasses import dataclass

from planner.errors import SkylampError
from planner.timeline import SortieProfile

__all__ = [
    "ReliefError",
    "Sortie",
    "StationSchedule",
    "StationTask",
    "dark_intervals",
    "schedule_relief",
]

_EPS_S = 1e-9


class ReliefError(SkylampError):
    """A station no drone of this model can serve (too far, battery too small)."""


@dataclass(frozen=True)
class Sortie:
    """One flight of one drone to one station; times in seconds from the first takeoff."""

    uav: int
    takeoff_s: float
    on_station_s: float
    off_station_s: float
    land_s: float
    energy_j: float
    battery_start_pct: float
    battery_end_pct: float

    @property
    def light_s(self) -> float:
        return self.off_station_s - self.on_station_s


@dataclass(frozen=True)
class StationTask:
    """What relief needs to know about a station: its id, sortie profile and lit window.

    ``profile`` is a sortie from the base; ``by_uav``, where given, is the sortie drone k
    flies (from its own pad, ``planner.timeline.flight_profile``), which the schedule prices
    each sortie with."""

    station_id: str
    profile: SortieProfile
    light_s: float  # the longest user's duration
    by_uav: Callable[[int], SortieProfile] | None = None

    def profile_for(self, uav: int) -> SortieProfile:
        return self.profile if self.by_uav is None else self.by_uav(uav)


@dataclass(frozen=True)
class StationSchedule:
    """A station's sorties in order, its window and the dark gaps (empty when fully lit)."""

    station_id: str
    light_from_s: float
    light_until_s: float
    sorties: tuple[Sortie, ...]
    dark: tuple[tuple[float, float], ...]

    @property
    def dark_s(self) -> float:
        return sum(b - a for a, b in self.dark)


def dark_intervals(
    window: tuple[float, float], lit: list[tuple[float, float]]
) -> tuple[tuple[float, float], ...]:
    """The parts of ``window`` not covered by any of the ``lit`` intervals."""
    start, end = window
    gaps: list[tuple[float, float]] = []
    t = start
    for a, b in sorted(lit):
        if a > t + _EPS_S:
            gaps.append((t, min(a, end)))
        t = max(t, b)
        if t >= end:
            break
    if t < end - _EPS_S:
        gaps.append((t, end))
    return tuple((a, b) for a, b in gaps if b - a > _EPS_S)


@dataclass
class _Drone:
    number: int
    ready_s: float = 0.0
    flown: bool = False


def schedule_relief(
    tasks: list[StationTask],
    *,
    battery_j: float,
    reserve_pct: float,
    handover_s: float,
    recharge_s: float,
    first_battery_pct: float = 100.0,
    fleet_size: int | None = None,
    idle_w: float = 0.0,
) -> list[StationSchedule]:
    """Sorties for every station (same order as ``tasks``) and the drones that fly them.

    ``reserve_pct`` is the battery every sortie must still hold when it lands. ``idle_w`` is
    what a powered-on drone draws waiting on the ground (from 0 s, or from the end of its
    recharge), so a relief that waits long takes off with less than it was given.
    """
    reserve_j = battery_j * reserve_pct / 100.0
    for task in tasks:
        _check_servable(task, battery_j, reserve_j, handover_s, first_battery_pct)

    drones: list[_Drone] = []
    sorties: list[list[Sortie]] = [[] for _ in tasks]
    starts = [t.profile.reach_s for t in tasks]  # first light if the first drone leaves at 0
    # Heap of (wanted takeoff, station index).
    heap: list[tuple[float, int]] = [(0.0, i) for i in range(len(tasks))]
    heapq.heapify(heap)
    lit_s = [0.0] * len(tasks)  # light delivered so far (union of on-station intervals)
    while heap:
        wanted_s, i = heapq.heappop(heap)
        task = tasks[i]
        drone = _pick_drone(drones, wanted_s, fleet_size)
        prof = task.profile_for(drone.number)
        # The wanted time is for the base's profile: this drone's own reach decides its takeoff.
        takeoff = max(wanted_s + task.profile.reach_s - prof.reach_s, drone.ready_s)
        if not sorties[i]:
            takeoff = max(wanted_s, drone.ready_s)
            starts[i] = prof.reach_s
        on = takeoff + prof.reach_s
        prev_off = sorties[i][-1].off_station_s if sorties[i] else on
        given_pct, since_s = (100.0, drone.ready_s) if drone.flown else (first_battery_pct, 0.0)
        start_pct = given_pct - 100.0 * idle_w * max(0.0, takeoff - since_s) / battery_j
        if prof.max_light_s(battery_j * start_pct / 100.0 - reserve_j) <= handover_s:
            raise ReliefError(
                f"station {task.station_id}: UAV {drone.number} would take off at "
                f"{takeoff:.0f} s with {start_pct:.1f} % after waiting powered on, too little "
                "to relieve anyone: shorten the scene or lower fleet.recharge_s"
            )
        available_j = battery_j * start_pct / 100.0 - reserve_j
        max_light = prof.max_light_s(available_j)
        remaining = task.light_s - lit_s[i]
        off = min(on + max_light, max(on, prev_off) + remaining)
        lit_s[i] += off - max(on, prev_off)
        land = off + prof.home_s
        energy = prof.energy_j(off - on)
        sorties[i].append(
            Sortie(
                uav=drone.number,
                takeoff_s=takeoff,
                on_station_s=on,
                off_station_s=off,
                land_s=land,
                energy_j=energy,
                battery_start_pct=start_pct,
                battery_end_pct=start_pct - 100.0 * energy / battery_j,
            )
        )
        drone.ready_s = land + recharge_s
        drone.flown = True
        if lit_s[i] < task.light_s - _EPS_S:
            relief_on = off - handover_s
            heapq.heappush(heap, (relief_on - task.profile.reach_s, i))

    result = []
    for task, start, own in zip(tasks, starts, sorties, strict=True):
        end = own[-1].off_station_s
        lit = [(s.on_station_s, s.off_station_s) for s in own]
        result.append(
            StationSchedule(
                task.station_id, start, end, tuple(own), dark_intervals((start, end), lit)
            )
        )
    return result


def _check_servable(
    task: StationTask,
    battery_j: float,
    reserve_j: float,
    handover_s: float,
    first_battery_pct: float,
) -> None:
    """A sortie must light for longer than the overlap, or relief could never catch up."""
    for pct, what in ((100.0, "a full battery"), (first_battery_pct, "fleet.battery_pct")):
        light = task.profile.max_light_s(battery_j * pct / 100.0 - reserve_j)
        if light <= handover_s:
            raise ReliefError(
                f"station {task.station_id}: {task.profile.distance_m:.1f} m from base at "
                f"{task.profile.altitude_m:.2f} m, a sortie on {what} ({pct:g} %) could light "
                f"for {max(light, 0.0):.0f} s, not more than the {handover_s:g} s handover: "
                "no fleet can serve it"
            )


def _pick_drone(drones: list[_Drone], wanted_s: float, fleet_size: int | None) -> _Drone:
    free = [d for d in drones if d.ready_s <= wanted_s + _EPS_S]
    if free:
        return min(free, key=lambda d: d.number)
    if fleet_size is None or len(drones) < fleet_size:
        drone = _Drone(len(drones) + 1)
        drones.append(drone)
        return drone
    return min(drones, key=lambda d: (d.ready_s, d.number))
