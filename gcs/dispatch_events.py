"""What the dispatcher decided or saw, as typed events (one frozen dataclass per kind).

The :class:`~gcs.dispatch.Dispatcher` hands each event to its ``on_event`` callback; the
orchestrator writes it to ``events.jsonl`` as ``{"kind": event.kind, **event.fields()}``,
the same line the run log has always had. Times are run seconds, rounded where the log
shows them rounded; ``battery_pct`` is the vehicle's latest reading.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

__all__ = [
    "DutyAdded",
    "DutyEvent",
    "DutySkipped",
    "EarlyLeaveForecast",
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
    "VehicleBack",
    "VehicleLost",
    "WindowShift",
]


@dataclass(frozen=True)
class DutyEvent:
    """Base: every event names its duty (or, for :class:`WindowShift`, its station)."""

    kind: ClassVar[str] = ""

    def fields(self) -> dict[str, Any]:
        """The event's fields in declaration order, as the log writes them."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclass(frozen=True)
class _OfDuty(DutyEvent):
    duty: str


@dataclass(frozen=True)
class _OfVehicle(_OfDuty):
    vehicle: int


@dataclass(frozen=True)
class VehicleLost(_OfVehicle):
    kind: ClassVar[str] = "vehicle_lost"
    station: str
    state: str  # the duty's state when it was lost


@dataclass(frozen=True)
class VehicleBack(_OfVehicle):
    kind: ClassVar[str] = "vehicle_back"
    landed_state: str


@dataclass(frozen=True)
class SortieAborted(_OfVehicle):
    kind: ClassVar[str] = "sortie_aborted"
    mode: str
    landed_state: str


@dataclass(frozen=True)
class OnStation(_OfVehicle):
    kind: ClassVar[str] = "on_station"
    station: str
    battery_pct: float | None


@dataclass(frozen=True)
class LeftStation(_OfVehicle):
    kind: ClassVar[str] = "left_station"
    station: str
    battery_pct: float | None


@dataclass(frozen=True)
class LeftEarly(_OfVehicle):
    kind: ClassVar[str] = "left_early"
    station: str
    off_s: float


@dataclass(frozen=True)
class Landed(_OfVehicle):
    kind: ClassVar[str] = "landed"
    battery_pct: float | None


@dataclass(frozen=True)
class EarlyLeaveForecast(_OfVehicle):
    kind: ClassVar[str] = "early_leave_forecast"
    k: float
    battery_pct: float | None
    planned_off_s: float
    must_leave_s: float


@dataclass(frozen=True)
class HomeByMission(_OfVehicle):
    kind: ClassVar[str] = "home_by_mission"
    battery_pct: float | None


@dataclass(frozen=True)
class ShortDuty(_OfVehicle):
    kind: ClassVar[str] = "short_duty"
    battery_pct: float
    light_s: float


@dataclass(frozen=True)
class ReliefEarly(_OfDuty):
    kind: ClassVar[str] = "relief_early"
    station: str
    planned_launch_s: float
    launch_s: float


@dataclass(frozen=True)
class DutyAdded(_OfDuty):
    kind: ClassVar[str] = "duty_added"
    station: str
    launch_s: float
    off_s: float
    reason: str


@dataclass(frozen=True)
class DutySkipped(_OfDuty):
    kind: ClassVar[str] = "duty_skipped"
    reason: str


@dataclass(frozen=True)
class NoFreeVehicle(_OfDuty):
    kind: ClassVar[str] = "no_free_vehicle"
    station: str


@dataclass(frozen=True)
class NoVehicleWithBattery(_OfDuty):
    kind: ClassVar[str] = "no_vehicle_with_battery"
    station: str
    best_battery_pct: float
    needed_pct: float


@dataclass(frozen=True)
class WindowShift(DutyEvent):
    kind: ClassVar[str] = "window_shift"
    station: str
    late_s: float
