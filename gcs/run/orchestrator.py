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
)
from gcs.link.mavlink_gcs import GcsLink
from gcs.link.mavlink_ids import mavlink
from gcs.link.telemetry import LandedState
from gcs.run.dispatch import (
    Action,
    DispatchConfig,
    Dispatcher,
    Duty,
    Launch,
    Release,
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
    ) -> None:
        """``stop``: the run's stop token (:class:`planner.stopping.StopToken`); once set, no
        more launches and everyone is sent home. ``reallocate``: the dispatcher's
        (:attr:`gcs.run.dispatch.DispatchConfig.reallocate`)."""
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
        need = self.plan.uavs_required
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

        yield Until(lambda: all(ready(v) for v in tel.vehicles.values()), self._vehicles_timeout_s)
        # A vehicle whose drone never answers (the bridge heartbeats for it, but has no
        # battery or landed state to report) is left out, never launched; the run goes on if
        # the rest are enough.
        silent = [s for s in found if s not in tel.vehicles or not ready(tel.vehicles[s])]
        found = [s for s in found if s not in silent]
        if len(found) < need:
            raise RunError(
                f"vehicles on {self.link.url} send no battery/landed-state telemetry "
                f"(sysids {', '.join(map(str, silent))}); {len(found)} of the {need} the plan "
                "needs do"
            )
        if silent:
            self.note("vehicles_silent", sysids=silent)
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
        return found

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
                    self._send_home_all(disp.stop(now))
                self._exits_answered(disp)
                snap = self.link.vehicles()
                actions = disp.tick(now, snap, self.clock.now())
                yield from self._carry_out(actions)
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
                    self._send_home_all(disp.stop(now))
                if disp.stopping and now > self._stop_deadline:
                    self.note("land_timeout", airborne=[d.id for d in disp.airborne_duties()])
                    break
                yield Pause(self._tick_s, interruptible=not disp.stopping)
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
        self._blocking(self.preflight_steps(vehicles))

    def preflight_steps(self, vehicles: list[int]) -> Steps[None]:
        for st in self.plan.stations:
            if not st.sorties:
                continue
            so = st.sorties[0]
            sysid = vehicles[(so.uav - 1) % len(vehicles)]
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
                refused = False
                for d in act.after:  # the incumbents' exits are answered first
                    fut = self._exits.get(d.id)
                    if fut is None:
                        continue
                    if not fut.done():
                        yield Await(fut)
                    refused = refused or self._exit_refused(d.id)
                if not refused:
                    self._release(act)
            else:
                self._send_home(act)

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
        """Exits answered since the last tick: a refused one is sent again (the dispatcher
        is told here, in the run's own thread, not in the link's callback)."""
        for duty_id in [k for k, f in self._exits.items() if f.done()]:
            self._exit_refused(duty_id)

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

    def _release(self, act: Release) -> None:
        """A relief beside its station moves in (its mission from SortieSeq.MOVE_IN)."""
        self.note("release", duty=act.duty.id, vehicle=act.vehicle, why=act.why)
        fut = self.link.command(act.vehicle, mission_current_command(SortieSeq.MOVE_IN))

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
