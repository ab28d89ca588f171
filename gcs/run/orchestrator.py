"""The run's edge: carry out the dispatcher's decisions on the vehicles of one MAVLink link.

:class:`Orchestrator` waits for the vehicles, sets their battery failsafe, uploads each
station's first mission before anything flies, then ticks the sans-I/O
:class:`~gcs.run.dispatch.Dispatcher` (whose module holds the run's theory of operation) with the
clock and the telemetry of a :class:`~gcs.link.mavlink_gcs.GcsLink`, and carries out its actions
(upload the duty's mission — ``planner.mission.mission_items`` — arm, MISSION_START; RTL),
logging every decision to the event log.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import TYPE_CHECKING, Any, TypeVar

from gcs.link.command_tx import (
    arm_command,
    mission_current_command,
    mission_start_command,
    rtl_command,
    set_mode_command,
)
from gcs.link.mavlink_gcs import GcsLink
from gcs.link.mavlink_ids import Px4Mode, mavlink
from gcs.link.telemetry import LandedState
from gcs.run.dispatch import (
    DECIDED_ON,
    Action,
    DispatchConfig,
    Dispatcher,
    Duty,
    HoldDescent,
    Launch,
    Release,
    Resume,
    SendHome,
    duty_mission,
    landing_floor_pct,
    plan_duties,
    station_geoms,
    vehicle_pads,
)
from gcs.run.dispatch_events import DutyEvent, FleetShort, StationUnservable
from gcs.run.steps import Await, Pause, Steps, Until, run_blocking
from planner.confidence import LEAVE_MARGIN_PCT, drain_sigma
from planner.errors import SkylampError
from planner.mission import SortieSeq

if TYPE_CHECKING:
    from concurrent.futures import Future

    from gcs.link.command_tx import CommandOutcome
    from planner.plan import Plan
    from planner.power_on import PowerOn

__all__ = ["Orchestrator", "RunError", "RunResult"]

T = TypeVar("T")
# Answers that say the vehicle will not fly its exit: its Tello unheard (the bridge's
# TEMPORARILY_REJECTED, docs/station.md#a-swap-onto-a-silent-drone), or refused outright.
# No answer at all (None) is taken as sent, as before: the jump may well be flying.
_REFUSED = (
    mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
    mavlink.MAV_RESULT_DENIED,
    mavlink.MAV_RESULT_FAILED,
)


class RunError(SkylampError):
    """A run that cannot start (too few vehicles, a link that does not answer, a bad plan)."""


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


LIGHT_MARGIN_S = 15.0
# How often the station looks for drones landed for good: a drone on its pad costs little
# for a few seconds more, and the check walks every duty (chosen, not a field figure).
RETIRE_CHECK_S = 5.0


class Orchestrator:
    """Carries out a plan on the vehicles of a :class:`GcsLink`; see the module docstring."""

    def __init__(
        self,
        plan: Plan,
        link: GcsLink,
        *,
        events: Any = None,
        vehicles_timeout_s: float = 15.0,
        tick_s: float = 0.5,
        sample_s: float = 1.0,
        land_timeout_s: float = 120.0,
        margin_pct: float = LEAVE_MARGIN_PCT,
        on_tick: Callable[[Orchestrator], None] | None = None,
        expect_vehicles: int | None = None,
        stop: threading.Event | None = None,
        reallocate: bool = True,
        power_on: Sequence[PowerOn] = (),
        crew: Callable[[int], None] | None = None,
        crew_off: Callable[[int], None] | None = None,
        tick_on_change: bool = False,
    ) -> None:
        """``stop``: the run's stop token (:class:`planner.stopping.StopToken`); once set, no
        more launches and everyone is sent home. ``reallocate``: the dispatcher's
        (:attr:`gcs.run.dispatch.DispatchConfig.reallocate`). ``power_on``: the plan's
        switch-on times (:func:`planner.power_on.power_on_schedule`) when the crew switches
        reliefs on just in time (docs/tello-field.md#power-on): the run starts without them,
        cues each at its time ("switch on drone N"; ``crew(sysid)`` is called then: the
        SITL's crew) and admits it once heard, and each drone landed for good is cued off
        ("switch off drone N"; ``crew_off(sysid)``: the SITL's crew) and counted no more;
        empty: every vehicle is on for the whole run. ``tick_on_change``: a tick whose
        inputs are the last one's and whose deadlines are not due is skipped
        (docs/station.md#when-the-station-ticks; the lockstep path); else one every
        ``tick_s``."""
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
        self._margin_pct = margin_pct
        self._reallocate = reallocate
        self._stop = stop if stop is not None else threading.Event()
        self._on_tick = on_tick
        self.dispatcher: Dispatcher | None = None
        self._pads: dict[int, tuple[float, float]] = {}
        self.t0_s = 0.0
        self.first_takeoff_wall_s: float | None = None
        self._exits: dict[str, Future[CommandOutcome]] = {}  # exit jumps not yet answered
        self._moves_in: dict[str, Future[CommandOutcome]] = {}  # ... and move-in jumps
        # Holds before a descent and the words to fly on, not yet answered (by duty id).
        self._holds: dict[str, tuple[Duty, Future[CommandOutcome]]] = {}
        self._resumes: dict[str, tuple[Duty, Future[CommandOutcome]]] = {}
        # Reliefs whose incumbents' exits are not yet answered: the bridge answers an exit
        # once it is seen flying (docs/station.md#an-exit-answered-once-it-flies), which may
        # take seconds on a lossy link, and the run goes on ticking meanwhile.
        self._parked: list[Release] = []
        # Plan drone k flies on vehicle k: the ones switched on later, by sysid.
        self._late = {p.uav: p for p in power_on if not p.first_wave}
        self._crew = crew
        self._unadmitted: set[int] = set()  # late vehicles not in the fleet yet
        self._admitting: dict[int, Future[float | None]] = {}  # BAT_RESERVE_PCT on its way
        self._cued: set[int] = set()
        self._missed: set[int] = set()
        # Landed for good (_switch_off): off, never counted again. Only where the crew follows
        # the plan's power-on (with every drone on from the start, none is switched off).
        self._retire = bool(power_on)
        self._crew_off = crew_off
        self._retired: set[int] = set()
        self._retire_due_s = 0.0
        self._tick_on_change = tick_on_change

    @property
    def switched_off(self) -> frozenset[int]:
        """The vehicles the crew has off now by the station's word: a relief before its cue,
        a drone switched off once landed for good (silent on purpose: not lost)."""
        waiting = {s for s in self._late if s not in self._cued and s in self._unadmitted}
        return frozenset(waiting | self._retired)

    def note(self, kind: str, **fields: Any) -> None:
        if self.events is not None:
            self.events.emit(kind, **fields)

    def _on_event(self, event: DutyEvent) -> None:
        self.note(event.kind, **event.fields())
        if isinstance(event, FleetShort):
            # At once on every channel: events.jsonl and the dashboard have the event; every
            # MAVLink ground station linked to the vehicles' bridge gets this text
            # (docs/mavlink-vehicle.md#ground-station-texts).
            self.link.say(mavlink.MAV_SEVERITY_WARNING, event.statustext())
        elif isinstance(event, StationUnservable):
            self.link.say(mavlink.MAV_SEVERITY_CRITICAL, event.statustext())

    def stop(self) -> None:
        """Ask the run to end: no more launches, everyone home. Safe from a signal handler."""
        self._stop.set()

    def run_s(self) -> float:
        return self.clock.now() - self.t0_s

    # -- phases

    def _blocking(self, steps: Steps[T]) -> T:
        return run_blocking(steps, self.clock, self.link.wait_for, self._stop)

    def connect(self) -> list[int]:
        """Wait for the vehicles the plan needs; raise RunError (nothing flown) if too few."""
        return self._blocking(self.connect_steps())

    def connect_steps(self) -> Steps[list[int]]:
        """:meth:`connect` as steps (:mod:`gcs.run.steps`), for either edge."""
        late = set(self._late)
        need = self.plan.uavs_required - len(late)  # on at the start
        tel = self.link.telemetry
        yield Until(lambda: len(tel.vehicles) >= need, self._vehicles_timeout_s)
        found = sorted(self.link.vehicles())
        if len(found) >= need:
            # Every vehicle on the link is fleet: hear the rest (heartbeats are 1 Hz).
            want = max(need, self._expect_vehicles or 0)
            yield Until(lambda: len(tel.vehicles) >= want, 3.0)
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
        def ready(v: Any) -> bool:
            return v.battery_pct is not None and v.landed_state != LandedState.UNDEFINED

        def ready_now(s: int) -> bool:
            return s in tel.vehicles and ready(tel.vehicles[s])

        yield Until(
            lambda: all(ready(v) for s, v in tel.vehicles.items() if s not in late),
            self._vehicles_timeout_s,
        )
        # A vehicle whose drone never answers (the bridge heartbeats for it, but has no
        # battery or landed state to report) is left out, never launched; the run goes on if
        # the rest are enough. One switched on later is admitted when heard (_power_on).
        silent = [s for s in found if s not in late and not ready_now(s)]
        fleet = sorted(set(found) | late)
        found = [s for s in found if s not in silent and (s not in late or ready_now(s))]
        if late:
            # Switched on by plan: plan drone k is vehicle k, so each keeps its place in the
            # fleet; any not heard yet (a silent one too) joins it once heard.
            self._unadmitted = set(fleet) - set(found)
        if len(found) < need:
            raise RunError(
                f"vehicles on {self.link.url} send no battery/landed-state telemetry "
                f"(sysids {', '.join(map(str, silent))}); {len(found)} of the {need} the plan "
                "needs do"
            )
        if silent:
            self.note("vehicles_silent", sysids=silent)
        if self._unadmitted:
            self.note("vehicles", sysids=found, later=sorted(self._unadmitted))
        else:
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
            value = yield Await(fut)
            self.note("param_set", vehicle=s, name="BAT_RESERVE_PCT", value=value)
        return fleet if late else found

    def run(self) -> RunResult:
        return self.run_connected(self.connect())

    def run_connected(self, vehicles: list[int]) -> RunResult:
        """Fly the plan on ``vehicles`` (from :meth:`connect`) until every duty is over."""
        return self._blocking(self.run_steps(vehicles))

    def run_steps(self, vehicles: list[int]) -> Steps[RunResult]:
        """:meth:`run_connected` as steps (:mod:`gcs.run.steps`), for either edge."""
        yield from self.preflight_steps(vehicles)
        model = self.plan.scenario.model
        cfg = DispatchConfig(
            battery_j=model.energy.battery_j,
            reserve_pct=landing_floor_pct(self.plan),
            handover_s=model.handover_s,
            margin_pct=self._margin_pct,
            lost_after_s=max(5.0, 1.0 * self.clock.speed),
            base_xy_m=self.plan.scenario.base,
            drain_sigma=drain_sigma(self.plan.scenario.fleet.spread_sigma),
            confidence_z=NormalDist().inv_cdf(self.plan.drain.confidence),
            recharge_s=self.plan.scenario.fleet.recharge_s,
            pads=vehicle_pads(self.plan, vehicles),
            layers_m=self.plan.layers_m,
            speed_mps=model.speed_mps,
            energy=model.energy,
            reallocate=self._reallocate,
        )
        self._pads = dict(cfg.pads)
        disp = Dispatcher(
            station_geoms(self.plan),
            plan_duties(self.plan),
            vehicles,
            cfg,
            on_event=self._on_event,
        )
        battery = self.plan.scenario.fleet.battery_pct
        disp.expected = {
            s: (self._late[s].launch_s, battery) for s in sorted(self._unadmitted & set(self._late))
        }
        self.dispatcher = disp
        samples: dict[int, list[tuple[float, float, float, float, float | None]]] = {
            s: [] for s in vehicles
        }
        self.t0_s = self.clock.now()
        self.note("run_start", duties=len(disp.duties), stations=len(disp.stations),
                  clock_t0_s=round(self.t0_s, 3))  # fmt: skip
        interrupted = False
        next_sample = 0.0
        home_s = max((s.home_s for s in disp.stations.values()), default=0.0)  # fixed stations
        seen: list[tuple[int, tuple[Any, ...], bool]] = []
        try:
            while True:
                now = self.run_s()
                if self._stop.is_set() and not disp.stopping:
                    interrupted = True
                    self.note("stop_requested")
                    self._send_home_all(disp.stop(now))
                self._exits_answered(disp)
                if self._tick_on_change:
                    seen = self._inputs(disp)
                snap = self.link.vehicles()
                if self._late:
                    self._power_on(now, snap, disp)
                if self._retire and now >= self._retire_due_s and not disp.stopping:
                    self._retire_due_s = now + RETIRE_CHECK_S
                    self._switch_off(now, snap, disp)
                if self._unadmitted or self._retired:  # not in the fleet (yet, or again)
                    snap = {s: v for s, v in snap.items()
                            if s not in self._unadmitted and s not in self._retired}  # fmt: skip
                actions = disp.tick(now, snap, self.clock.now())
                yield from self._carry_out(actions)
                if now >= next_sample:
                    next_sample = now + self._sample_s
                    self._sample(now, snap, samples)
                if self._on_tick is not None:
                    self._on_tick(self)
                if disp.finished:
                    break
                if not disp.stopping and now > self._overrun_s(disp, home_s):
                    # Something never came back (a drone the bridge still thinks is flying):
                    # end the run the safe way rather than wait for ever.
                    self.note("overrun", airborne=[d.id for d in disp.airborne_duties()])
                    self._send_home_all(disp.stop(now))
                if disp.stopping and now > self._stop_deadline:
                    self.note("land_timeout", airborne=[d.id for d in disp.airborne_duties()])
                    break
                yield from self._until_next_tick(disp)
                if not self._tick_on_change:
                    continue
                wake_s = self._wake_s(disp, now, home_s)
                while self._quiet(disp, seen, wake_s):
                    # Nothing to decide at this tick: what it would have recorded still is.
                    now = self.run_s()
                    disp.quiet_tick(now)
                    if now >= next_sample:
                        next_sample = now + self._sample_s
                        self._sample(now, snap, samples)
                    if self._on_tick is not None:
                        self._on_tick(self)
                    yield from self._until_next_tick(disp)
        except BaseException:
            # Whatever broke, nothing stays in the air.
            self._send_home_all(disp.stop(self.run_s(), at_once=True))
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

    @staticmethod
    def _sample(
        now_s: float,
        snap: dict[int, Any],
        samples: dict[int, list[tuple[float, float, float, float, float | None]]],
    ) -> None:
        for s, v in snap.items():
            if s in samples and v.east_m is not None:
                samples[s].append((now_s, v.east_m, v.north_m or 0.0, v.up_m or 0.0,
                                   v.battery_pct))  # fmt: skip

    def _inputs(self, disp: Dispatcher) -> list[tuple[int, tuple[Any, ...], bool]]:
        """What a tick decides on of each vehicle heard: its telemetry's fields and whether
        its heartbeat is older than the dispatcher's loss time (the one input that moves
        with the clock alone)."""
        tel_now = self.clock.now()
        lost_after = disp.config.lost_after_s
        return [(s, DECIDED_ON(v), tel_now - v.last_heartbeat_s > lost_after)
                for s, v in self.link.telemetry.vehicles.items()]  # fmt: skip

    def _wake_s(self, disp: Dispatcher, now_s: float, home_s: float) -> float:
        """The soonest run time after the tick at ``now_s`` at which a tick acts on the time
        alone: the dispatcher's (:meth:`Dispatcher.wake_s`) and this edge's own (the crew's
        cues, a late drone's launch, the switch-off check, the overrun, the landing
        timeout)."""
        soonest = disp.wake_s(now_s)
        if disp.stopping:
            if self._stop_at is not None:
                soonest = min(soonest, self._stop_at)
        else:
            soonest = min(soonest, self._overrun_s(disp, home_s))
            if self._retire:
                soonest = min(soonest, self._retire_due_s)
            if len(self._cued) < len(self._late):  # (only late ones are cued)
                for sysid, p in self._late.items():
                    if sysid not in self._cued:
                        soonest = min(soonest, p.power_on_s)
            for sysid in self._unadmitted:
                due = self._late.get(sysid)
                if due is not None and sysid not in self._missed:
                    soonest = min(soonest, due.launch_s)
        return soonest

    def _quiet(
        self,
        disp: Dispatcher,
        seen: list[tuple[int, tuple[Any, ...], bool]],
        wake_s: float,
    ) -> bool:
        """Whether the tick due now would decide nothing: no stop, no relief parked, no
        answer from the link since the last tick (an exit, a move-in, a late drone's
        parameter), none of its deadlines due, and each vehicle's telemetry as it was
        (``seen``, :meth:`_inputs`)."""
        if self._stop.is_set() or self._parked or self.run_s() >= wake_s:
            return False
        if any(f.done() for f in self._exits.values()):
            return False
        if any(f.done() for f in self._moves_in.values()):
            return False
        for sysid in self._unadmitted:
            fut = self._admitting.get(sysid)
            if fut is not None and fut.done():
                return False
        # (_inputs compared as it is built: a change is found at its first vehicle.)
        heard = self.link.telemetry.vehicles
        if len(heard) != len(seen):
            return False
        tel_now = self.clock.now()
        lost_after = disp.config.lost_after_s
        for (sysid, v), (was, fields, lost) in zip(heard.items(), seen, strict=True):
            if sysid != was or DECIDED_ON(v) != fields:
                return False
            if (tel_now - v.last_heartbeat_s > lost_after) != lost:
                return False
        return True

    def _power_on(self, now_s: float, snap: dict[int, Any], disp: Dispatcher) -> None:
        """The crew's cues and the late vehicles' admission (docs/tello-field.md#power-on):
        at its switch-on time "switch on drone N" on every channel; once heard with battery
        and landed state, its battery failsafe set and then it joins the fleet; not heard by
        its launch, "drone N missing": the fleet forecast stops counting on it and a spare
        flies its sortie (it is still admitted if heard later)."""
        for sysid, p in self._late.items() if len(self._cued) < len(self._late) else ():
            # (Only cued ones are in _cued: once every late one is, nothing is left to cue.)
            if sysid in self._cued or now_s < p.power_on_s or disp.stopping:
                continue
            self._cued.add(sysid)
            off = sysid in self._unadmitted  # else the crew switched it on early: a no-op
            self.note("switch_on", vehicle=sysid, station=p.station_id, sortie=p.sortie + 1,
                      launch_s=round(p.launch_s, 1), heard=not off)  # fmt: skip
            self.link.say(
                mavlink.MAV_SEVERITY_NOTICE,
                f"switch on drone {p.uav}: it flies {p.station_id} #{p.sortie + 1} "
                f"at {p.launch_s:.0f} s",
            )
            if off and self._crew is not None:
                self._crew(sysid)
        for sysid in sorted(self._unadmitted):
            v = snap.get(sysid)
            fut = self._admitting.get(sysid)
            if fut is None:
                if (
                    v is not None
                    and v.battery_pct is not None
                    and (v.landed_state != LandedState.UNDEFINED)
                ):
                    reserve = float(int(landing_floor_pct(self.plan)))
                    self._admitting[sysid] = self.link.set_param(
                        sysid, "BAT_RESERVE_PCT", reserve, param_type=mavlink.MAV_PARAM_TYPE_INT32
                    )
            elif fut.done():
                self._unadmitted.discard(sysid)
                disp.expected.pop(sysid, None)
                self.note("param_set", vehicle=sysid, name="BAT_RESERVE_PCT", value=fut.result())
                self.note("vehicle_admitted", vehicle=sysid,
                          battery_pct=None if v is None else v.battery_pct)  # fmt: skip
                continue
            due = self._late.get(sysid)
            if due is not None and sysid not in self._missed and now_s >= due.launch_s:
                self._missed.add(sysid)
                disp.expected.pop(sysid, None)
                self.note("vehicle_missing", vehicle=sysid, station=due.station_id,
                          sortie=due.sortie + 1)  # fmt: skip
                self.link.say(
                    mavlink.MAV_SEVERITY_WARNING,
                    f"drone {due.uav} not heard at its launch ({due.station_id} "
                    f"#{due.sortie + 1}): another drone flies it",
                )

    def _switch_off(self, now_s: float, snap: dict[int, Any], disp: Dispatcher) -> None:
        """A drone landed for good is switched off (docs/tello-field.md#power-on): on its pad,
        disarmed, heard, with no sortie left it could fly (``Dispatcher.landed_for_good``:
        none planned, and too little battery to light any open station as a spare). The
        crew is cued ("switch off drone N" on every channel); from here on the station counts
        it no more, so its Tello falling silent is no loss. One with enough battery stays
        on: a late spare."""
        tel_now = self.clock.now()
        for sysid in disp.vehicles:
            v = snap.get(sysid)
            if sysid in self._retired or sysid in self._unadmitted or v is None:
                continue
            if not disp.landed_for_good(sysid, v, now_s, tel_now):
                continue
            self._retired.add(sysid)
            flown = sum(1 for d in disp.duties if d.vehicle == sysid and d.landed_at_s)
            self.note("switch_off", vehicle=sysid, battery_pct=v.battery_pct, sorties=flown)
            self.link.say(
                mavlink.MAV_SEVERITY_NOTICE,
                f"switch off drone {sysid}: landed for good ({v.battery_pct:.0f} %)",
            )
            if self._crew_off is not None:
                self._crew_off(sysid)

    def _overrun_s(self, disp: Dispatcher, home_s: float) -> float:
        """``home_s``: the longest way home of ``disp``'s stations."""
        last_off = max((d.off_at_s for d in disp.duties), default=0.0)
        return last_off + home_s + self._overrun_grace_s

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
        self._blocking(self.preflight_steps(vehicles))

    def preflight_steps(self, vehicles: list[int]) -> Steps[None]:
        for st in self.plan.stations:
            if not st.sorties:
                continue
            so = st.sorties[0]
            sysid = vehicles[(so.uav - 1) % len(vehicles)]
            if sysid in self._unadmitted:
                continue  # switched on later: its mission goes up at its launch
            pad = vehicle_pads(self.plan, vehicles).get(sysid)
            items = duty_mission(self.plan, st.id, so.light_s, pad_xy_m=pad)
            up = yield Await(self.link.upload_mission(sysid, items))
            if not up.ok:
                raise RunError(f"station {st.id}: mission refused by vehicle {sysid}: {up.reason}")
        self.note("preflight_ok", stations=len(self.plan.stations))

    def _carry_out(self, actions: Sequence[Action]) -> Steps[None]:
        for act in actions:
            if isinstance(act, Launch):
                yield from self._launch(act)
            elif isinstance(act, Release):
                self._parked.append(act)  # released once the incumbents' exits are answered
                self._release_answered()
            elif isinstance(act, HoldDescent | Resume):
                self._hold_or_resume(act)
            else:
                self._send_home(act)

    def _until_next_tick(self, disp: Dispatcher) -> Steps[None]:
        """Wait ``tick_s``; a parked relief whose incumbents' exits are answered meanwhile
        moves in at once (a refused exit is told to the dispatcher, which sends it again at
        the next tick, not now: the bridge refuses an unheard Tello's jump in no time)."""
        end_s = self.clock.now() + self._tick_s
        while (left := end_s - self.clock.now()) > 0:
            if self._parked and not self._stop.is_set():
                yield Until(self._parked_answered, left)
                self._release_answered()
            else:
                yield Pause(left, interruptible=not disp.stopping)
                return

    def _parked_answered(self) -> bool:
        """A parked relief's incumbents all answered their exits (or the run is stopping)."""
        return self._stop.is_set() or any(self._exits_done(act) for act in self._parked)

    def _exits_done(self, act: Release) -> bool:
        return all(self._exits[d.id].done() for d in act.after if d.id in self._exits)

    def _release_answered(self) -> None:
        """Move in each parked relief whose incumbents' exits are answered and accepted (one
        refused: the dispatcher holds the relief and sends the exit again). A relief the
        dispatcher no longer has released (stopping, replaced) stays where it holds."""
        parked, self._parked = self._parked, []
        for act in parked:
            if not self._exits_done(act):
                self._parked.append(act)
                continue
            refused = False
            for d in act.after:
                if d.id in self._exits:
                    refused = self._exit_refused(d.id) or refused
            disp = self.dispatcher
            if refused or (disp is not None and disp.stopping) or not act.duty.released:
                continue
            self._release(act)

    def _exit_refused(self, duty_id: str) -> bool:
        """Whether the vehicle refused duty ``duty_id``'s jump to its exit lane (answered:
        the dispatcher is told, and the exit is forgotten)."""
        fut = self._exits.pop(duty_id)
        result = fut.result().result
        if result not in _REFUSED:
            return False
        assert self.dispatcher is not None
        for d in self.dispatcher.duties:
            if d.id == duty_id:
                self.dispatcher.exit_refused(d)
        return True

    def _exits_answered(self, disp: Dispatcher) -> None:
        """Exits and move-ins answered since the last tick: a refused one is sent again (the
        dispatcher is told here, in the run's own thread, not in the link's callback)."""
        self._release_answered()
        for duty_id in [k for k, f in self._exits.items() if f.done()]:
            self._exit_refused(duty_id)
        for duty_id in [k for k, f in self._moves_in.items() if f.done()]:
            if self._moves_in.pop(duty_id).result().result in _REFUSED:
                for d in disp.duties:
                    if d.id == duty_id:
                        disp.move_in_refused(d)
        # A Hold refused: the drone flies on. A word to fly on not taken (refused, or no
        # answer: a drone left in Hold would hover there): it is said again.
        for duty_id in [k for k, (_, f) in self._holds.items() if f.done()]:
            d, f = self._holds.pop(duty_id)
            if f.result().result in _REFUSED:
                disp.hold_refused(d)
        for duty_id in [k for k, (_, f) in self._resumes.items() if f.done()]:
            d, f = self._resumes.pop(duty_id)
            if not f.result().ok:
                disp.resume_refused(d)

    def _send_home_all(self, actions: Sequence[Action]) -> None:
        """Carry out a stop's actions (only ever SendHome: they need no waiting)."""
        for act in actions:
            if isinstance(act, SendHome):
                self._send_home(act)

    def _send_home(self, act: SendHome) -> None:
        self.note("send_home", duty=act.duty.id, vehicle=act.vehicle, why=act.why, seq=act.seq)
        if act.seq is None:
            spec, name = rtl_command(), "RTL"
        else:  # by its own exit lane: the mission from that item on
            spec, name = mission_current_command(act.seq), f"SET_MISSION_CURRENT {act.seq}"
        fut = self.link.command(act.vehicle, spec)
        if act.seq == SortieSeq.EXIT:
            self._exits[act.duty.id] = fut

        def acked(f: Future[CommandOutcome]) -> None:
            self.note("ack", duty=act.duty.id, vehicle=act.vehicle, command=name,
                      ok=f.result().ok, reason=f.result().reason)  # fmt: skip

        fut.add_done_callback(acked)

    def _hold_or_resume(self, act: HoldDescent | Resume) -> None:
        """Hold a drone on its way out before its descent (PX4 Hold), or let it fly on
        (Mission: the bridge goes on from the item it held in)."""
        hold = isinstance(act, HoldDescent)
        if isinstance(act, HoldDescent):
            self.note("hold_descent", duty=act.duty.id, vehicle=act.vehicle, behind=act.behind)
        else:
            self.note("resume", duty=act.duty.id, vehicle=act.vehicle)
        mode = Px4Mode.HOLD if hold else Px4Mode.MISSION
        fut = self.link.command(act.vehicle, set_mode_command(mode))
        (self._holds if hold else self._resumes)[act.duty.id] = (act.duty, fut)
        name = mode.name

        def acked(f: Future[CommandOutcome]) -> None:
            self.note("ack", duty=act.duty.id, vehicle=act.vehicle, command=name,
                      ok=f.result().ok, reason=f.result().reason)  # fmt: skip

        fut.add_done_callback(acked)

    def _release(self, act: Release) -> None:
        """A relief beside its station moves in (its mission from SortieSeq.MOVE_IN)."""
        self.note("release", duty=act.duty.id, vehicle=act.vehicle, why=act.why)
        fut = self.link.command(act.vehicle, mission_current_command(SortieSeq.MOVE_IN))
        self._moves_in[act.duty.id] = fut

        def acked(f: Future[CommandOutcome]) -> None:
            self.note("ack", duty=act.duty.id, vehicle=act.vehicle,
                      command="SET_MISSION_CURRENT move in", ok=f.result().ok,
                      reason=f.result().reason)  # fmt: skip

        fut.add_done_callback(acked)

    def _launch(self, act: Launch) -> Steps[None]:
        d = act.duty
        uav = act.vehicle
        # The station ends the lighting by the exit lane at the duty's off time; the
        # mission's own timer runs LIGHT_MARGIN_S longer, a fallback should that be lost.
        items = duty_mission(self.plan, d.station_id, act.light_s + LIGHT_MARGIN_S,
                             pad_xy_m=self._pads.get(uav), layer_m=act.layer_m,
                             gated=act.gated)  # fmt: skip
        self.note("launch", duty=d.id, vehicle=uav, station=d.station_id,
                  light_s=round(act.light_s, 1), battery_pct=d.battery_start_pct,
                  planned_uav=d.planned_uav, reason=d.reason)  # fmt: skip
        up = yield Await(self.link.upload_mission(uav, items))
        if not up.ok:
            self.note("upload_failed", duty=d.id, vehicle=uav, reason=up.reason)
            self._launch_failed(d)
            return
        arm = yield Await(self.link.command(uav, arm_command()))
        start = yield Await(self.link.command(uav, mission_start_command()))
        if self.first_takeoff_wall_s is None:
            import time

            self.first_takeoff_wall_s = time.perf_counter()
        self.note("started", duty=d.id, vehicle=uav, arm=arm.reason, start=start.reason,
                  items=len(items))  # fmt: skip
        if not start.ok:
            self._launch_failed(d)

    def _launch_failed(self, d: Duty) -> None:
        assert self.dispatcher is not None
        self.dispatcher.launch_failed(d)
