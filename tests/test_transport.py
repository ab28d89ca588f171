"""The Tello transport against the SITL on loopback: real UDP, OS-assigned ports, fast clock.

Addresses: each test's SITL drones live in the block the ``loopback`` fixture hands it.
"""

from __future__ import annotations

import math
import socket
import threading
from typing import Any

import pytest

from bridge.discovery import candidate_range, scan, subnets_24
from bridge.transport import ReplyKind, TelloTransport, TransportError
from planner.clock import sim_clock
from planner.errors import SkylampError
from sim.faults import FaultPlan
from sim.server import SimDrone
from sim.swarm import Swarm, SwarmConfig
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback

SPEED = 20.0


def _swarm(tp: TelloTransport, n: int, first_ip: str, **kw: Any) -> Swarm:
    cfg = SwarmConfig(
        n=n, first_ip=first_ip, port=0, state_port=tp.state_port, speed=SPEED, seed=4, **kw
    )
    return Swarm.start(cfg, clock=tp.clock)


def _transport() -> TelloTransport:
    return TelloTransport("127.0.0.1", 0, 0, clock=sim_clock(SPEED))


def test_commands_replies_and_state_are_demultiplexed_per_drone(loopback: LoopbackBlock) -> None:
    with _transport() as tp, _swarm(tp, 3, loopback.ip(11), battery_pct=(90, 70, 50)) as swarm:
        drones = [tp.drone(d.address) for d in swarm.drones]
        futures = [d.submit("command") for d in drones]
        assert all(f.result(timeout=10).kind is ReplyKind.OK for f in futures)
        serials = [d.send("sn?").value for d in drones]
        assert serials == [d.serial for d in swarm.drones]
        for d, pct in zip(drones, (90, 70, 50), strict=True):
            s = d.wait_state(lambda s: s.battery_pct is not None, 10.0)
            assert s is not None and s.battery_pct is not None
            assert pct - 2 <= s.battery_pct <= pct
        r = drones[1].send("forward 1000")
        assert r.kind is ReplyKind.ERROR and r.text == "out of range"
        r = drones[1].send("hover")
        assert r.kind is ReplyKind.ERROR


def test_takeoff_move_land_and_the_sitl_ran_each_once(loopback: LoopbackBlock) -> None:
    with _transport() as tp, _swarm(tp, 1, loopback.ip(21)) as swarm:
        sim = swarm.drones[0]
        d = tp.drone(sim.address)
        assert d.send("command").ok
        r = d.send("takeoff")
        assert r.kind is ReplyKind.OK and r.replied_at_s is not None and r.sent_at_s is not None
        assert r.replied_at_s - r.sent_at_s >= 5.0
        assert d.send("up 50").ok
        assert d.send("cw 90").ok
        assert d.send("land").ok
        assert not sim.model.flying
        assert len(sim.record.motions("up 50")) == 1
        assert len(sim.record.motions("cw 90")) == 1


def test_lossy_link_completes_and_no_move_runs_twice(loopback: LoopbackBlock) -> None:
    faults = FaultPlan(seed=7, drop_command=0.2, drop_reply=0.3, drop_state=0.1)
    with _transport() as tp, _swarm(tp, 1, loopback.ip(31), faults=faults) as swarm:
        sim = swarm.drones[0]
        d = tp.drone(sim.address)
        d.keepalive = True
        assert d.send("command").ok
        # Level moves of 1 m and more: under an accelerated clock on a loaded CPU the state
        # stream has gaps of up to a second, which could hide a shorter level move entirely
        # (then it is assumed done rather than risk flying it twice).
        moves = ["takeoff", "up 40", "forward 100", "cw 45", "back 100", "ccw 45", "down 20"]
        for move in moves:
            r = d.send(move)
            assert r.ok, (move, r)
        assert d.send("land").ok
        for move in moves:
            assert len(sim.record.motions(move)) == 1, (move, sim.record.motions(move))
        # The faults really bit: some replies were lost and the matcher made up for them.
        assert any(rep.dropped for rep in sim.record.replies)


def test_keepalive_holds_a_hovering_drone_past_the_auto_land(loopback: LoopbackBlock) -> None:
    with _transport() as tp, _swarm(tp, 1, loopback.ip(41)) as swarm:
        sim = swarm.drones[0]
        d = tp.drone(sim.address)
        d.send("command")
        d.send("takeoff")
        d.keepalive = True
        t0 = tp.clock.now()
        assert not swarm.wait_for(lambda: not sim.model.flying, 40.0)  # 40 s > 15 s watchdog
        assert tp.clock.now() - t0 >= 40.0
        kept = [c for c in sim.record.received("battery?") if c.time_s > t0]
        assert len(kept) >= 3
        d.keepalive = False
        assert swarm.wait_for(lambda: not sim.model.flying, 40.0)  # now it lands itself


def test_stale_duplicate_replies_never_answer_the_next_command(loopback: LoopbackBlock) -> None:
    faults = FaultPlan(seed=3, duplicate_reply=1.0)
    with _transport() as tp, _swarm(tp, 1, loopback.ip(51), faults=faults) as swarm:
        d = tp.drone(swarm.drones[0].address)
        assert d.send("command").ok
        assert d.send("takeoff").ok
        assert d.send("forward 50").ok
        assert d.send("battery?").kind is ReplyKind.VALUE
        assert d.send("sn?").value == swarm.drones[0].serial
        assert d.send("back 50").ok
        assert d.send("land").ok
        assert d.dropped  # every reply came twice; the second copies were dropped
        assert len(swarm.drones[0].record.motions("back 50")) == 1


def test_a_drone_that_stops_answering_mid_move_is_not_sent_the_move_again(
    loopback: LoopbackBlock,
) -> None:
    """The link dies during a move: no reply, no state. Timeout, and the move is not repeated.
    (Plain firmware; a framed drone is sent the same index again, which is safe.)"""
    with _transport() as tp, _swarm(tp, 1, loopback.ip(61), hardware="TELLO") as swarm:
        sim = swarm.drones[0]
        _lose_the_link_halfway_through(sim, "forward 200")
        d = tp.drone(sim.address)
        assert d.send("command").ok
        assert d.send("takeoff").ok
        r = d.send("forward 200")
        assert r.kind is ReplyKind.TIMEOUT, r
        # The move started and the link died during it (the SITL's truth, not the reply).
        (move,) = sim.record.motions("forward 200")
        assert all(rep.dropped for rep in sim.record.replies if rep.command_index == move.index)
        # At most the travel copy (sent while the first would still fly, had it arrived:
        # docs/tello-link.md#plain-firmware-plausibility), never one after the timeout. The
        # SITL counts what reached its port, heard or lost with the link: the travel copy goes
        # when the state is late to show the onset, so on a loaded machine it may arrive (the
        # flying drone refuses it) where an idle one sends none. Not ``r.attempts``: a refused
        # copy sets it to ``max_motion_attempts`` to stop further copies (5, after 2 sends).
        sent = [c for c in sim.record if c.text == "forward 200"]
        assert len(sent) <= 2, (r, sent)


def _lose_the_link_halfway_through(sim: SimDrone, move: str) -> None:
    """Kill ``sim``'s link (nothing heard, nothing answered) halfway through ``move``, timed
    from the moment the SITL starts it. A fixed clock time raced the drone's progress: on a
    loaded machine the takeoff had not finished by then. This runs on the SITL's I/O thread,
    inside the datagram's delivery, so it holds whatever the load."""
    feed = sim.model.feed

    def feed_then_plan_the_loss(text: str, now_s: float, peer: Any = None) -> Any:
        sends = feed(text, now_s, peer)
        end_s = sim.model.next_end_s()
        if text.strip() == move and sim.link.plan.link_loss_at_s is None and end_s != math.inf:
            sim.link.plan = sim.link.plan.with_(link_loss_at_s=(now_s + end_s) / 2)
        return sends

    sim.model.feed = feed_then_plan_the_loss  # type: ignore[method-assign]


def test_two_transports_coexist_and_close_cleanly(loopback: LoopbackBlock) -> None:
    before = threading.active_count()
    with _transport() as a, _transport() as b:
        assert a.command_port != b.command_port
        pending = a.drone((loopback.ip(99), 9)).submit("battery?")
    assert pending.result(timeout=5).kind in (ReplyKind.CANCELLED, ReplyKind.TIMEOUT)
    assert threading.active_count() == before


def test_port_in_use_is_a_clear_error() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        with pytest.raises(TransportError, match="address already in use"):
            TelloTransport("127.0.0.1", port, 0)


def test_scan_finds_drones_by_serial_and_names_what_it_found(loopback: LoopbackBlock) -> None:
    with _transport() as tp, _swarm(tp, 2, loopback.ip(71)) as swarm:
        port = swarm.drones[0].address[1]
        # Each SITL drone has its own OS-assigned port; scan the two exact addresses plus empty
        # loopback neighbours.
        candidates = [d.address for d in swarm.drones] + candidate_range(loopback.ip(73), 3, port)
        found = scan(tp, candidates, 2, timeout_s=10.0)
        assert {f.serial for f in found} == {d.serial for d in swarm.drones}
        with pytest.raises(SkylampError, match=r"found 2 of 3") as info:
            scan(tp, candidates, 3, timeout_s=8.0)
        assert swarm.drones[0].serial in str(info.value)


def test_subnet_enumeration_is_pure() -> None:
    hosts = subnets_24([("192.168.10.2", "255.255.255.0"), ("10.0.0.5", "255.0.0.0")])
    assert len(hosts) == 253 and "192.168.10.1" in hosts and "192.168.10.2" not in hosts
    assert "192.168.10.0" not in hosts and "192.168.10.255" not in hosts


def test_late_replies_never_answer_the_next_command(loopback: LoopbackBlock) -> None:
    """Half the replies held back 4 s: a late `ok` must not answer the next move or read."""
    faults = FaultPlan(seed=5, delay_reply=0.5, delay_s=4.0)
    with _transport() as tp, _swarm(tp, 1, loopback.ip(81), faults=faults) as swarm:
        sim = swarm.drones[0]
        d = tp.drone(sim.address)
        assert d.send("command").ok
        moves = ["takeoff", "up 50", "forward 100", "cw 90", "back 100", "ccw 90", "down 30"]
        for move in moves:
            assert d.send(move).ok, move
            assert d.send("sn?").value == sim.serial
            b = d.send("battery?")
            assert b.kind is ReplyKind.VALUE and isinstance(b.value, int)
        assert d.send("land").ok
        for move in moves:
            assert len(sim.record.motions(move)) == 1, move
        assert d.dropped  # the late copies arrived and were dropped as stale


def test_a_failing_io_thread_completes_every_pending_command(loopback: LoopbackBlock) -> None:
    """A bug inside the I/O loop must fail callers, not leave them waiting forever."""
    with _transport() as tp:
        d = tp.drone((loopback.ip(98), 9))
        pending = d.submit("battery?")

        def broken(now_s: float) -> list:
            raise RuntimeError("matcher bug")

        d._matcher.tick = broken  # type: ignore[method-assign]
        tp._wake()
        reply = pending.result(timeout=30)
        assert reply.kind is ReplyKind.CANCELLED and "matcher bug" in reply.text
        assert isinstance(tp.error, RuntimeError)
        assert d.send("battery?").kind is ReplyKind.CANCELLED  # later ones fail at once too
