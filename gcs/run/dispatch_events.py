"""What the dispatcher decided or saw, as typed events (one frozen dataclass per kind).

The :class:`~gcs.run.dispatch.Dispatcher` hands each event to its ``on_event`` callback; the
orchestrator writes it to ``events.jsonl`` as ``{"kind": event.kind, **event.fields()}``,
the same line the run log has always had. Times are run seconds, rounded where the log
shows them rounded; ``battery_pct`` is the vehicle's latest reading.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any, ClassVar

from planner.records import Frozen

__all__ = [
    "Choreography",
    "DutyAdded",
    "DutyEvent",
    "DutySkipped",
    "EarlyLeaveForecast",
    "FleetShort",
    "Reallocated",
    "HomeByMission",
    "Landed",
    "LeftEarly",
    "LeftStation",
    "NoFreeVehicle",
    "NoVehicleWithBattery",
    "OnStation",
    "ReliefEarly",
    "ShortDuty",
    "SortieAborted",
    "StationUnservable",
    "VehicleBack",
    "VehicleLost",
    "WindowShift",
]


class DutyEvent(Frozen):
    """Base: every subclass is a frozen dataclass whose ``kind`` is its name in snake case
    (``VehicleLost`` → ``vehicle_lost``), the name the log has always used."""

    kind: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        cls.kind = re.sub(r"(?<=[a-z])(?=[A-Z])", "_", cls.__name__.lstrip("_")).lower()
        super().__init_subclass__(**kwargs)

    def fields(self) -> dict[str, Any]:
        """The event's fields in declaration order, as the log writes them."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


class _OfDuty(DutyEvent):
    duty: str


class _OfVehicle(_OfDuty):
    vehicle: int


class Choreography(_OfVehicle):
    """A hand-over or deconfliction step (docs/separation.md): ``what`` is holding, exit,
    move_in or launch_held; ``detail`` its particulars."""

    station: str
    what: str
    detail: str


class VehicleLost(_OfVehicle):
    station: str
    state: str  # the duty's state when it was lost


class VehicleBack(_OfVehicle):
    landed_state: str


class SortieAborted(_OfVehicle):
    mode: str
    landed_state: str


class OnStation(_OfVehicle):
    station: str
    battery_pct: float | None


class LeftStation(_OfVehicle):
    station: str
    battery_pct: float | None


class LeftEarly(_OfVehicle):
    station: str
    off_s: float


class Landed(_OfVehicle):
    battery_pct: float | None


class EarlyLeaveForecast(_OfVehicle):
    k: float
    battery_pct: float | None
    planned_off_s: float
    must_leave_s: float


class HomeByMission(_OfVehicle):
    battery_pct: float | None


class ShortDuty(_OfVehicle):
    battery_pct: float
    light_s: float


class ReliefEarly(_OfDuty):
    station: str
    planned_launch_s: float
    launch_s: float


class DutyAdded(_OfDuty):
    station: str
    launch_s: float
    off_s: float
    reason: str


class DutySkipped(_OfDuty):
    reason: str


class NoFreeVehicle(_OfDuty):
    station: str


class NoVehicleWithBattery(_OfDuty):
    station: str
    best_battery_pct: float
    needed_pct: float


class FleetShort(DutyEvent):
    """The forecast says the free fleet cannot fly every pending duty: said at once, with
    the duties no vehicle's battery covers and the light they would have given."""

    duties: str  # comma-separated duty ids
    stations: str
    short_s: float  # lighting those duties were to give, seconds
    free_vehicles: int

    def statustext(self) -> str:
        """The one line every ground station is told (the dashboard's words, shorter)."""
        return (
            f"Fleet short: no battery for {self.duties} ({self.stations}, "
            f"{self.short_s:g} s of light)"
        )


class StationUnservable(DutyEvent):
    """Sorties in a row to ``station`` dropped their mission the same way (``mode``) before
    they lit anything: no more are launched there. Said at once, with the light its users
    still needed (``dark_s``, from now to the station's window end)."""

    station: str
    sorties: int  # sorties to it that dropped their mission since it was last lit
    mode: str
    dark_s: float
    skipped: str  # its pending duties, now skipped (comma-separated)

    def statustext(self) -> str:
        """The one line every ground station is told."""
        return (
            f"{self.station} unservable: {self.sorties} sorties dropped their mission "
            f"({self.mode}); its users stay dark {self.dark_s:g} s"
        )


class Reallocated(DutyEvent):
    """The fleet is short: the drones left were given to the stations where they keep the
    most users lit (gcs.run.reallocate), with the users' weighted dark time forecast so and
    station by station."""

    assignments: str  # "vehicle>station", in lighting order
    held_back: str  # pending duties given no drone (they fly only on one given to no duty)
    dark_user_s: float
    station_by_station_user_s: float


class WindowShift(DutyEvent):
    station: str
    late_s: float
