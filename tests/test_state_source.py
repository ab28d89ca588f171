"""Issue #19: Tello state only from the drone's own (ip, port); a state stream that jumps
implausibly is flagged and held, not obeyed."""

from __future__ import annotations

import socket
import time

import pytest

from bridge.state import ADOPT_S, JUMP_LIMITS, StateGate, parse_state
from bridge.transport import TelloTransport, TransportEvent
from bridge.vehicle import Mode, Phase
from planner.clock import sim_clock
from sim.swarm import Swarm, SwarmConfig
from tests.loopback import LoopbackBlock
from tests.test_bridge_vehicle import state
from tests.test_validation import flying

pytestmark = pytest.mark.loopback

FORGED = b"pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;h:0;bat:5;"


def test_state_from_the_drones_ip_but_another_port_is_dropped(loopback: LoopbackBlock) -> None:
    clock = sim_clock(10.0)
    with (
        TelloTransport(local_ip="127.0.0.1", command_port=0, state_port=0, clock=clock) as tp,
        Swarm.start(SwarmConfig(n=1, first_ip=loopback.ip(11), port=0, state_port=tp.state_port,
                                battery_pct=(80.0,)), clock=clock) as swarm,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as forger,
    ):  # fmt: skip
        address = swarm.drones[0].address
        drone = tp.drone(address)
        assert drone.send("command").ok
        seen: list[float] = []

        def on_event(e: TransportEvent) -> None:
            if e.kind == "state" and e.state is not None and e.state.battery_pct is not None:
                seen.append(e.state.battery_pct)

        tp.add_listener(on_event)
        assert drone.wait_state(lambda s: s.battery_pct is not None, timeout_s=20)
        forger.bind((address[0], 0))  # the drone's own ip, another port
        assert forger.getsockname()[1] != address[1]
        for _ in range(5):
            forger.sendto(FORGED, ("127.0.0.1", tp.state_port))
        deadline = time.monotonic() + 10
        while getattr(tp, "foreign_state", 0) < 5 and 5.0 not in seen:
            assert time.monotonic() < deadline, "the forged datagrams never arrived"
            time.sleep(0.01)  # polling a counter, not standing in for synchronisation
        assert 5.0 not in seen and drone.battery_pct != 5.0
        assert drone.wait_state(lambda s: s.battery_pct is not None and s.battery_pct > 50, 20)


def test_a_battery_jump_is_held_and_said_until_it_persists() -> None:
    gate = StateGate()
    out, notes = gate.feed(parse_state("bat:90;h:100;", 0.0))
    assert out.battery_pct == 90 and notes == []
    out, notes = gate.feed(parse_state("bat:40;h:100;", 1.0))
    assert out.battery_pct == 90 and any("implausible" in n for n in notes)
    out, _ = gate.feed(parse_state("bat:90;h:100;", 1.1))  # a one-packet glitch
    assert out.battery_pct == 90
    # A level that stays is believed after ADOPT_S, and said.
    t = 2.0
    while t < 2.0 + ADOPT_S + 0.5:
        out, notes = gate.feed(parse_state("bat:40;h:100;", t))
        t += 0.1
    assert out.battery_pct == 40
    assert gate.feed(parse_state("bat:40;h:100;", t))[0].battery_pct == 40


def test_small_steps_cannot_add_up_to_an_implausible_fall() -> None:
    gate = StateGate()
    gate.feed(parse_state("bat:90;", 0.0))
    believed: list[float] = []
    for k in range(1, 15):  # 4 % every 0.1 s: 40 %/s
        out, _ = gate.feed(parse_state(f"bat:{90 - 4 * k};", 0.1 * k))
        assert out.battery_pct is not None
        believed.append(out.battery_pct)
    assert min(believed) >= 80, believed


def test_a_gracefully_draining_battery_passes_untouched() -> None:
    gate = StateGate()
    for k in range(600):  # 0.3 %/s for 60 s at 10 Hz
        out, notes = gate.feed(parse_state(f"bat:{round(90 - 0.03 * k)};h:120;", 0.1 * k))
        assert notes == [] and out.battery_pct == round(90 - 0.03 * k)


def test_a_flying_vehicle_does_not_obey_one_forged_low_battery_packet() -> None:
    v = flying()  # airborne at 90 %
    v.on_state(state(3.5, h_cm=120, bat=5), 3.5)
    v.tick(3.5, 3.5)
    assert v.mode is not Mode.RTL and v.phase is Phase.AIRBORNE
    assert any("implausible" in s for s in v.statustexts)
    v.on_state(state(3.6, h_cm=0, bat=90), 3.6)  # nor a height of 0 from 1.2 m in 0.1 s
    for t in (4.0, 5.5, 7.5):
        v.on_state(state(t, h_cm=120), t)
        v.tick(t, t)
    assert v.phase is Phase.AIRBORNE and v.armed


@pytest.mark.parametrize(
    "texts",
    [
        # A forged low battery repeated: held until it persists ADOPT_S, then believed.
        ["bat:90;h:100;"] * 5 + ["bat:40;h:100;"] * 45 + ["bat:40;h:400;"] * 5,
        # A packet without the battery between: the jump cannot be held (no believed value
        # to hold) and each repeat is said again, as each fresh copy is.
        ["bat:90;h:100;", "h:100;"] + ["bat:40;h:100;"] * 10,
        # New strings whose judged fields (bat, h) do not change, a forged battery among
        # them, and small height steps that add up to more than the window allows.
        [f"bat:90;h:100;vgx:{k % 3};" for k in range(8)]
        + [f"bat:40;h:100;vgx:{k % 3};" for k in range(40)]
        + [f"bat:40;h:{100 + 9 * k};vgx:1;" for k in range(30)],
    ],
)
def test_a_repeated_packet_is_judged_as_a_fresh_parse_of_it_would_be(texts: list[str]) -> None:
    """The transport stamps a repeated state string with ``TelloState.at`` (no second parse)
    and the gate passes a packet whose judged fields did not change without comparing it
    again when the last packet showed no jump: every answer must be the one a fresh parse of
    each copy gets from a gate that compares every packet."""
    fresh, again = StateGate(), StateGate()
    quick = 0
    last = parse_state(texts[0], 0.0)
    said = []
    for k, text in enumerate(texts):
        t = 0.1 * k
        a = parse_state(text, t)
        if k and text != texts[k - 1]:
            last = parse_state(text, t)
        b = last.at(t)
        assert b == a and b.battery_pct == a.battery_pct and b.height_cm == a.height_cm
        fresh._clean, fresh._judged = False, ()  # the reference compares every packet
        quick += again._clean
        (out_a, notes_a), (out_b, notes_b) = fresh.feed(a), again.feed(b)
        assert (out_a.fields, notes_a) == (out_b.fields, notes_b), t
        said += notes_b
    assert said  # each case has something to say
    assert quick  # and some could go the quick way
    assert tuple(JUMP_LIMITS) == ("bat", "h")  # what the quick way reads by name
