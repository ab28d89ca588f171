"""The run's decisions: which vehicle flies which duty, when, and when it comes home (sans-I/O).

Theory of operation
-------------------
The plan (``planner.plan``) says which station needs light from when to when and lists the
sorties (*duties*) that keep it lit, each with a takeoff time. The plan is a forecast; the
run acts on what the vehicles report. :class:`Dispatcher` is the decision core (sans-I/O): it
is fed the run time and the telemetry of every vehicle and returns actions; the
:class:`~gcs.run.orchestrator.Orchestrator` edge carries them out over a
:class:`~gcs.link.mavlink_gcs.GcsLink` (upload the duty's mission —
``planner.mission.mission_items`` — arm, MISSION_START; RTL) and logs every decision to the event
log.

Duty states (every transition is a row of :data:`DUTY_TABLE`, moved by a :class:`DutyInput`)::

    PENDING ──launch──► LAUNCHED ──airborne──► OUTBOUND ──on station──► ON_STATION
       │                    │                      │                        │
       │ (no vehicle: wait) └──────── lost ────────┴────────── lost ────────┴─► LOST
       └─► SKIPPED (run over)            RETURNING ◄─ home ordered / left ──┘
                                         ▲  (link back, still in the air: from LOST)
                                              └──────── on ground ─────────────► DONE

Rules, applied every tick:

1. **Launch** a PENDING duty at its launch time on a free vehicle (landed, not lost, not on
   another duty) whose *measured* battery covers the flight out, the lighting until the duty's
   off time and the flight home plus the reserve; the planned vehicle is preferred. Its
   mission lights until the duty's absolute off time (so a relief launched early lights
   longer, not earlier). No vehicle with enough battery: the one with the most, lighting what
   it can (rule 2 then brings its relief early); none free at all: retry next tick. A
   vehicle whose pad is within the planning rule of a station still to be lit (its takeoff
   and landing pass beside that station's lit drone) is chosen only when no other can fly.
2. **Measured battery forecast.** For an airborne duty, the whole-percent readings since
   launch are fitted to the model's forecast drop for the same phases (``gcs.run.drain``: the
   times the reading steps down, weighted by how well each step is timed, with the fleet's
   calibrated spread as the prior), giving the drain factor ``k`` (the drone's consumption
   and capacity against the model's) and its uncertainty. The time the drone must leave
   (charge = home leg × k + reserve + one reading step) is ``must_leave``, forecast at the
   upper ``confidence_z`` bound of ``k``: while the readings are few the bound is the prior's,
   which the plan (made at a quantile of the same spread) already holds, so nothing moves on
   noise. If ``must_leave`` is before the duty's off time, the off time moves up to it and
   the station's next duty launches early enough to be on station ``handover_s`` before it;
   if the station has no next duty, an extra duty is created. At ``must_leave`` the drone is
   ordered home. When the pending duties then need more battery than the free fleet holds,
   a ``fleet_short`` event says so at once.
3. **Lost vehicle** (no heartbeat for ``lost_after_s``, or a critical state with its
   SYS_STATUS saying the IMU is unhealthy, ``VehicleTelemetry.link_lost``): its duty is LOST,
   the vehicle is never used again, and a replacement duty for the rest of the lost one's
   service launches now on the free fleet. If the lost vehicle
   is heard from again while still in the air (a link lost and restored), it is sent home
   (LOST → RETURNING) and the run waits for it to land. A drone that drops its mission
   before it lit anything (on the way out, holding beside the station) or lands on the way
   is replaced at once too; after :data:`UNSERVABLE_AFTER` such sorties in a row at one
   station, each dropped the same way (a dark floor: every first move refused, the drone
   lands), the station is given up: no more launches there, a ``station_unservable`` event
   and STATUSTEXT say its users stay dark.
4. **End**: when every duty is DONE/LOST/SKIPPED; or on
   :meth:`gcs.run.orchestrator.Orchestrator.stop` (Ctrl-C, SIGTERM) every airborne vehicle is
   ordered home and the run waits for them to land.
5. **Landing sequence** (docs/separation.md#landings): a lit drone due home (its off time,
   the stop) whose way home would meet a neighbour's landing or takeoff stays lit until it
   is clear, as its battery allows.
6. **Descent at the hold point**: a drone on its level leg to above its hold point holds
   there on its layer (Hold) while a way home crosses its column as now seen, and flies on
   once it is clear (docs/separation.md#the-hand-over).

Times inside the dispatcher are run seconds (0 = the run's first takeoff slot), the plan's
time base.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from operator import attrgetter
from typing import TYPE_CHECKING

import numpy as np

from gcs.link.mavlink_ids import Px4Mode
from gcs.link.telemetry import LandedState, VehicleTelemetry
from gcs.run.dispatch_events import (
    Choreography,
    DutyAdded,
    DutyEvent,
    DutySkipped,
    EarlyLeaveForecast,
    FleetShort,
    HomeByMission,
    Landed,
    LeftEarly,
    LeftStation,
    NoFreeVehicle,
    NoVehicleWithBattery,
    OnStation,
    Reallocated,
    ReliefEarly,
    ShortDuty,
    SortieAborted,
    StationUnservable,
    VehicleBack,
    VehicleLost,
    WindowShift,
)
from gcs.run.drain import DrainEstimate, Reading, estimate_drain
from gcs.run.reallocate import FleetDrone, Option, StationNeed, reallocate, station_by_station
from planner.confidence import LEAVE_MARGIN_PCT
from planner.deconflict import (
    NEIGHBOUR_PAD_M,
    PLAN_RULE,
    STAGGER_S,
    SeparationRule,
    SortieGeometry,
    Track,
    Waypoint,
    first_conflict,
    sortie_track,
    time_to_hold_s,
    track_as_seen,
)
from planner.energy import EnergyModel
from planner.mission import MissionItem, SortieSeq, sortie_items, sortie_shape
from planner.records import Frozen
from planner.timeline import SortieProfile, flight_profile

if TYPE_CHECKING:
    from planner.plan import Plan

__all__ = [
    "DECIDED_ON",
    "Action",
    "DispatchConfig",
    "Dispatcher",
    "Duty",
    "DUTY_TABLE",
    "DutyError",
    "DutyInput",
    "DutyState",
    "HoldDescent",
    "Launch",
    "Release",
    "Resume",
    "SendHome",
    "StationGeom",
    "VehicleAction",
    "duty_mission",
    "vehicle_pads",
    "landing_floor_pct",
    "next_state",
    "plan_duties",
    "station_geoms",
]


LAUNCH_ATTEMPTS = 3  # launches of one duty that may fail before it is given up
# Near its pad a drone is where its dead reckoning put it: 0.3-0.6 m off under the field's
# errors (docs/sitl.md#field-realism), for which the default grid's 1.25 m leaves nothing
# (a mission pad re-centres a landing only from 0.8 m). The paths of drones from
# neighbouring pads are checked against each other with that much more across (the landing
# sequence, docs/separation.md#landings).
PAD_DRIFT_M = 0.5
# A height at which a drone has certainly left its pad (the ToF reads ~0.1 m on the ground).
LEFT_GROUND_M = 0.3
# A drone held before its descent at its hold point flies on once its descent from now
# is clear of the way home by this much timing error (it was held with launch_slack_s,
# its own arrival above the hold point then still ahead): held by the full slack, seed 45's
# relief waited until the drone it relieved had to go, its users dark 3.4 s.
FLY_ON_SLACK_S = 1.0
# Its mission's items from its climb's end to its level leg's (planner.mission.SortieSeq).
_TO_HOLD_SEQS = (SortieSeq.SPEED, SortieSeq.TO_HOLD)
NEAR_PADS_RULE = replace(PLAN_RULE, horizontal_m=PLAN_RULE.horizontal_m + PAD_DRIFT_M)
# The dispatcher's position is the last LOCAL_POSITION_NED, streamed at 1 Hz
# (gcs.link.telemetry.STREAM_RATES_HZ): up to this old when it is read.
POSITION_AGE_S = 1.0
# A drone this far behind its expected path (after POSITION_AGE_S) has its path moved on.
CATCH_UP_MIN_S = 0.5
# A position farther than this from every point of a drone's expected way out is not
# matched to it (it is off its path, not behind it).
ON_PATH_M = 1.0


# Every field of a vehicle's telemetry the dispatcher and the orchestrator decide on: the
# same values of these (and the same answer to "heartbeat older than the loss time") decide
# nothing new (docs/station.md#when-the-station-ticks).
DECIDED_ON = attrgetter(
    "mode", "armed", "system_status", "battery_pct", "east_m", "north_m", "up_m",
    "landed_state", "mission_seq", "link_lost",
)  # fmt: skip


# Sorties in a row at one station that drop their mission the same way before it lit
# anything, after which the station is given up (seen: a floor too dark for the Tellos'
# vision positioning, 57 sorties each landing at its first move, nobody ever lit).
UNSERVABLE_AFTER = 3


class DutyState(enum.Enum):
    PENDING = "pending"
    LAUNCHED = "launched"
    OUTBOUND = "outbound"
    HOLDING = "holding"  # beside the station at its hold point, lit, waiting for the swap
    ON_STATION = "on_station"
    RETURNING = "returning"
    DONE = "done"
    LOST = "lost"
    SKIPPED = "skipped"


class DutyInput(enum.Enum):
    """What moves a duty from one state to the next (:data:`DUTY_TABLE`)."""

    LAUNCH = "launch"  # a free vehicle is given the duty
    LAUNCH_FAILED = "launch failed"  # the edge could not start its mission; try again
    GIVE_UP = "give up"  # launches failed LAUNCH_ATTEMPTS times
    SKIP = "skip"  # too late to be worth flying, or the run is stopping
    AIRBORNE = "airborne"
    MISSION_DROPPED = "mission dropped"  # out of mission mode on the way out: sent home
    AT_HOLD = "at hold"  # reached the station's hold point (planner.paths)
    ON_STATION = "on station"
    LEFT_STATION = "left station"
    LOST = "lost"
    BACK_IN_AIR = "back in air"  # a lost vehicle heard again while flying: sent home
    LANDED = "landed"


_S, _I = DutyState, DutyInput
_IN_FLIGHT = (_S.LAUNCHED, _S.OUTBOUND, _S.HOLDING, _S.ON_STATION, _S.RETURNING)
# The edge reports a failed launch when its upload or MISSION_START ends, by which time the
# ticks in between may have moved the duty on (even to LOST): it restarts from any of them.
_LAUNCHING = (*_IN_FLIGHT, _S.LOST)
DUTY_TABLE: dict[tuple[DutyState, DutyInput], DutyState] = {
    (_S.PENDING, _I.LAUNCH): _S.LAUNCHED,
    (_S.PENDING, _I.SKIP): _S.SKIPPED,
    **{(s, _I.LAUNCH_FAILED): _S.PENDING for s in _LAUNCHING},
    **{(s, _I.GIVE_UP): _S.SKIPPED for s in _LAUNCHING},
    (_S.LAUNCHED, _I.AIRBORNE): _S.OUTBOUND,
    (_S.LAUNCHED, _I.MISSION_DROPPED): _S.RETURNING,
    (_S.OUTBOUND, _I.MISSION_DROPPED): _S.RETURNING,
    (_S.OUTBOUND, _I.ON_STATION): _S.ON_STATION,
    (_S.OUTBOUND, _I.AT_HOLD): _S.HOLDING,
    (_S.HOLDING, _I.ON_STATION): _S.ON_STATION,
    (_S.HOLDING, _I.MISSION_DROPPED): _S.RETURNING,
    (_S.ON_STATION, _I.LEFT_STATION): _S.RETURNING,
    **{(s, _I.LOST): _S.LOST for s in _IN_FLIGHT},
    (_S.LOST, _I.BACK_IN_AIR): _S.RETURNING,
    **{(s, _I.LANDED): _S.DONE for s in _IN_FLIGHT},
}


class DutyError(AssertionError):
    """An input the duty table has no transition for in that state: a dispatcher bug."""


def next_state(state: DutyState, event: DutyInput) -> DutyState:
    try:
        return DUTY_TABLE[(state, event)]
    except KeyError:
        raise DutyError(f"duty in {state.value!r} cannot take {event.value!r}") from None


_ACTIVE = (
    DutyState.LAUNCHED,
    DutyState.OUTBOUND,
    DutyState.HOLDING,
    DutyState.ON_STATION,
    DutyState.RETURNING,
)
_AIRBORNE_LIGHTING = (
    DutyState.LAUNCHED,
    DutyState.OUTBOUND,
    DutyState.HOLDING,
    DutyState.ON_STATION,
)
_COMING = (DutyState.LAUNCHED, DutyState.OUTBOUND, DutyState.HOLDING)
_OUTBOUND = (DutyState.LAUNCHED, DutyState.OUTBOUND)
_FINAL = (DutyState.DONE, DutyState.LOST, DutyState.SKIPPED)


@dataclass
class Duty:
    """One sortie to one station, as the run flies it."""

    id: str
    station_id: str
    planned_uav: int | None  # the plan's drone number (None for a duty the run added)
    launch_at_s: float
    off_at_s: float  # when the light duty ends (run seconds)
    reason: str = "plan"
    state: DutyState = DutyState.PENDING
    vehicle: int | None = None
    launched_at_s: float | None = None
    on_station_at_s: float | None = None
    left_at_s: float | None = None
    landed_at_s: float | None = None
    battery_start_pct: float | None = None
    battery_end_pct: float | None = None
    home_ordered: bool = False
    k: float = 1.0
    must_leave_s: float | None = None
    light_s: float = 0.0  # lighting time in the uploaded mission
    was_airborne: bool = False
    # Run time its telemetry first showed it off the ground (height >= LEFT_GROUND_M): the
    # takeoff as flown, which command loss delays past MISSION_START (the stagger counts
    # from it, docs/separation.md#pads).
    off_ground_at_s: float | None = None
    samples: list[tuple[float, float]] = field(default_factory=list)  # (run s, battery %)
    readings: list[Reading] = field(default_factory=list)  # since launch (gcs.run.drain)
    k_sigma: float = 0.0  # the drain estimate's standard deviation
    layer_m: float = 0.0  # its transit layer
    gated: bool = False  # holds beside the station until released (a hand-over)
    released: bool = False  # told to move in from its hold point
    track: Track | None = None  # its path in run time, as the station expects it now
    geometry: SortieGeometry | None = None  # pad, station, hold, exit, layer
    exit_sent: bool = False  # told to leave the station by its exit lane
    track_hold_s: float = 0.0  # the hold its expected path assumes
    # How far behind its expected path its telemetry showed it on the way out (lost or late
    # replies hold each leg back: docs/separation.md#the-hand-over); the path starts this
    # much after the launch.
    track_lag_s: float = 0.0
    track_light_s: float = 0.0  # ... and the lighting
    drain_fit: tuple[int, DrainEstimate] | None = None  # (readings fitted, the fit)
    # Its legs as its vehicle flies them (planner.timeline.flight_profile: pad, layer, hold
    # and exit points); None where the plan has no paths (the station's profile is used).
    profile: SortieProfile | None = None
    assigned: int | None = None  # the vehicle a fleet-short re-allocation gave it
    held_back: bool = False  # ... or none: it flies only on a vehicle no other duty was given
    mode: str = ""  # its vehicle's flight mode, as last heard
    # The layer the plan flies it on (None: no paths): tried first at launch, since the plan
    # chose it against every other sortie's whole path (a return that crosses another).
    plan_layer_m: float | None = None
    # Told to hold where it is (PX4 Hold) before its descent at its hold point, because a
    # drone's way home crosses that column as now seen (docs/separation.md#the-hand-over),
    # since when, and the word to fly on sent but its vehicle not yet seen back in Mission.
    held_out_s: float | None = None
    resuming: bool = False
    held_total_s: float = 0.0  # ... and how long such holds lasted before this one


@dataclass(frozen=True)
class StationGeom:
    """What the dispatcher needs of a station: where, how high, when, and its flight costs."""

    id: str
    x_m: float
    y_m: float
    altitude_m: float
    light_from_s: float
    light_until_s: float
    reach_s: float  # takeoff → on station
    home_s: float  # off station → landed
    outbound_j: float
    inbound_j: float
    light_w: float
    outbound_phases: tuple[tuple[float, float], ...]  # (duration_s, energy_j) per phase
    hold_xy_m: tuple[float, float] | None = None  # where a relief waits (planner.paths)
    exit_xy_m: tuple[float, float] | None = None  # where the drone it relieves leaves to
    # When each of its users stops needing light (run s; the plan's, before a late start).
    user_ends_s: tuple[float, ...] = ()


class VehicleAction(Frozen):
    """What the orchestrator is to do with ``vehicle`` for ``duty``."""

    duty: Duty
    vehicle: int


class Launch(VehicleAction):
    light_s: float
    layer_m: float | None = None  # its transit layer (None: the plan's)
    gated: bool = False  # hold beside the station until a Release


class SendHome(VehicleAction):
    """Bring a vehicle home: by its own mission from item ``seq`` (its exit lane), or by
    RTL where ``seq`` is None."""

    why: str
    seq: int | None = None


class Release(VehicleAction):
    """Move a holding relief in to its station (its mission from SortieSeq.MOVE_IN), once
    each duty in ``after`` (the station's incumbents, told to leave by their exit lanes) had
    its exit accepted: a vehicle that refuses the jump (its Tello unheard) is not leaving."""

    why: str
    after: tuple[Duty, ...] = ()


class HoldDescent(VehicleAction):
    """Hold where it is (PX4 Hold: the Tello finishes the move it flies, then hovers on its
    layer) instead of descending at its hold point: ``behind``'s way home crosses that
    column."""

    behind: str


class Resume(VehicleAction):
    """Fly on with its mission (Mission mode, from the item it held in)."""


Action = Launch | SendHome | Release | HoldDescent | Resume


@dataclass(frozen=True)
class DispatchConfig:
    battery_j: float
    reserve_pct: float
    handover_s: float
    # On top of the reserve, for a launch and for the forecast that sends a drone home: what
    # the whole-percent charge can hide (the drain's spread is in the plan's quantile and the
    # forecast's bound already; the legs home are priced as flown). The plan keeps the same
    # (planner.confidence.LEAVE_MARGIN_PCT), so a drone on plan is not sent home early.
    margin_pct: float = LEAVE_MARGIN_PCT
    lost_after_s: float = 5.0
    on_station_tolerance_m: float = 0.35
    min_light_s: float = 5.0  # a launch that could light less than this is not worth it
    replan_s: float = 3.0  # a forecast must move the off time by more than this to act
    home_grace_s: float = 3.0  # a hover ending this soon is not cut short by an RTL
    abort_after_s: float = 8.0  # out of mission mode this long after launch: sortie aborted
    base_xy_m: tuple[float, float] = (0.0, 0.0)
    # The drain estimate (gcs.run.drain): the prior σ of a drone's drain factor (the fleet's
    # calibrated spread, planner.confidence.drain_sigma) and the one-sided z a leave time is
    # forecast at (1.645: the drone leaves in time for 95 % of what its readings allow).
    drain_sigma: float = 0.0424
    confidence_z: float = 1.645
    # A landed drone flies again with a full battery this long after landing (the plan's
    # fleet.recharge_s); None: never (the fleet-short forecast counts only what is left).
    recharge_s: float | None = None
    # Each vehicle's pad (scene metres): its home, from which it reports its position. A
    # vehicle without one is taken to be at the base.
    pads: Mapping[int, tuple[float, float]] = field(default_factory=dict)
    layers_m: tuple[float, ...] = ()  # transit layers (planner.deconflict.layer_heights)
    speed_mps: float = 1.0
    launch_slack_s: float = 3.0  # timing error a new path is checked against others with
    keep_for_relief_s: float = 30.0  # an incumbent waits this long past its time for a relief
    # A drone due home whose way home is not clear of a neighbour's landing or takeoff stays
    # lit on station, as its battery allows, at most this long past its time (the landing
    # sequence, docs/separation.md#landings); then it goes anyway.
    land_hold_max_s: float = 45.0
    # A drone on its way out holds on its layer before descending at its hold point while a
    # way home crosses that column (the descent check, docs/separation.md#the-hand-over), at
    # most this long; then it descends anyway (a way home that never comes, a stale path).
    descent_hold_max_s: float = 15.0
    # The energy model a duty's legs are priced with (planner.timeline.flight_profile, as the
    # plan's); None: the stations' plan profiles only.
    energy: EnergyModel | None = None
    # When the fleet runs short, give the drones left to the stations where they keep the
    # most users lit (gcs.run.reallocate); False: the shortage falls station by station.
    reallocate: bool = True


class Dispatcher:
    """The run's decisions (sans-I/O): ``tick(now, vehicles)`` → actions to carry out."""

    def __init__(
        self,
        stations: Sequence[StationGeom],
        duties: Sequence[Duty],
        vehicles: Sequence[int],
        config: DispatchConfig,
        *,
        on_event: Callable[[DutyEvent], None] | None = None,
    ) -> None:
        self.stations = {s.id: s for s in stations}
        self.duties: list[Duty] = list(duties)
        self.vehicles = list(vehicles)
        self.config = config
        self.lost: set[int] = set()
        # Vehicles of this run not on yet (switched on later: docs/tello-field.md#power-on),
        # each with when it is due ready and the battery it is expected to bring: the fleet
        # forecast counts them. The edge removes one once it is heard (or missed).
        self.expected: dict[int, tuple[float, float]] = {}
        self._on_event = on_event or (lambda event: None)
        self._pct_per_j = 100.0 / config.battery_j
        self._waiting_noted: set[str] = set()
        self._held_noted: set[tuple[str, str]] = set()
        self._extra = 0
        self.stopping = False
        # When each station must stay lit until: the plan's, moved later if its first drone
        # arrives late (the users' durations count from the moment they are lit).
        self.window_end = {s.id: s.light_until_s for s in stations}
        self._lit_once: set[str] = set()
        self._late_s: dict[str, float] = {}  # how far each station's window has moved
        # Per station: how each sortie since it was last lit dropped its mission (the mode
        # it was in), and the stations given up (UNSERVABLE_AFTER the same way in a row).
        self._aborts: dict[str, list[str]] = {}
        self.unservable: set[str] = set()
        self._launch_failures: dict[str, int] = {}
        self._short_noted: frozenset[str] = frozenset()
        self._profiles: dict[tuple[str, int, float], SortieProfile] = {}
        # Per duty: the model's drop at the end of its way out (_forecast's every tick),
        # with what it was worked out from (launch, reach, hold, legs): redone if one moves.
        self._reach_drop: dict[str, tuple[float, float, float, SortieProfile | None, float]] = {}
        # Stopping: the lit drones whose way home waits for a neighbour's (the landing
        # sequence), by duty id, each with why it is going home.
        self._homes_held: dict[str, str] = {}
        # The telemetry of the last tick: a held drone's way home is checked against where
        # the others are seen, not only where their forecast puts them (_home_waits).
        self._seen: Mapping[int, VehicleTelemetry] = {}
        # The duties whose run of equal battery readings the last tick carried to its time
        # (_forecast): a quiet tick carries them on (quiet_tick).
        self._read: list[Duty] = []
        # Per lit duty, what its last full _follow read (its vehicle's telemetry and what of
        # the duty its forecast rests on) and whether it carried its readings on: a tick
        # that finds the same follows it quietly (_lit_unchanged).
        self._lit_seen: dict[str, tuple[tuple[object, ...], bool]] = {}

    # -- public

    @property
    def finished(self) -> bool:
        return all(d.state in _FINAL for d in self.duties)

    def busy_vehicles(self) -> set[int]:
        return {d.vehicle for d in self.duties if d.state in _ACTIVE and d.vehicle is not None}

    def airborne_duties(self) -> list[Duty]:
        return [d for d in self.duties if d.state in _ACTIVE]

    def landed_for_good(
        self, sysid: int, v: VehicleTelemetry, now_s: float, tel_now_s: float
    ) -> bool:
        """``sysid`` (telemetry ``v``) is on its pad, disarmed, heard and free, and could
        never be given a sortie again: none is planned for it, and as a spare it could not
        make any launch the rules would make (at least ``min_light_s`` lit at a station still
        open, the energy priced leg by leg as a launch prices it). A pack on the ground only
        drains and windows only close, so once true it stays true, unless the forecast's
        battery swap (``recharge_s``) comes in time (then it is not). The station switches
        such a drone off (docs/tello-field.md#power-on)."""
        # The telemetry's own checks first: most vehicles asked are flying (off the ground),
        # and the busy set is built from every duty.
        if v.armed or v.battery_pct is None or v.landed_state != LandedState.ON_GROUND:
            return False
        if sysid in self.lost or sysid in self.busy_vehicles():
            return False
        if self._vehicle_lost(v, tel_now_s):
            return False
        return not self._could_fly_again(sysid, v.battery_pct, now_s)

    def _could_fly_again(self, sysid: int, battery_pct: float, now_s: float) -> bool:
        cfg = self.config
        for x in self.duties:
            if x.state is DutyState.PENDING and self._planned_vehicle(x) == sysid:
                return True
        landed = [x.landed_at_s for x in self.duties if x.vehicle == sysid and x.landed_at_s]
        last_end = max(self.window_end.values(), default=now_s)
        if cfg.recharge_s is not None and max(landed, default=now_s) + cfg.recharge_s < last_end:
            return True  # the fleet forecast counts its swapped pack (_check_fleet)
        spare_j = max(0.0, battery_pct - cfg.reserve_pct - cfg.margin_pct) / self._pct_per_j
        for st in self.stations.values():
            if st.id in self.unservable:
                continue
            prof = self._profile(st, sysid, min(cfg.layers_m, default=0.0))
            if prof is None:
                reach = st.reach_s
                light = (spare_j - st.outbound_j - st.inbound_j) / st.light_w
            else:
                reach, light = prof.reach_s, prof.max_light_s(spare_j)
            if min(light, self.window_end[st.id] - (now_s + reach)) >= cfg.min_light_s:
                return True
        return False

    def launch_failed(self, d: Duty) -> None:
        """The edge could not start ``d``'s mission (upload refused, MISSION_START failed):
        back to PENDING (the next tick tries again, maybe on another vehicle); after
        :data:`LAUNCH_ATTEMPTS` failures the duty is given up, and the forecast of its station
        finds the gap."""
        n = self._launch_failures.get(d.id, 0) + 1
        self._launch_failures[d.id] = n
        d.vehicle = None
        d.launched_at_s = None
        self._move(d, DutyInput.LAUNCH_FAILED if n < LAUNCH_ATTEMPTS else DutyInput.GIVE_UP)
        if n >= LAUNCH_ATTEMPTS:
            self._emit(DutySkipped(duty=d.id, reason=f"launch failed {n} times"))

    def stop(self, now_s: float, *, at_once: bool = False) -> list[Action]:
        """Ctrl-C / end: no more launches; every airborne vehicle is sent home. A lit drone
        whose way home would meet a neighbour's goes when it is clear (the next ticks: the
        landing sequence), unless ``at_once`` (the run is ending now: nothing waits)."""
        self.stopping = True
        out: list[Action] = []
        for d in sorted(self.duties, key=lambda x: x.must_leave_s or math.inf):
            if d.state is DutyState.PENDING:
                self._move(d, DutyInput.SKIP)
            elif d.state in _AIRBORNE_LIGHTING and d.vehicle is not None and not d.home_ordered:
                d.off_at_s = min(d.off_at_s, now_s)
                if d.state is DutyState.ON_STATION and not at_once:
                    self._homes_held[d.id] = "stop"
                    continue
                d.home_ordered = True
                out.append(self._home(d, "stop", now_s))
        if at_once:
            self._homes_held.clear()
        return out + self._held_homes(now_s)

    def _home(self, d: Duty, why: str, now_s: float) -> SendHome:
        """Home by the duty's own lanes: from the station by its exit lane, from anywhere
        else (on the way out, or holding beside the station) level at its layer to above its
        pad; RTL where the vehicle flies no mission of ours."""
        assert d.vehicle is not None
        lit = d.state is DutyState.ON_STATION or (d.state is DutyState.HOLDING and d.released)
        if lit and d.mode not in ("", "unknown", Px4Mode.MISSION):
            # Out of its mission (a move the link gave up: it holds, lit): a jump to the
            # exit item would be accepted and fly nothing, and its relief, released on it,
            # would move in onto it. RTL; the relief moves in once it has left.
            seq: int | None = None
        elif lit:
            seq = SortieSeq.EXIT
            self._retime(d, now_s, exit=True)
            d.exit_sent = True
        elif d.held_out_s is not None:
            # In Hold (or maybe still): a jump moves its mission's item and flies nothing.
            seq = None
            d.held_out_s, d.resuming = None, False
        elif d.state in (DutyState.LAUNCHED, DutyState.OUTBOUND, DutyState.HOLDING):
            seq = SortieSeq.TO_PAD
        else:
            seq = None
        return SendHome(d, d.vehicle, why, seq)

    def tick(
        self, now_s: float, vehicles: Mapping[int, VehicleTelemetry], tel_now_s: float
    ) -> list[Action]:
        """One decision round. ``tel_now_s`` is the clock value the telemetry is stamped in."""
        out: list[Action] = []
        self._seen = vehicles
        self._read = []
        for d in self.duties:
            if d.state in _ACTIVE and d.vehicle is not None:
                v = vehicles.get(d.vehicle)
                if d.state is not DutyState.ON_STATION:
                    out += self._follow(d, now_s, v, tel_now_s)
                    continue
                seen = self._lit_inputs(d, v, now_s, tel_now_s)
                was = self._lit_seen.get(d.id)
                if seen is not None and was is not None and was[0] == seen:
                    if was[1]:  # what the full one would have done but the forecast's time
                        last = d.readings[-1]
                        d.readings[-1] = Reading(last.pct, last.first_s, now_s)
                        self._read.append(d)
                    continue
                n_read = len(self._read)
                out += self._follow(d, now_s, v, tel_now_s)
                seen = self._lit_inputs(d, v, now_s, tel_now_s)
                if seen is None or d.state is not DutyState.ON_STATION:
                    self._lit_seen.pop(d.id, None)
                else:
                    self._lit_seen[d.id] = (seen, len(self._read) > n_read)
            elif d.state is DutyState.LOST and d.vehicle is not None and not d.home_ordered:
                out += self._recovered(d, vehicles.get(d.vehicle), tel_now_s)
        out += self._held_homes(now_s)
        if not self.stopping:
            out += self._descents(now_s)
            out += self._swaps(now_s, vehicles)
            # (Sorted only when one is due: nothing changes a duty before one launches.)
            due = any(d.state is DutyState.PENDING and d.launch_at_s <= now_s for d in self.duties)
            for d in sorted(self.duties, key=lambda x: x.launch_at_s) if due else ():
                if d.state is DutyState.PENDING and d.launch_at_s <= now_s:
                    act = self._launch(d, now_s, vehicles, tel_now_s)
                    if act is not None:
                        out.append(act)
            self._check_fleet(now_s, vehicles, tel_now_s)
        return out

    def _lit_inputs(
        self, d: Duty, v: VehicleTelemetry | None, now_s: float, tel_now_s: float
    ) -> tuple[object, ...] | None:
        """What :meth:`_follow` of ``d``, lit on station, decides on, where a follow with the
        same would decide nothing new; None where it must run in full: its vehicle unheard,
        the run stopping, ``d`` at or past its off time (the swaps and the landing sequence
        read its must-leave time this tick) or its must-leave time. With the same telemetry
        its transitions are the same (none), and its forecast's must-leave only moves later
        between two readings (the bound drains faster than the fit: ``wake_s``), so neither
        an early leave nor its home order can come of it; only the stored must-leave time
        stays the last full follow's."""
        if v is None or self.stopping or d.must_leave_s is None:
            return None
        if now_s >= d.off_at_s or now_s >= d.must_leave_s:
            return None
        return (
            DECIDED_ON(v),
            tel_now_s - v.last_heartbeat_s > self.config.lost_after_s,
            d.home_ordered,
            d.off_at_s,
            d.launched_at_s,
            d.battery_start_pct,
            d.track_hold_s,
            d.profile,
            len(d.readings),
            d.was_airborne,
        )

    def wake_s(self, now_s: float) -> float:
        """The soonest run time after the tick at ``now_s`` at which a tick could act on the
        time alone, every vehicle's telemetry staying as it was
        (docs/station.md#when-the-station-ticks): a pending duty's launch time, a lit drone's
        off time, a must-leave time, the end of an outbound duty's wait for its mission mode.
        One already past (a launch held, a lit drone past its time waiting for its relief or
        its way home, the stop's held homes) keeps every tick; with none, ``math.inf``."""
        if self._homes_held:
            return -math.inf
        abort_s = self.config.abort_after_s
        soonest = math.inf
        launches: list[float] = []
        for d in self.duties:
            state = d.state
            if state is DutyState.PENDING:
                if not self.stopping:
                    launches.append(d.launch_at_s)
                    soonest = min(soonest, d.launch_at_s)
                continue
            if state not in _AIRBORNE_LIGHTING or d.home_ordered:
                continue
            if d.held_out_s is not None:
                return -math.inf  # held before its descent: flies on as the way home passes
            # (Between two readings the forecast's must-leave only moves later: the bound
            # it is forecast at drains faster than the fit, so waking at the last one is
            # never late, and an early leave is found only as a reading comes in.)
            if d.must_leave_s is not None:
                soonest = min(soonest, d.must_leave_s)
            if state is DutyState.ON_STATION:
                if not self.stopping:
                    soonest = min(soonest, d.off_at_s)
            elif d.launched_at_s is not None and now_s - d.launched_at_s <= abort_s:
                # _follow's abort, until it is due (after, only a mode heard decides).
                soonest = min(soonest, d.launched_at_s + abort_s)
        recharge = self.config.recharge_s
        if recharge is not None and launches:
            # _check_fleet counts a busy drone's swapped pack from when it is back: once its
            # off time is past, that moves later with the clock, and it stops covering a
            # pending launch at launch - home - recharge (a little earlier: never late).
            latest = max(launches)
            for x in self.duties:
                if x.state not in _ACTIVE or x.vehicle is None:
                    continue
                lead = self.stations[x.station_id].home_s + recharge + 1e-6
                after = max(now_s, x.off_at_s) - 1e-6
                if latest - lead < after:
                    continue  # (the common case: a recharge longer than the run)
                for launch_s in launches:
                    if launch_s - lead >= after:
                        soonest = min(soonest, launch_s - lead)
        return soonest

    def quiet_tick(self, now_s: float) -> None:
        """The edge skipped the tick at ``now_s``: nothing the dispatcher reads changed since
        the last tick and no :meth:`wake_s` was due, so that tick would have decided nothing.
        What it would still have done, the same way: carry each run of equal battery
        readings on to ``now_s`` (the drain fit times a step from the last tick that read
        the level before it, :mod:`gcs.run.drain`), and move the expected path of a drone on
        its way out on as far as its position, still the last tick's, is now behind it
        (:meth:`_catch_up`: the position is up to a telemetry period old, so its lag shows
        only as the ticks go by)."""
        for d in self._read:
            last = d.readings[-1]
            d.readings[-1] = Reading(last.pct, last.first_s, now_s)
        for d in self.duties:
            if d.state in _OUTBOUND and d.vehicle is not None:
                v = self._seen.get(d.vehicle)
                if v is not None:
                    self._catch_up(d, now_s, v)

    def _check_fleet(
        self, now_s: float, vehicles: Mapping[int, VehicleTelemetry], tel_now_s: float
    ) -> None:
        """Say at once when the pending duties need more than the free fleet holds: match
        each (in launch order) to the weakest free vehicle whose battery covers it."""
        pending = sorted(
            (d for d in self.duties if d.state is DutyState.PENDING), key=lambda d: d.launch_at_s
        )
        if not pending:
            return
        recharge = self.config.recharge_s
        # One pass over the duties (this runs every tick), not one a vehicle: each vehicle's
        # first active duty (the busy ones) and, where drones recharge, its last landing.
        busy: dict[int, Duty] = {}
        last_landed: dict[int, float] = {}
        for x in self.duties:
            sysid = x.vehicle
            if sysid is None:
                continue
            if x.state in _ACTIVE and sysid not in busy:
                busy[sysid] = x
            if recharge is not None and x.landed_at_s:
                was = last_landed.get(sysid)
                if was is None or x.landed_at_s > was:
                    last_landed[sysid] = x.landed_at_s
        # (ready at, battery %) of every vehicle the pending duties could still have.
        pool: list[tuple[float, float]] = []
        for sysid, battery_pct in self._heard(vehicles, tel_now_s):
            own = busy.get(sysid)
            if own is not None:
                if recharge is not None:
                    back = max(now_s, own.off_at_s) + self.stations[own.station_id].home_s
                    pool.append((back + recharge, 100.0))
                continue
            pool.append((now_s, battery_pct))
            if recharge is None:
                continue
            last = last_landed.get(sysid)
            if last is not None:
                pool.append((last + recharge, 100.0))
        for sysid, (ready_s, battery_pct) in self.expected.items():
            if sysid not in self.lost:
                pool.append((max(now_s, ready_s), battery_pct))
        free = sum(1 for ready, _ in pool if ready <= now_s)
        short: list[tuple[Duty, float]] = []
        floor = self.config.reserve_pct + self.config.margin_pct
        for d in pending:
            st = self.stations[d.station_id]
            launch = max(now_s, d.launch_at_s)
            light = d.off_at_s - (launch + st.reach_s)
            need = self.sortie_cost_pct(st, light) + floor
            # The weakest that fits (the first of equals).
            best, best_pct = -1, 0.0
            for i, (ready, b) in enumerate(pool):
                if ready <= launch and b >= need and (best < 0 or b < best_pct):
                    best, best_pct = i, b
            if best < 0:
                short.append((d, max(0.0, light)))
            else:
                pool.pop(best)
        ids = frozenset(d.id for d, _ in short)
        if ids and not ids <= self._short_noted:
            self._short_noted |= ids
            if self.config.reallocate:
                dark = self._reallocate(now_s, vehicles, tel_now_s)
                if dark < 1.0:
                    # The duties as planned do not fit, but the drones left, re-allocated,
                    # keep every user lit (spare drones fill in): nothing to alarm anyone.
                    return
            self._emit(
                FleetShort(
                    duties=",".join(d.id for d, _ in short),
                    stations=",".join(sorted({d.station_id for d, _ in short})),
                    short_s=round(sum(s for _, s in short), 1),
                    free_vehicles=free,
                )
            )

    def _reallocate(
        self, now_s: float, vehicles: Mapping[int, VehicleTelemetry], tel_now_s: float
    ) -> float:
        """The fleet is short: the drones left go where they keep the most users lit, across
        stations (:func:`gcs.run.reallocate.reallocate`). Each station's pending duties take
        the drones it was given, in order, retimed to the choice (each on as the one before
        leaves, off when its charge says; the last lights to the station's end); the rest
        are held back (they fly only on a vehicle given to no duty: the choice is a
        forecast, and a vehicle that reappears, or a later re-allocation, may still serve
        them); a station given more drones than duties gets new ones. Returns the users'
        weighted dark time it forecasts."""
        cfg = self.config
        pending = [d for d in self.duties if d.state is DutyState.PENDING]
        sids = sorted({d.station_id for d in pending})
        busy = self.busy_vehicles()
        floor = cfg.reserve_pct + cfg.margin_pct
        drones: list[FleetDrone] = []
        options: list[Option] = []
        heard = [(s, b, now_s) for s, b in self._heard(vehicles, tel_now_s)]
        later = [(s, b, max(now_s, r)) for s, (r, b) in self.expected.items() if s not in self.lost]
        for sysid, battery_pct, ready in heard + later:
            batt = battery_pct
            if sysid in busy:
                if cfg.recharge_s is None:
                    continue
                d = next(x for x in self.duties if x.vehicle == sysid and x.state in _ACTIVE)
                ready = max(now_s, d.off_at_s) + self.stations[d.station_id].home_s
                ready, batt = ready + cfg.recharge_s, 100.0
            drones.append(FleetDrone(sysid, ready))
            spare_j = max(0.0, batt - floor) / self._pct_per_j
            for sid in sids:
                st = self.stations[sid]
                prof = self._profile(st, sysid, min(cfg.layers_m, default=0.0))
                if prof is None:
                    light = (spare_j - st.outbound_j - st.inbound_j) / st.light_w
                    options.append(Option(sysid, sid, st.reach_s, light))
                else:
                    options.append(Option(sysid, sid, prof.reach_s, prof.max_light_s(spare_j)))
        reach_of = {(o.vehicle, o.station): o.reach_s for o in options}
        first = {sid: min((d.ready_s + reach_of[(d.vehicle, sid)] for d in drones), default=now_s)
                 for sid in sids}  # fmt: skip
        needs = [self._need(self.stations[sid], now_s, first[sid]) for sid in sids]
        best = reallocate(needs, drones, options)
        plain = station_by_station(needs, drones, options)
        reach = {(o.vehicle, o.station): o.reach_s for o in options}
        held: list[str] = []
        for sid in sids:
            st = self.stations[sid]
            mine = sorted((d for d in pending if d.station_id == sid), key=lambda d: d.launch_at_s)
            given = best.for_station(sid)
            for i, a in enumerate(given):
                # On station as the one before leaves (the hand-over's lead), off when its
                # charge says; the last lights to the station's end (rule 2 brings it home).
                launch = max(now_s, a.on_s - reach[(a.vehicle, sid)] - cfg.handover_s)
                off = a.off_s if i < len(given) - 1 else max(a.off_s, self.window_end[sid])
                if i < len(mine):
                    d = mine[i]
                    d.launch_at_s, d.off_at_s = launch, off
                else:
                    d = self._add_duty(st, launch, off, "re-allocated")
                d.assigned, d.held_back = a.vehicle, False
            for d in mine[len(given) :]:
                d.assigned, d.held_back = None, True
                held.append(d.id)
        self._emit(
            Reallocated(
                assignments=",".join(f"{a.vehicle}>{a.station}" for a in best.assignments),
                held_back=",".join(held),
                dark_user_s=round(best.total_dark_user_s, 1),
                station_by_station_user_s=round(plain.total_dark_user_s, 1),
            )
        )
        return best.total_dark_user_s

    def _need(self, st: StationGeom, now_s: float, first_s: float) -> StationNeed:
        """What ``st`` still needs from now: lit until its drones there leave (now if none),
        each user until its end (moved as its window was, for a late first drone). A station
        never lit yet is taken as lit from ``first_s`` (the soonest a drone can be there):
        its users' time starts when they are lit, so the wait for it is not dark time."""
        there = [d.off_at_s for d in self.duties
                 if d.station_id == st.id and d.state in _AIRBORNE_LIGHTING]  # fmt: skip
        until = self.window_end[st.id]
        late = until - st.light_until_s
        lit_until = max([now_s, *there])
        if st.id not in self._lit_once and not there:
            wait = max(0.0, first_s - max(now_s, st.light_from_s + late))
            late, until, lit_until = late + wait, until + wait, max(lit_until, first_s)
        ends = tuple(min(until, e + late) for e in st.user_ends_s) or (until,)
        return StationNeed(st.id, lit_until, until, ends)

    def _emit(self, event: DutyEvent) -> None:
        self._on_event(event)

    def _say(self, what: str, d: Duty, **detail: object) -> None:
        """A hand-over or deconfliction step (docs/separation.md), as one event kind."""
        self._emit(
            Choreography(
                duty=d.id,
                vehicle=d.vehicle or 0,
                station=d.station_id,
                what=what,
                detail=", ".join(f"{k}={v}" for k, v in detail.items()),
            )
        )

    def _move(self, d: Duty, event: DutyInput) -> None:
        d.state = next_state(d.state, event)

    # -- rule 3 and state tracking

    def _heard(
        self, vehicles: Mapping[int, VehicleTelemetry], tel_now_s: float
    ) -> Iterator[tuple[int, float]]:
        """This run's vehicles, in order, that are not lost and are heard now, with the battery
        each reports (one that reports none is left out)."""
        for sysid in self.vehicles:
            v = vehicles.get(sysid)
            if sysid in self.lost or v is None or v.battery_pct is None:
                continue
            if self._vehicle_lost(v, tel_now_s):
                continue
            yield sysid, v.battery_pct

    def _vehicle_lost(self, v: VehicleTelemetry | None, tel_now_s: float) -> bool:
        if v is None:
            return True
        # (heartbeat_age_s's own subtraction, inline: asked for every vehicle every tick.)
        if tel_now_s - v.last_heartbeat_s > self.config.lost_after_s:
            return True
        return v.link_lost and v.critical  # the flag first: it is rarely set

    def _recovered(self, d: Duty, v: VehicleTelemetry | None, tel_now_s: float) -> list[Action]:
        """A lost vehicle heard from again while still in the air (a Wi-Fi link lost and
        restored): it stays out of the fleet (its replacement is on the way) but is brought
        home, and the run waits for it to land, instead of leaving it to land by itself
        wherever it hovers."""
        if v is None or self._vehicle_lost(v, tel_now_s):
            return []
        if not v.flying:
            return []
        assert d.vehicle is not None
        self._move(d, DutyInput.BACK_IN_AIR)
        d.home_ordered = True
        self._emit(VehicleBack(duty=d.id, vehicle=d.vehicle, landed_state=v.landed_state))
        return [SendHome(d, d.vehicle, "link back after loss")]

    def _follow(
        self, d: Duty, now_s: float, v: VehicleTelemetry | None, tel_now_s: float
    ) -> list[Action]:
        assert d.vehicle is not None
        st = self.stations[d.station_id]
        if self._vehicle_lost(v, tel_now_s):
            prev = d.state
            self._move(d, DutyInput.LOST)
            self.lost.add(d.vehicle)
            self._emit(
                VehicleLost(duty=d.id, vehicle=d.vehicle, station=d.station_id, state=prev.value)
            )
            if prev in _AIRBORNE_LIGHTING and not self.stopping and d.off_at_s > now_s:
                self._replace(st, d, now_s, "vehicle lost")
            return []
        assert v is not None
        in_air = v.flying
        d.mode = v.mode
        if (
            d.held_out_s is not None
            and v.mode == Px4Mode.MISSION
            and (d.resuming or (v.mission_seq or 0) > SortieSeq.TO_HOLD)
        ):
            self._flies_on(d, now_s)  # in its mission again, or descending: not held
        if in_air:
            d.was_airborne = True
        # No height reported (a link without local positions): its landed state stands in.
        up = v.up_m >= LEFT_GROUND_M if v.up_m is not None else in_air
        if d.off_ground_at_s is None and up:
            d.off_ground_at_s = now_s
        if d.state is DutyState.LAUNCHED and d.was_airborne:
            self._move(d, DutyInput.AIRBORNE)
        if d.state in _OUTBOUND:
            self._catch_up(d, now_s, v)
        if (
            d.state in _COMING
            and not d.home_ordered
            and not self.stopping
            and d.launched_at_s is not None
            and now_s - d.launched_at_s > self.config.abort_after_s
            and v.mode != Px4Mode.MISSION
            and d.held_out_s is None  # held by the station before its descent (Hold)
            and not self._on_station(st, v, d)  # holding there, lit: on station (below)
        ):
            # The vehicle dropped its mission on the way out or beside the station (a failed
            # takeoff, a failsafe, a move the link gave up on: it holds where it is): this
            # sortie will not light anything, so another one goes now.
            d.home_ordered = True
            self._move(d, DutyInput.MISSION_DROPPED)
            self._emit(
                SortieAborted(
                    duty=d.id, vehicle=d.vehicle, mode=v.mode, landed_state=v.landed_state
                )
            )
            if not self._gives_up(st, v.mode, now_s):
                self._replace(st, d, now_s, "mission dropped")
            return [SendHome(d, d.vehicle, f"mission dropped ({v.mode})")]
        # At its hold point once its mission holds there: by then it has passed LAMP_ON, so
        # a release (a jump to MOVE_IN) cannot skip the lamp, as one sent while it was still
        # lowering to the hold point did (seen: a relief lit nothing for 90 s). A vehicle that
        # reports no mission item is judged by where it is.
        if v.mission_seq is not None:
            at_hold = v.mission_seq >= SortieSeq.HOLD
        else:
            at_hold = self._at(st, st.hold_xy_m, d.vehicle, v, slack=2.0)
        if d.state is DutyState.OUTBOUND and at_hold:
            self._move(d, DutyInput.AT_HOLD)
            self._say("holding", d, gated=d.gated, battery_pct=v.battery_pct)
        if d.state in (DutyState.OUTBOUND, DutyState.HOLDING) and self._on_station(st, v, d):
            self._move(d, DutyInput.ON_STATION)
            d.on_station_at_s = now_s
            self._aborts.pop(st.id, None)
            if st.id not in self._lit_once:
                self._lit_once.add(st.id)
                self._shift_window(st, now_s - st.light_from_s)
            self._emit(
                OnStation(
                    duty=d.id, vehicle=d.vehicle, station=d.station_id, battery_pct=v.battery_pct
                )
            )
        if d.state is DutyState.ON_STATION and not self._on_station(st, v, d, slack=2.0):
            self._move(d, DutyInput.LEFT_STATION)
            d.left_at_s = now_s
            self._emit(
                LeftStation(
                    duty=d.id, vehicle=d.vehicle, station=d.station_id, battery_pct=v.battery_pct
                )
            )
            if (
                not d.home_ordered
                and not self.stopping
                and now_s < d.off_at_s - self.config.handover_s - 1.0
            ):
                # Off station long before its time and not sent home (a Tello that landed
                # itself, a failsafe): the station is dark, so replace it now.
                self._emit(
                    LeftEarly(
                        duty=d.id,
                        vehicle=d.vehicle,
                        station=d.station_id,
                        off_s=round(d.off_at_s, 1),
                    )
                )
                self._replace(st, d, now_s, "left early")
        if d.was_airborne and not in_air and v.landed_state == LandedState.ON_GROUND:
            if d.state in _COMING and not d.home_ordered and not self.stopping:
                # Down before it lit anything and not sent home (a Tello that landed itself
                # on the way): its station is still waiting, so a replacement goes now.
                self._emit(SortieAborted(duty=d.id, vehicle=d.vehicle, mode=v.mode,
                                         landed_state=v.landed_state))  # fmt: skip
                if not self._gives_up(st, v.mode, now_s) and d.off_at_s > now_s:
                    self._replace(st, d, now_s, "landed on the way")
            self._move(d, DutyInput.LANDED)
            d.landed_at_s = now_s
            d.battery_end_pct = v.battery_pct
            self._emit(Landed(duty=d.id, vehicle=d.vehicle, battery_pct=v.battery_pct))
            return []
        if d.state in _AIRBORNE_LIGHTING and d.was_airborne:
            return self._forecast(d, st, now_s, v)
        return []

    def _shift_window(self, st: StationGeom, late_s: float) -> None:
        """The station's first drone arrived ``late_s`` after the plan: light it that much
        longer (less what a replacement's slide, :meth:`_replace`, already moved), by the
        last of its duties not going home."""
        delta = late_s - self._late_s.get(st.id, 0.0)
        if delta <= 0.5:
            return
        self._late_s[st.id] = late_s
        self.window_end[st.id] += delta
        mine = [d for d in self.duties if d.station_id == st.id
                and d.state not in _FINAL and not d.home_ordered]  # fmt: skip
        last = max(mine, key=lambda d: d.off_at_s, default=None)
        if last is not None and (last.state is DutyState.PENDING or len(mine) == 1):
            last.off_at_s += delta
        self._emit(WindowShift(station=st.id, late_s=round(delta, 1)))

    def _gives_up(self, st: StationGeom, mode: str, now_s: float) -> bool:
        """A sortie to ``st`` dropped its mission in ``mode`` before it lit anything. After
        :data:`UNSERVABLE_AFTER` in a row dropped the same way, another would only burn a
        battery the same way: the station is given up (its pending duties skipped, nothing
        launches there again) and said so, with the light its users still needed."""
        seen = self._aborts.setdefault(st.id, [])
        seen.append(mode)
        last = seen[-UNSERVABLE_AFTER:]
        if st.id in self.unservable:
            return True
        if len(last) < UNSERVABLE_AFTER or len(set(last)) != 1:
            return False
        self.unservable.add(st.id)
        skipped = []
        for x in self.duties:
            if x.station_id == st.id and x.state is DutyState.PENDING:
                self._move(x, DutyInput.SKIP)
                skipped.append(x.id)
                self._emit(DutySkipped(duty=x.id, reason="station unservable"))
        dark = max(0.0, self.window_end[st.id] - max(now_s, st.light_from_s))
        self._emit(StationUnservable(station=st.id, sorties=len(seen), mode=mode,
                                     dark_s=round(dark, 1), skipped=",".join(skipped)))  # fmt: skip
        return True

    def _replace(self, st: StationGeom, d: Duty, now_s: float, why: str) -> Duty:
        """A duty that launches now for the rest of ``d``'s service (its vehicle lost,
        holding, down or home early). At a station not lit yet its users' time has not
        started (the verdict counts from their first light): the station's schedule slides
        to when the replacement can be there, so it lights what ``d`` was to light and the
        reliefs after it come that much later, instead of the replacement being skipped as
        too late for the plan's off time (seen: a first drone holding beside the station,
        its replacement skipped, the users never lit)."""
        off = d.off_at_s
        d.off_at_s = min(d.off_at_s, now_s)
        late = now_s + st.reach_s - st.light_from_s - self._late_s.get(st.id, 0.0)
        if st.id not in self._lit_once and late > 0.5:
            self._late_s[st.id] = self._late_s.get(st.id, 0.0) + late
            self.window_end[st.id] += late
            for x in self.duties:
                if x.station_id == st.id and x.state is DutyState.PENDING:
                    x.launch_at_s += late
                    x.off_at_s += late
            off += late
            self._emit(WindowShift(station=st.id, late_s=round(late, 1)))
        return self._add_duty(st, now_s, off, f"replaces {d.id} ({why})")

    def scene_xy(self, sysid: int, v: VehicleTelemetry) -> tuple[float, float] | None:
        """Where a vehicle is in the scene: its pad plus the offset it reports from home."""
        if v.east_m is None or v.north_m is None:
            return None
        px, py = self.config.pads.get(sysid, self.config.base_xy_m)
        return px + v.east_m, py + v.north_m

    def _at(
        self,
        st: StationGeom,
        xy: tuple[float, float] | None,
        sysid: int,
        v: VehicleTelemetry,
        slack: float = 1.0,
    ) -> bool:
        if xy is None or v.up_m is None:
            return False
        here = self.scene_xy(sysid, v)
        if here is None:
            return False
        tol = self.config.on_station_tolerance_m * slack
        return math.dist(here, xy) <= tol and abs(v.up_m - st.altitude_m) <= tol

    def _on_station(
        self, st: StationGeom, v: VehicleTelemetry, d: Duty, slack: float = 1.0
    ) -> bool:
        assert d.vehicle is not None
        return self._at(st, (st.x_m, st.y_m), d.vehicle, v, slack)

    # -- the hand-over

    def _swaps(self, now_s: float, vehicles: Mapping[int, VehicleTelemetry]) -> list[Action]:
        """Per station: an incumbent at its off time leaves by its exit lane (a little later
        if its relief is still on the way and its battery allows); a relief holding beside
        the station moves in once the station is free or as its incumbent leaves (the exit
        is sent first, in the same tick, and the orchestrator moves the relief in once the
        bridge answers that the exit flies: both then move the same way, 1.5 m apart)."""
        out: list[Action] = []
        cfg = self.config
        # Each station's active duties, in duty order (one pass over the duties, not one a
        # station: this runs every tick).
        active: dict[str, list[Duty]] = {sid: [] for sid in self.stations}
        for d in self.duties:
            if d.state in _ACTIVE and d.station_id in active:
                active[d.station_id].append(d)
        for sid, mine in active.items():
            if not mine:
                continue  # nothing lit, held or coming: nothing to swap
            waiting = [d for d in mine if d.state is DutyState.HOLDING and not d.released]
            coming = [d for d in mine if d.state in _COMING and not d.released]
            moving_in = [d for d in mine if d.state is DutyState.HOLDING and d.released]
            lit = [d for d in mine if d.state is DutyState.ON_STATION and not d.home_ordered]
            leaving: list[Duty] = []
            for d in lit:
                if now_s < d.off_at_s:
                    continue
                # A relief on its way, or due and held at launch (its path not yet clear).
                relief_near = any(c is not d for c in coming) or any(
                    x.station_id == sid and x.state is DutyState.PENDING and x.launch_at_s <= now_s
                    for x in self.duties
                )
                may_wait = (
                    d.must_leave_s is not None
                    and d.must_leave_s > now_s + cfg.replan_s
                    and now_s < d.off_at_s + cfg.keep_for_relief_s
                )
                if relief_near and not waiting and may_wait:
                    continue  # keep the light on until the relief holds beside it
                if self._home_waits(d, now_s):
                    continue  # lit a little longer: a neighbour lands or takes off first
                d.home_ordered = True
                out.append(self._home(d, "off time", now_s))
                leaving.append(d)
                self._say("exit", d, relieved_by=waiting[0].id if waiting else "")
            if not waiting or moving_in:
                continue
            w = min(waiting, key=lambda x: x.launched_at_s or 0.0)
            # Only a station no drone still holds: each one there is leaving by its exit lane
            # (told so, this tick or before), never one merely expected to go.
            there = [d for d in mine if d.state is DutyState.ON_STATION]
            still = [d for d in there if not d.exit_sent]
            # ... nor one that left it on its own (a Tello landing itself where it hovers, a
            # failsafe), not by its exit lane, while it is still up in the station's column
            # (seeds 101 and 264: a relief moved in over a drone landing itself).
            still += [d for d in mine if self._in_column(self.stations[sid], d, vehicles)]
            if not still:
                w.released = True
                self._retime(w, now_s, move_in=True)
                assert w.vehicle is not None
                why = "station free" if not leaving else "swap"
                out.append(Release(w, w.vehicle, why, after=tuple(there)))
                self._say("move_in", w, swap=bool(leaving))
        return out

    def _in_column(
        self, st: StationGeom, d: Duty, vehicles: Mapping[int, VehicleTelemetry]
    ) -> bool:
        """``d`` left ``st`` without its exit lane and is still airborne above the station,
        within the planned horizontal separation of it (unknown counts as there)."""
        if d.state is not DutyState.RETURNING or d.exit_sent or d.vehicle is None:
            return False
        if d.left_at_s is None:
            return False  # never lit here (a mission dropped on the way out)
        v = vehicles.get(d.vehicle)
        if v is None:
            return True
        up = v.up_m >= LEFT_GROUND_M if v.up_m is not None else v.flying
        here = self.scene_xy(d.vehicle, v)
        if not up:
            return False
        return here is None or math.dist(here, (st.x_m, st.y_m)) < PLAN_RULE.horizontal_m

    def move_in_refused(self, d: Duty) -> None:
        """The relief ``d`` refused its jump to the move-in (its Tello unheard, or landing
        itself): it still holds beside the station, so it is released again on a later tick."""
        if d.state is DutyState.HOLDING and d.released:
            d.released = False
            self._say("move_in_refused", d)

    def exit_refused(self, d: Duty) -> None:
        """The vehicle refused ``d``'s jump to its exit lane (the bridge has not heard its
        Tello: docs/station.md#a-swap-onto-a-silent-drone): it is still lit on station, so
        it is sent again on a later tick, and a relief released onto it holds beside the
        station until then."""
        if d.state is not DutyState.ON_STATION or not d.exit_sent:
            return
        d.exit_sent = False
        d.home_ordered = False
        if self.stopping:  # the landing sequence sends it again (no swaps while stopping)
            self._homes_held.setdefault(d.id, "stop")
        for w in self.duties:
            if w.station_id == d.station_id and w.state is DutyState.HOLDING and w.released:
                w.released = False
        if (d.id, "exit") not in self._held_noted:  # once: it is sent again every tick
            self._held_noted.add((d.id, "exit"))
            self._say("exit_refused", d)

    # -- the descent at the hold point

    def _descents(self, now_s: float) -> list[Action]:
        """A drone on its way out holds on its layer, before its descent at its hold point,
        while the way home of a drone already sent home crosses that column (both paths as
        their telemetry now shows them, ``launch_slack_s`` of timing error); it flies on once
        the column is clear, or after ``descent_hold_max_s`` in all. The way home was checked
        against it once, as its exit went (:meth:`_home_waits`), and its own link may lose
        it seconds after that (seen: fuzz three-stations seed 525, a climb's four copies
        lost 4.9 s, the descent then through the layer a way home flew past the column on,
        0.91 m apart). Holding the relief, not the drone going home: that one flies on
        what its battery has left, the relief on a full one."""
        out: list[Action] = []
        homing: list[Duty] | None = None
        cap_s = self.config.descent_hold_max_s
        for r in self.duties:
            if r.state is not DutyState.OUTBOUND or r.vehicle is None or r.home_ordered:
                continue
            if r.resuming:
                continue  # told to fly on; _follow sees it back in Mission
            held = r.held_out_s is not None
            if not held:
                v = self._seen.get(r.vehicle)
                # Only on its level leg to above its hold point, in its mission: a Hold then
                # stops it there on its layer, the descent all that is left when it flies
                # on (held on its climb, the level leg would be added to the wait).
                if (
                    r.held_total_s > 0.0  # held once on this way out, and flown on
                    or v is None
                    or v.mission_seq not in _TO_HOLD_SEQS
                    or v.mode != Px4Mode.MISSION
                ):
                    continue
            if homing is None:
                homing = [
                    x for x in self.duties
                    if x.state in _ACTIVE and (x.home_ordered or x.state is DutyState.RETURNING)
                    and x.vehicle is not None and x.track is not None and x.track.points
                ]  # fmt: skip
            # Held above its hold point, its descent starts as it is told to fly on: only
            # the way home's timing is still uncertain, over the few seconds to come.
            slack_s = FLY_ON_SLACK_S if held else self.config.launch_slack_s
            x = self._column_crossed(r, now_s, homing, slack_s) if homing else None
            if not held:
                if x is not None:
                    r.held_out_s = now_s
                    out.append(HoldDescent(r, r.vehicle, x.id))
                    self._say("hold_descent", r, behind=x.id)
                continue
            assert r.held_out_s is not None
            held_s = now_s - r.held_out_s
            if x is None or r.held_total_s + held_s >= cap_s:
                r.resuming = True
                out.append(Resume(r, r.vehicle))
                self._say("descend", r, held_s=round(held_s, 1), behind=x.id if x else "")
        return out

    def _column_crossed(
        self, r: Duty, now_s: float, homing: Sequence[Duty], slack_s: float
    ) -> Duty | None:
        """The first of ``homing`` whose way home, as now seen, meets ``r``'s descent at its
        hold point as now seen (from where it is, were it to fly on now), by the planning
        rule: the column is the hold point's, not a pad's, so the pads' drift
        (:data:`NEAR_PADS_RULE`) is the landing sequence's to keep, not this check's (a
        neighbour landing on its pad 1.4 m from the column held a relief 15 s, seed 525).
        One flying the same layer as ``r`` does not count: holding there would be in its
        way."""
        g = r.geometry
        if g is None or r.track is None or not r.track.points:
            return None
        column = _descent_of(self._track_seen(r, now_s), g, now_s)
        if column is None:
            return None
        for x in homing:
            if x is r or abs(x.layer_m - r.layer_m) < 0.5:
                continue
            # Its way home from now: what it already flew (its path as seen has it) meets
            # nothing any more, so a relief flies on as soon as it is past the column.
            seen = track_from(self._track_seen(x, now_s), now_s)
            if first_conflict(PLAN_RULE, column, seen, slack_s=slack_s):
                return x
        return None

    def hold_refused(self, d: Duty) -> None:
        """The vehicle did not take ``d``'s Hold: it flies on with its mission."""
        if d.held_out_s is not None and not d.resuming:
            d.held_out_s = None

    def resume_refused(self, d: Duty) -> None:
        """The vehicle did not take ``d``'s word to fly on: it is still held, and told again
        at the next tick."""
        d.resuming = False

    def _flies_on(self, d: Duty, now_s: float) -> None:
        """``d`` is seen back in its mission after a hold before its descent."""
        if d.held_out_s is not None:
            d.held_total_s += now_s - d.held_out_s
        d.held_out_s, d.resuming = None, False

    # -- the landing sequence

    def _held_homes(self, now_s: float) -> list[Action]:
        """Send home each drone the stop held (the most urgent first) once its way is clear."""
        out: list[Action] = []
        if not self._homes_held:
            return out
        for d in sorted(self.duties, key=lambda x: x.must_leave_s or math.inf):
            why = self._homes_held.get(d.id)
            if why is None:
                continue
            if d.home_ordered or d.state is not DutyState.ON_STATION or d.vehicle is None:
                del self._homes_held[d.id]  # gone home already (its battery), or not lit
                continue
            if self._home_waits(d, now_s):
                continue
            del self._homes_held[d.id]
            d.home_ordered = True
            out.append(self._home(d, why, now_s))
        return out

    def _home_waits(self, d: Duty, now_s: float) -> bool:
        """``d``, lit on station and due home, waits where it is: its way home from now
        (exit lane, layer, pad, landing) would meet the expected path of a drone already on
        its way home or on its way out (a neighbour's landing or takeoff, within
        ``launch_slack_s`` of timing error), and its battery allows it to stay lit (at most
        ``land_hold_max_s`` past its time). Lit drones elsewhere do not count: transit layers
        clear every station's column, and one lit there goes home after ``d`` and checks
        then; nor does its own station's relief (the hand-over's choreography)."""
        cfg = self.config
        if d.must_leave_s is None or d.must_leave_s <= now_s + cfg.replan_s:
            return False
        if now_s >= d.off_at_s + cfg.land_hold_max_s:
            return False
        whole = self._track_exiting(d, now_s)
        if whole is None:
            return False
        # Its way home from now: what it flew (as its path had it) meets nothing any more.
        mine = track_from(whole, now_s)
        for x in self.duties:
            if x is d or x.state not in _ACTIVE or x.track is None or not x.track.points:
                continue
            if not x.home_ordered and x.state not in (DutyState.LAUNCHED, DutyState.OUTBOUND):
                continue
            if x.station_id == d.station_id and not x.home_ordered:
                continue
            rule = self._rule_between(d.vehicle, x.vehicle)
            # A drone on its way out already behind its path is on a link that loses or
            # delays its replies: the rest of its way out is as uncertain again (seen: 2 s
            # behind when this check ran, 8 s by its descent at its hold point).
            slack = cfg.launch_slack_s + (x.track_lag_s if x.state in _OUTBOUND else 0.0)
            c = first_conflict(rule, mine, self._track_seen(x, now_s), slack_s=slack)
            if c is not None:
                if (d.id, x.id) not in self._held_noted:
                    self._held_noted.add((d.id, x.id))
                    self._say("home_held", d, behind=x.id, at_s=round(c.t_s, 1))
                return True
        return False

    def _track_seen(self, x: Duty, now_s: float) -> Track:
        """``x``'s expected path re-timed from where its telemetry shows it now: a climb
        whose commands were lost flies late, and a drone held behind it is released on it
        having climbed, not on its forecast having it climb (docs/separation.md#landings)."""
        assert x.track is not None
        v = self._seen.get(x.vehicle) if x.vehicle is not None else None
        xy = self.scene_xy(x.vehicle, v) if v is not None and x.vehicle is not None else None
        if v is None or xy is None or v.up_m is None:
            return x.track
        return track_as_seen(x.track, now_s, (xy[0], xy[1], v.up_m))

    def _rule_between(self, a: int | None, b: int | None) -> SeparationRule:
        """The rule two drones' paths are checked with: wider across when their pads are
        neighbours (:data:`NEAR_PADS_RULE`)."""
        cfg = self.config
        pa, pb = (cfg.pads.get(v or 0, cfg.base_xy_m) for v in (a, b))
        return NEAR_PADS_RULE if math.dist(pa, pb) < NEIGHBOUR_PAD_M else PLAN_RULE

    def _track_exiting(self, d: Duty, exit_s: float) -> Track | None:
        """``d``'s expected path if it leaves its station by its exit lane at ``exit_s``."""
        if d.geometry is None or d.launched_at_s is None:
            return None
        v = self.config.speed_mps
        took = d.geometry.leg_durations_s(v)
        start = d.launched_at_s + d.track_lag_s
        arrive = start + time_to_hold_s(d.geometry, v)
        light = max(0.0, exit_s - (arrive + d.track_hold_s + took["move_in"]))
        return sortie_track(d.id, d.geometry, v, start, d.track_hold_s, light)

    # -- rule 2

    def _expected_drain_pct(self, st: StationGeom, flown_s: float, d: Duty | None = None) -> float:
        """The model's battery drop (%) after ``flown_s`` of duty ``d``'s flight: its own
        legs and the hold its path expects where known, else the station's plan profile."""
        if d is not None and d.profile is not None:
            return d.profile.used_j(flown_s, d.track_hold_s) * self._pct_per_j
        energy = 0.0
        left = flown_s
        for dur, e in st.outbound_phases:
            if left <= 0:
                break
            frac = min(1.0, left / dur) if dur > 0 else 1.0
            energy += e * frac
            left -= dur
        if left > 0:
            energy += st.light_w * left
        return energy * self._pct_per_j

    def _forecast(
        self, d: Duty, st: StationGeom, now_s: float, v: VehicleTelemetry
    ) -> list[Action]:
        if v.battery_pct is None or d.battery_start_pct is None or d.launched_at_s is None:
            return []
        if d.vehicle is None:  # set with launched_at_s (never one without the other)
            return []
        cfg = self.config
        launched = d.launched_at_s
        flown = now_s - launched
        model_rate = st.light_w * self._pct_per_j  # % per second on station, by the model
        pct = round(v.battery_pct)
        last = d.readings[-1] if d.readings else None
        if last is not None and last.pct == pct:
            d.readings[-1] = Reading(pct, last.first_s, now_s)
            self._read.append(d)
        elif last is None or pct < last.pct:
            d.readings.append(Reading(pct, now_s, now_s))
            self._read.append(d)

        memo: dict[float, float] = {}  # the fit asks for each crossing's times three times

        def model_drop(t_s: float) -> float:
            got = memo.get(t_s)
            if got is None:
                got = memo[t_s] = self._expected_drain_pct(st, max(0.0, t_s - launched), d)
            return got

        # The fit changes only when a new step is heard (a run of equal readings growing
        # moves no crossing), so it is redone then and not every tick.
        if d.drain_fit is None or d.drain_fit[0] != len(d.readings):
            d.drain_fit = (len(d.readings), estimate_drain(d.readings, model_drop, cfg.drain_sigma))
        est = d.drain_fit[1]
        d.k, d.k_sigma = est.k, est.sigma
        # Act on the factor the readings allow at the stated confidence, never the bare fit:
        # a drone whose readings are still few keeps the prior's spread, which the plan
        # (made at a quantile of the same spread) already holds.
        k = est.upper(cfg.confidence_z)
        rate = k * model_rate
        # On station after the legs out and the hold its path expects; home by its own exit
        # lane, layer and pad (the same legs the plan priced).
        reach_s, home_j = st.reach_s, st.inbound_j
        if d.profile is not None:
            reach_s, home_j = d.profile.reach_s + d.track_hold_s, d.profile.inbound_j
        outbound_left = max(0.0, reach_s - flown)
        m_now = model_drop(now_s)
        out_left_pct = k * max(0.0, self._reach_drop_pct(d, st, reach_s) - m_now)
        # The charge: the fit's, inside what the whole-percent reading allows (±0.5).
        charge = min(pct + 0.5, max(pct - 0.5, est.charge_pct(m_now)))
        at_station_pct = charge - out_left_pct
        threshold = cfg.reserve_pct + cfg.margin_pct + k * home_j * self._pct_per_j
        must_leave = now_s + outbound_left + max(0.0, at_station_pct - threshold) / rate
        d.must_leave_s = must_leave
        out: list[Action] = []
        if must_leave < d.off_at_s - cfg.replan_s:
            old_off = d.off_at_s
            d.off_at_s = must_leave
            self._emit(
                EarlyLeaveForecast(
                    duty=d.id,
                    vehicle=d.vehicle,
                    k=round(k, 3),
                    battery_pct=v.battery_pct,
                    planned_off_s=round(old_off, 1),
                    must_leave_s=round(must_leave, 1),
                )
            )
            self._bring_relief(st, d, must_leave, old_off, now_s)
        if now_s >= must_leave and not d.home_ordered:
            d.home_ordered = True
            d.off_at_s = min(d.off_at_s, now_s)
            if d.state is not DutyState.ON_STATION and self._mission_heading_home(d, v, now_s):
                # Its own mission is already bringing it home: a second RTL on top of the
                # mission's return would only make the vehicle re-plan a leg in flight.
                self._emit(HomeByMission(duty=d.id, vehicle=d.vehicle, battery_pct=v.battery_pct))
            else:
                out.append(self._home(d, f"battery {v.battery_pct:.0f}%", now_s))
        return out

    def _reach_drop_pct(self, d: Duty, st: StationGeom, reach_s: float) -> float:
        """The model's drop (%) at ``reach_s`` after ``d``'s launch, as :meth:`_forecast`'s
        ``model_drop(launched + reach_s)`` works it out (the same float operations, so the
        same bits), once per launch, reach, hold and profile: it asked for it every tick."""
        launched = d.launched_at_s
        assert launched is not None
        got = self._reach_drop.get(d.id)
        if (
            got is not None
            and got[0] == launched
            and got[1] == reach_s
            and got[2] == d.track_hold_s
            and got[3] is d.profile
        ):
            return got[4]
        drop = self._expected_drain_pct(st, max(0.0, (launched + reach_s) - launched), d)
        self._reach_drop[d.id] = (launched, reach_s, d.track_hold_s, d.profile, drop)
        return drop

    def _mission_heading_home(self, d: Duty, v: VehicleTelemetry, now_s: float) -> bool:
        """The vehicle is past its lighting hover, or its hover ends in a moment anyway."""
        if v.mode in (Px4Mode.RTL, Px4Mode.LAND):
            return True
        if v.mission_seq is not None and v.mission_seq > SortieSeq.LOITER:
            return True
        st = self.stations[d.station_id]
        if d.launched_at_s is None:
            return False
        loiter_end = d.launched_at_s + st.reach_s + d.light_s
        return now_s >= loiter_end - self.config.home_grace_s

    def _bring_relief(
        self, st: StationGeom, d: Duty, leave_s: float, old_off_s: float, now_s: float
    ) -> None:
        if self.stopping:
            return
        # On station handover_s before the incumbent leaves, with a cushion for a forecast
        # that is still settling (the drain ratio is measured as the drone hovers).
        cushion = max(5.0, 0.1 * max(0.0, leave_s - now_s))
        want = leave_s - self.config.handover_s - st.reach_s - cushion
        nxt = self._next_duty(d)
        if nxt is not None and nxt.state is DutyState.PENDING:
            if want < nxt.launch_at_s:
                self._emit(
                    ReliefEarly(
                        duty=nxt.id,
                        station=st.id,
                        planned_launch_s=round(nxt.launch_at_s, 1),
                        launch_s=round(max(want, now_s), 1),
                    )
                )
                nxt.launch_at_s = max(want, now_s)
            return
        until = self.window_end[st.id]
        if nxt is None and leave_s < until - 1.0:
            self._add_duty(st, max(want, now_s), max(old_off_s, until),
                           f"extra relief for {d.id}")  # fmt: skip

    def _next_duty(self, d: Duty) -> Duty | None:
        later = [
            x
            for x in self.duties
            if x.station_id == d.station_id
            and x is not d
            and x.state not in (DutyState.LOST, DutyState.SKIPPED)
            and x.off_at_s > d.off_at_s
        ]
        return min(later, key=lambda x: x.off_at_s) if later else None

    def _add_duty(self, st: StationGeom, launch_s: float, off_s: float, reason: str) -> Duty:
        self._extra += 1
        duty = Duty(f"{st.id}+{self._extra}", st.id, None, launch_s, off_s, reason=reason)
        self.duties.append(duty)
        self._emit(
            DutyAdded(
                duty=duty.id,
                station=st.id,
                launch_s=round(launch_s, 1),
                off_s=round(off_s, 1),
                reason=reason,
            )
        )
        return duty

    # -- rule 1

    def sortie_cost_pct(self, st: StationGeom, light_s: float) -> float:
        return (st.outbound_j + st.light_w * max(0.0, light_s) + st.inbound_j) * self._pct_per_j

    def _launch(
        self, d: Duty, now_s: float, vehicles: Mapping[int, VehicleTelemetry], tel_now_s: float
    ) -> Launch | None:
        st = self.stations[d.station_id]
        light = d.off_at_s - (now_s + st.reach_s)
        if st.id in self.unservable:  # a duty added there since (a re-allocation)
            self._move(d, DutyInput.SKIP)
            self._emit(DutySkipped(duty=d.id, reason="station unservable"))
            return None
        if d.off_at_s <= now_s + st.reach_s + self.config.min_light_s:
            self._move(d, DutyInput.SKIP)
            self._emit(DutySkipped(duty=d.id, reason="too late to be worth flying"))
            return None
        others = [x for x in self.duties if x.station_id == d.station_id and x.state in _ACTIVE]
        if any(x.state in _COMING and not x.released for x in others):
            return None  # one relief at a time beside a station: its hold point is one place
        busy = self.busy_vehicles()
        free: list[tuple[int, float]] = []
        for sysid in self.vehicles:
            v = vehicles.get(sysid)
            if sysid in busy or sysid in self.lost or v is None:
                continue
            if self._vehicle_lost(v, tel_now_s) or v.battery_pct is None:
                continue
            if v.landed_state not in (LandedState.ON_GROUND, LandedState.UNDEFINED) or v.armed:
                continue
            free.append((sysid, v.battery_pct))
        if d.held_back:  # re-allocated to no vehicle: only one given to no other duty
            given = {x.assigned for x in self.duties if x.state is DutyState.PENDING}
            free = [p for p in free if p[0] not in given]
        if not free:
            if d.id not in self._waiting_noted:
                self._waiting_noted.add(d.id)
                self._emit(NoFreeVehicle(duty=d.id, station=st.id))
            return None
        floor = self.config.reserve_pct + self.config.margin_pct

        def need_pct(sysid: int) -> float:
            prof = self._profile(st, sysid, min(self.config.layers_m, default=0.0))
            if prof is None:
                return self.sortie_cost_pct(st, light) + floor
            return prof.energy_j(d.off_at_s - (now_s + prof.reach_s)) * self._pct_per_j + floor

        need = need_pct(self._planned_vehicle(d) or free[0][0])
        enough = [(s, b) for s, b in free if b >= need_pct(s)]
        if enough:
            planned = self._planned_vehicle(d)
            # Keep vehicles the plan reserves for later duties free when another will do.
            reserved = {
                self._planned_vehicle(x)
                for x in self.duties
                if x.state is DutyState.PENDING and x is not d
            }

            # A spare (no later duty planned for it) by the cheapest sortie first: the pad
            # nearest the station (one from the far end of the grid lands beside other
            # stations: seen holding a relief's launch 33 s); then the most battery.
            def rank(p: tuple[int, float]) -> tuple[bool, bool, float, float]:
                spare = p[0] not in reserved
                return (p[0] == planned, spare, -round(need_pct(p[0]), 3) if spare else 0.0, p[1])

            ranked = sorted(enough, key=rank)
            choices = [s for s, _ in reversed(ranked)]
            # A pad beside a station still to be lit is the last resort: that drone climbs
            # and, coming home, lands beside whoever lights the station then (seen: a spare
            # from a pad 1.2 m from S1 chosen for S2; S1's relief, lit when it would land,
            # was held 26 s at launch and S1 went dark 20 s).
            clear = [s for s in choices if not self._pad_by_station(s, now_s)]
            choices = clear or choices
            short: ShortDuty | None = None
        else:
            pinned = [p for p in free if p[0] == d.assigned]
            sysid, batt = pinned[0] if pinned else max(free, key=lambda p: p[1])
            spare = batt - self.config.reserve_pct - self.config.margin_pct
            low = self._profile(st, sysid, min(self.config.layers_m, default=0.0))
            light = (spare / self._pct_per_j - st.outbound_j - st.inbound_j) / st.light_w
            if low is not None:
                light = low.max_light_s(spare / self._pct_per_j)
            if light < self.config.min_light_s:
                if d.id not in self._waiting_noted:
                    self._waiting_noted.add(d.id)
                    self._emit(
                        NoVehicleWithBattery(
                            duty=d.id,
                            station=st.id,
                            best_battery_pct=batt,
                            needed_pct=round(need, 1),
                        )
                    )
                return None
            short = ShortDuty(duty=d.id, vehicle=sysid, battery_pct=batt, light_s=round(light, 1))
            choices = [sysid]
        gated = any(x.state in _ACTIVE for x in others)
        hold_s = 0.0
        if gated:
            # Expected wait beside the station: until the drones there are due to leave.
            hold_s = max(0.0, max(x.off_at_s for x in others) - (now_s + st.reach_s))
        # The preferred vehicle whose pad and path are clear of the drones in the air.
        why = ""
        track: Track | None = None
        layer, geom = 0.0, None
        for sysid in choices:
            if self._pad_busy(sysid, vehicles):
                why = "a drone is low over a neighbouring pad"
                continue
            layer, track, geom = self._clear_path(d, sysid, now_s, hold_s, light)
            if track is not None:
                break
            why = "its path is not clear of the drones in the air"
        if track is None:
            if (d.id, why) not in self._held_noted:
                self._held_noted.add((d.id, why))
                self._say("launch_held", d, vehicle=choices[0], reason=why)
            return None
        if short is not None:
            self._emit(short)
        self._move(d, DutyInput.LAUNCH)
        d.vehicle = sysid
        d.launched_at_s = now_s
        d.battery_start_pct = vehicles[sysid].battery_pct
        d.light_s = light
        d.layer_m = layer
        d.gated = gated
        d.released = not gated  # a first drone at a station flies straight in
        d.track = track
        d.geometry = geom
        d.track_hold_s = hold_s
        d.track_light_s = light
        d.profile = self._profile(st, sysid, layer) if geom is not None else None
        return Launch(d, sysid, light, layer if self.config.layers_m else None, gated)

    def _profile(self, st: StationGeom, sysid: int, layer_m: float) -> SortieProfile | None:
        """The sortie ``sysid`` flies to ``st`` on ``layer_m``, priced leg by leg as the
        planner prices it (planner.timeline.flight_profile); None without paths."""
        cfg = self.config
        if cfg.energy is None or st.hold_xy_m is None or st.exit_xy_m is None:
            return None
        key = (st.id, sysid, layer_m)
        if key not in self._profiles:
            geom = SortieGeometry(cfg.pads.get(sysid, cfg.base_xy_m), (st.x_m, st.y_m),
                                  st.altitude_m, st.hold_xy_m, st.exit_xy_m, layer_m)  # fmt: skip
            self._profiles[key] = flight_profile(geom, cfg.speed_mps, cfg.energy)
        return self._profiles[key]

    def _pad_by_station(self, sysid: int, now_s: float) -> bool:
        """``sysid``'s pad is closer to a station whose window is still open than the
        planning rule's distance (the transit layers clear the stations' columns; a takeoff
        and a landing do not)."""
        cfg = self.config
        pad = cfg.pads.get(sysid, cfg.base_xy_m)
        return any(
            math.dist(pad, (st.x_m, st.y_m)) < PLAN_RULE.horizontal_m
            and now_s < self.window_end[st.id]
            and st.id not in self.unservable
            for st in self.stations.values()
        )

    def _pad_busy(self, sysid: int, vehicles: Mapping[int, VehicleTelemetry]) -> bool:
        """A drone on a neighbouring pad (closer than NEIGHBOUR_PAD_M: the default grid's
        1.25 m leaves nothing for a drone landing 0.3-0.6 m off its pad by dead reckoning, and
        explicit ``fleet.pads`` may be as close as 0.5 m) is low over it, taking off or
        landing, or on its way down to it: this pad's takeoff would climb beside it, so it
        waits. Read from telemetry."""
        cfg = self.config
        pad = cfg.pads.get(sysid, cfg.base_xy_m)
        low_m = (min(cfg.layers_m) if cfg.layers_m else 2.0) - 0.5
        for x in self.duties:
            if x.state not in _ACTIVE or x.vehicle is None or x.vehicle == sysid:
                continue
            xpad = cfg.pads.get(x.vehicle, cfg.base_xy_m)
            if math.dist(xpad, pad) >= NEIGHBOUR_PAD_M - 1e-9:
                continue  # far enough for both to be low at once, whatever the drift
            if self._takeoff_pending(x):
                return True  # its mission started, its takeoff not yet flown: both would climb
            v = vehicles.get(x.vehicle)
            here = None if v is None else self.scene_xy(x.vehicle, v)
            if here is None or v is None or v.landed_state == "on_ground":
                continue  # standing on its pad: nothing for a neighbour's climb to meet
            near_pad = math.dist(here, xpad) < PLAN_RULE.horizontal_m
            low = v.up_m is not None and v.up_m < low_m
            if near_pad and (low or x.state is DutyState.RETURNING):
                return True
        return False

    @staticmethod
    def _takeoff_pending(x: Duty) -> bool:
        """``x`` was launched (MISSION_START sent) but its telemetry has not yet shown it off
        the ground: its takeoff is still to come, however long ago the mission started."""
        return x.state in (DutyState.LAUNCHED, DutyState.OUTBOUND) and x.off_ground_at_s is None

    def _clear_path(
        self, d: Duty, sysid: int, now_s: float, hold_s: float, light_s: float
    ) -> tuple[float, Track | None, SortieGeometry | None]:
        """A transit layer on which ``d`` flown by ``sysid`` from now is clear of every
        duty in the air (planner.deconflict, with ``launch_slack_s`` of timing error; the
        same station's drones are choreographed by the hand-over instead) and whose takeoff
        is STAGGER_S after any takeoff from a neighbouring pad."""
        cfg = self.config
        st = self.stations[d.station_id]
        if not cfg.layers_m or st.hold_xy_m is None or st.exit_xy_m is None:
            return 0.0, Track(d.id, ()), None  # no paths known (a plan without flights)
        pad = cfg.pads.get(sysid, cfg.base_xy_m)
        self._expected_now(now_s)
        air = [x for x in self.duties if x.state in _ACTIVE and x is not d]
        for x in air:
            xpad = cfg.pads.get(x.vehicle or 0, cfg.base_xy_m)
            # The stagger counts from the takeoff its telemetry showed, not from the mission
            # start: lost commands hold a takeoff back (seen: fuzz three-stations seed 21).
            up_s = x.off_ground_at_s
            recent = self._takeoff_pending(x) or (up_s is not None and now_s - up_s < STAGGER_S)
            if recent and math.dist(xpad, pad) < NEIGHBOUR_PAD_M:
                return 0.0, None, None
        # The plan's layer where it is clear, else the lowest clear one (the least energy):
        # the launch check sees the others' paths as now expected, and their times still
        # move (a forecast retimes an exit), so a crossing the plan put on two layers stays
        # on two (seen: two returns met on one layer and collided, relief-measured-battery).
        layers = sorted(cfg.layers_m, key=lambda z: (z != d.plan_layer_m, z))
        for layer in layers:
            geom = SortieGeometry(pad, (st.x_m, st.y_m), st.altitude_m, st.hold_xy_m,
                                  st.exit_xy_m, layer)  # fmt: skip
            track = sortie_track(d.id, geom, cfg.speed_mps, now_s, hold_s, light_s)
            at_hold_s = now_s + time_to_hold_s(geom, cfg.speed_mps)
            if all(self._clear_of(track, sysid, d.station_id, x, at_hold_s) for x in air):
                return layer, track, geom
        return 0.0, None, None

    def _clear_of(
        self, track: Track, sysid: int, station_id: str, x: Duty, at_hold_s: float
    ) -> bool:
        """``track`` keeps clear of duty ``x``'s expected path (``launch_slack_s`` of timing
        error). A drone of the same station is choreographed by the hand-over from the hold
        point on, so only the way there counts against it: a pad under the station, whose
        climb meets the lit drone, does (seen: a relief took off beneath it and collided)."""
        if x.track is None or not x.track.points:
            return True
        # A drone of the same station is 1.5 m from its hold point by design: the planning
        # rule; one from a neighbouring pad elsewhere, the rule widened for the drift there.
        same = x.station_id == station_id
        rule = PLAN_RULE if same else self._rule_between(sysid, x.vehicle)
        c = first_conflict(rule, track, x.track, slack_s=self.config.launch_slack_s)
        if c is None:
            return True
        return same and c.t_s >= at_hold_s - 1e-6

    def _catch_up(self, d: Duty, now_s: float, v: VehicleTelemetry) -> None:
        """On its way out, ``d``'s expected path follows where its telemetry shows it: a
        drone behind its path (a takeoff or a leg whose reply was lost or late: each costs
        the link a timeout, 3-8 s a sortie under the fuzz default profile) has the rest of
        its path moved that much later, so the checks of other drones' launches and ways
        home against it (``launch_slack_s``) see it where it will be, not where it was
        expected at launch. Seen: a relief's descent at its hold point 7-8 s behind its
        path crossed the layer a drone going home flew past the hold point on, 0.96-0.98 m
        apart (fuzz three-stations seeds 152, 163, 185; the home check had found them 4 s
        apart). The position is up to a telemetry period old, so the lag counted is that
        much less (a lower bound). The hold and the light its path expects stay (the
        battery forecast prices them); the station's release and exit retime them."""
        if d.track is None or d.geometry is None or d.launched_at_s is None:
            return
        assert d.vehicle is not None
        here = self.scene_xy(d.vehicle, v)
        if here is None or v.up_m is None:
            return
        spd = self.config.speed_mps
        start = d.launched_at_s + d.track_lag_s
        arrive = start + time_to_hold_s(d.geometry, spd)
        t_at = track_time_at(d.track, (here[0], here[1], v.up_m), until_s=arrive)
        if t_at is None:
            return
        lag = now_s - POSITION_AGE_S - t_at
        if lag < CATCH_UP_MIN_S:
            return
        d.track_lag_s += lag
        d.track = sortie_track(d.id, d.geometry, spd, start + lag, d.track_hold_s,
                               d.track_light_s)  # fmt: skip

    def _retime(self, d: Duty, now_s: float, *, move_in: bool = False, exit: bool = False) -> None:
        """The station decided when ``d`` moves in or leaves: its expected path follows."""
        if d.geometry is None or d.launched_at_s is None or d.track is None:
            return
        v = self.config.speed_mps
        took = d.geometry.leg_durations_s(v)
        start = d.launched_at_s + d.track_lag_s
        arrive = start + time_to_hold_s(d.geometry, v)
        hold = d.track_hold_s
        if move_in:
            hold = max(0.0, now_s - arrive)
        light = d.track_light_s
        if exit:
            light = max(0.0, now_s - (arrive + hold + took["move_in"]))
        d.track_hold_s = hold
        d.track_light_s = light
        d.track = sortie_track(d.id, d.geometry, v, start, hold, light)

    def _expected_now(self, now_s: float) -> None:
        """A drone still holding or lighting past the time its expected path has it leave
        (it waits for the station's word) is expected to go now, not to have gone."""
        v = self.config.speed_mps
        for x in self.duties:
            if x.geometry is None or x.launched_at_s is None or x.track is None:
                continue
            start = x.launched_at_s + x.track_lag_s
            move_in = start + time_to_hold_s(x.geometry, v) + x.track_hold_s
            if x.state is DutyState.HOLDING and not x.released and move_in < now_s:
                self._retime(x, now_s, move_in=True)
            elif x.state is DutyState.ON_STATION and not x.home_ordered:
                exit_s = move_in + x.geometry.leg_durations_s(v)["move_in"] + x.track_light_s
                if exit_s < now_s:
                    self._retime(x, now_s, exit=True)

    def _planned_vehicle(self, d: Duty) -> int | None:
        # Plan drone k flies on vehicle k (sysids 1..N in order) unless the run reassigns.
        if d.assigned is not None:
            return d.assigned
        if d.planned_uav is None:
            return None
        idx = d.planned_uav - 1
        return self.vehicles[idx] if 0 <= idx < len(self.vehicles) else None


# --- building the dispatcher's inputs from a plan -------------------------------------------


def _descent_of(track: Track, geom: SortieGeometry, now_s: float) -> Track | None:
    """The piece of a drone's way out ``track`` that descends from its layer to the station's
    height at its hold point (None if that is behind it by ``now_s``)."""
    hx, hy = geom.hold
    pts = track.points
    for i in range(1, len(pts)):
        b = pts[i]
        if b.t_s < now_s or abs(b.z_m - geom.altitude_m) > 0.05:
            continue
        if math.hypot(b.x_m - hx, b.y_m - hy) > 0.05:
            continue
        a = pts[i - 1]
        return Track(track.name, (a, b)) if a.z_m > b.z_m + 0.05 else None
    return None


def track_from(track: Track, t_s: float) -> Track:
    """``track`` from ``t_s`` on (its position then, then every later point)."""
    later = tuple(p for p in track.points if p.t_s > t_s)
    if not later or later[0] is track.points[0]:
        return track if not later else Track(track.name, later)
    x, y, z = (float(c) for c in track.sample(np.array([t_s]))[0])
    return Track(track.name, (Waypoint(t_s, x, y, z), *later))


def track_time_at(
    track: Track, at_m: tuple[float, float, float], *, until_s: float
) -> float | None:
    """The last time up to ``until_s`` that ``track`` is at the point nearest ``at_m``
    (x, y, z metres): where a drone seen at ``at_m`` is along its path (the end of a hover
    it is in). None if no point of the track up to then is within :data:`ON_PATH_M`."""
    best: tuple[float, float] | None = None  # (distance, time)
    pts = track.points
    for a, b in zip(pts, pts[1:], strict=False):
        if a.t_s > until_s:
            break
        if b.t_s > until_s:  # the piece as far as it is flown by then
            f = (until_s - a.t_s) / (b.t_s - a.t_s)
            b = Waypoint(until_s, *(p + f * (q - p) for p, q in
                                    ((a.x_m, b.x_m), (a.y_m, b.y_m), (a.z_m, b.z_m))))  # fmt: skip
        d = (b.x_m - a.x_m, b.y_m - a.y_m, b.z_m - a.z_m)
        rel = (at_m[0] - a.x_m, at_m[1] - a.y_m, at_m[2] - a.z_m)
        length2 = d[0] ** 2 + d[1] ** 2 + d[2] ** 2
        u = (
            1.0
            if length2 == 0.0
            else min(1.0, max(0.0, sum(p * q for p, q in zip(rel, d, strict=True)) / length2))
        )
        gap = math.dist(at_m, (a.x_m + u * d[0], a.y_m + u * d[1], a.z_m + u * d[2]))
        t = a.t_s + u * (b.t_s - a.t_s)
        if best is None or gap < best[0] - 1e-6 or (gap <= best[0] + 1e-6 and t > best[1]):
            best = (gap, t)
    if best is None or best[0] > ON_PATH_M:
        return None
    return best[1]


def station_geoms(plan: Plan) -> list[StationGeom]:
    out = []
    energy = plan.scenario.model.energy
    duration = {u.id: u.duration_s for u in plan.scenario.users}
    for st in plan.stations:
        prof = st.profile
        phases = tuple(
            (p.duration_s, energy.energy_j(p.duration_s, p.speed_mps, p.climb_mps, p.lamp_on))
            for p in prof.outbound
        )
        out.append(
            StationGeom(
                id=st.id,
                x_m=st.center[0],
                y_m=st.center[1],
                altitude_m=st.altitude_m,
                light_from_s=st.light_from_s,
                light_until_s=st.light_until_s,
                reach_s=prof.reach_s,
                home_s=prof.home_s,
                outbound_j=prof.outbound_j,
                inbound_j=prof.inbound_j,
                light_w=prof.light_w,
                outbound_phases=phases,
                hold_xy_m=_hold_of(plan, st.id),
                exit_xy_m=_exit_of(plan, st.id),
                user_ends_s=tuple(st.light_from_s + duration[u] for u in st.users),
            )
        )
    return out


def _hold_of(plan: Plan, station_id: str) -> tuple[float, float] | None:
    f = next((f for f in plan.flights if f.station_id == station_id), None)
    return None if f is None else f.geometry.hold


def _exit_of(plan: Plan, station_id: str) -> tuple[float, float] | None:
    f = next((f for f in plan.flights if f.station_id == station_id), None)
    return None if f is None else f.geometry.exit


def vehicle_pads(plan: Plan, vehicles: Sequence[int]) -> dict[int, tuple[float, float]]:
    """Vehicle (sysid) k stands on the scene's k-th pad (``planner.scenario.pads_for``)."""
    if not vehicles:
        return {}
    pads = plan.scenario.pads_for(max(vehicles))
    return {v: pads[v - 1] for v in vehicles if v >= 1}


def plan_duties(plan: Plan) -> list[Duty]:
    duties = []
    for st in plan.stations:
        for i, so in enumerate(st.sorties):
            layer = next((f.geometry.layer_m for f in plan.flights
                          if f.station_id == st.id and f.index == i), None)  # fmt: skip
            duties.append(Duty(f"{st.id}#{i + 1}", st.id, so.uav, so.takeoff_s, so.off_station_s,
                               plan_layer_m=layer))  # fmt: skip
    return duties


def duty_mission(
    plan: Plan,
    station_id: str,
    light_s: float,
    *,
    pad_xy_m: tuple[float, float] | None = None,
    layer_m: float | None = None,
    gated: bool = False,
) -> list[MissionItem]:
    """The mission items of one duty: the sortie that lights ``station_id`` for ``light_s``
    (:func:`planner.mission.sortie_items`, the builder the planner's files use too), from the
    vehicle's pad on its layer; ``gated``: it holds beside the station until released."""
    st = next(s for s in plan.stations if s.id == station_id)
    shape = sortie_shape(plan, st, light_s, pad_xy_m=pad_xy_m, layer_m=layer_m,
                         hold_s=None if gated else 0.0)  # fmt: skip
    return sortie_items(shape)


def landing_floor_pct(plan: Plan) -> float:
    """The battery no drone may go below: the Tello's own auto-land level plus the scenario's
    reserve (``planner.scenario.Model.min_landing_pct``; the reserve alone if absent)."""
    model = plan.scenario.model
    return float(getattr(model, "min_landing_pct", model.reserve_pct))
