"""The watchdog of a hovering drone, fed between keep-alives: one ``rc 0 0 0 0`` a second
while nothing is in flight, and one at once when the state comes back after a silence
(``MatcherConfig.hover_rc_s``, docs/tello-link.md#the-watchdog-of-a-hovering-drone). The
matcher is driven with clock values; the outage case flies a SITL drone on the lockstep clock
and network."""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import replace

import pytest

from bridge.tello_protocol import MatcherConfig, Reply, TelloMatcher
from bridge.transport import TelloDrone
from bridge.vehicle import HOVER_RC_S, KEEPALIVE_S
from sim.faults import FaultPlan
from sim.lockstep.clock import VirtualClock
from sim.lockstep.loop import Lockstep
from sim.lockstep.network import DatagramNetwork, LinkProfile
from tests.test_tello_protocol import sends, state, stream

pytestmark = pytest.mark.core

RC = "rc 0 0 0 0"


def fed() -> TelloMatcher:
    return TelloMatcher(MatcherConfig(hover_rc_s=HOVER_RC_S))


def test_a_hovering_idle_drone_gets_one_rc_a_second_and_nothing_on_its_pad() -> None:
    m = fed()
    outs = stream(m, 0.0, 10.0)  # 10 Hz, still, 80 cm up
    rc = [s for s in sends(outs) if s.text == RC]
    assert len(rc) >= 8 and rc == sends(outs)  # nothing else is sent
    assert all(s.frame_index is None and s.copies == 1 for s in rc)  # one datagram each
    assert stream(TelloMatcher(), 0.0, 10.0) == []  # a bare matcher: off
    m = fed()
    assert sends(stream(m, 0.0, 10.0, h=0)) == []  # on the ground nothing needs feeding


def test_no_rc_over_a_pilots_sticks_or_in_a_state_gap() -> None:
    m = fed()
    m.submit("rc 20 0 0 0", 0.0)  # a joystick's stream keeps the drone fed itself
    assert [s.text for s in sends(stream(m, 0.0, 5.0))] == []
    m = fed()
    stream(m, 0.0, 3.0)
    # No sample after 2.9 s: the state stopped (a gap, an outage). Nothing goes blind...
    assert [s.text for t in (4.1, 5.0, 6.0) for s in sends(m.tick(t))] == []
    # ... until the first sample after the silence, which gets an rc at once.
    assert [s.text for s in sends(m.receive_state(state(6.3)))] == [RC]


def test_the_first_sample_after_a_silence_is_answered_by_a_feed_only_while_still() -> None:
    m = fed()
    stream(m, 0.0, 2.0)
    assert sends(m.receive_state(state(4.0, vgz=-5))) == []  # sinking by itself: not fed
    m = fed()
    stream(m, 0.0, 2.0)
    assert sends(m.receive_state(state(4.0, h=0))) == []  # landed meanwhile


class _Keeper:
    """The vehicle's own keep-alive: ``battery?`` every KEEPALIVE_S from ``first_s``."""

    def __init__(self, drone: TelloDrone, first_s: float) -> None:
        self.drone = drone
        self.due_s = first_s
        self.pending: Future[Reply] | None = None

    def next_deadline_s(self) -> float:
        return self.due_s

    def step(self, now_s: float) -> None:
        if self.pending is None or self.pending.done():
            self.pending = self.drone.submit("battery?")
        self.due_s += KEEPALIVE_S


def _fly_through_outage(hover_rc_s: float | None) -> str | None:
    """A TT hovering on the lockstep path, kept alive by a ``battery?`` every 5 s; its link
    lost 4 s after one of them, for 13.5 s (three-stations seed 710's outage, 13.5 s from
    1.8 s after the last keep-alive), then restored. Returns why the drone landed itself."""
    from gcs.sitl.lockstep_edges import LockstepTransport
    from sim.lockstep.sitl import LockstepSwarm
    from sim.swarm import SwarmConfig

    clock = VirtualClock(25.0, start_s=0.0)
    net = DatagramNetwork(clock.now, seed=1)
    loop = Lockstep(clock, net)
    tp = LockstepTransport(net, clock)
    faults = FaultPlan(seed=1, link_loss_at_s=54.0, link_restore_at_s=67.5)
    swarm = LockstepSwarm(SwarmConfig(n=1, port=0, speed=25.0, seed=1, faults=faults,
                                      state_port=tp.state_port), clock, net)  # fmt: skip
    sim = swarm.drones[0]
    net.set_link(sim.address[0], "127.0.0.1", LinkProfile(latency_s=0.01))
    d = tp.drone(sim.address, replace(tp.config, hover_rc_s=hover_rc_s))
    for c in (swarm, tp):
        loop.add(c)
    up = [d.submit("command"), d.submit("takeoff")]
    assert loop.run_until(lambda: all(r.done() for r in up), 30.0)
    assert all(r.result().ok for r in up) and sim.model.flying
    loop.add(_Keeper(d, first_s=20.0))  # ..., 45, 50: the last one the drone gets before 54
    loop.run_until(None, 100.0 - clock.now())
    assert sim.record.received("battery?")  # the keeper's keep-alives got through
    return sim.model.auto_land_reason


def test_a_13_5_s_outage_is_ridden_out_by_the_hover_feed_not_by_the_keepalive_alone() -> None:
    assert _fly_through_outage(None) == "watchdog"  # 17.5 s unheard: landed on station
    assert _fly_through_outage(HOVER_RC_S) is None  # fed up to 1 s before: 14.5 s, still up
