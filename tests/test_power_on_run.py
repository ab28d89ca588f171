"""Drones switched on as the plan says (docs/tello-field.md#power-on): the SITL's off drone
sends and answers nothing until its crew switches it on, a run whose reliefs are switched
on late admits each when heard and flies its sortie on it, and a drone landed for good is
switched off while one landed with battery to spare stays on."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from gcs.link.telemetry import LandedState, VehicleTelemetry
from gcs.run.dispatch import DispatchConfig, Dispatcher, plan_duties, station_geoms
from gcs.run.pipeline import RunOptions, fly_scenario, power_on_mode
from gcs.views.run_view import run_frame
from planner.build import build_plan
from planner.errors import SkylampError
from planner.power_on import SwitchOn, power_on_schedule
from planner.scenario import parse_scenario
from sim.lockstep.clock import VirtualClock
from sim.lockstep.loop import Lockstep
from sim.lockstep.network import DatagramNetwork
from sim.lockstep.sitl import LockstepSwarm
from sim.swarm import SwarmConfig

pytestmark = pytest.mark.core

# The orchestrator tests' relief scene: four sorties at one station, the last two launching
# at ~113 s and ~161 s, so drones 3 and 4 are switched on at ~53 s and ~101 s.
SCENE: dict[str, Any] = {
    "name": "late-reliefs",
    "fleet": {"battery_pct": 35, "recharge_s": 86400},
    "users": [
        {"id": "a", "x": 2.0, "y": 3.0, "level": 1, "duration_s": 200},
        {"id": "b", "x": 2.3, "y": 3.2, "level": 1, "duration_s": 200},
    ],
}


class Station:
    """A lockstep component at the station's address that records what reaches it."""

    def __init__(self, net: DatagramNetwork) -> None:
        self.ep = net.bind(("127.0.0.1", 0))
        self.got: list[tuple[bytes, tuple[str, int]]] = []

    def next_deadline_s(self) -> float:
        return -float("inf") if self.ep.pending else float("inf")

    def step(self, now_s: float) -> None:
        while (got := self.ep.recvfrom()) is not None:
            self.got.append(got)


def test_an_off_sitl_drone_sends_and_answers_nothing_until_switched_on() -> None:
    clock = VirtualClock(speed=25.0)
    net = DatagramNetwork(clock.now)
    station = Station(net)
    config = SwarmConfig(n=2, port=0, state_port=station.ep.address[1], speed=25.0)
    swarm = LockstepSwarm(config, clock, net, off=frozenset({1}))
    loop = Lockstep(clock, net)
    loop.add(swarm)
    loop.add(station)
    on, off = swarm.drones
    for d in (on, off):
        station.ep.sendto(b"command", d.address)
    loop.run_until(None, 5.0)
    heard = {src for _, src in station.got}
    assert on.address in heard and off.address not in heard  # no reply, no state stream
    assert len(off.record) == 0 and not off.trace and not off.record.replies
    assert net.stats.unreachable == 1  # the `command` sent to it found nobody
    assert on.model.battery_pct < 100.0 and off.model.battery_pct == 100.0

    swarm.switch_on(1)
    t_on = clock.now()
    station.got.clear()
    station.ep.sendto(b"command", off.address)
    loop.run_until(None, 5.0)
    replies = [data for data, src in station.got if src == off.address and data == b"ok"]
    assert replies == [b"ok"]
    assert off.record[0].text == "command" and off.record[0].time_s >= t_on
    assert off.trace and off.trace[0].time_s >= t_on  # its clock started when it came up


def _events(report: Any) -> list[dict[str, Any]]:
    lines = report.run_dir.events_path.read_text(encoding="utf-8").splitlines()
    return [json.loads(line) for line in lines]


def test_reliefs_switched_on_late_are_admitted_and_fly_their_sorties(tmp_path: Path) -> None:
    opts = RunOptions(
        runs_dir=str(tmp_path),
        sim_drones=4,  # no spare: only the late reliefs can fly the late sorties
        speed=25.0,
        figures=False,
        power_on="plan",
    )
    report = fly_scenario(dict(SCENE), opts)
    late = {p.uav: p.power_on_s for p in power_on_schedule(report.plan) if not p.first_wave}
    assert sorted(late) == [3, 4]
    events = _events(report)
    kinds = [e["event"] for e in events]
    start = next(e for e in events if e["event"] == "vehicles")
    assert start["sysids"] == [1, 2] and start["later"] == [3, 4]
    flown = {d.id: d.vehicle for d in report.result.duties if d.launched_at_s is not None}
    assert flown == {"S1#1": 1, "S1#2": 2, "S1#3": 3, "S1#4": 4}
    assert report.verdict is not None
    assert report.verdict.passed, report.verdict.failures()
    ev = {(e["event"], e.get("vehicle")): e for e in events}
    for sysid, duty in ((3, "S1#3"), (4, "S1#4")):
        cue, admitted = ev[("switch_on", sysid)], ev[("vehicle_admitted", sysid)]
        launch = next(e for e in events if e["event"] == "launch" and e["duty"] == duty)
        assert cue["t_s"] < admitted["t_s"] < launch["t_s"]
        # The SITL's truth: the drone was off until its plan time (from the run start,
        # after the first wave's drones came up), then flew.
        first, drone = report.evidence[0], report.evidence[sysid - 1]
        assert drone.trace[0].time_s - first.trace[0].time_s >= late[sysid]
        assert any(s.flying for s in drone.trace)
    assert "vehicle_missing" not in kinds


def _on_pad(sysid: int, t_s: float, battery_pct: float) -> VehicleTelemetry:
    v = VehicleTelemetry(sysid=sysid, first_seen_s=0.0, last_heartbeat_s=t_s)
    v.battery_pct, v.landed_state, v.armed = battery_pct, LandedState.ON_GROUND, False
    return v


def test_landed_for_good_means_no_sortie_left_it_could_fly() -> None:
    plan = build_plan(parse_scenario(SCENE))
    model = plan.scenario.model
    last = max(so.uav for st in plan.stations for so in st.sorties)
    spare = last + 1

    def dispatcher(recharge_s: float | None) -> Dispatcher:
        cfg = DispatchConfig(battery_j=model.energy.battery_j, reserve_pct=model.min_landing_pct,
                             handover_s=model.handover_s, recharge_s=recharge_s)  # fmt: skip
        return Dispatcher(station_geoms(plan), plan_duties(plan), range(1, spare + 1), cfg)

    disp = dispatcher(None)
    flat = model.min_landing_pct + 2.0  # above the floor, far too little to fly out and back
    assert disp.landed_for_good(spare, _on_pad(spare, 0.0, flat), 0.0, 0.0)
    # Its planned sortie is still to come: on, whatever its battery says.
    assert not disp.landed_for_good(last, _on_pad(last, 0.0, flat), 0.0, 0.0)
    # A full pack is a spare while a station is open, and nothing once every window closed.
    assert not disp.landed_for_good(spare, _on_pad(spare, 0.0, 35.0), 0.0, 0.0)
    end = max(disp.window_end.values())
    assert disp.landed_for_good(spare, _on_pad(spare, end, 35.0), end, end)
    # Not on its pad and disarmed, or not heard: not for the station to switch off.
    armed = _on_pad(spare, 0.0, flat)
    armed.armed = True
    assert not disp.landed_for_good(spare, armed, 0.0, 0.0)
    assert not disp.landed_for_good(spare, _on_pad(spare, 0.0, flat), 30.0, 30.0)
    # A battery swap the forecast counts on before the windows close keeps it on.
    assert not dispatcher(60.0).landed_for_good(spare, _on_pad(spare, 0.0, flat), 0.0, 0.0)


def test_drones_landed_for_good_are_switched_off_and_one_with_battery_stays_on(
    tmp_path: Path,
) -> None:
    # Four drones, no spare; drone 2 carries a far bigger pack than the plan counts on, so it
    # comes home from S1#2 with enough for another sortie: a late spare while S1 is lit.
    seen: dict[int, set[str]] = {1: set(), 3: set()}  # the dashboard's phases of 1 and 3

    def on_tick(orch: Any) -> None:
        if orch.switched_off & {1, 3}:
            for d in run_frame(orch, "t").drones:
                if d.number in seen and d.number in orch.switched_off:
                    seen[d.number].add(d.phase)

    opts = RunOptions(runs_dir=str(tmp_path), sim_drones=4, speed=25.0, figures=False,
                      power_on="plan", battery_pct=(35.0, 80.0, 35.0, 35.0),
                      on_tick=on_tick)  # fmt: skip
    report = fly_scenario(dict(SCENE), opts)
    assert seen == {1: {"off"}, 3: {"off"}}  # silent on its pad, never shown "lost"
    assert report.verdict is not None
    assert report.verdict.passed, report.verdict.failures()
    events = _events(report)
    t0 = next(e["clock_t0_s"] for e in events if e["event"] == "run_start")
    offs = {e["vehicle"]: e for e in events if e["event"] == "switch_off"}
    landed = {e["vehicle"]: e for e in events if e["event"] == "landed"}
    last_launch = max(e["t_s"] for e in events if e["event"] == "launch")
    # Drones 1 and 3 came home below what any sortie left needs: off soon after landing.
    for sysid in (1, 3):
        off = offs[sysid]
        assert landed[sysid]["t_s"] < off["t_s"] < landed[sysid]["t_s"] + 10.0
        assert off["battery_pct"] < 30.0 and off["sorties"] == 1
        # The SITL's truth: it sends no state after the crew switched it off, and what the
        # bridge still sends it (its `command` retries) finds nobody.
        drone = report.evidence[sysid - 1]
        assert drone.trace[-1].time_s <= t0 + off["t_s"] + 0.01
        assert all(c.time_s <= t0 + off["t_s"] + 0.01 for c in drone.record)
    # Drone 2 landed with battery to spare: on while a launch could still use it.
    assert landed[2]["battery_pct"] > 60.0
    assert 2 not in offs or offs[2]["t_s"] > last_launch
    # Its Tello falling silent on the ground is no loss and takes no sortie away.
    assert report.result.lost == []
    flown = {d.id: d.vehicle for d in report.result.duties if d.launched_at_s is not None}
    assert flown == {"S1#1": 1, "S1#2": 2, "S1#3": 3, "S1#4": 4}
    assert not any("lost" in e["event"] or "missing" in e["event"] for e in events)


def test_the_power_on_option_names_its_choices() -> None:
    assert power_on_mode("plan") is SwitchOn.PLAN
    with pytest.raises(SkylampError, match="power_on: 'later' is not one of start, plan"):
        power_on_mode("later")
