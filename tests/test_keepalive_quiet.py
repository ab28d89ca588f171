"""The vehicle's keep-alive counts from the last datagram the transport sent its Tello, so a
hovering drone fed one ``rc 0 0 0 0`` a second by the transport gets no ``battery?`` (four
framed copies and four answers, with nothing in them the state's ``bat`` does not say), and
one fed nothing (a state gap pauses the feed) still gets it KEEPALIVE_S after the last send
(docs/tello-link.md#what-needs-a-datagram)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from bridge.vehicle import HOVER_RC_S, KEEPALIVE_S, Vehicle
from sim.lockstep.clock import VirtualClock
from sim.lockstep.loop import Lockstep
from sim.lockstep.network import DatagramNetwork, LinkProfile
from tests.test_bridge_vehicle import state
from tests.test_silent_incumbent import _hovering_vehicle

pytestmark = pytest.mark.core


def _hover(v: Vehicle, t0: float, t1: float, fed_until_s: float) -> list[tuple[float, str]]:
    """Tick ``v`` hovering from t0 to t1 (10 Hz state, ticks at 0.5 s), the transport having
    sent it a datagram every second up to ``fed_until_s``; the SDK strings asked for."""
    asked: list[tuple[float, str]] = []
    t = t0
    while t < t1:
        t = round(t + 0.1, 6)
        v.on_state(state(t, h_cm=80), t)
        if round(t * 10) % 5:
            continue
        v.fed_s = min(math.floor(t), fed_until_s)
        v.tick(t, t)
        asked += [(t, r.text) for r in v.take_sdk()]
    return asked


def test_a_fed_hovering_drone_gets_no_keepalive_and_an_unfed_one_still_does() -> None:
    v = _hovering_vehicle()  # hovering on a 30 s loiter from 4 s
    assert _hover(v, 4.0, 25.0, fed_until_s=math.inf) == []  # an rc every second: no battery?
    assert v.next_deadline_s() is not None
    # The feed pauses (a state gap: no fresh state, no rc) after the datagram at 25 s: the
    # keep-alive goes KEEPALIVE_S after it, at the first tick past, as before the feed.
    asked = _hover(v, 25.0, 34.0, fed_until_s=25.0)
    assert [text for _, text in asked] == ["battery?"]
    assert 25.0 + KEEPALIVE_S <= asked[0][0] <= 25.0 + KEEPALIVE_S + 0.5
    # Not told (fed_s left at -inf, a Vehicle without a transport): every KEEPALIVE_S as ever.
    w = _hovering_vehicle()
    assert [text for _, text in _hover(w, 4.0, 10.0, fed_until_s=-math.inf)] == ["battery?"]


def test_the_transport_says_when_it_last_sent_a_drone_a_datagram() -> None:
    """``TelloDrone.sent_s`` on the lockstep path: the hover feed's ``rc`` moves it, and a
    drone on its pad (nothing to feed) is sent nothing."""
    from gcs.sitl.lockstep_edges import LockstepTransport
    from sim.lockstep.sitl import LockstepSwarm
    from sim.swarm import SwarmConfig

    clock = VirtualClock(25.0, start_s=0.0)
    net = DatagramNetwork(clock.now, seed=1)
    loop = Lockstep(clock, net)
    tp = LockstepTransport(net, clock)
    swarm = LockstepSwarm(SwarmConfig(n=1, port=0, speed=25.0, seed=1,
                                      state_port=tp.state_port), clock, net)  # fmt: skip
    sim = swarm.drones[0]
    net.set_link(sim.address[0], "127.0.0.1", LinkProfile(latency_s=0.01))
    d = tp.drone(sim.address, replace(tp.config, hover_rc_s=HOVER_RC_S))
    for c in (swarm, tp):
        loop.add(c)
    assert d.sent_s == -math.inf
    first = d.submit("command")
    assert loop.run_until(first.done, 10.0)
    on_pad_s = d.sent_s  # the probe's last copies
    loop.run_until(None, 10.0)
    assert d.sent_s == on_pad_s  # on the pad nothing is sent
    up = d.submit("takeoff")
    assert loop.run_until(up.done, 30.0) and up.result().ok
    loop.run_until(None, 20.0)
    assert clock.now() - d.sent_s <= HOVER_RC_S + 0.2  # fed about once a second
    assert sim.record.received("rc 0 0 0 0")
