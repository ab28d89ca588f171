"""A duty whose drone will not light its station (lost, holding where the link gave up, down
on the way) gets its relief now, and before the station was ever lit that relief lights the
whole duty: the users' time starts at their first light (gcs/sitl/verdict.py), so the
station's schedule slides instead of the relief being skipped as too late for the plan.

Sans-I/O first (the dispatcher fed telemetry over a real plan), then the whole stack on the
lockstep path, judged from the SITL's truth: the fuzz seed where this was found."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs.link.mavlink_ids import Px4Mode
from gcs.link.telemetry import LandedState, VehicleTelemetry
from gcs.run.dispatch import (
    UNSERVABLE_AFTER,
    DispatchConfig,
    Dispatcher,
    DutyState,
    Launch,
    Release,
    SendHome,
    plan_duties,
    station_geoms,
)
from planner.build import build_plan
from planner.mission import SortieSeq
from planner.plan import Plan
from planner.scenario import parse_scenario
from tests.test_orchestrator import SCENE as ORCHESTRATOR_SCENE

pytestmark = pytest.mark.core  # the lockstep harness opens no socket

# The orchestrator tests' two-sortie scene: one station, a first sortie and its relief.
SCENE = ORCHESTRATOR_SCENE


@pytest.fixture(scope="module")
def plan() -> Plan:
    p = build_plan(parse_scenario(SCENE), solver="exact")
    assert len(p.stations) == 1 and len(p.stations[0].sorties) >= 2
    return p


def _dispatcher(plan: Plan, notes: list[tuple[str, dict[str, object]]]) -> Dispatcher:
    model = plan.scenario.model
    cfg = DispatchConfig(battery_j=model.energy.battery_j, reserve_pct=model.min_landing_pct,
                         handover_s=model.handover_s, lost_after_s=5.0)  # fmt: skip
    return Dispatcher(station_geoms(plan), plan_duties(plan), [1, 2, 3], cfg,
                      on_event=lambda ev: notes.append((ev.kind, ev.fields())))  # fmt: skip


def _landed(sysid: int) -> VehicleTelemetry:
    v = VehicleTelemetry(sysid=sysid, first_seen_s=0.0, last_heartbeat_s=0.0, battery_pct=35.0)
    v.landed_state, v.armed = LandedState.ON_GROUND, False
    v.east_m = v.north_m = v.up_m = 0.0
    return v


def _heard(tel: dict[int, VehicleTelemetry], t: float, *, but: int | None = None) -> None:
    for s, v in tel.items():
        if s != but:
            v.last_heartbeat_s = t


def _first_drone_out(plan: Plan, disp: Dispatcher) -> tuple[dict[int, VehicleTelemetry], Launch]:
    """The first duty launched at 0 s; its drone in the air on its mission."""
    tel = {s: _landed(s) for s in (1, 2, 3)}
    (launch,) = disp.tick(0.0, tel, 0.0)
    assert isinstance(launch, Launch)
    v = tel[launch.vehicle]
    v.landed_state, v.armed, v.mode, v.mission_seq = LandedState.IN_AIR, True, Px4Mode.MISSION, 1
    v.up_m = 2.0
    _heard(tel, 1.0)
    disp.tick(1.0, tel, 1.0)
    assert launch.duty.state is DutyState.OUTBOUND
    return tel, launch


def test_a_drone_that_holds_beside_its_station_is_relieved_at_once_for_the_whole_duty(
    plan: Plan,
) -> None:
    # Plain firmware, three state gaps back to back: the link gives the move-in up and the
    # vehicle holds at the hold point (fuzz one-station harsh plain seeds 128, 262).
    notes: list[tuple[str, dict[str, object]]] = []
    disp = _dispatcher(plan, notes)
    tel, launch = _first_drone_out(plan, disp)
    duty = launch.duty
    st = disp.stations[duty.station_id]
    planned_light = duty.off_at_s - st.light_from_s
    v = tel[launch.vehicle]
    assert st.hold_xy_m is not None
    v.east_m, v.north_m, v.up_m = st.hold_xy_m[0], st.hold_xy_m[1], st.altitude_m
    v.mission_seq = SortieSeq.HOLD
    _heard(tel, 12.0)
    disp.tick(12.0, tel, 12.0)
    assert duty.state is DutyState.HOLDING
    t = duty.off_at_s - st.reach_s  # too late for the plan's off time: the plan is moot
    v.mode = Px4Mode.HOLD
    _heard(tel, t)
    acts = disp.tick(t, tel, t)
    assert [a.vehicle for a in acts if isinstance(a, SendHome)] == [launch.vehicle]
    (relief,) = [a for a in acts if isinstance(a, Launch)]
    assert relief.vehicle != launch.vehicle and "mission dropped" in relief.duty.reason
    assert relief.light_s == pytest.approx(planned_light, abs=0.5)
    assert ("sortie_aborted", {"duty": duty.id, "vehicle": launch.vehicle, "mode": "hold",
                               "landed_state": "in_air"}) in notes  # fmt: skip


def test_a_first_drone_lost_on_the_way_late_is_replaced_and_the_station_slides(
    plan: Plan,
) -> None:
    notes: list[tuple[str, dict[str, object]]] = []
    disp = _dispatcher(plan, notes)
    tel, launch = _first_drone_out(plan, disp)
    duty, nxt = launch.duty, disp.duties[1]
    st = disp.stations[duty.station_id]
    planned_light = duty.off_at_s - st.light_from_s
    t = duty.off_at_s - st.reach_s
    slide = t + st.reach_s - st.light_from_s
    nxt_launch, nxt_off = nxt.launch_at_s, nxt.off_at_s
    _heard(tel, t, but=launch.vehicle)  # its link went at 1 s
    acts = disp.tick(t, tel, t)
    assert duty.state is DutyState.LOST
    (relief,) = [a for a in acts if isinstance(a, Launch)]
    assert relief.vehicle != launch.vehicle and "vehicle lost" in relief.duty.reason
    assert relief.light_s == pytest.approx(planned_light, abs=0.5)
    assert not [n for n in notes if n[0] == "duty_skipped"]
    # The relief after it comes as much later as its users' light starts.
    assert nxt.launch_at_s == pytest.approx(nxt_launch + slide)
    assert nxt.off_at_s == pytest.approx(nxt_off + slide)
    assert disp.window_end[st.id] == pytest.approx(st.light_until_s + slide)


def test_a_first_drone_whose_move_in_is_refused_is_relieved_for_the_users_whole_time(
    tmp_path: Path,
) -> None:
    # The whole stack, judged from the SITL's truth. Drone 1's fifth motion (the move-in
    # from its hold point) answers "error No valid imu": the vehicle drops its mission and
    # lands beside the station. Before, nothing replaced a drone dropping its mission there
    # (fuzz one-station harsh plain seeds 128/262 held it the same way, the link giving the
    # move up): the users were never lit. (A replacement too late for the plan's off time
    # is the sans-I/O test above.)
    from gcs.run.pipeline import RunOptions, fly_scenario
    from sim.faults import FaultPlan

    scene = json.loads((Path(__file__).parent / "fuzz" / "one-station.json").read_text())
    scene.pop("expect")
    opts = RunOptions(runs_dir=str(tmp_path), figures=False, sim_drones=3, speed=25,
                      faults=(FaultPlan(imu_error_on_motion=5), None, None),
                      allow_not_home=("drone1",))  # fmt: skip
    report = fly_scenario(scene, opts)
    events = [json.loads(x) for x in report.run_dir.events_path.read_text().splitlines()]
    (aborted,) = [e for e in events if e["event"] == "sortie_aborted"]
    assert aborted["vehicle"] == 1
    assert report.verdict is not None
    assert report.verdict.passed, [c for c in report.verdict.checks if not c.ok]


def test_three_sorties_dropped_the_same_way_give_the_station_up(plan: Plan) -> None:
    notes: list[tuple[str, dict[str, object]]] = []
    disp = _dispatcher(plan, notes)
    tel = {s: _landed(s) for s in (1, 2, 3)}
    t, flown = 0.0, []
    for _ in range(2 * UNSERVABLE_AFTER):  # bounded, whatever the station does
        _heard(tel, t)
        launches = [a for a in disp.tick(t, tel, t) if isinstance(a, Launch)]
        if not launches:
            break
        (launch,) = launches
        flown.append(launch.vehicle)
        v = tel[launch.vehicle]
        v.landed_state, v.armed, v.mode = LandedState.IN_AIR, True, Px4Mode.MISSION
        _heard(tel, t + 1.0)
        disp.tick(t + 1.0, tel, t + 1.0)
        # Its first move refused (no vision positioning): the vehicle lands where it is.
        v.mode, t = Px4Mode.LAND, t + 10.0
        _heard(tel, t)
        acts = disp.tick(t, tel, t)
        assert [a.vehicle for a in acts if isinstance(a, SendHome)] == [launch.vehicle]
        v.landed_state, v.armed = LandedState.ON_GROUND, False
        t += 3.0
    assert len(flown) == UNSERVABLE_AFTER  # and no more
    (gave_up,) = [f for kind, f in notes if kind == "station_unservable"]
    assert gave_up["station"] == "S1" and gave_up["mode"] == "land"
    assert gave_up["sorties"] == UNSERVABLE_AFTER and float(str(gave_up["dark_s"])) > 100
    assert all(d.state is not DutyState.PENDING for d in disp.duties)
    _heard(tel, t + 60.0)
    assert not [a for a in disp.tick(t + 60.0, tel, t + 60.0) if isinstance(a, Launch)]


def test_a_floor_too_dark_to_fly_is_said_and_not_flown_again_and_again(tmp_path: Path) -> None:
    # Field realism over a 50 lx floor: every first move is refused ("No valid imu") and
    # the drone lands. The station gives it up after UNSERVABLE_AFTER sorties (was: one
    # relaunch after another until the run ended), says so on MAVLink, and the verdict
    # (the SITL's truth) reports its users dark.
    from pymavlink import mavutil

    from gcs.run.pipeline import RunOptions, fly_scenario
    from gcs.sitl.embedded import field_realism

    scene = json.loads((Path(__file__).parent / "fuzz" / "one-station.json").read_text())
    scene.pop("expect")
    scene["site"] = {"floor_lux": 50}
    opts = RunOptions(runs_dir=str(tmp_path), figures=False, sim_drones=4,
                      field=field_realism(), speed=25)  # fmt: skip
    report = fly_scenario(scene, opts)
    events = [json.loads(x) for x in report.run_dir.events_path.read_text().splitlines()]
    kinds = [e["event"] for e in events]
    assert kinds.count("launch") == UNSERVABLE_AFTER
    assert kinds.count("station_unservable") == 1
    assert report.verdict is not None and not report.verdict.passed
    assert all(u.first_lit_s is None for u in report.verdict.users)
    log = mavutil.mavlink_connection(str(report.run_dir.tlog_path))
    said = []
    while (msg := log.recv_match(type="STATUSTEXT")) is not None:
        if msg.get_srcSystem() == 255:
            said.append(msg)
    log.close()
    # One text (its MAVLink 2 chunks share an id), at CRITICAL.
    assert {(m.id, m.severity) for m in said} == {
        (said[0].id, mavutil.mavlink.MAV_SEVERITY_CRITICAL)
    }
    text = "".join(m.text for m in sorted(said, key=lambda m: m.chunk_seq))
    assert text.startswith("S1 unservable: 3 sorties dropped their mission (land)"), text


def test_a_spare_on_a_pad_beside_a_station_flies_only_when_no_other_can(plan: Plan) -> None:
    # Vehicle 3 stands 0.8 m from the station (it would climb, and later land, beside the
    # lit drone there); vehicle 4, with less battery, stands clear. The lost drone's
    # replacement takes 4; with 2 and 4 too weak to fly it, 3 is the last resort.
    st = station_geoms(plan)[0]
    beside = (st.x_m - 0.8, st.y_m)
    model = plan.scenario.model
    pads = {1: (0.0, 0.0), 2: (1.25, 0.0), 3: beside, 4: (2.5, 0.0)}
    cfg = DispatchConfig(battery_j=model.energy.battery_j, reserve_pct=model.min_landing_pct,
                         handover_s=model.handover_s, lost_after_s=5.0, pads=pads)  # fmt: skip
    for weak, expected in (((), 4), ((2, 4), 3)):
        disp = Dispatcher(station_geoms(plan), plan_duties(plan), [1, 2, 3, 4], cfg)
        tel = {s: _landed(s) for s in (1, 2, 3, 4)}
        tel[3].battery_pct = 40.0
        for s in weak:
            tel[s].battery_pct = 10.0
        (launch,) = disp.tick(0.0, tel, 0.0)
        assert launch.vehicle == 1
        v = tel[1]
        v.landed_state, v.armed, v.mode = LandedState.IN_AIR, True, Px4Mode.MISSION
        _heard(tel, 1.0)
        disp.tick(1.0, tel, 1.0)
        _heard(tel, 8.0, but=1)  # lost on the way out
        (relief,) = [a for a in disp.tick(8.0, tel, 8.0) if isinstance(a, Launch)]
        assert relief.vehicle == expected, weak


def test_a_lit_drone_out_of_its_mission_is_brought_home_by_rtl_before_its_relief_moves_in(
    plan: Plan,
) -> None:
    # The link gave up a move but the drone got on station and holds there, lit (Hold mode):
    # a jump to its exit item would be accepted and fly nothing, and the relief released
    # on it would move in onto it.
    disp = _dispatcher(plan, [])
    tel, launch = _first_drone_out(plan, disp)
    duty, nxt = launch.duty, disp.duties[1]
    st = disp.stations[duty.station_id]
    v = tel[launch.vehicle]
    v.east_m, v.north_m, v.up_m = st.x_m, st.y_m, st.altitude_m
    v.mission_seq, v.mode = SortieSeq.LOITER, Px4Mode.HOLD
    _heard(tel, 20.0)
    disp.tick(20.0, tel, 20.0)
    assert duty.state is DutyState.ON_STATION
    t = nxt.launch_at_s
    _heard(tel, t)
    (relief,) = [a for a in disp.tick(t, tel, t) if isinstance(a, Launch)]
    r = tel[relief.vehicle]
    r.landed_state, r.armed, r.mode = LandedState.IN_AIR, True, Px4Mode.MISSION
    assert st.hold_xy_m is not None
    r.east_m, r.north_m, r.up_m = st.hold_xy_m[0], st.hold_xy_m[1], st.altitude_m
    r.mission_seq = SortieSeq.HOLD
    t = max(duty.off_at_s, t + 1.0)
    _heard(tel, t)
    acts = disp.tick(t, tel, t)
    assert [(a.vehicle, a.seq) for a in acts if isinstance(a, SendHome)] == [(launch.vehicle, None)]
    assert not [a for a in acts if isinstance(a, Release)]  # the station is not free yet
    v.east_m += 3.0  # it has left
    _heard(tel, t + 3.0)
    acts = disp.tick(t + 3.0, tel, t + 3.0)
    assert [a.vehicle for a in acts if isinstance(a, Release)] == [relief.vehicle]
