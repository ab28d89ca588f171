"""An in-memory datagram network for the lockstep path: UDP semantics, no sockets, seeded.

Endpoints are bound to ``(ip, port)`` addresses as sockets would be (port 0: the network picks
the next free ephemeral port, deterministically). A datagram sent from one endpoint to an
address is delivered after the directed link's latency, or lost, duplicated or held back so a
later one overtakes it, as :class:`LinkProfile` says; a datagram to an address nobody has
bound is lost, as UDP's is. Delivery is an event in time: the scheduler asks
:meth:`DatagramNetwork.next_deadline_s` and calls :meth:`DatagramNetwork.deliver_due`.

Determinism: each directed link ``(source address, destination address)`` draws from its own
generator seeded from the network's seed and the two addresses, so what one link loses never
depends on traffic elsewhere; ties in delivery time are broken by send order. Without
``reorder`` a link is FIFO (jitter never lets a datagram overtake an earlier one).

These are the network's faults (the Wi-Fi between station and drones); the SITL's own
:class:`~sim.faults.FaultPlan` faults (a drone dropping, delaying, doubling its replies) are
applied by the SITL on top, exactly as over real sockets.
"""

from __future__ import annotations

import heapq
import itertools
import random
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from planner.errors import SkylampError

__all__ = ["Address", "DatagramNetwork", "Endpoint", "LinkProfile", "NetworkStats"]

Address = tuple[str, int]
EPHEMERAL_PORT_FIRST = 40000


@dataclass(frozen=True)
class LinkProfile:
    """What one directed link does to datagrams. Times in simulated seconds, rates 0..1.

    A datagram takes ``latency_s`` plus a uniform draw in ``[0, jitter_s]``; a fraction
    ``loss`` is lost, ``duplicate`` arrives twice (the copy ``jitter_s`` later at most), and
    ``reorder`` is held back a further ``reorder_s`` so datagrams sent after it overtake it.
    """

    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("latency_s", "jitter_s", "reorder_s"):
            if not getattr(self, name) >= 0:
                raise SkylampError(f"link {name} must be >= 0 s, got {getattr(self, name)!r}")
        for name in ("loss", "duplicate", "reorder"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise SkylampError(
                    f"link {name} must be a fraction 0..1, got {getattr(self, name)!r}"
                )

    @property
    def ideal(self) -> bool:
        """Only a fixed latency: no draws needed."""
        return not (self.jitter_s or self.loss or self.duplicate or self.reorder)


@dataclass
class NetworkStats:
    sent: int = 0
    delivered: int = 0
    lost: int = 0  # by a link's loss
    duplicated: int = 0
    unreachable: int = 0  # nobody bound at the destination


class Endpoint:
    """A bound address: ``sendto`` onto the network, ``recvfrom`` what has arrived."""

    __slots__ = ("_net", "address", "_inbox", "closed", "on_arrival", "_links", "direct", "take",
                 "_last_to", "_last_link")  # fmt: skip

    def __init__(self, network: DatagramNetwork, address: Address) -> None:
        self._net = network
        self.address: Address = address
        self._inbox: deque[tuple[bytes, Address]] = deque()
        self.closed = False
        # Called when a datagram lands (the owner may note that it has work now).
        self.on_arrival: Callable[[], None] | None = None
        # This endpoint's links by destination (the network's own, looked up once each).
        self._links: dict[Address, _LinkState] = {}
        # Its owner reads it only in its own step, and no sender reads it: a datagram that
        # would be delivered at the very instant it is sent may land at once, without the
        # heap (the inbox, the arrival call and the counts are what deliver_due would make).
        self.direct = False
        # A direct endpoint's owner may take a datagram as it lands (True: taken, not
        # queued and no arrival call): only where taking it then is what reading it in
        # its own step would do.
        self.take: Callable[[bytes, Address], bool] | None = None
        # The destination of the last send and its link: most senders send to one address
        # over and over (a drone's state port), with the same tuple, so no hash of it.
        self._last_to: Address | None = None
        self._last_link: _LinkState | None = None

    @property
    def pending(self) -> bool:
        return bool(self._inbox)

    @property
    def inbox(self) -> deque[tuple[bytes, Address]]:
        """What has arrived and its sources, oldest first: a reader that takes many at once
        may pop them here (as :meth:`recvfrom` would, one by one)."""
        return self._inbox

    def sendto(self, data: bytes, to: Address) -> None:
        if self.closed:
            return
        if type(data) is not bytes:
            data = bytes(data)  # a bytearray the sender may reuse
        net = self._net
        link = self._last_link if to is self._last_to else None
        if link is None:
            link = self._links.get(to)
            if link is None:
                link = self._links[to] = net._link(self.address, to)
            self._last_to, self._last_link = to, link
        if link.rng is None:  # DatagramNetwork.send's fixed-latency path, written out here:
            # this runs for every datagram of a run (state packets, MAVLink, commands).
            now = net._now_s()
            stats = net.stats
            stats.sent += 1
            due = now + link.latency_s
            if due < link.last_due_s:
                due = link.last_due_s
            link.last_due_s = due
            heap = net._heap
            if due == now and (not heap or heap[0][0] > now):
                # Due now with nothing else due before it: deliver_due would hand it over
                # next, in this order, so a direct endpoint takes it at once. The link keeps
                # who is bound at its destination while nothing was bound or unbound since.
                if link.bound_at != net._binds:
                    link.dst, link.bound_at = net._bound.get(to), net._binds
                ep = link.dst
                if ep is not None and ep.direct:
                    stats.delivered += 1
                    if ep.take is not None and ep.take(data, self.address):
                        return
                    ep._inbox.append((data, self.address))
                    if ep.on_arrival is not None:
                        ep.on_arrival()
                    return
            heapq.heappush(heap, (due, next(net._seq), to, data, self.address))
        else:
            net._send_on(link, self.address, to, data)

    def recvfrom(self) -> tuple[bytes, Address] | None:
        """The oldest datagram that has arrived and its source, or None."""
        return self._inbox.popleft() if self._inbox else None

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._inbox.clear()
            self._net._unbind(self)

    def _arrive(self, data: bytes, src: Address) -> None:
        self._inbox.append((data, src))
        if self.on_arrival is not None:
            self.on_arrival()

    def __repr__(self) -> str:
        return f"Endpoint({self.address[0]}:{self.address[1]})"


class _LinkState:
    __slots__ = ("profile", "rng", "last_due_s", "latency_s", "dst", "bound_at")

    def __init__(self, profile: LinkProfile, rng: random.Random | None) -> None:
        self.profile = profile
        self.rng = rng
        self.last_due_s = -float("inf")
        self.latency_s = profile.latency_s
        # The endpoint bound at the destination as of the network's bind count bound_at
        # (-1: not looked up yet).
        self.dst: Endpoint | None = None
        self.bound_at = -1


class DatagramNetwork:
    """Every endpoint of a lockstep run and the datagrams in flight between them."""

    def __init__(
        self, now_s: Callable[[], float], *, seed: int = 0, default: LinkProfile | None = None
    ) -> None:
        self._now_s = now_s
        self.seed = seed
        self.default = default or LinkProfile()
        self._bound: dict[Address, Endpoint] = {}
        self._profiles: dict[tuple[str, str], LinkProfile] = {}
        self._links: dict[tuple[Address, Address], _LinkState] = {}
        self._heap: list[tuple[float, int, Address, bytes, Address]] = []
        self._seq = itertools.count()
        self._next_port = EPHEMERAL_PORT_FIRST
        self.stats = NetworkStats()
        self._binds = 0  # binds and unbinds so far (what a link's kept endpoint is as of)

    # -- topology

    def bind(self, address: Address) -> Endpoint:
        """An endpoint at ``address``; port 0 picks a free one. Raises if already bound."""
        ip, port = address[0], int(address[1])
        if port == 0:
            while (ip, self._next_port) in self._bound:
                self._next_port += 1
            port = self._next_port
            self._next_port += 1
        if (ip, port) in self._bound:
            raise SkylampError(f"lockstep network: {ip}:{port} is already bound")
        ep = Endpoint(self, (ip, port))
        self._bound[(ip, port)] = ep
        self._binds += 1
        return ep

    def set_link(self, src_ip: str, dst_ip: str, profile: LinkProfile) -> None:
        """Impair datagrams from ``src_ip`` to ``dst_ip`` (one direction); before traffic."""
        self._profiles[(src_ip, dst_ip)] = profile
        for key in [k for k in self._links if (k[0][0], k[1][0]) == (src_ip, dst_ip)]:
            del self._links[key]
        for ep in self._bound.values():  # their lookups of a link now gone
            ep._links.clear()
            ep._last_to = ep._last_link = None

    def _unbind(self, ep: Endpoint) -> None:
        if self._bound.get(ep.address) is ep:
            del self._bound[ep.address]
            self._binds += 1

    # -- traffic

    def send(self, src: Address, dst: Address, data: bytes) -> None:
        link = self._links.get((src, dst))
        if link is None:
            link = self._link(src, dst)
        if link.rng is None:
            now = self._now_s()
            self.stats.sent += 1
            due = max(now + link.latency_s, link.last_due_s)
            link.last_due_s = due
            heapq.heappush(self._heap, (due, next(self._seq), dst, data, src))
        else:
            self._send_on(link, src, dst, data)

    def _link(self, src: Address, dst: Address) -> _LinkState:
        """The directed link ``src`` -> ``dst``, made on its first datagram."""
        link = self._links.get((src, dst))
        if link is None:
            profile = self._profiles.get((src[0], dst[0]), self.default)
            rng = None if profile.ideal else random.Random(f"{self.seed}:{src}->{dst}")
            link = self._links[(src, dst)] = _LinkState(profile, rng)
        return link

    def _send_on(self, link: _LinkState, src: Address, dst: Address, data: bytes) -> None:
        """One datagram on an impaired link (one with a generator)."""
        now = self._now_s()
        self.stats.sent += 1
        p, rng = link.profile, link.rng
        assert rng is not None
        # Draw every number every time so one rate never shifts another's sequence.
        lost = rng.random() < p.loss
        dup = rng.random() < p.duplicate
        held = rng.random() < p.reorder
        jitter = rng.random() * p.jitter_s
        jitter2 = rng.random() * p.jitter_s
        if lost:
            self.stats.lost += 1
            return
        due = now + p.latency_s + jitter
        if held:
            due += p.reorder_s  # not FIFO-clamped: later datagrams overtake this one
        else:
            due = max(due, link.last_due_s)
            link.last_due_s = due
        heapq.heappush(self._heap, (due, next(self._seq), dst, data, src))
        if dup:
            self.stats.duplicated += 1
            heapq.heappush(self._heap, (due + jitter2, next(self._seq), dst, data, src))

    def next_deadline_s(self) -> float:
        return self._heap[0][0] if self._heap else float("inf")

    def deliver_due(self, now_s: float) -> int:
        """Hand every datagram due by ``now_s`` to its endpoint; returns how many arrived."""
        heap = self._heap
        if not heap or heap[0][0] > now_s:  # most calls (the loop asks after every step)
            return 0
        bound, stats, n = self._bound, self.stats, 0
        while heap and heap[0][0] <= now_s:
            _, _, dst, data, src = heapq.heappop(heap)
            ep = bound.get(dst)
            if ep is None:
                stats.unreachable += 1
                continue
            ep._inbox.append((data, src))  # Endpoint._arrive, written out
            stats.delivered += 1
            n += 1
            if ep.on_arrival is not None:
                ep.on_arrival()
        return n
