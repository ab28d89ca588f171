"""The lockstep core: a virtual clock that jumps to deadlines, a seeded in-memory network."""

from __future__ import annotations

import math
from typing import Any

import pytest

from planner.clock import Clock
from planner.errors import SkylampError
from sim.lockstep.clock import ClockError, VirtualClock
from sim.lockstep.loop import Lockstep
from sim.lockstep.network import DatagramNetwork, LinkProfile, NetworkStats

pytestmark = pytest.mark.core


class Timer:
    """A component that wants to run every ``period_s`` and records when it ran."""

    def __init__(self, clock: VirtualClock, period_s: float) -> None:
        self.period_s = period_s
        self.due_s = clock.now() + period_s
        self.ran: list[float] = []

    def next_deadline_s(self) -> float:
        return self.due_s

    def step(self, now_s: float) -> None:
        self.ran.append(now_s)
        self.due_s = now_s + self.period_s


def test_virtual_clock_moves_only_forward_and_refuses_to_block() -> None:
    clock = VirtualClock(speed=25.0, start_s=1000.0)
    assert isinstance(clock, Clock)
    assert clock.now() == 1000.0 and clock.speed == 25.0
    clock.advance_to(1002.5)
    clock.advance_to(1001.0)  # a deadline already past leaves time where it is
    assert clock.now() == 1002.5
    with pytest.raises(ClockError, match="sleep"):
        clock.sleep(1.0)
    with pytest.raises(ClockError):
        clock.advance_to(math.inf)


def test_loop_jumps_to_the_earliest_deadline_of_any_component() -> None:
    clock = VirtualClock(start_s=5.0)
    loop = Lockstep(clock)
    fast, slow = Timer(clock, 0.3), Timer(clock, 1.0)
    loop.add(fast)
    loop.add(slow)
    assert loop.run_until(None, 2.0) is False  # time ran out, work remains
    assert clock.now() == 7.0
    assert slow.ran == pytest.approx([6.0, 7.0])
    assert fast.ran == pytest.approx([5.3 + 0.3 * k for k in range(6)])
    # Only deadlines were visited: no polling between them.
    assert loop.jumps == len(set(fast.ran) | set(slow.ran))


class _Asked(Timer):
    """A Timer that counts the loop's questions and, when it runs, may make another
    component due at once (a later component waking an earlier one, as the bridge's
    submit does the transport)."""

    def __init__(self, clock: VirtualClock, period_s: float, wakes: Timer | None = None) -> None:
        super().__init__(clock, period_s)
        self.asked = 0
        self.wakes = wakes

    def next_deadline_s(self) -> float:
        self.asked += 1
        return self.due_s

    def step(self, now_s: float) -> None:
        super().step(now_s)
        if self.wakes is not None:
            self.wakes.due_s = now_s  # due now: must run in this instant's next round


def test_the_round_after_a_step_asks_only_up_to_the_last_that_ran() -> None:
    """At one instant, what was asked after the last component that ran has not changed:
    the next round asks the rest again only if an earlier one runs (and then all of them)."""
    clock = VirtualClock()
    loop = Lockstep(clock)
    first = _Asked(clock, 1.0)
    waker = _Asked(clock, 2.5, wakes=first)  # wakes `first` (before it) when it runs
    tail = _Asked(clock, 100.0)
    for c in (first, waker, tail):
        loop.add(c)
    loop.run_until(None, 5.0)
    assert first.ran == pytest.approx([1.0, 2.0, 2.5, 3.5, 4.5, 5.0])  # woken at 2.5 and 5
    assert waker.ran == pytest.approx([2.5, 5.0])
    assert loop.rounds == 8  # 1, 2, 3.5, 4.5: first runs; 2.5, 5: the waker, then first
    # `first` is asked every round (15: the start's, each instant's rounds and its quiet
    # one); `tail`, after both, not in a quiet round that follows a step (9, not 15).
    assert (first.asked, tail.asked) == (15, 9)


def test_loop_stops_when_the_predicate_holds() -> None:
    clock = VirtualClock()
    loop = Lockstep(clock)
    t = Timer(clock, 0.5)
    loop.add(t)
    assert loop.run_until(lambda: len(t.ran) == 3, 100.0)
    assert clock.now() == 1.5


def test_a_component_due_for_ever_is_reported_not_spun_on() -> None:
    class Stuck:
        def next_deadline_s(self) -> float:
            return 0.0

        def step(self, now_s: float) -> None:
            pass

    loop = Lockstep(VirtualClock(), max_spins=50)
    loop.add(Stuck())
    with pytest.raises(ClockError, match="Stuck"):
        loop.run_until(None, 1.0)


def _net(seed: int = 0, profile: LinkProfile | None = None) -> tuple[VirtualClock, DatagramNetwork]:
    clock = VirtualClock()
    return clock, DatagramNetwork(clock.now, seed=seed, default=profile)


def _send_many(profile: LinkProfile, seed: int, n: int = 400) -> list[tuple[float, bytes]]:
    clock, net = _net(seed, profile)
    a, b = net.bind(("127.0.0.1", 0)), net.bind(("127.0.0.11", 8889))
    got: list[tuple[float, bytes]] = []
    b.on_arrival = lambda: got.append((clock.now(), b.recvfrom()[0]))  # type: ignore[index]
    for i in range(n + 1000):
        while net.next_deadline_s() <= i * 0.01:
            clock.advance_to(net.next_deadline_s())
            net.deliver_due(clock.now())
        clock.advance_to(i * 0.01)
        if i < n:
            a.sendto(str(i).encode(), b.address)
    assert not math.isfinite(net.next_deadline_s())
    return got


def test_ideal_link_delivers_everything_in_order_after_the_latency() -> None:
    got = _send_many(LinkProfile(latency_s=0.002), seed=1, n=50)
    assert [int(d) for _, d in got] == list(range(50))
    assert [t for t, _ in got] == pytest.approx([i * 0.01 + 0.002 for i in range(50)])


def test_faulty_link_loses_doubles_and_reorders_at_its_rates_reproducibly() -> None:
    profile = LinkProfile(latency_s=0.001, jitter_s=0.02, loss=0.2, duplicate=0.1, reorder=0.1)
    got = _send_many(profile, seed=7)
    order = [int(d) for _, d in got]
    distinct = set(order)
    assert 0.7 < len(distinct) / 400 < 0.9  # ~20 % lost
    assert 0.05 < (len(order) - len(distinct)) / len(distinct) < 0.15  # ~10 % doubled
    overtaken = sum(1 for i in range(1, len(order)) if order[i] < order[i - 1])
    assert overtaken > 10
    # Same seed: the same datagrams lost, doubled and late, at the same instants.
    assert _send_many(profile, seed=7) == got
    assert _send_many(profile, seed=8) != got


def test_jitter_without_reorder_keeps_a_link_fifo() -> None:
    got = _send_many(LinkProfile(latency_s=0.0, jitter_s=0.05), seed=3, n=200)
    assert [int(d) for _, d in got] == list(range(200))


def test_links_are_directed_and_independent() -> None:
    clock, net = _net(seed=2)
    net.set_link("127.0.0.1", "127.0.0.11", LinkProfile(loss=1.0))
    station, drone = net.bind(("127.0.0.1", 0)), net.bind(("127.0.0.11", 8889))
    station.sendto(b"command", drone.address)
    drone.sendto(b"ok", station.address)
    clock.advance_to(1.0)
    net.deliver_due(clock.now())
    assert drone.recvfrom() is None
    assert station.recvfrom() == (b"ok", ("127.0.0.11", 8889))
    assert net.stats.lost == 1


def test_bind_and_unreachable_behave_like_udp() -> None:
    clock, net = _net()
    a = net.bind(("127.0.0.1", 0))
    assert a.address == ("127.0.0.1", 40000)
    assert net.bind(("127.0.0.1", 0)).address == ("127.0.0.1", 40001)
    with pytest.raises(SkylampError, match="already bound"):
        net.bind(("127.0.0.1", 40000))
    a.sendto(b"x", ("127.0.0.99", 1))
    clock.advance_to(1.0)
    net.deliver_due(clock.now())
    assert net.stats.unreachable == 1
    with pytest.raises(SkylampError, match="loss"):
        LinkProfile(loss=1.5)


class _DeadlineWitness:
    """A component after the transport that, each round the loop polls it, checks the
    transport's cached deadline against every matcher's own (it never needs to run)."""

    def __init__(self, transport: object) -> None:
        self.tp = transport
        self.checks = 0

    def next_deadline_s(self) -> float:
        tp = self.tp
        cached = tp.next_deadline_s()  # type: ignore[attr-defined]
        if cached != -math.inf:  # (-inf: a datagram waits in its endpoint)
            fresh = [d._matcher.next_deadline_s() for d in tp.drones]  # type: ignore[attr-defined]
            assert cached == min((t for t in fresh if t is not None), default=math.inf)
            self.checks += 1
        return math.inf

    def step(self, now_s: float) -> None:
        raise AssertionError("never due")


def test_the_transports_cached_deadline_is_every_matchers_own_through_a_lossy_flight() -> None:
    """The lockstep transport keeps each matcher's deadline until it next feeds that matcher
    (most packets are repeats an idle matcher takes without moving it): through takeoffs,
    moves, lost replies and keep-alives it must always be what the matchers say."""
    from gcs.sitl.lockstep_edges import LockstepTransport
    from sim.lockstep.sitl import LockstepSwarm
    from sim.swarm import SwarmConfig

    clock = VirtualClock(25.0, start_s=100.0)
    net = DatagramNetwork(clock.now, seed=3)
    loop = Lockstep(clock, net)
    tp = LockstepTransport(net, clock)
    swarm = LockstepSwarm(SwarmConfig(n=2, port=0, speed=25.0, seed=3,
                                      state_port=tp.state_port), clock, net)  # fmt: skip
    for d in swarm.drones:
        net.set_link(d.address[0], "127.0.0.1", LinkProfile(loss=0.2, latency_s=0.01))
    witness = _DeadlineWitness(tp)
    for c in (swarm, tp, witness):
        loop.add(c)
    drones = [tp.drone(d.address) for d in swarm.drones]
    drones[0].keepalive = True
    replies = [d.submit(c) for d in drones for c in ("command", "takeoff", "forward 100", "land")]
    assert loop.run_until(lambda: all(r.done() for r in replies), 200.0)
    loop.run_until(None, 20.0)  # on the pads: repeats, keep-alives
    assert witness.checks > 500
    assert sum(len(d.record.motions("forward 100")) for d in swarm.drones) <= 2


def _transport_flight(long_way: bool) -> tuple[list[object], object, int]:
    """Two drones flown through the lockstep transport (lost state packets, a keep-alive);
    every matcher's view of its drone every 0.05 s, and the SITL records."""
    from gcs.sitl.lockstep_edges import LockstepTransport
    from sim.faults import FaultPlan
    from sim.lockstep.sitl import LockstepSwarm
    from sim.swarm import SwarmConfig

    class LongWay(LockstepTransport):
        def __init__(self, *a: Any, **k: Any) -> None:
            super().__init__(*a, **k)
            # every state datagram through the heap, the inbox and _on_state
            self._state.direct, self._state.take = False, None

        def _on_states(self, inbox: Any) -> None:
            while inbox:
                self._on_state(*inbox.popleft())

    clock = VirtualClock(25.0, start_s=100.0)
    net = DatagramNetwork(clock.now, seed=5)
    loop = Lockstep(clock, net)
    tp = (LongWay if long_way else LockstepTransport)(net, clock)
    slow_replies = FaultPlan(seed=5, delay_reply=0.7, delay_s=4.0)  # busy, then late replies
    swarm = LockstepSwarm(SwarmConfig(n=2, port=0, speed=25.0, seed=5, faults=(slow_replies, None),
                                      state_port=tp.state_port), clock, net)  # fmt: skip
    net.set_link(swarm.drones[1].address[0], "127.0.0.1", LinkProfile(loss=0.2))
    for c in (swarm, tp):
        loop.add(c)
    taken = [0]
    if not long_way:
        take = tp._take_state

        def counted(data: bytes, src: tuple[str, int]) -> bool:
            ok = take(data, src)
            taken[0] += ok
            return ok

        tp._state.take = counted
    drones = [tp.drone(d.address) for d in swarm.drones]
    drones[0].keepalive = True
    script = ["command", "takeoff", "battery?", "forward 100", "battery?", "land"]
    for d in drones:
        for text in script + ["battery?"] * 6:  # late replies to an idle matcher
            d.submit(text)
    seen: list[object] = []
    for _ in range(1600):  # 80 s: the flight, then on the pads (repeats, keep-alives)
        loop.run_until(None, 0.05)
        for d in tp.drones:
            m = d._matcher
            seen.append((clock.now(), m.last_state, m._seen_s, m.battery_pct, m.state,
                         m.next_deadline_s()))  # fmt: skip
    records = [(d.record.commands, d.record.replies, list(d.trace)) for d in swarm.drones]
    return seen, records, taken[0]


def test_the_transports_quick_repeats_leave_every_matcher_as_the_long_way_would() -> None:
    # LockstepTransport takes an idle matcher's repeats as they land (_take_state) or from
    # its inbox (_on_states), without _on_state's lock and calls: after every step each
    # matcher must be as _on_state leaves it, and the SITL must fly the same.
    quick, slow = _transport_flight(False), _transport_flight(True)
    assert quick[2] > 50  # repeats taken as they landed
    assert quick[:2] == slow[:2]


def _direct_run(direct: bool) -> tuple[list[tuple[list[object], int]], NetworkStats]:
    """Three senders to one endpoint at shared instants: a zero-latency ideal link, a lossy
    one with no delay (its datagrams go through the heap, due at once) and a slow one; what
    the endpoint holds after each instant's delivery, and the counts."""
    clock, net = _net(seed=2)
    dst = net.bind(("127.0.0.1", 9000))
    dst.direct = direct
    net.set_link("127.0.0.3", "127.0.0.1", LinkProfile(loss=0.3))
    net.set_link("127.0.0.4", "127.0.0.1", LinkProfile(latency_s=0.05))
    senders = [net.bind((f"127.0.0.{i}", 8889)) for i in (2, 3, 4)]
    arrivals = [0]
    dst.on_arrival = lambda: arrivals.__setitem__(0, arrivals[0] + 1)
    seen: list[tuple[list[object], int]] = []
    for k in range(200):
        clock.advance_to(k * 0.02)
        net.deliver_due(clock.now())
        for j in (k % 3, (k + 1) % 3, k % 2):
            senders[j].sendto(f"{k}:{j}".encode(), dst.address)
        net.deliver_due(clock.now())
        seen.append((list[object](dst.inbox), arrivals[0]))
        if k % 5 == 0:
            while dst.recvfrom() is not None:
                pass
    return seen, net.stats


def test_a_direct_endpoint_holds_what_deliver_due_would_hand_it_in_the_same_order() -> None:
    # Endpoint.direct: a datagram due the instant it is sent, with nothing due before it,
    # lands at once instead of through the heap.
    quick, slow = _direct_run(True), _direct_run(False)
    assert quick == slow
    assert slow[1].lost > 0 and len({len(s[0]) for s in slow[0]}) > 3


def _rebind_run(forget: bool) -> tuple[list[list[list[bytes]]], NetworkStats]:
    """One sender to one address while what is bound there changes (a direct endpoint,
    nobody, another direct endpoint, a plain one) and its link is impaired after traffic;
    what each endpoint holds after each send and after each delivery. ``forget``: the
    sender's last link and every link's endpoint looked up again at every send (the long
    way)."""
    clock, net = _net(seed=5)
    src = net.bind(("127.0.0.2", 8889))
    to = ("127.0.0.1", 9000)
    got: list[list[list[bytes]]] = []
    holders: list[Any] = []

    def bind(direct: bool) -> None:
        ep = net.bind(to)
        ep.direct = direct
        holders.append(ep)

    for k in range(50):
        clock.advance_to(k * 0.01)
        if k == 0:
            bind(True)
        elif k == 10:
            holders[-1].close()
        elif k == 15:
            bind(True)
        elif k == 25:
            holders[-1].close()
            bind(False)
        elif k == 35:
            net.set_link("127.0.0.2", "127.0.0.1", LinkProfile(loss=0.5))
        if forget:
            src._last_to = src._last_link = None
            for link in net._links.values():
                link.bound_at = -1
        src.sendto(f"{k}".encode(), to)
        got.append([[bytes(d) for d, _ in ep.inbox] for ep in holders])
        net.deliver_due(clock.now())
        got.append([[bytes(d) for d, _ in ep.inbox] for ep in holders])
    return got, net.stats


def test_a_senders_kept_link_and_endpoint_follow_binds_closes_and_new_links() -> None:
    # Endpoint.sendto keeps its last destination's link, and the link the endpoint bound
    # there as of the network's bind count: against looking both up at every send.
    quick, slow = _rebind_run(False), _rebind_run(True)
    assert quick == slow
    got, stats = quick
    assert got[2 * 9][0] == [str(k).encode() for k in range(10)]  # direct: before delivery
    assert got[2 * 24][1] == [str(k).encode() for k in range(15, 25)]
    assert got[2 * 25][2] == [] and got[2 * 25 + 1][2] == [b"25"]  # plain: on delivery
    assert got[-1][2][:10] == [str(k).encode() for k in range(25, 35)]
    assert stats.unreachable == 5 and 0 < stats.lost < 15  # nobody there; then the loss
