"""The lighting plan: stations, heights, sorties, drones (the model; frozen dataclasses).

:func:`planner.build.build_plan` makes a :class:`Plan` from a scenario; the writers in
:mod:`planner.outputs` (``plan.json``, ``flight.txt``, ``missions/``, ``figures/``) read it.

A station's ``level`` is the brightest (lowest) level among its users; its height lies in
every one of its users' ranges. A sortie lands with at least ``model.min_landing_pct`` = the
Tello's auto-land level (10 %) + ``reserve_pct``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner.confidence import DrainQuantile
from planner.errors import SkylampError
from planner.geo import enu_to_geo
from planner.illuminance import Source, illuminance_at_lx, uniformity
from planner.paths import Flight
from planner.relief import Sortie
from planner.scenario import Scenario
from planner.timeline import SortieProfile, phase_energy_j

__all__ = [
    "Plan",
    "PlanError",
    "SolverReport",
    "Sortie",
    "Station",
    "StationSA",
    "battery_trace",
]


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
    # Horizontal distance from the hover point to the nearest user of the scene: at least
    # planner.clearance.MIN_CLEARANCE_M where the cover allows (a drone that lands where it
    # hovers must not land on anyone); less only where no such point lights the station.
    clearance_m: float = math.inf
    # Seconds of light in hand at the plan's confidence (docs/energy.md): what its last
    # sortie could still light after its users' time at the quantile drain; negative = that
    # much dark.
    margin_s: float = math.inf
    # How far inside its lit disc the position error model (planner.position_error) asks the
    # farthest user to be; ``margin_m`` is how far it is (less where the band tops out).
    margin_wanted_m: float = 0.0

    @property
    def margin_m(self) -> float:
        return max(0.0, self.radius_m - self.farthest_user_m)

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
    cover_decided: tuple[tuple[str, int], ...] = ()  # components per deciding step


@dataclass(frozen=True)
class Plan:
    """The whole lighting plan; ``scenario`` is kept so outputs can draw and geolocate."""

    scenario: Scenario
    stations: tuple[Station, ...]
    uavs_required: int
    stations_lower_bound: int
    stations_optimal: bool
    solver: SolverReport
    drain: DrainQuantile = DrainQuantile(0.95, 0.0, 1, 0.95, 0.0, 1.0)

    flights: tuple[Flight, ...] = ()  # every sortie's deconflicted path (planner.paths)
    layers_m: tuple[float, ...] = ()  # the transit layers
    paths_ms: float = 0.0  # time spent placing paths
    # Why the stations do not keep the position margin (planner.position_error), if they
    # do not: the fleet it would leave short ("" = kept, as far as each band allows).
    margin_note: str = ""

    @property
    def margin_s(self) -> float:
        """The least station margin (seconds of light in hand at the plan's confidence)."""
        return min((s.margin_s for s in self.stations), default=math.inf)

    @property
    def dark_s(self) -> float:
        return sum(s.dark_s for s in self.stations)

    def flight(self, station_id: str, index: int) -> Flight:
        """The ``index``-th (0-based) sortie of ``station_id`` as flown."""
        for f in self.flights:
            if f.station_id == station_id and f.index == index:
                return f
        raise KeyError((station_id, index))

    def pad(self, uav: int) -> tuple[float, float]:
        """Drone ``uav``'s launch and landing pad (``fleet.pads`` or the default grid)."""
        return self.scenario.pad(uav)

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

    @cached_property
    def _station_by_user(self) -> dict[str, Station]:
        return {uid: st for st in self.stations for uid in st.users}

    def station_of(self, user_id: str) -> Station:
        return self._station_by_user[user_id]

    def sources(self) -> list[Source]:
        """Every station's lamp as planned: centre and hover height."""
        return [Source(st.center[0], st.center[1], st.altitude_m) for st in self.stations]

    @cached_property
    def _users_lx(self) -> dict[str, float]:
        users = self.scenario.users
        xy = np.array([(u.x_m, u.y_m) for u in users], dtype=np.float64).reshape(-1, 2)
        lux = illuminance_at_lx(self.scenario.model.lamp, self.sources(), xy)
        return {u.id: float(v) for u, v in zip(users, lux, strict=True)}

    def illuminance_lx(self, user_id: str) -> float:
        """The light the plan gives ``user_id`` (lux) with every station lit at once."""
        return self._users_lx[user_id]

    def uniformity(self, station: Station) -> float:
        """EN 1838's max:min ratio of the planned light over the station's users."""
        return uniformity([self.illuminance_lx(uid) for uid in station.users])


def battery_trace(plan: Plan, uav: int) -> list[tuple[float, float]]:
    """Forecast battery (time s, percent) of drone ``uav`` at every phase boundary.

    On the ground it drains slowly (avionics, powered on) from 0 s, or from 100 % at the end
    of a recharge, to its ``battery_start_pct`` at takeoff.
    """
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
