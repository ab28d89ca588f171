"""The run: fly a lighting plan over MAVLink and keep every station lit, live.

Theory of operation
-------------------
The plan (``planner.plan``) says which station needs light from when to when and lists the
sorties (*duties*) that keep it lit, each with a takeoff time. The plan is a forecast; the
run acts on what the vehicles report. :class:`Dispatcher` is the decision core (sans-I/O): it
is fed the run time and the telemetry of every vehicle and returns actions; the
:class:`Orchestrator` edge carries them out over a :class:`~gcs.mavlink_gcs.GcsLink`
(upload the duty's mission — ``planner.mission.mission_items`` — arm, MISSION_START; RTL) and
logs every decision to the event log.

Duty states::

    PENDING ──launch──► LAUNCHED ──airborne──► OUTBOUND ──on station──► ON_STATION
       │                    │                      │                        │
       │ (no vehicle: wait) └──────── lost ────────┴────────── lost ────────┴─► LOST
       └─► SKIPPED (run over)            RETURNING ◄─ home ordered / left ──┘
                                              └──────── on ground ─────────────► DONE

Rules, applied every tick:

1. **Launch** a PENDING duty at its launch time on a free vehicle (landed, not lost, not on
   another duty) whose *measured* battery covers the flight out, the lighting until the duty's
   off time and the flight home plus the reserve; the planned vehicle is preferred. Its
   mission lights until the duty's absolute off time (so a relief launched early lights
   longer, not earlier). No vehicle with enough battery: the one with the most, lighting what
   it can (rule 2 then brings its relief early); none free at all: retry next tick.
2. **Measured battery forecast.** For an airborne duty, the battery drop so far is compared
   with the model's forecast for the same phases; the ratio ``k`` (the drone's real
   consumption and capacity against the model's) scales the rest of the forecast. The time
   the drone must leave (battery = home leg × k + reserve + margin) is ``must_leave``. If that
   is before the duty's off time, the duty's off time moves up to it and the station's next
   duty launches early enough to be on station ``handover_s`` before it; if the station has
   no next duty, an extra duty is created. At ``must_leave`` the drone is ordered home.
3. **Lost vehicle** (no heartbeat for ``lost_after_s``, or the vehicle's critical state with a
   link-lost text): its duty is LOST, the vehicle is never used again, and a replacement duty
   for the rest of the lost one's service launches now on the free fleet.
4. **End**: when every duty is DONE/LOST/SKIPPED; or on :meth:`Orchestrator.stop` (Ctrl-C,
   SIGTERM) every airborne vehicle is ordered home and the run waits for them to land.

Times inside the dispatcher are run seconds (0 = the run's first takeoff slot), the plan's
time base.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import math
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from gcs.command_tx import arm_command, mission_start_command, rtl_command
from gcs.mavlink_gcs import GcsLink
from gcs.mavlink_ids import mavlink
from gcs.telemetry import VehicleTelemetry
from planner.errors import SkylampError
from planner.relief import Sortie

__all__ = [
    "Action",
    "Dispatcher",
    "Duty",
    "DutyState",
    "Launch",
    "Orchestrator",
    "RunError",
    "RunResult",
    "SendHome",
]


# The lighting hover's index in a ``planner.mission`` sortie (takeoff, speed, waypoint, lamp
# on, LOITER_TIME, lamp off, RTL, land).
LOITER_SEQ = 4


class RunError(SkylampError):
    """A run that cannot start (too few vehicles, a link that does not answer, a bad plan)."""


class DutyState(enum.Enum):
    PENDING = "pending"
    LAUNCHED = "launched"
    OUTBOUND = "outbound"
    ON_STATION = "on_station"
    RETURNING = "returning"
    DONE = "done"
    LOST = "lost"
    SKIPPED = "skipped"


_ACTIVE = (DutyState.LAUNCHED, DutyState.OUTBOUND, DutyState.ON_STATION, DutyState.RETURNING)
_AIRBORNE_LIGHTING = (DutyState.LAUNCHED, DutyState.OUTBOUND, DutyState.ON_STATION)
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
    samples: list[tuple[float, float]] = field(default_factory=list)  # (run s, battery %)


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


@dataclass(frozen=True)
class Launch:
    duty: Duty
    vehicle: int
    light_s: float


@dataclass(frozen=True)
class SendHome:
    duty: Duty
    vehicle: int
    why: str


Action = Launch | SendHome


@dataclass(frozen=True)
class DispatchConfig:
    battery_j: float
    reserve_pct: float
    handover_s: float
    margin_pct: float = 3.0
    lost_after_s: float = 5.0
    on_station_tolerance_m: float = 0.35
    min_light_s: float = 5.0  # a launch that could light less than this is not worth it
    replan_s: float = 3.0  # a forecast must move the off time by more than this to act
    home_grace_s: float = 3.0  # a hover ending this soon is not cut short by an RTL
    abort_after_s: float = 8.0  # out of mission mode this long after launch: sortie aborted
    base_xy_m: tuple[float, float] = (0.0, 0.0)


Note = Callable[..., None]


class Dispatcher:
    """The run's decisions (sans-I/O): ``tick(now, vehicles)`` → actions to carry out."""

    def __init__(
        self,
        stations: Sequence[StationGeom],
        duties: Sequence[Duty],
        vehicles: Sequence[int],
        config: DispatchConfig,
        *,
        note: Note | None = None,
    ) -> None:
        self.stations = {s.id: s for s in stations}
        self.duties: list[Duty] = list(duties)
        self.vehicles = list(vehicles)
        self.config = config
        self.lost: set[int] = set()
        self._note = note or (lambda *a, **k: None)
        self._pct_per_j = 100.0 / config.battery_j
        self._waiting_noted: set[str] = set()
        self._extra = 0
        self.stopping = False
        # When each station must stay lit until: the plan's, moved later if its first drone
        # arrives late (the users' durations count from the moment they are lit).
        self.window_end = {s.id: s.light_until_s for s in stations}
        self._lit_once: set[str] = set()

    # -- public

    @property
    def finished(self) -> bool:
        return all(d.state in _FINAL for d in self.duties)

    def busy_vehicles(self) -> set[int]:
        return {d.vehicle for d in self.duties if d.state in _ACTIVE and d.vehicle is not None}

    def airborne_duties(self) -> list[Duty]:
        return [d for d in self.duties if d.state in _ACTIVE]

    def stop(self, now_s: float) -> list[Action]:
        """Ctrl-C / end: no more launches; every airborne vehicle is sent home."""
        self.stopping = True
        out: list[Action] = []
        for d in self.duties:
            if d.state is DutyState.PENDING:
                d.state = DutyState.SKIPPED
            elif d.state in _AIRBORNE_LIGHTING and d.vehicle is not None and not d.home_ordered:
                d.home_ordered = True
                d.off_at_s = min(d.off_at_s, now_s)
                out.append(SendHome(d, d.vehicle, "stop"))
        return out

    def tick(
        self, now_s: float, vehicles: Mapping[int, VehicleTelemetry], tel_now_s: float
    ) -> list[Action]:
        """One decision round. ``tel_now_s`` is the clock value the telemetry is stamped in."""
        out: list[Action] = []
        for d in self.duties:
            if d.state in _ACTIVE and d.vehicle is not None:
                out += self._follow(d, now_s, vehicles.get(d.vehicle), tel_now_s)
        if not self.stopping:
            for d in sorted(self.duties, key=lambda x: x.launch_at_s):
                if d.state is DutyState.PENDING and d.launch_at_s <= now_s:
                    act = self._launch(d, now_s, vehicles, tel_now_s)
                    if act is not None:
                        out.append(act)
        return out

    # -- rule 3 and state tracking

    def _vehicle_lost(self, v: VehicleTelemetry | None, tel_now_s: float) -> bool:
        if v is None:
            return True
        if v.heartbeat_age_s(tel_now_s) > self.config.lost_after_s:
            return True
        return v.critical and v.link_lost

    def _follow(
        self, d: Duty, now_s: float, v: VehicleTelemetry | None, tel_now_s: float
    ) -> list[Action]:
        assert d.vehicle is not None
        st = self.stations[d.station_id]
        if self._vehicle_lost(v, tel_now_s):
            prev = d.state
            d.state = DutyState.LOST
            self.lost.add(d.vehicle)
            self._note("vehicle_lost", duty=d.id, vehicle=d.vehicle, station=d.station_id,
                       state=prev.value)  # fmt: skip
            if prev in _AIRBORNE_LIGHTING and not self.stopping and d.off_at_s > now_s:
                self._add_duty(st, now_s, d.off_at_s, f"replaces {d.id} (vehicle lost)")
            return []
        assert v is not None
        in_air = v.landed_state in ("in_air", "takeoff", "landing") or v.armed
        if in_air:
            d.was_airborne = True
        if d.state is DutyState.LAUNCHED and d.was_airborne:
            d.state = DutyState.OUTBOUND
        if (
            d.state in (DutyState.LAUNCHED, DutyState.OUTBOUND)
            and not d.home_ordered
            and not self.stopping
            and d.launched_at_s is not None
            and now_s - d.launched_at_s > self.config.abort_after_s
            and v.mode != "mission"
        ):
            # The vehicle dropped its mission on the way out (a failed takeoff, a failsafe):
            # this sortie will not light anything, so another one goes now.
            d.home_ordered = True
            d.state = DutyState.RETURNING
            self._note("sortie_aborted", duty=d.id, vehicle=d.vehicle, mode=v.mode,
                       landed_state=v.landed_state)  # fmt: skip
            self._add_duty(st, now_s, d.off_at_s, f"replaces {d.id} (mission dropped)")
            d.off_at_s = now_s
            return [SendHome(d, d.vehicle, f"mission dropped ({v.mode})")]
        if d.state is DutyState.OUTBOUND and self._on_station(st, v):
            d.state = DutyState.ON_STATION
            d.on_station_at_s = now_s
            if st.id not in self._lit_once:
                self._lit_once.add(st.id)
                self._shift_window(st, now_s - st.light_from_s)
            self._note("on_station", duty=d.id, vehicle=d.vehicle, station=d.station_id,
                       battery_pct=v.battery_pct)  # fmt: skip
        if d.state is DutyState.ON_STATION and not self._on_station(st, v, slack=2.0):
            d.state = DutyState.RETURNING
            d.left_at_s = now_s
            self._note("left_station", duty=d.id, vehicle=d.vehicle, station=d.station_id,
                       battery_pct=v.battery_pct)  # fmt: skip
            if (
                not d.home_ordered
                and not self.stopping
                and now_s < d.off_at_s - self.config.handover_s - 1.0
            ):
                # Off station long before its time and not sent home (a Tello that landed
                # itself, a failsafe): the station is dark, so replace it now.
                self._note("left_early", duty=d.id, vehicle=d.vehicle, station=d.station_id,
                           off_s=round(d.off_at_s, 1))  # fmt: skip
                self._add_duty(st, now_s, d.off_at_s, f"replaces {d.id} (left early)")
                d.off_at_s = now_s
        if d.was_airborne and not in_air and v.landed_state == "on_ground":
            d.state = DutyState.DONE
            d.landed_at_s = now_s
            d.battery_end_pct = v.battery_pct
            self._note("landed", duty=d.id, vehicle=d.vehicle, battery_pct=v.battery_pct)
            return []
        if d.state in _AIRBORNE_LIGHTING and d.was_airborne:
            return self._forecast(d, st, now_s, v)
        return []

    def _shift_window(self, st: StationGeom, late_s: float) -> None:
        """The station's first drone arrived ``late_s`` after the plan: light it that much
        longer, by the last of its duties."""
        if late_s <= 0.5:
            return
        self.window_end[st.id] += late_s
        mine = [d for d in self.duties if d.station_id == st.id and d.state not in _FINAL]
        last = max(mine, key=lambda d: d.off_at_s, default=None)
        if last is not None and (last.state is DutyState.PENDING or len(mine) == 1):
            last.off_at_s += late_s
        self._note("window_shift", station=st.id, late_s=round(late_s, 1))

    def _on_station(self, st: StationGeom, v: VehicleTelemetry, slack: float = 1.0) -> bool:
        if v.east_m is None or v.north_m is None or v.up_m is None:
            return False
        bx, by = self.config.base_xy_m
        tol = self.config.on_station_tolerance_m * slack
        return (
            math.hypot(v.east_m + bx - st.x_m, v.north_m + by - st.y_m) <= tol
            and abs(v.up_m - st.altitude_m) <= tol
        )

    # -- rule 2

    def _expected_drain_pct(self, st: StationGeom, flown_s: float) -> float:
        """The model's battery drop (%) after ``flown_s`` of this duty's flight profile."""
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
        cfg = self.config
        flown = now_s - d.launched_at_s
        model_rate = st.light_w * self._pct_per_j  # % per second on station, by the model
        if d.state is DutyState.ON_STATION:
            if not d.samples or d.samples[-1][1] != v.battery_pct:
                d.samples.append((now_s, v.battery_pct))
            d.k = _drain_ratio(d.samples, model_rate, d.k)
        k = d.k
        rate = k * model_rate
        outbound_left = max(0.0, st.reach_s - flown)
        out_left_pct = k * (
            self._expected_drain_pct(st, st.reach_s)
            - self._expected_drain_pct(st, min(flown, st.reach_s))
        )
        # The battery reads whole percent, floored: the charge is half a percent above it on
        # average.
        at_station_pct = v.battery_pct + 0.5 - out_left_pct
        threshold = cfg.reserve_pct + cfg.margin_pct + k * st.inbound_j * self._pct_per_j
        must_leave = now_s + outbound_left + max(0.0, at_station_pct - threshold) / rate
        d.must_leave_s = must_leave
        out: list[Action] = []
        if must_leave < d.off_at_s - cfg.replan_s:
            old_off = d.off_at_s
            d.off_at_s = must_leave
            self._note("early_leave_forecast", duty=d.id, vehicle=d.vehicle, k=round(k, 3),
                       battery_pct=v.battery_pct, planned_off_s=round(old_off, 1),
                       must_leave_s=round(must_leave, 1))  # fmt: skip
            self._bring_relief(st, d, must_leave, old_off, now_s)
        if now_s >= must_leave and not d.home_ordered:
            d.home_ordered = True
            d.off_at_s = min(d.off_at_s, now_s)
            if self._mission_heading_home(d, v, now_s):
                # Its own mission is already bringing it home: a second RTL on top of the
                # mission's return would only make the vehicle re-plan a leg in flight.
                self._note("home_by_mission", duty=d.id, vehicle=d.vehicle,
                           battery_pct=v.battery_pct)  # fmt: skip
            else:
                out.append(SendHome(d, d.vehicle or 0, f"battery {v.battery_pct:.0f}%"))
        return out

    def _mission_heading_home(self, d: Duty, v: VehicleTelemetry, now_s: float) -> bool:
        """The vehicle is past its lighting hover, or its hover ends in a moment anyway."""
        if v.mode in ("rtl", "land"):
            return True
        if v.mission_seq is not None and v.mission_seq > LOITER_SEQ:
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
                self._note("relief_early", duty=nxt.id, station=st.id,
                           planned_launch_s=round(nxt.launch_at_s, 1),
                           launch_s=round(max(want, now_s), 1))  # fmt: skip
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
        self._note("duty_added", duty=duty.id, station=st.id, launch_s=round(launch_s, 1),
                   off_s=round(off_s, 1), reason=reason)  # fmt: skip
        return duty

    # -- rule 1

    def sortie_cost_pct(self, st: StationGeom, light_s: float) -> float:
        return (st.outbound_j + st.light_w * max(0.0, light_s) + st.inbound_j) * self._pct_per_j

    def _launch(
        self, d: Duty, now_s: float, vehicles: Mapping[int, VehicleTelemetry], tel_now_s: float
    ) -> Launch | None:
        st = self.stations[d.station_id]
        light = d.off_at_s - (now_s + st.reach_s)
        if d.off_at_s <= now_s + st.reach_s + self.config.min_light_s:
            d.state = DutyState.SKIPPED
            self._note("duty_skipped", duty=d.id, reason="too late to be worth flying")
            return None
        busy = self.busy_vehicles()
        free: list[tuple[int, float]] = []
        for sysid in self.vehicles:
            v = vehicles.get(sysid)
            if sysid in busy or sysid in self.lost or v is None:
                continue
            if self._vehicle_lost(v, tel_now_s) or v.battery_pct is None:
                continue
            if v.landed_state not in ("on_ground", "undefined") or v.armed:
                continue
            free.append((sysid, v.battery_pct))
        if not free:
            if d.id not in self._waiting_noted:
                self._waiting_noted.add(d.id)
                self._note("no_free_vehicle", duty=d.id, station=st.id)
            return None
        need = self.sortie_cost_pct(st, light) + self.config.reserve_pct + self.config.margin_pct
        enough = [(s, b) for s, b in free if b >= need]
        if enough:
            planned = self._planned_vehicle(d)
            # Keep vehicles the plan reserves for later duties free when another will do.
            reserved = {
                self._planned_vehicle(x)
                for x in self.duties
                if x.state is DutyState.PENDING and x is not d
            }
            sysid = max(enough, key=lambda p: (p[0] == planned, p[0] not in reserved, p[1]))[0]
        else:
            sysid, batt = max(free, key=lambda p: p[1])
            spare = batt - self.config.reserve_pct - self.config.margin_pct
            light = (spare / self._pct_per_j - st.outbound_j - st.inbound_j) / st.light_w
            if light < self.config.min_light_s:
                if d.id not in self._waiting_noted:
                    self._waiting_noted.add(d.id)
                    self._note("no_vehicle_with_battery", duty=d.id, station=st.id,
                               best_battery_pct=batt, needed_pct=round(need, 1))  # fmt: skip
                return None
            self._note("short_duty", duty=d.id, vehicle=sysid, battery_pct=batt,
                       light_s=round(light, 1))  # fmt: skip
        d.state = DutyState.LAUNCHED
        d.vehicle = sysid
        d.launched_at_s = now_s
        d.battery_start_pct = vehicles[sysid].battery_pct
        d.light_s = light
        return Launch(d, sysid, light)

    def _planned_vehicle(self, d: Duty) -> int | None:
        # Plan drone k flies on vehicle k (sysids 1..N in order) unless the run reassigns.
        if d.planned_uav is None:
            return None
        idx = d.planned_uav - 1
        return self.vehicles[idx] if 0 <= idx < len(self.vehicles) else None


def _drain_ratio(samples: Sequence[tuple[float, float]], model_rate: float, prior: float) -> float:
    """The measured on-station drain rate over the model's (least-squares slope of the
    whole-percent readings), once they span enough to beat the 1 % quantisation."""
    if len(samples) < 3:
        return prior
    t0, b0 = samples[0]
    t1, b1 = samples[-1]
    if t1 - t0 < 20.0 or b0 - b1 < 3.0:
        return prior
    n = len(samples)
    mt = sum(t for t, _ in samples) / n
    mb = sum(b for _, b in samples) / n
    num = sum((t - mt) * (b - mb) for t, b in samples)
    den = sum((t - mt) ** 2 for t, _ in samples)
    if den <= 0:
        return prior
    slope = -num / den
    return min(1.6, max(0.7, slope / model_rate))


# --- building the dispatcher's inputs from a plan -------------------------------------------


def station_geoms(plan: Any) -> list[StationGeom]:
    out = []
    energy = plan.scenario.model.energy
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
            )
        )
    return out


def plan_duties(plan: Any) -> list[Duty]:
    duties = []
    for st in plan.stations:
        for i, so in enumerate(st.sorties):
            duties.append(Duty(f"{st.id}#{i + 1}", st.id, so.uav, so.takeoff_s, so.off_station_s))
    return duties


def duty_mission(plan: Any, station_id: str, uav: int, light_s: float) -> list[Any]:
    """The mission items of one duty: ``planner.mission.mission_items`` on a one-sortie view
    of the plan in which drone ``uav`` lights ``station_id`` for ``light_s``."""
    from planner.mission import mission_items

    st = next(s for s in plan.stations if s.id == station_id)
    reach, home = st.profile.reach_s, st.profile.home_s
    so = Sortie(
        uav=uav,
        takeoff_s=0.0,
        on_station_s=reach,
        off_station_s=reach + light_s,
        land_s=reach + light_s + home,
        energy_j=st.profile.energy_j(light_s),
        battery_start_pct=100.0,
        battery_end_pct=0.0,
    )
    view_st = dataclasses.replace(st, sorties=(so,))
    view = dataclasses.replace(plan, stations=(view_st,))
    return list(mission_items(view, uav, 0))


# --- the edge -------------------------------------------------------------------------------


@dataclass
class RunResult:
    """What a run did, as the station saw it (the verdict judges it from the SITL)."""

    duties: list[Duty]
    t0_s: float  # clock time of run second 0
    end_s: float  # run seconds at the end
    interrupted: bool
    vehicles: list[int]
    lost: list[int]
    samples: dict[int, list[tuple[float, float, float, float, float | None]]] = field(
        default_factory=dict
    )  # sysid -> (run_s, east, north, up, battery)
    first_takeoff_wall_s: float | None = None

    @property
    def sorties_flown(self) -> int:
        return sum(1 for d in self.duties if d.launched_at_s is not None)


class Orchestrator:
    """Carries out a plan on the vehicles of a :class:`GcsLink`; see the module docstring."""

    def __init__(
        self,
        plan: Any,
        link: GcsLink,
        *,
        events: Any = None,
        vehicles_timeout_s: float = 15.0,
        tick_s: float = 0.5,
        sample_s: float = 1.0,
        land_timeout_s: float = 120.0,
        margin_pct: float = 3.0,
        on_tick: Callable[[Orchestrator], None] | None = None,
        expect_vehicles: int | None = None,
    ) -> None:
        self.plan = plan
        self._expect_vehicles = expect_vehicles
        self.link = link
        self.clock = link.clock
        self.events = events
        self._vehicles_timeout_s = vehicles_timeout_s
        self._tick_s = tick_s
        self._sample_s = sample_s
        self._land_timeout_s = land_timeout_s
        self._overrun_grace_s = 60.0
        self._stop_at: float | None = None
        self._launch_failures: dict[str, int] = {}
        self._margin_pct = margin_pct
        self._stop = threading.Event()
        self._on_tick = on_tick
        self.dispatcher: Dispatcher | None = None
        self.t0_s = 0.0
        self.first_takeoff_wall_s: float | None = None

    def note(self, kind: str, **fields: Any) -> None:
        if self.events is not None:
            self.events.emit(kind, **fields)

    def stop(self) -> None:
        """Ask the run to end: no more launches, everyone home. Safe from a signal handler."""
        self._stop.set()

    def run_s(self) -> float:
        return self.clock.now() - self.t0_s

    # -- phases

    def connect(self) -> list[int]:
        """Wait for the vehicles the plan needs; raise RunError (nothing flown) if too few."""
        need = self.plan.uavs_required
        found = self.link.wait_vehicles(need, self._vehicles_timeout_s)
        if len(found) >= need:
            # Every vehicle on the link is fleet: hear the rest (heartbeats are 1 Hz).
            want = max(need, self._expect_vehicles or 0)
            self.link.wait_for(lambda: len(self.link.telemetry.vehicles) >= want, 3.0)
            found = sorted(self.link.vehicles())
        if not found:
            raise RunError(
                f"no MAVLink vehicle answered on {self.link.url} within "
                f"{self._vehicles_timeout_s:g} s"
            )
        if len(found) < need:
            raise RunError(
                f"the plan needs {need} vehicles, {len(found)} answered on {self.link.url} "
                f"(sysids {', '.join(map(str, found))})"
            )
        # Telemetry (battery, landed state) must be in before anyone is chosen to fly.
        ok = self.link.wait_for(
            lambda: all(
                v.battery_pct is not None and v.landed_state != "undefined"
                for v in self.link.telemetry.vehicles.values()
            ),
            self._vehicles_timeout_s,
        )
        if not ok:
            raise RunError(f"vehicles on {self.link.url} send no battery/landed-state telemetry")
        self.note("vehicles", sysids=found)
        # The vehicle's own battery failsafe must agree with the plan's reserve (PX4-style
        # bridges default to a higher one, which would end a planned sortie early).
        reserve = float(int(landing_floor_pct(self.plan)))
        futs = {
            s: self.link.set_param(
                s, "BAT_RESERVE_PCT", reserve, param_type=mavlink.MAV_PARAM_TYPE_INT32
            )  # fmt: skip
            for s in found
        }
        for s, fut in futs.items():
            self.note("param_set", vehicle=s, name="BAT_RESERVE_PCT", value=fut.result())
        return found

    def run(self) -> RunResult:
        return self.run_connected(self.connect())

    def run_connected(self, vehicles: list[int]) -> RunResult:
        """Fly the plan on ``vehicles`` (from :meth:`connect`) until every duty is over."""
        self.preflight(vehicles)
        model = self.plan.scenario.model
        cfg = DispatchConfig(
            battery_j=model.energy.battery_j,
            reserve_pct=landing_floor_pct(self.plan),
            handover_s=model.handover_s,
            margin_pct=self._margin_pct,
            lost_after_s=max(5.0, 1.0 * self.clock.speed),
            base_xy_m=self.plan.scenario.base,
        )
        disp = Dispatcher(
            station_geoms(self.plan), plan_duties(self.plan), vehicles, cfg, note=self.note
        )
        self.dispatcher = disp
        samples: dict[int, list[tuple[float, float, float, float, float | None]]] = {
            s: [] for s in vehicles
        }
        self.t0_s = self.clock.now()
        self.note("run_start", duties=len(disp.duties), stations=len(disp.stations),
                  clock_t0_s=round(self.t0_s, 3))  # fmt: skip
        interrupted = False
        next_sample = 0.0
        try:
            while True:
                now = self.run_s()
                if self._stop.is_set() and not disp.stopping:
                    interrupted = True
                    self.note("stop_requested")
                    self._carry_out(disp.stop(now))
                snap = self.link.vehicles()
                actions = disp.tick(now, snap, self.clock.now())
                self._carry_out(actions)
                if now >= next_sample:
                    next_sample = now + self._sample_s
                    for s, v in snap.items():
                        if s in samples and v.east_m is not None:
                            samples[s].append((now, v.east_m, v.north_m or 0.0, v.up_m or 0.0,
                                               v.battery_pct))  # fmt: skip
                if self._on_tick is not None:
                    self._on_tick(self)
                if disp.finished:
                    break
                if not disp.stopping and now > self._overrun_s(disp):
                    # Something never came back (a drone the bridge still thinks is flying):
                    # end the run the safe way rather than wait for ever.
                    self.note("overrun", airborne=[d.id for d in disp.airborne_duties()])
                    self._carry_out(disp.stop(now))
                if disp.stopping and now > self._stop_deadline:
                    self.note("land_timeout", airborne=[d.id for d in disp.airborne_duties()])
                    break
                if disp.stopping:
                    self.clock.sleep(self._tick_s)
                else:
                    self.clock.wait(self._stop, self._tick_s)
        except BaseException:
            # Whatever broke, nothing stays in the air.
            self._carry_out(disp.stop(self.run_s()))
            raise
        end = self.run_s()
        self.note("run_end", interrupted=interrupted, sorties=sum(
            1 for d in disp.duties if d.launched_at_s is not None))  # fmt: skip
        return RunResult(
            duties=disp.duties,
            t0_s=self.t0_s,
            end_s=end,
            interrupted=interrupted,
            vehicles=vehicles,
            lost=sorted(disp.lost),
            samples=samples,
            first_takeoff_wall_s=self.first_takeoff_wall_s,
        )

    def _overrun_s(self, disp: Dispatcher) -> float:
        last_off = max((d.off_at_s for d in disp.duties), default=0.0)
        home = max((s.home_s for s in disp.stations.values()), default=0.0)
        return last_off + home + self._overrun_grace_s

    @property
    def _stop_deadline(self) -> float:
        """Run seconds by which everyone sent home must have landed (set on first use)."""
        if self._stop_at is None:
            self._stop_at = self.run_s() + self._land_timeout_s
        return self._stop_at

    def preflight(self, vehicles: list[int]) -> None:
        """Upload each station's first mission to its planned vehicle before anything flies:
        a mission the vehicles refuse (geofence, unsupported item) stops the run on the
        ground."""
        for st in self.plan.stations:
            if not st.sorties:
                continue
            so = st.sorties[0]
            sysid = vehicles[(so.uav - 1) % len(vehicles)]
            items = duty_mission(self.plan, st.id, sysid, so.light_s)
            up = self.link.upload_mission(sysid, items).result()
            if not up.ok:
                raise RunError(f"station {st.id}: mission refused by vehicle {sysid}: {up.reason}")
        self.note("preflight_ok", stations=len(self.plan.stations))

    def _carry_out(self, actions: Sequence[Action]) -> None:
        for act in actions:
            if isinstance(act, Launch):
                self._launch(act)
            else:
                self.note("send_home", duty=act.duty.id, vehicle=act.vehicle, why=act.why)
                fut = self.link.command(act.vehicle, rtl_command())
                fut.add_done_callback(
                    lambda f, a=act: self.note(
                        "ack", duty=a.duty.id, vehicle=a.vehicle, command="RTL",
                        ok=f.result().ok, reason=f.result().reason,
                    )
                )  # fmt: skip

    def _launch(self, act: Launch) -> None:
        d = act.duty
        uav = act.vehicle
        items = duty_mission(self.plan, d.station_id, uav, act.light_s)
        self.note("launch", duty=d.id, vehicle=uav, station=d.station_id,
                  light_s=round(act.light_s, 1), battery_pct=d.battery_start_pct,
                  planned_uav=d.planned_uav, reason=d.reason)  # fmt: skip
        up = self.link.upload_mission(uav, items).result()
        if not up.ok:
            self.note("upload_failed", duty=d.id, vehicle=uav, reason=up.reason)
            self._launch_failed(d)
            return
        arm = self.link.command(uav, arm_command()).result()
        start = self.link.command(uav, mission_start_command()).result()
        if self.first_takeoff_wall_s is None:
            import time

            self.first_takeoff_wall_s = time.perf_counter()
        self.note("started", duty=d.id, vehicle=uav, arm=arm.reason, start=start.reason,
                  items=len(items))  # fmt: skip
        if not start.ok:
            self._launch_failed(d)

    def _launch_failed(self, d: Duty) -> None:
        """Back to PENDING (the next tick tries again, maybe on another vehicle); after three
        failures the duty is given up, and the forecast of its station finds the gap."""
        n = self._launch_failures.get(d.id, 0) + 1
        self._launch_failures[d.id] = n
        d.vehicle = None
        d.launched_at_s = None
        d.state = DutyState.PENDING if n < 3 else DutyState.SKIPPED
        if n >= 3:
            self.note("duty_skipped", duty=d.id, reason="launch failed 3 times")


# --- the whole run: plan → connect → fly → judge → report -----------------------------------


@dataclass
class RunOptions:
    """Everything ``skylamp run``/``demo``/``regress`` decide about one run."""

    runs_dir: str = "runs"
    mavlink_url: str | None = None  # None: the embedded SITL + bridge
    sim_drones: int | None = None  # embedded: drones to start (default: one per sortie)
    speed: float = 20.0
    seed: int = 0
    solver: str = "sa"
    sim_seed: int = 0
    battery_pct: tuple[float, ...] | None = None
    faults: Any = None  # FaultPlan or a tuple of them (embedded only)
    vehicles_timeout_s: float = 20.0
    gap_tolerance_s: float = 2.0
    allow_not_home: tuple[str, ...] = ()
    figures: bool = True
    on_tick: Callable[[Orchestrator], None] | None = None
    on_link: Callable[[GcsLink], None] | None = None
    stop_event: threading.Event | None = None


@dataclass
class RunReport:
    run_dir: Any
    plan: Any
    result: RunResult
    verdict: Any  # gcs.verdict.Verdict for embedded runs, None otherwise
    summary: dict[str, Any]
    latency_s: float | None  # scenario read → first takeoff command sent (wall)
    timings: dict[str, float] = field(default_factory=dict)  # wall seconds per phase


def landing_floor_pct(plan: Any) -> float:
    """The battery no drone may go below: the Tello's own auto-land level plus the scenario's
    reserve (``planner.scenario.Model.min_landing_pct``; the reserve alone if absent)."""
    model = plan.scenario.model
    return float(getattr(model, "min_landing_pct", model.reserve_pct))


def default_sim_drones(plan: Any) -> int:
    """The SITL cannot swap batteries: every planned sortie gets its own drone, plus one
    spare for an early relief or a lost drone's replacement."""
    return max(plan.uavs_required, sum(len(st.sorties) for st in plan.stations)) + 1


def check_servable(plan: Any) -> None:
    """Refuse (nothing flown) a plan with dark time: the fleet cannot keep everyone lit."""
    if not plan.fully_lit:
        size = plan.scenario.fleet.size
        raise RunError(
            f"fleet.size {size}: cannot keep every station lit ({plan.dark_s:.0f} s dark in the "
            f"plan); add drones or shorten durations"
        )


def fly_scenario(scenario_path: Any, options: RunOptions) -> RunReport:
    """Plan ``scenario_path``, fly it (embedded or on ``options.mavlink_url``), write the run
    folder and, for simulated runs, judge it from the SITL's record."""
    import time
    from pathlib import Path

    from gcs.rundir import RunDir
    from planner.plan import build_plan, write_outputs
    from planner.scenario import load_scenario, parse_scenario
    from sim.clock import ScaledClock

    t_read = time.perf_counter()
    if isinstance(scenario_path, dict):
        scenario = parse_scenario(scenario_path, source=str(scenario_path.get("name", "scene")))
    else:
        scenario = _load_run_scenario(Path(scenario_path), load_scenario, parse_scenario)
    plan = build_plan(scenario, solver=options.solver, seed=options.seed)
    t_planned = time.perf_counter()
    check_servable(plan)
    run_dir = RunDir.create(Path(options.runs_dir), scenario.name)
    write_outputs(plan, run_dir.path, figures=False)

    stack_cm: Any = contextlib.nullcontext(None)
    if options.mavlink_url is None:
        from gcs.embedded import EmbeddedStack

        n = options.sim_drones or default_sim_drones(plan)
        battery = options.battery_pct
        if battery is None:
            battery = (scenario.fleet.battery_pct,) * n  # the charge the plan assumed
        stack_cm = EmbeddedStack(
            n,
            speed=options.speed,
            seed=options.sim_seed,
            battery_pct=battery,
            faults=options.faults,
            origin=scenario.origin,
        )
    with stack_cm as stack:
        clock = stack.clock if stack is not None else ScaledClock(options.speed)
        url = stack.gcs_url if stack is not None else options.mavlink_url
        epoch0 = time.time() - clock.now()
        from gcs.rundir import EventLog

        t0_holder: list[float] = [clock.now()]
        events = EventLog(run_dir.events_path, lambda: clock.now() - t0_holder[0])
        events.emit("plan", scenario=scenario.name, stations=len(plan.stations),
                    uavs_required=plan.uavs_required, url=url, speed=clock.speed)  # fmt: skip
        try:
            with GcsLink(url, clock, tlog_path=run_dir.tlog_path, epoch0_s=epoch0) as link:
                if options.on_link is not None:
                    options.on_link(link)
                orch = Orchestrator(
                    plan, link, events=events, vehicles_timeout_s=options.vehicles_timeout_s,
                    on_tick=options.on_tick,
                    expect_vehicles=stack.n if stack is not None else None,
                )  # fmt: skip
                if options.stop_event is not None:
                    _forward_stop(options.stop_event, orch)
                t_link = time.perf_counter()
                vehicles = orch.connect()
                t_connected = time.perf_counter()
                result = orch.run_connected(vehicles)
        finally:
            events.close()
        verdict = None
        sitl: dict[str, Any] | None = None
        sitl_tracks: dict[str, list[Any]] | None = None
        if stack is not None:
            sitl_tracks = _sitl_tracks(stack, plan.scenario.base, result.t0_s)
            verdict = _judge_embedded(plan, stack, result, options)
            sitl = _sitl_stats(stack)
            # The in-process bridge counts exceptions it survived: a run that went wrong
            # because of one says so.
            errors = int(getattr(stack.bridge, "_errors", 0) or 0)
            if errors:
                sitl["bridge_errors"] = errors
                sitl["bridge_last_error"] = str(getattr(stack.bridge, "_last_error", ""))
            _write_sitl_evidence(run_dir.path / "sitl", stack)
    latency = None
    if result.first_takeoff_wall_s is not None:
        latency = result.first_takeoff_wall_s - t_read
    summary = _summary(plan, result, verdict, latency)
    if sitl is not None:
        summary["sitl"] = sitl
    run_dir.write_json("summary.json", summary)
    if verdict is not None:
        run_dir.write_json("verdict.json", verdict.as_dict())
    if options.figures:
        _figures(plan, run_dir, result, sitl_tracks)
    timings = {"plan_s": t_planned - t_read, "start_vehicles_s": t_link - t_planned,
               "connect_s": t_connected - t_link}  # fmt: skip
    if result.first_takeoff_wall_s is not None:
        timings["connected_to_takeoff_s"] = result.first_takeoff_wall_s - t_connected
    return RunReport(run_dir, plan, result, verdict, summary, latency, timings)


def _load_run_scenario(path: Any, load: Any, parse: Any) -> Any:
    """A scenario file; a regression-suite file's ``expect`` block (``gcs.regress``) is set
    aside, so ``skylamp run tests/regress/X.json`` flies that case as planned."""
    if path.suffix.lower() == ".json" and path.is_file():
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            return load(path)  # the planner words the error
        if isinstance(data, dict) and "expect" in data:
            data.pop("expect")
            data.setdefault("name", path.stem)
            return parse(data, source=str(path), base_dir=path.parent)
    return load(path)


def _forward_stop(event: threading.Event, orch: Orchestrator) -> None:
    def watch() -> None:
        while not orch._stop.is_set():
            if event.wait(0.1):
                orch.stop()
                return

    threading.Thread(target=watch, name="stop-forward", daemon=True).start()


def user_needs(plan: Any) -> list[Any]:
    from gcs.verdict import UserNeed

    model = plan.scenario.model
    return [
        UserNeed(u.id, u.x_m, u.y_m, *model.level_range_m(u.level), u.duration_s)
        for u in plan.scenario.users
    ]


def _judge_embedded(plan: Any, stack: Any, result: RunResult, options: RunOptions) -> Any:
    from gcs.verdict import judge

    model = plan.scenario.model
    drones = stack.evidence(scene_offset_m=plan.scenario.base)
    judged = [d for d in drones if d.name not in options.allow_not_home]
    verdict = judge(
        user_needs(plan),
        drones,
        tan_alpha=model.tan_alpha,
        reserve_pct=landing_floor_pct(plan),
        gap_tolerance_s=options.gap_tolerance_s,
        start_s=result.t0_s - 1.0,
    )
    if options.allow_not_home:
        # Lost drones land where the link died: judge "landed at base" on the others only.
        home = judge([], judged, tan_alpha=model.tan_alpha, reserve_pct=landing_floor_pct(plan),
                     start_s=result.t0_s - 1.0)  # fmt: skip
        checks = tuple(
            next(c for c in home.checks if c.name == "landed at base")
            if c.name == "landed at base"
            else c
            for c in verdict.checks
        )
        verdict = dataclasses.replace(verdict, checks=checks)
    return verdict


def _write_sitl_evidence(folder: Any, stack: Any) -> None:
    """The SITL's own record and trace per drone, so a verdict can be re-checked later."""
    folder.mkdir(exist_ok=True)
    for d in stack.evidence():
        with open(folder / f"{d.name}_trace.csv", "w", encoding="utf-8") as f:
            f.write("time_s,x_m,y_m,height_m,yaw_deg,battery_pct,flying,lamp_on\n")
            for t in d.trace:
                row = (f"{t.time_s:.2f}", f"{t.x_m:.3f}", f"{t.y_m:.3f}", f"{t.height_m:.3f}",
                       f"{t.yaw_deg:.1f}", f"{t.battery_pct:.2f}", str(int(t.flying)),
                       str(int(t.lamp_on)))  # fmt: skip
                f.write(",".join(row) + "\n")
        with open(folder / f"{d.name}_record.jsonl", "w", encoding="utf-8") as f:
            for c in d.record:
                f.write(json.dumps({"time_s": round(c.time_s, 3), "text": c.text,
                                    "delivered": c.delivered, "executed": c.executed,
                                    "reply": c.reply}) + "\n")  # fmt: skip


def _sitl_stats(stack: Any) -> dict[str, Any]:
    """What the SITL saw per drone: datagrams received, lost by faults, motions run."""
    out: dict[str, Any] = {}
    for d in stack.evidence():
        out[d.name] = {
            "commands": len(d.record),
            "commands_dropped": sum(1 for c in d.record if not c.delivered),
            "replies_dropped": sum(1 for r in d.replies if r.dropped),
            "motions": sum(1 for c in d.record if c.executed),
        }
    return out


def _summary(plan: Any, result: RunResult, verdict: Any, latency: float | None) -> dict[str, Any]:
    asked = sum(u.duration_s for u in plan.scenario.users)
    landing = {
        f"vehicle{d.vehicle}": d.battery_end_pct
        for d in result.duties
        if d.vehicle is not None and d.landed_at_s is not None
    }
    out: dict[str, Any] = {
        "scenario": plan.scenario.name,
        "stations": len(plan.stations),
        "users": len(plan.scenario.users),
        "sorties_planned": sum(len(st.sorties) for st in plan.stations),
        "sorties_flown": result.sorties_flown,
        "vehicles": result.vehicles,
        "lost": result.lost,
        "interrupted": result.interrupted,
        "light_asked_min": round(asked / 60.0, 2),
        "battery_at_landing_pct": landing,
        "duration_s": round(result.end_s, 1),
        "first_takeoff_latency_s": None if latency is None else round(latency, 4),
        "duties": [
            {
                "id": d.id,
                "station": d.station_id,
                "vehicle": d.vehicle,
                "state": d.state.value,
                "reason": d.reason,
                "launched_s": None if d.launched_at_s is None else round(d.launched_at_s, 1),
                "on_station_s": None if d.on_station_at_s is None else round(d.on_station_at_s, 1),
                "landed_s": None if d.landed_at_s is None else round(d.landed_at_s, 1),
                "battery_start_pct": d.battery_start_pct,
                "battery_end_pct": d.battery_end_pct,
                "k": round(d.k, 3),
            }
            for d in result.duties
        ],
    }
    if verdict is not None:
        out["passed"] = verdict.passed
        out["users_lit"] = verdict.users_lit
        out["light_delivered_min"] = round(verdict.light_delivered_s / 60.0, 2)
        out["failures"] = verdict.failures()
    return out


def _sitl_tracks(
    stack: Any, base: tuple[float, float], t0_s: float, period_s: float = 0.5
) -> dict[str, list[Any]]:
    """The SITL's own pose traces (with lamp and flying), in run seconds, thinned."""
    from gcs.rundir import TrackSample

    out: dict[str, list[Any]] = {}
    for i, d in enumerate(stack.evidence()):
        rows: list[Any] = []
        last = -math.inf
        for t in d.trace:
            if t.time_s < t0_s - 1.0 or t.time_s - last < period_s:
                continue
            last = t.time_s
            rows.append(TrackSample(t.time_s - t0_s, t.x_m + base[0], t.y_m + base[1],
                                    t.height_m, t.battery_pct, t.lamp_on, t.flying))  # fmt: skip
        out[f"vehicle{i + 1}"] = rows
    return out


def _figures(
    plan: Any, run_dir: Any, result: RunResult, sitl_tracks: dict[str, list[Any]] | None = None
) -> None:
    """The run's figures; from the SITL's own traces when it was a simulated run (lamp and
    all), else from the MAVLink telemetry the station recorded."""
    from gcs.rundir import StationView, TrackSample, UserView, write_figures

    bx, by = plan.scenario.base
    stations = [
        StationView(
            st.id,
            st.center[0],
            st.center[1],
            st.altitude_m,
            st.radius_m,
            st.level,
            st.light_from_s,
            st.light_until_s,
        )  # fmt: skip
        for st in plan.stations
    ]
    users = [UserView(u.id, u.x_m, u.y_m, u.level) for u in plan.scenario.users]
    tracks = sitl_tracks or {
        f"vehicle{s}": [TrackSample(t, e + bx, n + by, u, b) for t, e, n, u, b in rows]
        for s, rows in result.samples.items()
    }
    sa_trace = None
    if plan.stations and plan.stations[0].sa.trace:
        sa_trace = [(row[0], row[2]) for row in plan.stations[0].sa.trace]
    write_figures(
        run_dir.figures_dir,
        stations=stations,
        users=users,
        tracks=tracks,
        base_xy_m=(bx, by),
        tan_alpha=plan.scenario.model.tan_alpha,
        sa_trace=sa_trace,
        reserve_pct=landing_floor_pct(plan),
    )


# --- the live view --------------------------------------------------------------------------

_EVENT_TEXT = {
    "launch": "launch {duty} on vehicle {vehicle} → {station} ({light_s:.0f} s light, "
    "battery {battery_pct}%)",
    "on_station": "{duty}: vehicle {vehicle} on station {station}",
    "left_station": "{duty}: vehicle {vehicle} left {station} at {battery_pct}%",
    "landed": "{duty}: vehicle {vehicle} landed at {battery_pct}%",
    "early_leave_forecast": "{duty}: vehicle {vehicle} must leave at {must_leave_s} s "
    "(planned {planned_off_s} s, k={k})",
    "relief_early": "relief {duty} launches early at {launch_s} s (planned {planned_launch_s} s)",
    "duty_added": "new duty {duty} for {station}: {reason}",
    "vehicle_lost": "vehicle {vehicle} LOST ({duty})",
    "left_early": "{duty}: vehicle {vehicle} left {station} early: replacing it",
    "sortie_aborted": "{duty}: vehicle {vehicle} dropped its mission ({mode}): replacing it",
    "overrun": "run overran: landing everyone",
    "send_home": "vehicle {vehicle} ordered home: {why}",
    "home_by_mission": "{duty}: vehicle {vehicle} on its way home by its mission",
    "no_free_vehicle": "{duty}: no free vehicle",
    "upload_failed": "{duty}: upload to {vehicle} failed: {reason}",
}
_EVENT_LEVEL = {
    "vehicle_lost": "error",
    "left_early": "error",
    "sortie_aborted": "error",
    "overrun": "error",
    "upload_failed": "error",
    "early_leave_forecast": "warn",
    "relief_early": "warn",
    "duty_added": "warn",
    "no_free_vehicle": "warn",
}


def run_frame(orch: Orchestrator, title: str, events: Any = None) -> Any:
    """A ``gcs.dashboard.DashboardFrame`` of the run right now."""
    from gcs.dashboard import DashboardFrame, EventLine
    from gcs.telemetry_view import drone_views

    link = orch.link
    now_s = orch.run_s() if orch.dispatcher is not None else 0.0
    phases: dict[int, str] = {}
    left: dict[int, float] = {}
    labels: dict[int, str] = {}
    disp = orch.dispatcher
    if disp is not None:
        for d in disp.duties:
            if d.vehicle is None:
                continue
            labels[d.vehicle] = d.id
            if d.state is DutyState.ON_STATION:
                phases[d.vehicle] = "lighting"
                left[d.vehicle] = max(0.0, d.off_at_s - now_s)
            elif d.state is DutyState.LOST:
                phases[d.vehicle] = "lost"
    views = drone_views(link.vehicles(), link.clock.now(), phases=phases,
                        lighting_left_s=left, labels=labels)  # fmt: skip
    lines = []
    for ev in list(getattr(events, "events", ()))[-40:]:
        fmt = _EVENT_TEXT.get(ev["event"])
        if fmt is None:
            continue
        try:
            text = fmt.format(**ev)
        except (KeyError, ValueError):
            text = ev["event"]
        lines.append(EventLine(ev["t_s"], text, _EVENT_LEVEL.get(ev["event"], "info")))
    totals: dict[str, str] = {}
    if disp is not None:
        lit = sum(1 for d in disp.duties if d.state is DutyState.ON_STATION)
        flown = sum(1 for d in disp.duties if d.launched_at_s is not None)
        totals = {
            "stations lit": f"{lit}/{len(disp.stations)}",
            "sorties": f"{flown}/{len(disp.duties)}",
            "lost": str(len(disp.lost)),
        }
    return DashboardFrame(title, now_s, views, lines, totals)
