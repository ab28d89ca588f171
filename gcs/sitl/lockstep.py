"""The embedded stack on the lockstep path: SITL, transport, bridge and station in one thread
on one :class:`~sim.lockstep.clock.VirtualClock` and one in-memory network.

:class:`LockstepStack` is :class:`~gcs.sitl.embedded.EmbeddedStack`'s twin (same ``swarm``,
``transport``, ``bridge``, ``clock``, ``gcs_url``, ``evidence()``): the same SITL core, the
same transport core and matchers, the same bridge and vehicles, the same station
(:class:`~gcs.link.mavlink_gcs.GcsLink`, :class:`~gcs.run.orchestrator.Orchestrator`), each a
lockstep component instead of a thread. Tello SDK strings cross the network as strings and MAVLink
frames are packed and parsed by pymavlink on both sides. The orchestrator's procedure runs as
a :class:`~gcs.run.steps.StepsTask`. Nothing reads the wall clock or sleeps (``pace`` only holds
the loop back for a person watching), so a scene, its seeds and its faults decide the run:
the SITL record, ``events.jsonl`` and the ``.tlog`` come out the same byte for byte.

``clock_start_s`` starts the virtual clock at an offset (issue 18: runs at random clock
offsets find time arithmetic that only works near 0). ``network`` impairs the Wi-Fi between
the station and every drone (both directions) on top of the SITL's own fault plans.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from gcs.link.mavlink_gcs import GcsLink
from gcs.link.mavlink_ids import GCS_COMPID, GCS_SYSID, mavlink
from gcs.run.steps import Steps, StepsTask
from gcs.sitl.embedded import SitlSetup, StackEdges, pad_homes, swarm_evidence
from gcs.sitl.lockstep_edges import EndpointConn, LockstepTransport
from gcs.sitl.verdict import DroneEvidence
from planner.errors import SkylampError
from sim.lockstep.clock import VirtualClock
from sim.lockstep.loop import Lockstep
from sim.lockstep.network import DatagramNetwork, Endpoint, LinkProfile
from sim.lockstep.sitl import LockstepSwarm
from sim.tello import REBOOT_DELAY_S

__all__ = ["LOCKSTEP_EPOCH_S", "LockstepStack"]

T = TypeVar("T")

# Wall stamps on the lockstep path (the .tlog's, events.jsonl's "wall") are this epoch plus
# simulated time: 2026-01-01T00:00:00Z, fixed so two runs write the same bytes.
LOCKSTEP_EPOCH_S = 1_767_225_600.0
STATION_IP = "127.0.0.1"
# A drone switched on answers this long after (the SITL's reboot time, sim/tello.py; docs/
# give no cold-boot figure: docs/tello-field.md#power-on).
BOOT_S = REBOOT_DELAY_S


class GcsEndpointConn(EndpointConn):
    """The station's end: what :class:`GcsLink` uses of a pymavlink connection."""

    def __init__(self, endpoint: Endpoint, peer: tuple[str, int]) -> None:
        super().__init__(endpoint, peer)
        self.mav = mavlink.MAVLink(self, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.mav.robust_parsing = True
        self._parsed: list[Any] = []
        self._inbox = endpoint.inbox
        self.port = None

    @property
    def pending(self) -> bool:
        # Asked at every round of the loop (GcsLink.next_deadline_s): the inbox read here.
        return bool(self._parsed or self._inbox)

    def recv_msg(self) -> Any:
        if self._parsed:
            return self._parsed.pop(0)
        recv = self.endpoint.recvfrom  # EndpointConn.recv, written out: once a message
        while (got := recv()) is not None:
            data, src = got
            if self.peer is None:
                self.peer = src
            if not data:
                return None
            if _one_v2_frame(data):
                # The bridge's link writes one frame per datagram: pymavlink decodes it
                # (CRC, fields) without its byte-by-byte framing search.
                try:
                    return self.mav.decode(bytearray(data))
                except Exception:  # noqa: BLE001  (then let the parser count it as bad)
                    pass
            self._parsed = list(self.mav.parse_buffer(bytearray(data)) or [])
            if self._parsed:
                return self._parsed.pop(0)
        return None

    def recv_all(self) -> list[Any]:
        """Every message waiting, oldest first: what :meth:`recv_msg` would return call
        after call until nothing is pending (an empty datagram's None left out), read in
        one pass over the inbox (:meth:`GcsLink.step`)."""
        out = self._parsed
        self._parsed = []
        inbox = self._inbox
        decode = self.mav.decode
        while inbox:
            data, src = inbox.popleft()
            if self.peer is None:
                self.peer = src
            n = len(data)
            if not n:
                continue
            # One MAVLink 2 frame, by its header (_one_v2_frame, written out).
            if n >= 12 and data[0] == 0xFD and n == 12 + data[1] + (13 if data[2] & 0x01 else 0):
                try:
                    out.append(decode(bytearray(data)))
                    continue
                except Exception:  # noqa: BLE001  (then let the parser count it as bad)
                    pass
            out += self.mav.parse_buffer(bytearray(data)) or []
        return out

    def select(self, timeout_s: float) -> bool:
        return self.pending


class _Periodic:
    """A lockstep component that calls ``action`` on a fixed simulated period."""

    def __init__(self, first_s: float, period_s: float, action: Callable[[], object]) -> None:
        if not period_s > 0:
            raise ValueError(f"period must be > 0 s, got {period_s!r}")
        self._due_s = first_s
        self._period_s = period_s
        self._action = action

    def next_deadline_s(self) -> float:
        return self._due_s

    def step(self, now_s: float) -> None:
        self._due_s = now_s + self._period_s
        self._action()


class _Crew:
    """The people at the pads: each drone switched on comes up when its boot is over; one
    switched off goes dark at once (a press of its button)."""

    def __init__(self) -> None:
        self.swarm: LockstepSwarm | None = None
        self._boots: list[tuple[float, int]] = []  # (up at, drone index), soonest first
        self._pressed: set[int] = set()

    def press(self, index: int, up_s: float) -> None:
        if index in self._pressed:
            return
        self._pressed.add(index)
        heapq.heappush(self._boots, (up_s, index))

    def release(self, index: int) -> None:
        """Drone ``index`` is switched off now (landed for good: docs/tello-field.md#power-on)."""
        assert self.swarm is not None
        self.swarm.switch_off(index)

    def next_deadline_s(self) -> float:
        return self._boots[0][0] if self._boots else math.inf

    def step(self, now_s: float) -> None:
        assert self.swarm is not None
        while self._boots and self._boots[0][0] <= now_s:
            self.swarm.switch_on(heapq.heappop(self._boots)[1])


def _one_v2_frame(data: bytes) -> bool:
    """``data`` is exactly one MAVLink 2 frame (unsigned or signed), by its header."""
    if len(data) < 12 or data[0] != 0xFD:
        return False
    return len(data) == 12 + data[1] + (13 if data[2] & 0x01 else 0)


class LockstepStack(StackEdges):
    """N SITL drones + transport + bridge (+ the station's link) on one virtual clock."""

    def __init__(
        self,
        n: int,
        *,
        clock_start_s: float = 0.0,
        network: LinkProfile | None = None,
        pace: float | None = None,
        off: frozenset[int] = frozenset(),
        **sitl: Any,
    ) -> None:
        """``sitl``: the fields of :class:`gcs.sitl.embedded.SitlSetup`. ``off``: the
        indices of drones the crew leaves switched off until :meth:`switch_on`
        (docs/tello-field.md#power-on); any drone can be switched off with
        :meth:`switch_off`."""
        super().__init__(n, SitlSetup(**sitl))
        self._off = frozenset(off)
        self._crew = _Crew()
        self.clock = VirtualClock(self.setup.speed, start_s=clock_start_s)
        self.network = DatagramNetwork(self.clock.now, seed=self.setup.seed)
        self.loop = Lockstep(self.clock, self.network, pace=pace)
        self._profile = network
        self.swarm: LockstepSwarm | None = None
        self.transport: LockstepTransport | None = None
        self.bridge: Any = None
        self.gcs_url = ""
        self._bridge_ep: Endpoint | None = None

    def _start(self) -> None:
        from bridge.server import Bridge, BridgeConfig

        net, clock = self.network, self.clock
        self.transport = self._stack.enter_context(LockstepTransport(net, clock))
        config = dataclasses.replace(self._config, state_port=self.transport.state_port)
        self.swarm = LockstepSwarm(config, clock, net, off=self._off)
        self._crew.swarm = self.swarm
        self._stack.callback(self.swarm.stop)
        if self._profile is not None:
            for ip in config.addresses():
                net.set_link(STATION_IP, ip, self._profile)
                net.set_link(ip, STATION_IP, self._profile)
        self._bridge_ep = net.bind((STATION_IP, 0))
        host, port = self._bridge_ep.address
        bridge_ep = self._bridge_ep
        cfg = BridgeConfig(
            tellos=[d.address for d in self.swarm.drones],
            mavlink_urls=[f"lockstep:{host}:{port}"],
            home=(self.origin.lat_deg, self.origin.lon_deg, self.origin.alt_m),
            homes=pad_homes(self.origin, self.setup.pads_m),
            **self._bridge_options,
        )
        self.bridge = Bridge(
            cfg, clock=clock, transport=self.transport, connect=lambda url: EndpointConn(bridge_ep)
        )
        self.bridge.start(thread=False)
        self._stack.callback(self.bridge.close)
        self.gcs_url = f"lockstep:{host}:{port}"
        if self._off:  # the crew has work only if some drone is left off
            self.loop.add(self._crew)
        for component in (self.swarm, self.transport, self.bridge):
            self.loop.add(component)

    def gcs_link(
        self,
        *,
        tlog_path: Path | None = None,
        epoch0_s: float = LOCKSTEP_EPOCH_S,
        set_rates: bool = True,
    ) -> GcsLink:
        """The station's MAVLink link to the bridge, on the network, driven by the loop;
        ``set_rates``: it asks for the streams it reads only (docs/simulation.md#cost)."""
        assert self._bridge_ep is not None, "enter the stack first"
        conn = GcsEndpointConn(self.network.bind((STATION_IP, 0)), self._bridge_ep.address)
        link = GcsLink(self.gcs_url, self.clock, tlog_path=tlog_path, epoch0_s=epoch0_s,
                       conn=conn, set_rates=set_rates)  # fmt: skip
        self.loop.add(link)
        self._stack.callback(link.close)
        return link

    def switch_on(self, index: int, boot_s: float = BOOT_S) -> None:
        """The crew switches drone ``index`` on now; it answers once booted, ``boot_s`` on
        (a drone already on or already switched on: nothing)."""
        self._crew.press(index, self.clock.now() + boot_s)

    def switch_off(self, index: int) -> None:
        """The crew switches drone ``index`` off now: it answers and sends nothing more, and
        keeps its record and trace (a drone already off: nothing)."""
        self._crew.release(index)

    def every(self, period_s: float, action: Callable[[], object]) -> None:
        """Call ``action`` every ``period_s`` simulated seconds while the stack runs."""
        self.loop.add(_Periodic(self.clock.now() + period_s, period_s, action))

    def run(self, steps: Steps[T], stop: threading.Event | None = None) -> T:
        """Carry out ``steps`` (:mod:`gcs.run.steps`) with the whole stack until they return."""
        task = StepsTask(steps, self.clock, stop or threading.Event())
        self.loop.add(task)
        try:
            self.loop.run_until(lambda: task.done, math.inf)
        finally:
            self.loop.remove(task)
        if not task.done:
            raise SkylampError("lockstep: the run stopped with nothing left to wait for")
        return task.result  # type: ignore[return-value]

    def evidence(self, scene_offset_m: tuple[float, float] = (0.0, 0.0)) -> list[DroneEvidence]:
        """Each SITL drone's record and trace, named ``drone<sysid>``."""
        assert self.swarm is not None
        return swarm_evidence(self.swarm.drones, scene_offset_m)
