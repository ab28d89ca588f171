"""The bridge's Tello traffic the field does not need. The vehicle's keep-alive counts from the
last datagram the transport sent its Tello, so a hovering drone fed one ``rc 0 0 0 0`` a second
by the transport gets no ``battery?`` (four framed copies and four answers, with nothing in them
the state's ``bat`` does not say), and one fed nothing (a state gap pauses the feed) still gets
it KEEPALIVE_S after the last send (docs/tello-link.md#what-needs-a-datagram). A Tello gone
silent on its pad, disarmed (switched off by the crew) costs what one never heard costs: the
heartbeat alone, once the loss is told (docs/bridge.md#a-tello-gone-silent-on-its-pad)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.vehicle import HOVER_RC_S, KEEPALIVE_S, Vehicle
from gcs.link.telemetry import AIRCRAFT_SENSORS
from sim.lockstep.clock import VirtualClock
from sim.lockstep.loop import Lockstep
from sim.lockstep.network import DatagramNetwork, LinkProfile
from tests.test_bridge_deadlines import Drive
from tests.test_bridge_vehicle import HOME, state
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


def _recorded(d: Drive) -> list[tuple[float, Any]]:
    """Every message ``d``'s vehicle sends, with its time."""
    msgs: list[tuple[float, Any]] = []
    out = d._out

    def keep(outs: list[Any]) -> None:
        msgs.extend((d.t, o.msg) for o in outs)
        out(outs)

    d._out = keep  # type: ignore[method-assign]
    return msgs


def test_a_tello_gone_silent_on_its_pad_gets_the_heartbeat_alone_once_the_loss_is_told() -> None:
    """Switched off by the crew on its pad (the station's `switch_off` cue): the loss is told
    (a WARNING, the heartbeat CRITICAL, one SYS_STATUS with the unhealthy bits), then the
    vehicle sends its heartbeat alone, as one never heard, and keeps asking for `command`;
    when the Tello is back every stream goes again."""
    v = Vehicle(1, HOME, clock_speed=25.0)
    d = Drive(v, lambda t: (0 if t < 40.0 or t >= 200.0 else -1, 90))
    msgs = _recorded(d)
    d.run_deadlines(199.9, {})
    lost_s = next(t for t, msg in msgs if msg.get_type() == "STATUSTEXT")
    # 1.5 s of wall time at 25x after the last packet (LINK_LOSS_WALL_S), at a ground sample.
    assert 39.9 + 37.5 <= lost_s <= 39.9 + 37.5 + 1.0
    (text,) = [msg for _, msg in msgs if msg.get_type() == "STATUSTEXT"]
    assert (text.severity, text.text) == (m.MAV_SEVERITY_WARNING, "Tello link lost")
    after = [(t, msg) for t, msg in msgs if t >= lost_s]
    told = [(t, msg) for t, msg in after if msg.get_type() == "SYS_STATUS"]
    assert len(told) == 1 and not told[0][1].onboard_control_sensors_health & AIRCRAFT_SENSORS
    later = {msg.get_type() for t, msg in after if t > told[0][0]}
    assert later == {"HEARTBEAT"}
    beats = [msg for t, msg in after if msg.get_type() == "HEARTBEAT"]
    assert len(beats) >= 120 and {b.system_status for b in beats} == {m.MAV_STATE_CRITICAL}
    assert [t for t, text in d.sdk if t > lost_s and text == "command"]  # still asked for
    d.run_deadlines(202.0, {}, start_s=200.0)
    back = {msg.get_type() for t, msg in msgs if t >= 200.0}
    assert {"SYS_STATUS", "BATTERY_STATUS", "EXTENDED_SYS_STATE"} <= back
    assert "Tello link regained" in v.statustexts and v.link_ok


def test_a_tello_lost_in_the_air_keeps_every_stream_and_is_critical() -> None:
    v = _hovering_vehicle()  # flying its mission at speed 1, the last state at 4.0 s
    msgs: list[tuple[float, Any]] = []
    t = 4.0
    while t < 20.0:
        t = round(t + 0.1, 6)
        msgs += [(t, o.msg) for o in v.tick(t, t)]
        v.take_sdk()
    (text,) = [msg for _, msg in msgs if msg.get_type() == "STATUSTEXT"]
    assert (text.severity, text.text) == (m.MAV_SEVERITY_CRITICAL, "Tello link lost")
    late = {msg.get_type() for t, msg in msgs if t > 12.0}
    assert {"HEARTBEAT", "SYS_STATUS", "BATTERY_STATUS", "GLOBAL_POSITION_INT"} <= late
