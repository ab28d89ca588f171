"""The lockstep scheduler: run every component that is due, then jump the clock to the next
deadline any of them (or the network) reports. One thread, no sleeping, no wall clock.

A component is anything with ``next_deadline_s() -> float`` (``inf``: nothing scheduled; a
value at or before now: it has work now, e.g. a datagram waiting in its endpoint) and
``step(now_s)``. Components run in the order they were added, every round, so a run is a pure
function of its inputs. A round in which something ran is followed by another at the same
instant (a reply one component produced is consumed by the next at once, through the
network's latency); only when nothing is due does time move.

``pace`` (simulated seconds per wall second) makes the loop wait for the wall before each jump
so a person can watch a dashboard; it changes when things happen on the wall and nothing
else. A component that reports itself due but does nothing about it would spin for ever at
one instant: after ``max_spins`` rounds without time moving the loop raises, naming it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol

from sim.lockstep.clock import ClockError, VirtualClock
from sim.lockstep.network import DatagramNetwork

__all__ = ["Component", "Lockstep"]

MAX_SPINS = 10_000


class Component(Protocol):
    def next_deadline_s(self) -> float:
        """When this component next needs :meth:`step` (``inf``: not until something arrives)."""

    def step(self, now_s: float) -> None:
        """Do everything due at ``now_s``."""


class Lockstep:
    """Drives components on one :class:`VirtualClock` and one :class:`DatagramNetwork`."""

    def __init__(
        self,
        clock: VirtualClock,
        network: DatagramNetwork | None = None,
        *,
        pace: float | None = None,
        max_spins: int = MAX_SPINS,
    ) -> None:
        if pace is not None and not pace > 0:
            raise ValueError(f"pace must be > 0, got {pace!r}")
        self.clock = clock
        self.network = network
        self.pace = pace
        self.max_spins = max_spins
        self._components: list[Component] = []
        # Each component's two bound methods, in the same order (looked up once, not twice
        # per component per round); changed in place, as the component list is.
        self._calls: list[tuple[Callable[[], float], Callable[[float], None]]] = []
        self._changes = 0  # adds and removes (a run_until round's positions hold across none)
        self.rounds = 0  # rounds in which something ran (a cost figure for the bench)
        self.jumps = 0
        self._wall0: float | None = None
        self._sim0 = 0.0

    def add(self, component: Component) -> None:
        self._components.append(component)
        self._calls.append((component.next_deadline_s, component.step))
        self._changes += 1

    def remove(self, component: Component) -> None:
        if component in self._components:
            del self._calls[self._components.index(component)]
            self._components.remove(component)
            self._changes += 1

    def next_deadline_s(self) -> float:
        due = self.network.next_deadline_s() if self.network is not None else math.inf
        for c in self._components:
            t = c.next_deadline_s()
            if t < due:
                due = t
        return due

    def run_until(self, predicate: Callable[[], bool] | None, timeout_s: float) -> bool:
        """Run until ``predicate()`` holds (checked after every round) or ``timeout_s``
        simulated seconds pass; returns the predicate's last value (False on a timeout with
        no predicate, True if nothing is left to do and no predicate was given)."""
        clock, net, comps, calls = self.clock, self.network, self._components, self._calls
        deliver = net.deliver_due if net is not None else _nothing_arrives
        # The network's own heap (changed in place, never replaced): most rounds and steps
        # have nothing due, and deliver_due would return 0 at once; asked here, no call.
        heap = net._heap if net is not None else []
        end_s = clock.now() + timeout_s
        spins = 0
        # The round after one in which something ran is at the same instant. The components
        # asked after the last one that ran gave answers nothing has changed since (no step
        # ran; deliveries follow steps), so that round asks only the first `stale` and takes
        # the rest's earliest (`rest_due`) as it was, unless one of the first runs again:
        # the same steps in the same order, fewer questions (most rounds follow the SITL and
        # the transport, the first two). A jump in time or a datagram makes every one stale.
        stale, rest_due = len(calls), math.inf
        while True:
            if predicate is not None and predicate():
                return True
            now = clock.now()
            changes = self._changes
            ran = bool(heap) and heap[0][0] <= now and deliver(now) > 0
            if ran:
                stale = len(calls)
            due = math.inf  # the earliest among the components asked after the last step
            last = -1
            for i, (next_deadline_s, step) in enumerate(calls):
                if i >= stale and last < 0:
                    if rest_due < due:
                        due = rest_due
                    break
                t = next_deadline_s()
                if t <= now:
                    step(now)
                    ran, last, due = True, i, math.inf
                    # What it sent with no latency reaches the components after it in this
                    # same round (the stack is ordered downstream: drones first).
                    if heap and heap[0][0] <= now:
                        deliver(now)
                elif t < due:
                    due = t
            if ran:
                stale, rest_due = (last + 1, due) if changes == self._changes else (len(calls), 0.0)
                self.rounds += 1
                spins += 1
                if spins > self.max_spins:
                    stuck = [type(c).__name__ for c in comps if c.next_deadline_s() <= now]
                    raise ClockError(f"lockstep: stuck at t={now:.6f}: {', '.join(stuck)} due "
                                     "but makes no progress")  # fmt: skip
                continue
            spins = 0
            stale = len(calls)
            t = heap[0][0] if heap and heap[0][0] < due else due  # min(due, the network's)
            if t <= now:
                continue  # the network has something due now
            if t > end_s or not math.isfinite(t):
                if math.isfinite(end_s):
                    self._wait_wall(end_s)
                    clock.advance_to(end_s)
                return predicate() if predicate is not None else not math.isfinite(t)
            if self.pace is not None:
                self._wait_wall(t)
            clock.advance_to(t)
            self.jumps += 1

    def _wait_wall(self, t_s: float) -> None:
        if self.pace is None:
            return
        if self._wall0 is None:
            self._wall0, self._sim0 = time.perf_counter(), self.clock.now()
        ahead = self._wall0 + (t_s - self._sim0) / self.pace - time.perf_counter()
        if ahead > 0:
            time.sleep(ahead)


def _nothing_arrives(now_s: float) -> int:
    return 0
