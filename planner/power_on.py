"""When the operator switches each drone on: just in time for its first launch.

A Tello powered on the ground heats to its shutdown in about 4 minutes
(docs/tello-field.md#battery-and-heat); the station's ``motoron`` cools a grounded drone that
runs hot (bridge/state_checks.py, HeatWatch) but spins its props and drains its pack. So a
relief that launches at 250 s is switched on shortly before its launch, not at the start.

The lead covers boot, the join to the access point (station mode: the drone reboots 3 s after
``ap``, docs/tello-sdk.md), the station's first ``command`` and framing probe
(docs/tello-link.md) and the preflight mission upload (docs/station.md). docs/ gives no boot
or join time, so ``POWER_ON_LEAD_S`` is a chosen margin: 60 s is many times the documented
parts (a 3 s reboot, a 28 ms ``command`` reply, docs/tello-field.md#link) and short of the
~129 s a grounded drone takes to reach the HeatWatch threshold (40 to 96 °C in 240 s, 70 °C
at ``COOL_AT_C``, docs/sitl.md idle heat row), so a relief that launches on time never
needs ``motoron``. Pure: times are seconds from the run start (the first takeoff).

``skylamp run`` follows it under :attr:`SwitchOn.PLAN` (gcs/run/orchestrator.py: the station
cues each relief's switch-on and admits it when heard; the lockstep SITL's crew leaves it off
until the cue) and has the crew switch off each drone landed for good; the flight text's
``scan`` still finds every drone at the start
(docs/tello-field.md#power-on).
"""

from __future__ import annotations

import contextlib
import enum
from dataclasses import dataclass

from planner.plan import Plan

__all__ = ["POWER_ON_LEAD_S", "PowerOn", "SwitchOn", "power_on_schedule"]

POWER_ON_LEAD_S = 60.0  # chosen margin, see the module docstring


class SwitchOn(enum.Enum):
    """When a run's drones are switched on (a run option, docs/tello-field.md#power-on)."""

    START = "start"  # every drone at the start (the station waits for all)
    # First wave and spares at the start, each relief at its power_on_s; a drone landed for
    # good (no sortie left it could fly) is switched off (gcs/run/orchestrator.py).
    PLAN = "plan"


@dataclass(frozen=True)
class PowerOn:
    """Drone ``uav``'s switch-on: before its first sortie (``sortie`` at ``station_id``)."""

    uav: int
    station_id: str
    sortie: int  # the sortie's place among its station's, 0-based
    launch_s: float
    power_on_s: float

    @property
    def first_wave(self) -> bool:
        """Switched on at the run start: its launch is nearer than the lead."""
        return self.power_on_s == 0.0


def power_on_schedule(plan: Plan, lead_s: float = POWER_ON_LEAD_S) -> tuple[PowerOn, ...]:
    """The latest sensible power-on time of every drone in ``plan``, by drone number.

    The launch is the first sortie's takeoff as flown (with the deconfliction's shift, where
    the plan has paths); the power-on is ``lead_s`` before it, never before the run start.
    A later sortie follows a battery swap on the ground (``recharge_s``) and is not listed.
    """
    first: dict[int, PowerOn] = {}
    for st in plan.stations:
        for k, so in enumerate(st.sorties):
            launch_s = so.takeoff_s
            with contextlib.suppress(KeyError):  # a plan without paths: the schedule's
                launch_s = plan.flight(st.id, k).takeoff_s
            seen = first.get(so.uav)
            if seen is None or launch_s < seen.launch_s:
                power_on_s = max(0.0, launch_s - lead_s)
                first[so.uav] = PowerOn(so.uav, st.id, k, launch_s, power_on_s)
    return tuple(first[u] for u in sorted(first))
