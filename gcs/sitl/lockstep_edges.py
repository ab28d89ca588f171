"""The bridge's edges on the lockstep path: the Tello transport and the MAVLink links over
endpoints of a :class:`~sim.lockstep.network.DatagramNetwork` instead of UDP sockets.

:class:`LockstepTransport` is the transport's shared per-step core
(:class:`~bridge.transport.TransportCore`: matchers, replies, state, futures) with two
endpoints (command and state port) and no thread; it is a lockstep component.
:class:`EndpointConn` stands where a pymavlink connection stands in a
:class:`~bridge.mavlink_link.Link` (``recv``/``write``/``fd``/``close``), so MAVLink frames
are packed and parsed by pymavlink exactly as on a socket link. A ``lockstep:`` link answers
the peer it last heard from, as a ``udpin:`` one does.

It lives in ``gcs/``, not ``bridge/``, because it joins the bridge to the simulator's network
and the bridge (the hardware path) never imports ``sim``.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from bridge.tello_protocol import MatcherConfig
from bridge.transport import Address, TransportCore
from planner.clock import Clock
from sim.lockstep.network import DatagramNetwork, Endpoint

__all__ = ["EndpointConn", "LockstepTransport"]


class LockstepTransport(TransportCore):
    """The Tello transport bound on ``network`` at ``local_ip`` (command and state ports)."""

    def __init__(
        self,
        network: DatagramNetwork,
        clock: Clock,
        *,
        local_ip: str = "127.0.0.1",
        command_port: int = 0,
        state_port: int = 0,
        config: MatcherConfig | None = None,
    ) -> None:
        super().__init__(clock, config)
        self._cmd = network.bind((local_ip, command_port))
        self._state = network.bind((local_ip, state_port))
        self.local_ip = local_ip
        self.command_port = self._cmd.address[1]
        self.state_port = self._state.address[1]
        self._arrived = False  # a datagram waits in an endpoint (set by the network)
        self._cmd.on_arrival = self._state.on_arrival = self._mark
        # Only the drones send to the state port and only step reads it: what they send at
        # an instant may land at once (sim.lockstep.network.Endpoint.direct), and an idle
        # matcher's repeat be taken as it lands (_take_state).
        self._state.direct = True
        self._state.take = self._take_state
        self._cmd_inbox, self._state_inbox = self._cmd.inbox, self._state.inbox

    def _mark(self) -> None:
        self._arrived = True

    def _send_datagram(self, data: bytes, address: Address) -> None:
        self._cmd.sendto(data, address)

    def next_deadline_s(self) -> float:
        # Asked every lockstep round. The core caches each matcher's deadline until it next
        # feeds that matcher, and their earliest; one thread, so no lock to read it.
        if self._arrived:
            return -math.inf
        due = self._due_min
        return due if due is not None else self._matchers_due_s()

    def step(self, now_s: float) -> None:
        self._arrived = False  # (drained below; nothing arrives during a step)
        # A network source is already an (ip, int port) tuple, as the core keys its drones.
        recv = self._cmd.recvfrom
        while (got := recv()) is not None:
            self._on_reply(got[0], got[1])
        inbox = self._state.inbox
        if inbox:
            self._on_states(inbox)
        # (One thread: the core's cached earliest read as next_deadline_s reads it; tick_due
        # would find nothing due before it.)
        due = self._due_min
        if due is None or due <= now_s:
            self.tick_due(now_s)

    def _take_state(self, data: bytes, src: Address) -> bool:
        """A state datagram as it lands, in the drones' step: taken now if it is a repeat
        an idle matcher takes with nobody to tell, as step would take it this round.

        It lands directly only when the network has nothing else due now (Endpoint.direct),
        so no reply of this drone sent earlier in the step waits to be read before it; a
        drone sends nothing after its state packet in the same step; the other drones'
        datagrams touch other matchers; nothing reads this one before step. (Nothing
        waiting in either port is checked too.) False: queued as any datagram, nothing
        changed."""
        # (Most datagrams of a run come here: the ports' deques are held, not looked up.)
        if self._cmd_inbox or self._state_inbox or self._listeners:
            return False
        d = self._drones.get(src)
        if d is None or d._state_waiters or data != d._raw_state:
            return False
        last = d._last_parsed
        return last is not None and d._matcher.take_repeat(last.at(self.clock.now()))

    def _on_states(self, inbox: deque[tuple[bytes, Address]]) -> None:
        """``_on_state`` for every state datagram waiting, oldest first. A repeat an idle
        matcher takes, with nobody to tell, is taken here as ``_on_state`` would take it,
        without its lock (one thread) or its calls: most packets of a run."""
        drones, now = self._drones, self.clock.now()
        quiet = not self._listeners
        while inbox:
            data, src = inbox.popleft()
            d = drones.get(src)
            if quiet and d is not None and not d._state_waiters and data == d._raw_state:
                last = d._last_parsed
                if last is not None and d._matcher.take_repeat(last.at(now)):
                    continue
            self._on_state(data, src)  # (a repeat not taken: take_repeat changed nothing)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._cancel_all("transport closed")
        self._cmd.close()
        self._state.close()

    def __enter__(self) -> LockstepTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class EndpointConn:
    """A network endpoint with the surface :class:`~bridge.mavlink_link.Link` and
    :class:`~gcs.link.mavlink_gcs.GcsLink` use of a pymavlink connection."""

    def __init__(self, endpoint: Endpoint, peer: Address | None = None) -> None:
        self.endpoint = endpoint
        # What has arrived (the endpoint's own deque), where `pending` is just that deque not
        # being empty: the bridge's lockstep deadline reads it directly, every round. (A
        # subclass with a `pending` of its own has none.)
        self.inbox: deque[tuple[bytes, Address]] | None = (
            endpoint.inbox if type(self).pending is EndpointConn.pending else None
        )
        self.peer = peer  # None: answer whoever was heard last (udpin)
        self.fd: int | None = None
        self.mav: Any = None  # set by the owner (its MAVLink parser/encoder; untyped pymavlink)

    @property
    def pending(self) -> bool:
        return self.endpoint.pending

    def recv(self, n: int = 65535) -> bytes:
        got = self.endpoint.recvfrom()
        if got is None:
            return b""
        data, src = got
        if self.peer is None:
            self.peer = src
        return data[:n]

    def write(self, buf: bytes) -> None:
        if self.peer is not None:
            self.endpoint.sendto(buf, self.peer)  # (sendto copies a bytearray, as bytes() did)

    def close(self) -> None:
        self.endpoint.close()
