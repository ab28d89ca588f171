"""The run's decisions: the sans-I/O dispatcher fed with vehicle telemetry (as the station's
cache holds it) over a real plan, and one embedded run interrupted mid-flight."""

from __future__ import annotations

import threading

import pytest

from gcs.link.mavlink_ids import Px4Mode
from gcs.link.telemetry import LandedState, VehicleTelemetry
from gcs.run.dispatch import (
    DispatchConfig,
    Dispatcher,
    DutyState,
    Launch,
    SendHome,
    plan_duties,
    station_geoms,
)
from gcs.run.pipeline import RunOptions, fly_scenario
from planner.build import build_plan
from planner.scenario import parse_scenario

pytestmark = pytest.mark.loopback

SCENE = {
    "name": "two-sorties",
    "fleet": {"battery_pct": 35, "recharge_s": 86400},
    "users": [
        {"id": "a", "x": 2.0, "y": 3.0, "level": 1, "duration_s": 200},
        {"id": "b", "x": 2.3, "y": 3.2, "level": 1, "duration_s": 200},
    ],
}


@pytest.fixture(scope="module")
def plan():  # type: ignore[no-untyped-def]
    p = build_plan(parse_scenario(SCENE), solver="exact")
    assert len(p.stations) == 1 and len(p.stations[0].sorties) >= 2
    return p


def _vehicle(sysid: int, t: float, battery: float, *, landed: bool = True) -> VehicleTelemetry:
    v = VehicleTelemetry(sysid=sysid, first_seen_s=0.0, last_heartbeat_s=t, battery_pct=battery)
    v.landed_state = LandedState.ON_GROUND if landed else LandedState.IN_AIR
    v.armed = not landed
    v.east_m = v.north_m = v.up_m = 0.0
    return v


def _dispatcher(plan, vehicles=(1, 2, 3), notes=None):  # type: ignore[no-untyped-def]
    model = plan.scenario.model
    cfg = DispatchConfig(
        battery_j=model.energy.battery_j,
        reserve_pct=model.min_landing_pct,
        handover_s=model.handover_s,
        lost_after_s=5.0,
    )
    on_event = (lambda ev: notes.append((ev.kind, ev.fields()))) if notes is not None else None
    return Dispatcher(
        station_geoms(plan), plan_duties(plan), list(vehicles), cfg, on_event=on_event
    )


def _fly_to_station(disp, plan, v: VehicleTelemetry, t: float) -> None:  # type: ignore[no-untyped-def]
    st = plan.stations[0]
    v.landed_state, v.armed, v.mode = LandedState.IN_AIR, True, Px4Mode.MISSION
    v.east_m, v.north_m, v.up_m = st.center[0], st.center[1], st.altitude_m
    v.last_heartbeat_s = t


def _first_on_station(disp, plan):  # type: ignore[no-untyped-def]
    """Three vehicles at 35 %; the first duty launched and on station at 20 s, all heard then."""
    tel = {s: _vehicle(s, 0.0, 35.0) for s in (1, 2, 3)}
    (launch,) = disp.tick(0.0, tel, 0.0)
    v = tel[launch.vehicle]
    _fly_to_station(disp, plan, v, 20.0)
    for s in tel:
        tel[s].last_heartbeat_s = 20.0
    disp.tick(20.0, tel, 20.0)
    return tel, launch, v


def test_launches_each_duty_at_its_takeoff_time_on_the_planned_vehicle(plan) -> None:  # type: ignore[no-untyped-def]
    disp = _dispatcher(plan)
    tel = {s: _vehicle(s, 0.0, 35.0) for s in (1, 2, 3)}
    (act,) = disp.tick(0.0, tel, 0.0)
    assert isinstance(act, Launch) and act.vehicle == plan.stations[0].sorties[0].uav
    second = disp.duties[1]
    assert second.state is DutyState.PENDING
    assert disp.tick(second.launch_at_s - 1.0, tel, second.launch_at_s - 1.0) == []


def test_a_launch_that_fails_is_retried_then_given_up(plan) -> None:  # type: ignore[no-untyped-def]
    """``launch_failed`` is the dispatcher's input from the edge (an upload the vehicle
    refused): the duty goes back to PENDING and launches again, until the third failure."""
    notes: list = []
    disp = _dispatcher(plan, notes=notes)
    tel = {s: _vehicle(s, 0.0, 35.0) for s in (1, 2, 3)}
    for attempt in range(3):
        (act,) = [a for a in disp.tick(float(attempt), tel, float(attempt)) if a.duty.id == "S1#1"]
        assert isinstance(act, Launch) and act.duty.state is DutyState.LAUNCHED
        disp.launch_failed(act.duty)
    assert act.duty.state is DutyState.SKIPPED and act.duty.vehicle is None
    assert ("duty_skipped", {"duty": "S1#1", "reason": "launch failed 3 times"}) in notes
    assert not [a for a in disp.tick(3.0, tel, 3.0) if a.duty.id == "S1#1"]


def test_event_kinds_are_the_log_names_the_runs_have_always_written() -> None:
    from gcs.run import dispatch_events as ev

    kinds = {getattr(ev, name).kind for name in ev.__all__ if name != "DutyEvent"}
    assert kinds == {
        "choreography", "duty_added", "duty_skipped", "early_leave_forecast", "fleet_short",
        "home_by_mission",
        "landed",
        "left_early", "left_station", "no_free_vehicle", "no_vehicle_with_battery",
        "on_station", "reallocated", "relief_early", "short_duty", "sortie_aborted",
        "station_unservable",
        "vehicle_back",
        "vehicle_lost", "window_shift",
    }  # fmt: skip
    lost = ev.VehicleLost(duty="S1#1", vehicle=2, station="S1", state="on_station")
    assert lost.fields() == {"duty": "S1#1", "vehicle": 2, "station": "S1", "state": "on_station"}


def test_duty_states_move_only_by_the_table() -> None:
    from gcs.run.dispatch import DUTY_TABLE, DutyError, DutyInput, next_state

    assert next_state(DutyState.PENDING, DutyInput.LAUNCH) is DutyState.LAUNCHED
    assert next_state(DutyState.LOST, DutyInput.BACK_IN_AIR) is DutyState.RETURNING
    with pytest.raises(DutyError, match="'done' cannot take 'launch'"):
        next_state(DutyState.DONE, DutyInput.LAUNCH)
    finals = {DutyState.DONE, DutyState.SKIPPED}
    assert not [key for key in DUTY_TABLE if key[0] in finals]  # nothing leaves them


def test_a_vehicle_too_weak_for_the_duty_is_passed_over(plan) -> None:  # type: ignore[no-untyped-def]
    disp = _dispatcher(plan)
    tel = {1: _vehicle(1, 0.0, 22.0), 2: _vehicle(2, 0.0, 35.0), 3: _vehicle(3, 0.0, 35.0)}
    (act,) = disp.tick(0.0, tel, 0.0)
    assert isinstance(act, Launch) and act.vehicle != 1


def test_faster_drain_than_forecast_brings_the_relief_early_then_sends_home(plan) -> None:  # type: ignore[no-untyped-def]
    notes: list = []
    disp = _dispatcher(plan, notes=notes)
    tel = {s: _vehicle(s, 0.0, 35.0) for s in (1, 2, 3)}
    (launch,) = disp.tick(0.0, tel, 0.0)
    duty, relief = disp.duties[0], disp.duties[1]
    planned_relief_launch = relief.launch_at_s
    v = tel[launch.vehicle]
    geom = disp.stations[duty.station_id]
    t = geom.reach_s
    _fly_to_station(disp, plan, v, t)
    v.battery_pct = 33.0
    disp.tick(t, tel, t)
    assert duty.state is DutyState.ON_STATION
    # On station the battery falls 1.5x as fast as the model says.
    rate = 1.5 * geom.light_w * 100.0 / plan.scenario.model.energy.battery_j
    sent_home = None
    for k in range(1, 400):
        now = t + k
        v.battery_pct = float(int(33.0 - rate * k))
        v.last_heartbeat_s = now
        for other in (s for s in tel if s != launch.vehicle):
            tel[other].last_heartbeat_s = now
        acts = disp.tick(now, tel, now)
        for a in acts:
            if isinstance(a, Launch):  # the vehicle takes the mission, as the bridge does
                tel[a.vehicle].mode, tel[a.vehicle].armed = "mission", True
        if any(isinstance(a, SendHome) and a.vehicle == launch.vehicle for a in acts):
            sent_home = now
            break
    assert relief.launch_at_s < planned_relief_launch - 5.0
    assert any(kind == "relief_early" for kind, _ in notes)
    assert sent_home is not None and duty.home_ordered
    # The drone was sent home with enough left to fly back above the floor.
    home_pct = 1.5 * geom.inbound_j * 100.0 / plan.scenario.model.energy.battery_j
    assert v.battery_pct - home_pct >= plan.scenario.model.min_landing_pct


def test_a_lost_vehicle_is_replaced_at_once_on_the_free_fleet(plan) -> None:  # type: ignore[no-untyped-def]
    notes: list = []
    disp = _dispatcher(plan, notes=notes)
    tel, launch, v = _first_on_station(disp, plan)
    # Heartbeats from the others keep coming; this one stops.
    for s in tel:
        if s != launch.vehicle:
            tel[s].last_heartbeat_s = 30.0
    acts = disp.tick(30.0, tel, 30.0)
    assert disp.duties[0].state is DutyState.LOST and launch.vehicle in disp.lost
    (replacement,) = [a for a in acts if isinstance(a, Launch)]
    assert replacement.vehicle != launch.vehicle
    assert replacement.duty.reason.startswith("replaces")
    assert any(kind == "vehicle_lost" for kind, _ in notes)


def test_stop_sends_every_airborne_vehicle_home_and_launches_nothing_more(plan) -> None:  # type: ignore[no-untyped-def]
    disp = _dispatcher(plan)
    tel = {s: _vehicle(s, 0.0, 35.0) for s in (1, 2, 3)}
    (launch,) = disp.tick(0.0, tel, 0.0)
    _fly_to_station(disp, plan, tel[launch.vehicle], 15.0)
    disp.tick(15.0, tel, 15.0)
    (home,) = disp.stop(16.0)
    assert isinstance(home, SendHome) and home.vehicle == launch.vehicle
    assert all(d.state is DutyState.SKIPPED for d in disp.duties[1:])
    later = disp.duties[1].launch_at_s + 1
    for s in tel:
        tel[s].last_heartbeat_s = later
    assert not [a for a in disp.tick(later, tel, later) if isinstance(a, Launch)]


def test_ctrl_c_mid_flight_lands_every_drone_at_base(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """An embedded run stopped (as Ctrl-C does) while lighting: everyone lands at the base,
    judged from the SITL's own trace."""
    stop = threading.Event()

    def on_tick(orch) -> None:  # type: ignore[no-untyped-def]
        d = orch.dispatcher
        if d is not None and any(x.state is DutyState.ON_STATION for x in d.duties):
            stop.set()

    scene = dict(SCENE, name="interrupted")
    report = fly_scenario(
        scene,
        RunOptions(runs_dir=str(tmp_path), speed=30.0, on_tick=on_tick, stop_event=stop,
                   figures=False),
    )  # fmt: skip
    assert report.result.interrupted
    verdict = report.verdict
    assert verdict is not None
    checks = {c.name: c for c in verdict.checks}
    assert checks["landed at base"].ok, checks["landed at base"].detail
    assert checks["battery reserve"].ok
    assert not checks["users lit"].ok  # it was stopped: the users were not lit to the end
    events = (report.run_dir.path / "events.jsonl").read_text()
    assert '"event": "stop_requested"' in events and '"event": "send_home"' in events


def test_a_drone_off_station_long_before_its_time_is_replaced(plan) -> None:  # type: ignore[no-untyped-def]
    # A Tello that landed itself on station (the bridge still reports it in the air).
    disp = _dispatcher(plan)
    tel, launch, v = _first_on_station(disp, plan)
    v.up_m = 0.0
    for s in tel:
        tel[s].last_heartbeat_s = 21.0
    acts = disp.tick(21.0, tel, 21.0)
    (replacement,) = [a for a in acts if isinstance(a, Launch)]
    assert replacement.vehicle != launch.vehicle and "left early" in replacement.duty.reason


def test_a_vehicle_that_drops_its_mission_on_the_way_out_is_replaced(plan) -> None:  # type: ignore[no-untyped-def]
    # E.g. the bridge saw the takeoff fail and went to Hold on the ground.
    disp = _dispatcher(plan)
    tel = {s: _vehicle(s, 0.0, 35.0) for s in (1, 2, 3)}
    (launch,) = disp.tick(0.0, tel, 0.0)
    v = tel[launch.vehicle]
    v.armed, v.mode = True, Px4Mode.MISSION
    disp.tick(1.0, tel, 1.0)
    v.mode = Px4Mode.HOLD
    for s in tel:
        tel[s].last_heartbeat_s = 12.0
    acts = disp.tick(12.0, tel, 12.0)
    assert any(isinstance(a, SendHome) and a.vehicle == launch.vehicle for a in acts)
    (replacement,) = [a for a in acts if isinstance(a, Launch)]
    assert replacement.vehicle != launch.vehicle and "mission dropped" in replacement.duty.reason


def test_a_lost_vehicle_heard_again_in_the_air_is_brought_home(plan) -> None:  # type: ignore[no-untyped-def]
    disp = _dispatcher(plan)
    tel, launch, v = _first_on_station(disp, plan)
    for s in tel:  # the link to this one drops: no heartbeat for longer than lost_after_s
        if s != launch.vehicle:
            tel[s].last_heartbeat_s = 30.0
    acts = disp.tick(30.0, tel, 30.0)
    duty = launch.duty
    assert duty.state is DutyState.LOST and launch.vehicle in disp.lost
    assert any(isinstance(a, Launch) for a in acts)  # its replacement goes now
    v.last_heartbeat_s = 31.0  # the link is back, the drone still hovering where it was
    for s in tel:
        tel[s].last_heartbeat_s = 31.0
    acts = disp.tick(31.0, tel, 31.0)
    home = [a for a in acts if isinstance(a, SendHome)]
    assert [(a.vehicle, a.duty) for a in home] == [(launch.vehicle, duty)]
    assert duty.state is DutyState.RETURNING and not disp.finished
    assert not [a for a in disp.tick(32.0, tel, 32.0) if isinstance(a, SendHome)]  # once
    assert launch.vehicle in disp.lost  # never flown again
