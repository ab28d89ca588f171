"""One sortie's service cycle, phase by phase, and the energy it costs.

The paper's service cycle is ``T = T_off + T_deploy + T_light + T_back + T_land``. skylamp
flies it the same way in every output (flight text, QGC missions, MAVLink upload), so the
forecast and the flight describe one path:

============  =================================================================  ===========
phase         what the drone does                                                lamp
============  =================================================================  ===========
takeoff       ``takeoff``: base → 0.8 m (:data:`planner.tello.TAKEOFF_HEIGHT_M`),  off
              :data:`~planner.tello.TAKEOFF_DURATION_S` as measured on hardware
climb         vertical to the station height at ``speed_mps`` (``up``/``down``)    off
transit       level flight base → station at ``speed_mps`` (``go``)                off
light         hover on station                                                     on
return        level flight station → base at ``speed_mps``                         off
descend       ``land``: station height → 0.8 m at ``speed_mps``                    off
land          the last 0.8 m, :data:`~planner.tello.LAND_DURATION_S`               off
============  =================================================================  ===========

With a transit layer (``layer_m``, ``planner.deconflict``) the drone climbs to the layer at its
pad instead, flies level at the layer, lowers to the station height beside the station
(``lower``) and moves in sideways (``move_in``, ``lateral_m``); it leaves sideways
(``exit``), rises to the layer (``rise``), flies back and ``descend`` s from the layer.

:func:`flight_profile` is that sortie as one drone flies it (the path of a
:class:`planner.deconflict.SortieGeometry`): from its own pad to the station's hold point H
and back from the exit point X, each leg as long as the path's, lamp on from H to X. A relief
waits at H, lit, for the swap (``hold``, at the lighting power), between ``lower`` and
``move_in``. Each leg takes what a Tello takes: its SDK moves at speed, each settling on its
target, and ``land`` from the layer. The run's dispatcher prices every duty with this function;
the relief schedule still prices a sortie from the base (:func:`sortie_profile`)
(docs/energy.md#sortie-legs).

``T_deploy`` = climb + transit (+ lower + move_in) and ``T_back`` = return (+ exit + rise);
``T_land`` = descend + land.
Energy is ``Σ P(phase)·duration`` with :class:`planner.energy.EnergyModel` (climb adds the
potential-energy rate; descent is charged at hover power).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from planner.energy import EnergyModel
from planner.tello import LAND_DURATION_S, TAKEOFF_DURATION_S, TAKEOFF_HEIGHT_M

if TYPE_CHECKING:
    from planner.deconflict import SortieGeometry

__all__ = [
    "Phase",
    "ServiceCycle",
    "SortieProfile",
    "flight_profile",
    "phase_energy_j",
    "sortie_profile",
]


@dataclass(frozen=True)
class Phase:
    """A stretch of constant flight: duration, horizontal speed, climb rate, lamp."""

    name: str
    duration_s: float
    speed_mps: float = 0.0
    climb_mps: float = 0.0
    lamp_on: bool = False


def phase_energy_j(phase: Phase, energy: EnergyModel) -> float:
    """Electrical energy (J) of one phase."""
    return energy.energy_j(phase.duration_s, phase.speed_mps, phase.climb_mps, phase.lamp_on)


@dataclass(frozen=True)
class ServiceCycle:
    """The paper's T = T_off + T_deploy + T_light + T_back + T_land, in seconds."""

    t_off_s: float
    t_deploy_s: float
    t_light_s: float
    t_back_s: float
    t_land_s: float

    @property
    def total_s(self) -> float:
        return self.t_off_s + self.t_deploy_s + self.t_light_s + self.t_back_s + self.t_land_s


@dataclass(frozen=True)
class SortieProfile:
    """Everything about a sortie to one station except how long it lights.

    ``outbound`` are the phases before lighting, ``inbound`` those after. ``light_w`` is the
    power while lighting. Times are relative to takeoff.
    """

    distance_m: float
    altitude_m: float
    outbound: tuple[Phase, ...]
    inbound: tuple[Phase, ...]
    light_w: float
    outbound_j: float
    inbound_j: float
    # Each outbound phase's energy, and where in ``outbound`` a relief holds (None: nowhere).
    outbound_phase_j: tuple[float, ...] = ()
    hold_at: int | None = None

    # The durations below are read at every forecast of the dispatcher (each tick of each
    # airborne duty): worked out once (the phases are frozen), with the same sums.
    @functools.cached_property
    def reach_s(self) -> float:
        """Takeoff → on station, with no hold."""
        return sum(p.duration_s for p in self.outbound)

    @functools.cached_property
    def to_hold_s(self) -> float:
        """Takeoff → at the hold point, lit (on station where there is no hold)."""
        at = len(self.outbound) if self.hold_at is None else self.hold_at
        return sum(p.duration_s for p in self.outbound[:at])

    @functools.cached_property
    def _outbound_legs(self) -> tuple[tuple[float, float], ...]:
        """Each outbound phase's (duration, energy): :meth:`used_j` runs at every forecast."""
        return tuple(zip((p.duration_s for p in self.outbound), self.outbound_phase_j,
                         strict=True))  # fmt: skip

    @functools.cached_property
    def _legs_around_hold(
        self,
    ) -> tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]]:
        """:attr:`_outbound_legs` before the hold point and from it on."""
        at = len(self.outbound) if self.hold_at is None else self.hold_at
        return self._outbound_legs[:at], self._outbound_legs[at:]

    def used_j(self, flown_s: float, hold_s: float = 0.0) -> float:
        """Energy spent ``flown_s`` after takeoff by a drone that holds ``hold_s`` at the
        hold point (lit) and then lights on station for as long as it is asked."""
        # The legs before the hold, the hold (lit), the legs after it, summed in that order.
        before, after = self._legs_around_hold
        used, left = 0.0, flown_s
        for dur_s, e_j in itertools.chain(before, ((hold_s, self.light_w * hold_s),), after):
            if left <= 0.0:
                return used
            if dur_s > 0:
                f = left / dur_s
                used += e_j * (f if f < 1.0 else 1.0)
            else:
                used += e_j
            left -= dur_s
        return used + self.light_w * max(0.0, left)

    @functools.cached_property
    def home_s(self) -> float:
        """Off station → landed."""
        return sum(p.duration_s for p in self.inbound)

    def energy_j(self, light_s: float, hold_s: float = 0.0) -> float:
        """Energy of the whole sortie when it holds ``hold_s`` beside the station (lit) and
        lights for ``light_s``."""
        return self.outbound_j + self.light_w * (hold_s + light_s) + self.inbound_j

    def max_light_s(self, available_j: float) -> float:
        """Longest lighting time with ``available_j`` to spend (may be ≤ 0: unservable)."""
        return (available_j - self.outbound_j - self.inbound_j) / self.light_w

    def phases(self, light_s: float, hold_s: float = 0.0) -> tuple[Phase, ...]:
        light = Phase("light", light_s, 0.0, 0.0, True)
        out = list(self.outbound)
        if hold_s > 0.0 and self.hold_at is not None:
            out.insert(self.hold_at, Phase("hold", hold_s, 0.0, 0.0, True))
        return (*out, light, *self.inbound)

    def cycle(self, light_s: float) -> ServiceCycle:
        by = {p.name: p.duration_s for p in (*self.outbound, *self.inbound)}
        t_land = by.get("descend", 0.0) + by["land"]
        return ServiceCycle(
            t_off_s=by["takeoff"],
            t_deploy_s=self.reach_s - by["takeoff"],
            t_light_s=light_s,
            t_back_s=self.home_s - t_land,
            t_land_s=t_land,
        )


def sortie_profile(
    base: tuple[float, float],
    station: tuple[float, float],
    altitude_m: float,
    speed_mps: float,
    energy: EnergyModel,
    *,
    layer_m: float | None = None,
    lateral_m: float = 0.0,
) -> SortieProfile:
    """The phases of a sortie from ``base`` to ``station`` (local metres) at ``altitude_m``;
    with ``layer_m``, by that transit layer and ``lateral_m`` sideways in and out."""
    distance = math.hypot(station[0] - base[0], station[1] - base[1])
    if layer_m is not None:
        return _layered_profile(distance, altitude_m, speed_mps, energy, layer_m, lateral_m)
    dz = altitude_m - TAKEOFF_HEIGHT_M
    climb_s = abs(dz) / speed_mps
    transit_s = distance / speed_mps
    descend_s = max(0.0, dz) / speed_mps
    outbound = (
        Phase("takeoff", TAKEOFF_DURATION_S, 0.0, TAKEOFF_HEIGHT_M / TAKEOFF_DURATION_S),
        Phase("climb", climb_s, 0.0, speed_mps if dz > 0 else -speed_mps),
        Phase("transit", transit_s, speed_mps),
    )
    inbound = (
        Phase("return", transit_s, speed_mps),
        Phase("descend", descend_s, 0.0, -speed_mps),
        Phase("land", LAND_DURATION_S, 0.0, -TAKEOFF_HEIGHT_M / LAND_DURATION_S),
    )
    return _profile(distance, altitude_m, outbound, inbound, energy)


def flight_profile(geom: SortieGeometry, speed_mps: float, energy: EnergyModel) -> SortieProfile:
    """The sortie one drone flies along ``geom`` (its pad, the station's hold and exit points,
    its transit layer) at ``speed_mps``: every leg as long as the path's, the lamp on from the
    hold point to the exit point (``planner.mission``'s items), a relief's hold between
    ``lower`` and ``move_in``."""
    # The path's own leg names (planner.deconflict.SortieGeometry.legs); each leg flies at
    # speed and then hovers, settling, for what is left of its duration.
    length, took = geom.leg_lengths_m(), geom.leg_durations_s(speed_mps)
    v = speed_mps

    def leg(name: str, leg_name: str, climb: float, lamp: bool = False) -> tuple[Phase, ...]:
        fly_s = length[leg_name] / v
        moving = Phase(name, fly_s, 0.0 if climb else v, climb, lamp)
        return moving, Phase(f"{name}_settle", took[leg_name] - fly_s, 0.0, 0.0, lamp)

    land_s = took["lower"]
    outbound = (
        Phase("takeoff", TAKEOFF_DURATION_S, 0.0, TAKEOFF_HEIGHT_M / TAKEOFF_DURATION_S),
        *leg("climb", "climb", v),
        *leg("transit", "transit", 0.0),
        *leg("lower", "descend", -v),
        *leg("move_in", "move_in", 0.0, True),
    )
    inbound = (
        *leg("exit", "exit", 0.0, True),
        *leg("rise", "rise", v),
        *leg("return", "return", 0.0),
        Phase("land", land_s, 0.0, -geom.layer_m / land_s),
    )
    distance = math.dist(geom.pad, geom.station)
    return _profile(distance, geom.altitude_m, outbound, inbound, energy, hold_at=7)


def _layered_profile(
    distance_m: float,
    altitude_m: float,
    speed_mps: float,
    energy: EnergyModel,
    layer_m: float,
    lateral_m: float,
) -> SortieProfile:
    up_s = (layer_m - TAKEOFF_HEIGHT_M) / speed_mps
    drop_s = (layer_m - altitude_m) / speed_mps
    side_s = lateral_m / speed_mps
    transit_s = distance_m / speed_mps
    outbound = (
        Phase("takeoff", TAKEOFF_DURATION_S, 0.0, TAKEOFF_HEIGHT_M / TAKEOFF_DURATION_S),
        Phase("climb", up_s, 0.0, speed_mps),
        Phase("transit", transit_s, speed_mps),
        Phase("lower", drop_s, 0.0, -speed_mps),
        Phase("move_in", side_s, speed_mps),
    )
    inbound = (
        Phase("exit", side_s, speed_mps),
        Phase("rise", drop_s, 0.0, speed_mps),
        Phase("return", transit_s, speed_mps),
        Phase("descend", up_s, 0.0, -speed_mps),
        Phase("land", LAND_DURATION_S, 0.0, -TAKEOFF_HEIGHT_M / LAND_DURATION_S),
    )
    return _profile(distance_m, altitude_m, outbound, inbound, energy, hold_at=4)


def _profile(
    distance_m: float,
    altitude_m: float,
    outbound: tuple[Phase, ...],
    inbound: tuple[Phase, ...],
    energy: EnergyModel,
    *,
    hold_at: int | None = None,
) -> SortieProfile:
    """A profile from its legs, with their energies priced once."""
    out_j = tuple(phase_energy_j(p, energy) for p in outbound)
    return SortieProfile(
        distance_m=distance_m,
        altitude_m=altitude_m,
        outbound=outbound,
        inbound=inbound,
        light_w=energy.flight_power_w(0.0, 0.0, lamp_on=True),
        outbound_j=sum(out_j),
        inbound_j=sum(phase_energy_j(p, energy) for p in inbound),
        outbound_phase_j=out_j,
        hold_at=hold_at,
    )
