"""The SITL's per-tick shortcuts give the answers of the long way round, to the bit.

A still drone skips the boundary search while it is well before the last boundary found
(``sim.tello._REST_MARGIN_S``), and :class:`sim.server.SimCore` judges a flying drone's body
against the drones off the ground only. Each test flies one script both ways (the shortcut
turned off by a monkeypatch) and compares the records, traces and contacts exactly; each
script reaches the decision the shortcut could get wrong (a battery crossing and a watchdog
while still, a collision and a downwash between drones that took off at different times).
"""

from __future__ import annotations

import math
from typing import Any

import pytest

import sim.tello as tello
from sim.faults import FaultLink, FaultPlan
from sim.lockstep.clock import VirtualClock
from sim.lockstep.network import DatagramNetwork
from sim.server import SimCore, SimDrone

pytestmark = pytest.mark.core

STATION = ("127.0.0.1", 40000)
STATE_PORT = ("127.0.0.1", 8890)


def _core(
    homes: list[float], plans: list[FaultPlan] | None = None
) -> tuple[VirtualClock, DatagramNetwork, SimCore]:
    clock = VirtualClock(25.0)
    net = DatagramNetwork(clock.now)
    net.bind(STATION)
    net.bind(STATE_PORT)  # packets land and are left there
    core = SimCore(clock, state_early_s=0.05, count_lag=False)
    for i, x in enumerate(homes):
        model = tello.SimTello(f"0TQDGFASTPATH{i}", now_s=0.0, x_m=x, state_phase_s=i * 0.013)
        ep = net.bind((f"127.0.0.{11 + i}", 8889))
        link = FaultLink(FaultPlan(seed=4, drop_state=0.1) if plans is None else plans[i], i)
        core.drones.append(SimDrone(i, model.serial, ep.address, model, link, ep))
    core.start_drones(0.0)
    return clock, net, core


def _fly(
    homes: list[float],
    script: list[tuple[float, int, str]],
    until_s: float,
    plans: list[FaultPlan] | None = None,
) -> Any:
    """Run ``script`` (time, drone, command) on a core; every drone's record, trace, fault
    link draws and the swarm's contacts. A command ``plan N``: drone's plan := ``plans[N]``."""
    clock, net, core = _core(homes, plans)
    todo = sorted(script)
    while True:
        t = min(core.next_deadline_s(), net.next_deadline_s(), todo[0][0] if todo else math.inf)
        if t > until_s:
            break
        clock.advance_to(t)
        while todo and todo[0][0] <= t:
            _, i, text = todo.pop(0)
            if text.startswith("plan ") and plans is not None:
                core.drones[i].link.plan = plans[int(text[5:])]
            else:
                core.feed(core.drones[i], text.encode(), STATION)
        core.run_due()
        net.deliver_due(t)
    return (
        [
            (d.model.record.commands, d.model.record.replies, list(d.model.trace))
            for d in core.drones
        ],
        [
            (
                d.state_sent,
                d.state_dropped,
                d.model.auto_land_reason,
                d.model.auto_land_s,
                d.model.crashed,
            )
            for d in core.drones
        ],  # fmt: skip
        core.bodies.contacts,
        list(net._bound[STATE_PORT].inbox),  # every state string, in the order it arrived
    )


def test_a_still_drone_meets_its_battery_level_and_its_watchdog_as_without_the_shortcut(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def script(low: float) -> list[tuple[float, int, str]]:
        return [(0.5, 0, "command"), (0.5, 1, "command"), (1.0, 0, "takeoff"),
                (1.0, 1, "takeoff"), (low, 1, "battery?")]  # fmt: skip

    def run() -> Any:
        # Drone 1 hovers until its battery reaches the auto-land level; drone 0 until its
        # watchdog lands it; both then sit on the ground, powered, draining slowly.
        orig = tello.SimTello.__init__

        def low_battery(self: tello.SimTello, *a: Any, **k: Any) -> None:
            orig(self, *a, **k)
            if self.serial.endswith("1"):
                self.start_battery_pct = tello.CRITICAL_BATTERY_PCT + 1.2

        with monkeypatch.context() as m:
            m.setattr(tello.SimTello, "__init__", low_battery)
            return _fly([0.0, 3.0], script(12.0), 150.0)

    fast = run()
    with monkeypatch.context() as m:
        m.setattr(tello, "_REST_MARGIN_S", math.inf)  # never skip the search
        slow = run()
    assert [s[2] for s in fast[1]] == ["watchdog", "battery"]
    assert fast == slow


def test_bodies_judge_the_drones_off_the_ground_as_they_would_every_drone(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # 3 takes off under 2 and climbs over it (a downwash each way); 0 flies right into 1
    # (a collision); 4 stays on its pad.
    homes = [0.0, 1.0, 3.0, 3.4, 6.0]
    script = [(0.5, i, "command") for i in range(5)] + [
        (1.0, 1, "takeoff"), (2.0, 2, "takeoff"), (3.0, 0, "takeoff"), (9.5, 3, "takeoff"),
        (10.0, 0, "right 100"), (16.0, 3, "up 100"), (20.0, 2, "battery?"),
    ]  # fmt: skip
    fast = _fly(homes, script, 40.0)

    def every_drone(self: SimCore, drone: SimDrone, flying: bool) -> None:
        drone._airborne = flying
        self._airborne = [(d.serial, d.model) for d in self.drones]

    monkeypatch.setattr(SimCore, "_note_flight", every_drone)
    slow = _fly(homes, script, 40.0)
    # (the last: 3 lands itself by its watchdog, down through 2's wash)
    assert [(c.kind, c.a[-1], c.b[-1]) for c in fast[2]] == [
        ("downwash", "2", "3"), ("collision", "0", "1"), ("downwash", "3", "2"),
        ("downwash", "2", "3"),
    ]  # fmt: skip
    assert fast == slow


def test_a_drone_at_rest_ticks_as_the_long_way_round(monkeypatch: pytest.MonkeyPatch) -> None:
    # SimTello.rest_tick against tick alone: drones resting on their pads (the battery's
    # percent stepping down, reads and a lamp while resting, one put in SDK mode late) and
    # hovering (the motor time stepping the string each second, a downwash sinking one, a
    # collision, a watchdog landing).
    homes = [0.0, 1.0, 3.0, 3.4, 6.0]
    script = [(0.5, i, "command") for i in (0, 1, 2, 3)] + [
        (1.0, 1, "takeoff"), (2.0, 2, "takeoff"), (3.0, 0, "takeoff"), (9.5, 3, "takeoff"),
        (10.0, 0, "right 100"), (16.0, 3, "up 100"), (20.0, 2, "battery?"),
        (25.0, 4, "command"), (30.0, 4, "battery?"), (31.0, 4, "EXT led 255 0 0"),
        (33.3, 4, "EXT led 0 0 0"), (40.0, 4, "battery?"),
    ]  # fmt: skip
    orig = tello.SimTello.rest_tick
    taken = [0]

    def counted(self: tello.SimTello, now_s: float, state_early_s: float = 0.0) -> str | None:
        out = orig(self, now_s, state_early_s)
        taken[0] += out is not None
        return out

    monkeypatch.setattr(tello.SimTello, "rest_tick", counted)
    fast = _fly(homes, script, 300.0)
    assert taken[0] > 10_000  # (most ticks: the shortcut is what is compared)
    monkeypatch.setattr(tello.SimTello, "rest_tick", lambda *a, **k: None)
    slow = _fly(homes, script, 300.0)
    assert len({bytes(d) for d, _ in fast[3]}) > 100  # strings that changed while resting
    assert fast == slow


def test_a_moving_drone_prices_its_flight_power_as_the_long_way_round(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # SimTello._power_w keeps the flight power of the last velocity it priced: against the
    # formula worked out at every call, on moves up, down, sideways, on a curve and a `go`,
    # with the lamp switched on and off in flight.
    homes = [0.0, 4.0]
    script = [(0.5, i, "command") for i in (0, 1)] + [
        (1.0, 0, "takeoff"), (1.0, 1, "takeoff"), (8.0, 0, "up 80"), (8.0, 1, "right 200"),
        (9.0, 1, "EXT led 0 255 0"), (14.0, 0, "go 100 50 -40 60"), (14.0, 1, "down 50"),
        (20.0, 0, "curve 50 50 0 100 0 0 40"), (20.0, 1, "EXT led 0 0 0"),
        (27.0, 1, "forward 150"), (34.0, 0, "land"), (34.0, 1, "back 150"),
    ]  # fmt: skip

    def long_way(self: tello.SimTello, ve: float, vn: float, vu: float) -> float:
        if not self.powered:
            return 0.0
        lamp = self.energy.lamp_w if any(self.lamp_rgb) else 0.0
        if self.phase is tello.Phase.LANDED:
            spin = self.field.motoron_w if self.field is not None and self.motor_on else 0.0
            return (self.energy.avionics_w + spin) * self.power_factor + lamp
        horizontal = math.hypot(ve, vn)
        return self.energy.flight_power_w(horizontal, vu, False) * self.power_factor + lamp

    fast = _fly(homes, script, 60.0)
    monkeypatch.setattr(tello.SimTello, "_power_w", long_way)
    slow = _fly(homes, script, 60.0)
    assert [d[2] for d in fast[0]] and fast[0][0][2][-1].flying is False  # it flew and landed
    assert fast == slow


def test_a_drone_whose_plan_loses_no_state_sends_each_packet_as_the_long_way_round(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # FaultLink.state_always (no link loss, no state gap, no state loss) lets SimCore send
    # a state packet without asking send_state: against asking at every packet, with plans
    # that lose state and one replaced in flight both ways (a gap, then no faults).
    homes = [0.0, 2.0, 4.0, 6.0]
    plans = [
        FaultPlan(seed=4),
        FaultPlan(seed=4, drop_state=0.2),
        FaultPlan(seed=4, state_gaps=((5.0, 2.0),)),
        FaultPlan(seed=4, link_loss_at_s=8.0, link_restore_at_s=11.0),
        FaultPlan(seed=4, drop_state=0.5, state_gaps=((14.0, 1.0),)),
    ]
    script = [(0.5, i, "command") for i in range(4)] + [
        (1.0, 1, "takeoff"), (1.0, 2, "takeoff"), (6.0, 0, "plan 4"), (9.0, 1, "right 100"),
        (12.0, 3, "plan 0"), (16.0, 0, "plan 0"), (18.0, 2, "land"),
    ]  # fmt: skip
    fast = _fly(homes, script, 25.0, plans)

    def always_ask(self: FaultLink, plan: FaultPlan) -> None:
        self._plan, self.state_always = plan, False

    monkeypatch.setattr(FaultLink, "plan", property(lambda self: self._plan, always_ask))
    slow = _fly(homes, script, 25.0, plans)
    sent = [(d[0], d[1]) for d in fast[1]]
    assert sent[0][1] > 0 and sent[1][1] > 0 and sent[2][1] > 0 and sent[3][1] > 0
    assert fast == slow


def test_the_state_string_is_format_state_of_the_state_values(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # SimTello._format_state lays the numbers out in one expression: against
    # format_state(_state_values()) on random states (with and without field realism, its
    # heat and a pad in view), and on a flight whose climbs and turns format at every packet.
    import random

    from sim.field import FieldConfig, MissionPad
    from sim.state import format_state

    rng = random.Random(7)
    pads = (MissionPad(1, 0.0, 0.0),)
    fields = [None, FieldConfig(heat=False), FieldConfig(pads=pads), FieldConfig(heat=True)]
    for k in range(1200):
        m = tello.SimTello("0TQDGFORMAT", now_s=0.0, field=fields[k % 4])
        m.height_m = rng.choice([0.0, 0.05, 0.1049, 0.11, rng.uniform(0.0, 12.0)])
        ve, vn, vu = (rng.choice([0.0, -0.0, rng.uniform(-1.5, 1.5)]) for _ in "enu")
        m.velocity_mps = (ve, vn, vu)
        m.motor_time_s = rng.uniform(0.0, 2000.0)
        m.temp_c = rng.uniform(30.0, 99.0)
        m.baro_base_m = rng.uniform(-20.0, 400.0)
        m.pads_on, m.pad_direction = rng.random() < 0.5, rng.choice([0, 1, 2])
        m.phase = rng.choice([tello.Phase.LANDED, tello.Phase.HOVERING])
        yaw, bat = rng.uniform(-180.0, 180.0), rng.choice([0.0, 49.5, rng.uniform(0, 100)])
        assert m._format_state(yaw, bat) == format_state(m._state_values(yaw, bat))
    homes = [0.0, 4.0]
    script = [(0.5, i, "command") for i in (0, 1)] + [
        (1.0, 0, "takeoff"), (1.0, 1, "takeoff"), (8.0, 0, "up 80"), (8.0, 1, "cw 270"),
        (14.0, 0, "go 100 50 -40 60"), (14.0, 1, "down 50"), (20.0, 0, "land"),
    ]  # fmt: skip
    fast = _fly(homes, script, 30.0)
    monkeypatch.setattr(
        tello.SimTello, "_format_state", lambda m, y, b: format_state(m._state_values(y, b))
    )
    slow = _fly(homes, script, 30.0)
    assert len({bytes(d) for d, _ in fast[3]}) > 150
    assert fast == slow


def test_the_bodies_cull_is_worked_out_again_for_rules_replaced_between_ticks() -> None:
    # Bodies keeps its cull's reach per rules object: a wider collision rule put in between
    # two ticks widens the cull at once (0.8 m apart: culled at 0.5 m, a contact at 1 m).
    from sim.bodies import Bodies, BodyRules

    class _M:
        def __init__(self, x: float) -> None:
            self.x_m, self.y_m, self.height_m, self.flying = x, 0.0, 1.0, True

        def crash(self, now: float, why: str) -> None:
            self.flying = False

    bodies = Bodies()
    a, b = _M(0.0), _M(0.8)
    bodies.after_tick("a", a, [("a", a), ("b", b)], 10.0)
    assert not bodies.contacts
    bodies.rules = BodyRules(collision_m=1.0)
    bodies.after_tick("a", a, [("a", a), ("b", b)], 10.1)
    assert [c.kind for c in bodies.contacts] == ["collision"]
