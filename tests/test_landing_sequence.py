"""Landings are sequenced: two drones due home at once to pads closer than the separation
rule's 1.0 m land one after the other, judged from the SITL's own trace (docs/separation.md
#landings)."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import pytest

from gcs.run.dispatch import DutyState
from gcs.run.pipeline import RunOptions, fly_scenario

pytestmark = pytest.mark.loopback


def _scene(gap_m: float) -> dict[str, Any]:
    return {
        "name": "twin-return",
        "fleet": {"pads": [{"x": 0.0, "y": 0.0}, {"x": gap_m, "y": 0.0}]},
        "users": [
            {"id": "a", "x": 3.0, "y": 4.0, "level": 1, "duration_s": 60},
            {"id": "b", "x": -3.0, "y": 4.0, "level": 1, "duration_s": 60},
        ],
    }


@pytest.mark.parametrize(("gap_m", "how"), [(0.8, "stop"), (1.0, "off time")])
def test_two_drones_due_home_at_once_to_neighbouring_pads_land_in_turn(
    tmp_path: Path, gap_m: float, how: str
) -> None:
    """Both lit, both sent home in the same tick (the run stopped, as Ctrl-C does; or both
    users' need ending at once): on one transit layer to pads 0.8-1.0 m apart they would fly
    in side by side and land together (measured without the sequence: one breach of 7.6-7.8 s,
    0.8-1.0 m apart at one height). The second stays lit until its way home is clear."""
    stop = threading.Event()
    due: list[float] = []

    def on_tick(orch: Any) -> None:
        disp = orch.dispatcher
        lit = [] if disp is None else [d for d in disp.duties if d.state is DutyState.ON_STATION]
        if len(lit) < 2 or due:
            return
        due.append(orch.run_s())
        if how == "stop":
            stop.set()
        for d in lit:
            d.off_at_s = min(d.off_at_s, due[0])

    opts = RunOptions(runs_dir=str(tmp_path), sim_drones=2, on_tick=on_tick, figures=False,
                      stop_event=stop if how == "stop" else None)  # fmt: skip
    report = fly_scenario(_scene(gap_m), opts)
    assert report.verdict is not None
    checks = {c.name: c for c in report.verdict.checks}
    assert checks["separation"].ok, checks["separation"].detail
    assert checks["landed at base"].ok and checks["no collision"].ok
    events = (report.run_dir.path / "events.jsonl").read_text()
    assert '"what": "home_held"' in events
    landed = [d.landed_at_s for d in report.result.duties]
    assert all(t is not None for t in landed)


def _on_their_pads(pads: dict[int, Any], heard_s: float) -> dict[int, Any]:
    """Telemetry of a grounded, disarmed fleet at 90 %, each vehicle heard at ``heard_s``."""
    from gcs.link.telemetry import LandedState, VehicleTelemetry

    tel = {}
    for sysid in pads:
        v = VehicleTelemetry(
            sysid=sysid, first_seen_s=0.0, last_heartbeat_s=heard_s, battery_pct=90.0
        )
        v.landed_state, v.armed = LandedState.ON_GROUND, False
        v.east_m = v.north_m = v.up_m = 0.0
        tel[sysid] = v
    return tel


def test_a_takeoff_waits_while_a_drone_lands_on_the_next_pad_of_the_default_grid() -> None:
    """Pads 1.25 m apart (the default grid) were far enough by the rule for both drones to be
    low at once, but a drone landing by dead reckoning is 0.3-0.6 m off its pad
    (docs/sitl.md#field-realism): measured, a takeoff climbing 0.73-0.97 m from a drone
    landing beside it. The relief does not take off from the next pad while the drone it
    relieves is coming down on its own; it takes a pad farther away."""
    from gcs.link.telemetry import LandedState
    from gcs.run.dispatch import DispatchConfig, Dispatcher, Duty, Launch, station_geoms
    from planner.build import build_plan
    from planner.scenario import parse_scenario

    scene = {"users": [{"id": "a", "x": 2.0, "y": 3.0, "level": 1, "duration_s": 200}],
             "fleet": {"battery_pct": 35, "recharge_s": 86400}}  # fmt: skip
    plan = build_plan(parse_scenario(scene), solver="exact")
    model = plan.scenario.model
    pads = {1: (0.0, 0.0), 2: (1.25, 0.0), 3: (2.5, 0.0)}
    cfg = DispatchConfig(battery_j=model.energy.battery_j, reserve_pct=model.min_landing_pct,
                         handover_s=model.handover_s, pads=pads)  # fmt: skip
    st = plan.stations[0].id
    home = Duty("S1#1", st, 1, 0.0, 50.0, state=DutyState.RETURNING, vehicle=1,
                launched_at_s=0.0, was_airborne=True)  # fmt: skip
    relief = Duty("S1#2", st, 2, 60.0, 200.0)
    tel = _on_their_pads(pads, heard_s=60.0)
    down = tel[1]
    down.landed_state, down.armed, down.up_m = LandedState.IN_AIR, True, 0.9  # over its pad
    notes: list[str] = []
    disp = Dispatcher(station_geoms(plan), [home, relief], [1, 2, 3], cfg,
                      on_event=lambda e: notes.append(str(e)))  # fmt: skip
    (launch,) = [a for a in disp.tick(60.0, tel, 60.0) if isinstance(a, Launch)]
    assert launch.duty is relief and launch.vehicle == 3, notes


def test_a_neighbours_takeoff_waits_on_the_takeoff_flown_not_the_mission_start() -> None:
    """The stagger between neighbouring pads counted from MISSION_START: lost commands held
    one takeoff back, so its neighbour's launch, 5 s later, climbed with it and one crossed
    under the other's climb (fuzz three-stations seed 21 at ab6866b: 0.90 m apart, 0.93 m
    vertically). A launched drone still on its pad by its telemetry holds the next pad's
    takeoff, and the stagger counts from when its height showed it off the ground."""
    from gcs.link.mavlink_ids import Px4Mode
    from gcs.link.telemetry import LandedState
    from gcs.run.dispatch import DispatchConfig, Dispatcher, Duty, Launch, station_geoms
    from planner.build import build_plan
    from planner.scenario import parse_scenario

    users = [{"id": "a", "x": 0.0, "y": 6.0}, {"id": "b", "x": 1.25, "y": -6.0}]
    scene = {"users": [{**u, "level": 1, "duration_s": 200} for u in users]}
    plan = build_plan(parse_scenario(scene), solver="exact")
    model = plan.scenario.model
    pads = {1: (0.0, 0.0), 2: (1.25, 0.0)}  # the default grid's 1.25 m
    cfg = DispatchConfig(battery_j=model.energy.battery_j, reserve_pct=model.min_landing_pct,
                         handover_s=model.handover_s, pads=pads, layers_m=plan.layers_m,
                         speed_mps=model.speed_mps, energy=model.energy)  # fmt: skip
    s1, s2 = (st.id for st in plan.stations)
    first = Duty(f"{s1}#1", s1, 1, 0.0, 150.0, state=DutyState.LAUNCHED, vehicle=1,
                 launched_at_s=0.0)  # fmt: skip
    second = Duty(f"{s2}#1", s2, 2, 0.0, 150.0)
    tel = _on_their_pads(pads, heard_s=0.0)
    tel[1].armed, tel[1].mode = True, Px4Mode.MISSION  # started; its takeoff lost so far
    notes: list[str] = []
    disp = Dispatcher(station_geoms(plan), [first, second], [1, 2], cfg,
                      on_event=lambda e: notes.append(str(e)))  # fmt: skip

    def launches(t_s: float, up_m: float, state: LandedState) -> list[Launch]:
        tel[1].up_m, tel[1].landed_state = up_m, state
        for v in tel.values():
            v.last_heartbeat_s = t_s
        return [a for a in disp.tick(t_s, tel, t_s) if isinstance(a, Launch)]

    assert launches(5.0, 0.0, LandedState.ON_GROUND) == []  # 5 s after its MISSION_START
    assert launches(6.0, 0.8, LandedState.IN_AIR) == []  # off the ground now: low over it
    first.state = DutyState.OUTBOUND
    # Up at its layer, but only 2 s after the takeoff flown (8 s after its mission start).
    assert launches(8.0, max(plan.layers_m), LandedState.IN_AIR) == []
    assert first.off_ground_at_s == 6.0
    later = launches(9.5, max(plan.layers_m), LandedState.IN_AIR)  # STAGGER_S after it
    assert len(later) == 1, notes
    (launch,) = later
    assert launch.duty is second and launch.vehicle == 2


def test_a_drone_held_behind_a_climb_lost_waits_for_the_climb_flown_not_its_forecast() -> None:
    """A drone due home was held behind a neighbour's way home and released once that
    neighbour's *forecast* had it climb clear; its `up` lost 4 copies and climbed 5.7 s late,
    and the two met on one layer (fuzz three-stations seed 21 with deadline-driven bridge
    ticks: 0.87 m). The held drone now checks against the neighbour's path re-timed from where
    its telemetry shows it: while it sits at its exit point un-climbed, the other stays lit
    (up to the hold's battery bound, ``land_hold_max_s``)."""
    import dataclasses

    from gcs.link.mavlink_ids import Px4Mode
    from gcs.link.telemetry import LandedState
    from gcs.run.dispatch import DispatchConfig, Dispatcher, Duty, SendHome, station_geoms
    from planner.build import build_plan
    from planner.scenario import parse_scenario

    plan = build_plan(parse_scenario(_scene(0.8)), solver="exact")
    model = plan.scenario.model
    pads = {1: (0.0, 0.0), 2: (0.8, 0.0)}
    cfg = DispatchConfig(battery_j=model.energy.battery_j, reserve_pct=model.min_landing_pct,
                         handover_s=model.handover_s, pads=pads, layers_m=plan.layers_m,
                         speed_mps=model.speed_mps, energy=model.energy)  # fmt: skip
    s1, s2 = (st.id for st in plan.stations)
    a, b = Duty(f"{s1}#1", s1, 1, 0.0, 100.0), Duty(f"{s2}#1", s2, 2, 0.0, 100.0)
    tel = _on_their_pads(pads, heard_s=0.0)
    for d in (a, b):  # each launched at 0 on its own (its path and geometry set)
        Dispatcher(station_geoms(plan), [d], [d.planned_uav or 0], cfg).tick(0.0, tel, 0.0)
    disp = Dispatcher(station_geoms(plan), [a, b], [1, 2], cfg)
    assert a.geometry is not None and b.geometry is not None
    b.geometry = dataclasses.replace(b.geometry, layer_m=a.geometry.layer_m)  # one layer

    def put(sysid: int, xy: tuple[float, float], up_m: float) -> None:
        v, (px, py) = tel[sysid], pads[sysid]
        v.east_m, v.north_m, v.up_m = xy[0] - px, xy[1] - py, up_m
        v.landed_state, v.armed, v.mode = LandedState.IN_AIR, True, Px4Mode.MISSION

    for d in (a, b):  # both lit on station, a due home first
        d.state, d.was_airborne = DutyState.ON_STATION, True
        d.home_ordered = d.exit_sent = False
        d.must_leave_s = 300.0
        put(d.vehicle or 0, d.geometry.station, d.geometry.altitude_m)  # type: ignore[union-attr]
    a.off_at_s, b.off_at_s = 100.0, 101.0
    homes: list[tuple[float, str]] = []
    for i in range(120):
        t = 100.0 + 0.5 * i
        for v in tel.values():
            v.last_heartbeat_s = t
        if t == 102.0:  # at its exit point; its climb lost from here on
            put(1, a.geometry.exit, a.geometry.altitude_m)
        homes += [(t, x.duty.id) for x in disp.tick(t, tel, t) if isinstance(x, SendHome)]
    assert homes[0] == (100.0, a.id)
    # Without the re-timing b went at 108.5, on a's forecast climb, a still at its exit point.
    assert homes[1] == (b.off_at_s + cfg.land_hold_max_s, b.id), homes
