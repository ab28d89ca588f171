"""The SITL drones on the lockstep path: the same :class:`~sim.server.SimCore` (vehicle model,
heaps, fault links) as the UDP server, with each drone's command port an endpoint of a
:class:`~sim.lockstep.network.DatagramNetwork` instead of a socket.

It is a lockstep component: :meth:`LockstepSwarm.next_deadline_s` is now when a datagram is
waiting, else the next motion end, delayed reply or state packet; :meth:`LockstepSwarm.step`
feeds what arrived and serves what is due. Drones carry the same ``record``/``trace`` as on
the UDP path, so tests and the verdict judge both alike.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

from planner.clock import Clock
from sim.bodies import Bodies
from sim.lockstep.network import DatagramNetwork, Endpoint
from sim.server import STATE_BATCH_WALL_S, SimCore, SimDrone
from sim.swarm import SwarmConfig, booted_model, build_drones

__all__ = ["LockstepSwarm"]


class LockstepSwarm:
    """The drones of ``config`` bound on ``network``; add it to a :class:`~sim.lockstep.loop.
    Lockstep` loop. ``config.port`` 0 gives each drone the network's next free port."""

    def __init__(
        self,
        config: SwarmConfig,
        clock: Clock,
        network: DatagramNetwork,
        *,
        off: frozenset[int] = frozenset(),
    ) -> None:
        """``off``: the indices of drones left switched off (docs/tello-field.md#power-on):
        each keeps its address and its place on its pad, but its port is
        closed, it is not ticked and sends nothing until :meth:`switch_on`."""
        self.config = config
        self.clock = clock
        self._network = network
        self.off = set(off)
        # State packets due within the same window as on the UDP path are served together
        # (the same model behaviour as SimServer at this speed, and far fewer instants).
        self.core = SimCore(clock, state_early_s=STATE_BATCH_WALL_S * clock.speed, count_lag=False)
        self._dirty = False
        self._ports: list[tuple[SimDrone, Endpoint]] = []
        # The ports a datagram reached since the last step, by position in _ports: only
        # those are read (in _ports order, as reading every port in turn would).
        self._ready: list[int] = []
        for spec in build_drones(config, clock.now()):
            ep = network.bind(spec.address)
            ep.on_arrival = functools.partial(self._mark, len(self._ports))
            drone = SimDrone(spec.index, spec.serial, ep.address, spec.model, spec.link, ep)
            self.core.drones.append(drone)
            self._ports.append((drone, ep))
            if spec.index in self.off:
                ep.close()  # nobody listens there: what is sent to it is lost
        self.core.start_drones(clock.now(), self.off)
        self._scene = self.core.drones[0].model.scene if self.core.drones else None

    def switch_on(self, index: int) -> None:
        """Drone ``index``, left off, comes up now (booted): it opens its port and is served
        from here on, its battery, clock and heat starting now. A drone already on: nothing."""
        if index not in self.off:
            return
        self.off.discard(index)
        now = self.clock.now()
        drone = self.core.drones[index]
        ep = self._network.bind(drone.address)
        ep.on_arrival = functools.partial(self._mark, index)
        drone.sock = ep
        self._ports[index] = (drone, ep)
        self.core.switch_on(drone, booted_model(self.config, index, now, self._scene), now)

    def switch_off(self, index: int) -> None:
        """Drone ``index`` is switched off now (landed for good): its port closes, it is not
        ticked and sends nothing; its record and trace keep what it did. Already off:
        nothing."""
        if index in self.off:
            return
        self.off.add(index)
        drone, ep = self._ports[index]
        ep.close()
        self.core.switch_off(drone)

    @property
    def drones(self) -> list[SimDrone]:
        return self.core.drones

    @property
    def bodies(self) -> Bodies:
        """Collisions and downwash between the drones (:mod:`sim.bodies`)."""
        return self.core.bodies

    def _mark(self, port: int) -> None:
        self._dirty = True
        self._ready.append(port)

    def next_deadline_s(self) -> float:
        return -math.inf if self._dirty else self.core.next_deadline_s()

    def step(self, now_s: float) -> None:
        if self._dirty:
            self._dirty = False
            ready, self._ready = self._ready, []
            feed, ports = self.core.feed, self._ports
            for i in sorted(set(ready)):
                drone, ep = ports[i]
                while (got := ep.recvfrom()) is not None:
                    feed(drone, got[0], got[1])
        self.core.run_due()

    def stop(self) -> None:
        for drone in self.core.drones:
            drone.sock.close()

    @property
    def error(self) -> BaseException | None:
        return None  # an exception on the lockstep path propagates out of the loop instead

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        raise RuntimeError("LockstepSwarm.wait_for: run the Lockstep loop with this predicate")
