"""The UDP edge of the SITL: every simulated Tello of a process on ONE thread.

One :mod:`selectors` loop watches all drones' command sockets; one timer heap holds every
drone's next model event (a move ending, the next 10 Hz state packet) and every delayed reply.
The loop sleeps until the earlier of a datagram and the heap's head, so 50 idle drones cost 500
wake-ups a second at real time and a reply leaves within the loop's jitter of its modelled
time. Time is the shared :class:`~planner.clock.Clock` (simulated seconds); the vehicle logic is the
sans-I/O :class:`~sim.tello.SimTello`; faults are decided by :class:`~sim.faults.FaultLink`.

Each drone's socket is bound to its own loopback address and command port and is used both for
replies and for its state stream, so state arrives from ``(drone ip, command port)`` and a
station demultiplexes by source address as it would with hardware.

The per-step logic (the heaps, what a datagram does, what a drone sends) is :class:`SimCore`,
shared with the lockstep path (:mod:`sim.lockstep.sitl`), where the same core runs on a
virtual clock and an in-memory network; :class:`SimServer` adds only sockets and the thread.

A drone whose model (or its own fault link) raises is faulted alone
(:meth:`~sim.tello.SimTello.fail`): it goes silent, its record says why, and the core serves
the others on. Only an error of the loop itself (the selector, the clock) stops the server.
"""

from __future__ import annotations

import bisect
import contextlib
import heapq
import itertools
import logging
import math
import selectors
import socket
import threading
from collections.abc import Callable, Container, MutableSequence
from dataclasses import dataclass, field
from typing import Protocol

from planner.clock import Clock
from planner.tello_frame import HEADER_LEN, unframe
from sim.bodies import Bodies
from sim.faults import GARBAGE_REPLY, TAKEOFF_OK_GAP_S, FaultLink, OutDecision
from sim.record import CommandRecord, ReplyRecord, SimRecord, TraceSample
from sim.tello import Phase, Send, SendKind, SimTello

__all__ = ["LAG_BUCKETS_MS", "DatagramPort", "SimCore", "SimDrone", "SimServer"]

_LOG = logging.getLogger("skylamp.sim")
LAG_BUCKETS_MS = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, math.inf)
STATE_BATCH_WALL_S = 0.002
_MAX_DATAGRAM = 2048
_STATE = SendKind.STATE


class DatagramPort(Protocol):
    """What a drone sends through: a UDP socket, or a lockstep network endpoint."""

    def sendto(self, data: bytes, address: tuple[str, int], /) -> object: ...

    def close(self) -> None: ...


@dataclass
class SimDrone:
    """One SITL Tello as the outside sees it: serial, address, live model, record and trace."""

    index: int
    serial: str
    address: tuple[str, int]
    model: SimTello
    link: FaultLink
    sock: DatagramPort = field(repr=False)
    state_sent: int = 0
    state_dropped: int = 0
    _end_due: float | None = field(default=None, repr=False)  # its entry in the timer heap
    _state_due: float | None = field(default=None, repr=False)  # its entry in the state heap
    _replied: bool = field(default=False, repr=False)  # a reply went out (garbage_first_reply)
    _held: Send | None = field(default=None, repr=False)  # shift_after_loss: the reply held back
    # The last state string sent and its bytes: a drone at rest repeats it 10 times a second.
    _state_text: str = field(default="", repr=False)
    _state_bytes: bytes = field(default=b"", repr=False)
    _airborne: bool = field(default=False, repr=False)  # in SimCore._airborne

    @property
    def record(self) -> SimRecord:
        return self.model.record

    @property
    def trace(self) -> MutableSequence[TraceSample]:
        return self.model.trace


class SimCore:
    """The SITL's per-step logic, shared by the UDP edge (:class:`SimServer`) and the lockstep
    path (:mod:`sim.lockstep.sitl`): the drones, one heap of motion ends and delayed replies,
    one of 10 Hz state packets, and what to do with a datagram that arrived. No thread, no
    wait: the owner calls :meth:`run_due` when :meth:`next_deadline_s` comes and
    :meth:`feed` for every datagram, and each drone's ``sock`` carries what it sends.

    ``state_early_s`` lets one pass serve every state packet due that little later (the UDP
    edge batches its wake-ups so); the lockstep path serves each at its own instant (0).
    """

    def __init__(self, clock: Clock, *, state_early_s: float = 0.0, count_lag: bool = True) -> None:
        self.clock = clock
        self.drones: list[SimDrone] = []
        # Motion ends and delayed replies (served when due, never early) ...
        self._heap: list[tuple[float, int, SimDrone, Send | None, bool]] = []
        # ... and 10 Hz state packets, served in batches of ``state_early_s``.
        self._states: list[tuple[float, int, SimDrone]] = []
        self._state_early_s = state_early_s
        self._seq = itertools.count()
        # How late (wall ms) each timer was served: lag_counts[i] counts lags up to
        # LAG_BUCKETS_MS[i]; the bench reads it to tell the loop's own lag from the client's.
        self.lag_counts = [0] * len(LAG_BUCKETS_MS)
        self._count = count_lag  # off on a virtual clock: every timer is served at its instant
        # Collisions and downwash between the drones (sim.bodies): the one swarm-level hook.
        self.bodies = Bodies()
        # The drones off the ground as (serial, model), in the order of ``drones``: what
        # sim.bodies judges a flying drone against (it skips a drone on the ground, so the
        # others would change nothing). Updated after every tick and datagram of a drone,
        # which is where a drone leaves the ground; one that has just landed may linger here
        # until its own next tick, which changes nothing either.
        self._airborne: list[tuple[str, SimTello]] = []

    def start_drones(self, now: float, off: Container[int] = ()) -> None:
        """Each drone's first tick (its state grid, its first deadlines), but those whose
        index is in ``off``: switched off, they cost and send nothing until
        :meth:`switch_on`."""
        for drone in self.drones:
            if drone.index not in off:
                self._emit(drone, drone.model.tick(now), now)
                self._reschedule(drone)

    def switch_on(self, drone: SimDrone, model: SimTello, now: float) -> None:
        """A drone left off by :meth:`start_drones` comes up at ``now`` as ``model`` (booted:
        its clock starts now) and is served from here on."""
        drone.model = model  # on the ground: _airborne takes it up once it flies
        self._emit(drone, model.tick(now), now)
        self._reschedule(drone)

    def switch_off(self, drone: SimDrone) -> None:
        """``drone`` is switched off now: nothing it had due (its state, a motion end, a
        delayed reply) is served any more; its record and trace stay as they were."""
        drone._end_due = drone._state_due = None  # its heap entries are skipped as stale
        self._heap[:] = [e for e in self._heap if e[2] is not drone]  # its replies, dropped
        heapq.heapify(self._heap)
        if drone._airborne:
            self._note_flight(drone, False)

    def next_deadline_s(self) -> float:
        """The earliest simulated time :meth:`run_due` has something to do (``inf``: none)."""
        t = self._heap[0][0] if self._heap else math.inf
        states = self._states
        if states and states[0][0] < t:  # min() without the call (asked every round)
            t = states[0][0]
        return t

    def run_due(self) -> None:
        heap, states, early = self._heap, self._states, self._state_early_s
        while True:
            now = self.clock.now()
            if heap and heap[0][0] <= now:
                due, _, drone, send, dup = heapq.heappop(heap)
                if send is not None:
                    try:
                        self._put_reply(drone, send, now, dup)
                    except Exception as exc:
                        self._fault(drone, exc, now)
                elif drone._end_due == due:  # else superseded by a later reschedule
                    if self._count:
                        self._count_lag(now, due)
                    drone._end_due = None
                    self._tick(drone, now)
            elif states and states[0][0] <= now + early:
                due, _, drone = heapq.heappop(states)
                if drone._state_due == due:
                    if self._count:
                        self._count_lag(now, due)
                    drone._state_due = None
                    self._tick(drone, now)
            else:
                return

    def _tick(self, drone: SimDrone, now: float) -> None:
        model = drone.model
        try:
            # A drone still at its last tick's rest sends its state without a list of sends
            # (most ticks of a run: drones on their pads).
            text = model.rest_tick(now, self._state_early_s) if model._rest_ok else None
            if text is not None:
                if text:  # _emit of its one state send, written out
                    link = drone.link
                    if link.state_always or link.send_state(now):
                        if text is not drone._state_text:
                            drone._state_text, drone._state_bytes = text, text.encode()
                        to: tuple[str, int] = model.state_to  # type: ignore[assignment]
                        try:  # noqa: SIM105  (as in _emit)
                            drone.sock.sendto(drone._state_bytes, to)
                        except OSError:
                            pass
                        drone.state_sent += 1
                    else:
                        drone.state_dropped += 1
                # Still at that rest, on the ground or in the air as the last tick noted it
                # (_airborne is up to date) and with no move to end: unless the bodies below
                # have a word (they may crash it), only the next state packet to schedule.
                if (model._rest_flags[0] or drone.serial in self.bodies._washed) and len(
                    self.drones
                ) > 1:
                    # The long tail's steps for it: its flight is as noted, the bodies judge
                    # it, then its deadlines. If they left it at that rest (a crash or a
                    # sink clears _rest_ok) it has no move to end: only its state again.
                    self.bodies.after_tick(drone.serial, model, self._airborne, now)
                    if not model._rest_ok:
                        self._reschedule(drone)
                        return
                state = model._next_state_s
                if state != drone._state_due:
                    drone._state_due = state
                    heapq.heappush(self._states, (state, next(self._seq), drone))
                return
            else:
                sends = model.tick(now, self._state_early_s)
                if len(sends) == 1 and sends[0].kind is _STATE:  # most others: _emit, written out
                    link = drone.link
                    if link.state_always or link.send_state(now):
                        text = sends[0].text
                        if text is not drone._state_text:
                            drone._state_text, drone._state_bytes = text, text.encode()
                        try:  # noqa: SIM105  (as in _emit)
                            drone.sock.sendto(drone._state_bytes, sends[0].to)
                        except OSError:
                            pass
                        drone.state_sent += 1
                    else:
                        drone.state_dropped += 1
                elif sends:
                    self._emit(drone, sends, now)
            flying = model.phase is not Phase.LANDED
            if flying is not drone._airborne:
                self._note_flight(drone, flying)
            # A drone on the ground meets nobody (sim.bodies judges only flying drones); its
            # call would only end a downwash stretch it is no longer in.
            if (flying or self.bodies.washing(drone.serial)) and len(self.drones) > 1:
                self.bodies.after_tick(drone.serial, model, self._airborne, now)
            # _reschedule, written out (this runs at every tick of every drone)
            end = model.next_end_s()
            if end != drone._end_due and end != math.inf:
                drone._end_due = end
                heapq.heappush(self._heap, (end, next(self._seq), drone, None, False))
            state = model.next_state_s
            if state != drone._state_due and state != math.inf:
                drone._state_due = state
                heapq.heappush(self._states, (state, next(self._seq), drone))
        except Exception as exc:  # this drone's fault (its link, its sends) is its own
            self._fault(drone, exc, now)

    def _note_flight(self, drone: SimDrone, flying: bool) -> None:
        """``drone`` has left the ground or come back to it: rebuild the airborne list."""
        drone._airborne = flying
        self._airborne = [(d.serial, d.model) for d in self.drones if d._airborne]

    @staticmethod
    def _fault(drone: SimDrone, exc: Exception, now: float) -> None:
        _LOG.error("SITL drone %s faulted: %r", drone.serial, exc)
        drone.model.fail(exc, now)

    def _count_lag(self, now: float, due: float) -> None:
        lag_ms = (now - due) / self.clock.speed * 1000.0
        self.lag_counts[bisect.bisect_left(LAG_BUCKETS_MS, lag_ms)] += 1

    def feed(self, drone: SimDrone, data: bytes, addr: tuple[str, int]) -> None:
        """One datagram that reached ``drone``'s command port from ``addr``, now. Never raises:
        an error handling it faults that drone alone."""
        now = self.clock.now()
        try:
            self._deliver(drone, data, addr, now)
        except Exception as exc:
            self._fault(drone, exc, now)

    def _deliver(self, drone: SimDrone, data: bytes, addr: tuple[str, int], now: float) -> None:
        text = data.decode("utf-8", errors="replace")
        if not drone.link.deliver_command(now):
            record = drone.model.record
            framed = unframe(text) if drone.model.speaks_re else None
            body = text if framed is None else framed.payload
            record.commands.append(
                CommandRecord(
                    index=len(record.commands),
                    time_s=now,
                    text=body.strip().strip("\x00").strip(),
                    peer=addr,
                    kind="dropped",
                    delivered=False,
                    pose_before=drone.model.pose,
                    frame=None if framed is None else text[:HEADER_LEN],
                    frame_key=None if framed is None else framed.key,
                )
            )
            return
        sends = drone.model.feed(text, now, addr)
        flying = drone.model.phase is not Phase.LANDED
        if flying is not drone._airborne:
            self._note_flight(drone, flying)
        self._emit(drone, sends, now)
        self._reschedule(drone)

    def _reschedule(self, drone: SimDrone) -> None:
        """Keep one live entry per drone in each heap (older ones are skipped when popped)."""
        model = drone.model
        end = model.next_end_s()
        if end != drone._end_due and end != math.inf:
            drone._end_due = end
            heapq.heappush(self._heap, (end, next(self._seq), drone, None, False))
        state = model.next_state_s
        if state != drone._state_due and state != math.inf:  # inf: the drone has faulted
            drone._state_due = state
            heapq.heappush(self._states, (state, next(self._seq), drone))

    def _emit(self, drone: SimDrone, sends: list[Send], now: float) -> None:
        for send in sends:
            if send.kind is _STATE:
                if drone.link.state_always or drone.link.send_state(now):
                    text = send.text
                    if text is not drone._state_text:
                        drone._state_text, drone._state_bytes = text, text.encode()
                    try:  # noqa: SIM105  (as in _sendto: a full or unheard port loses it)
                        drone.sock.sendto(drone._state_bytes, send.to)
                    except OSError:
                        pass
                    drone.state_sent += 1
                else:
                    drone.state_dropped += 1
                continue
            plan = drone.link.plan
            if plan.garbage_first_reply and not drone._replied:
                drone._replied = True
                with contextlib.suppress(OSError):
                    drone.sock.sendto(GARBAGE_REPLY, send.to)
                drone.model.record.replies.append(
                    ReplyRecord(now, GARBAGE_REPLY.hex(), send.to, send.command_index, True)
                )
                continue
            drone._replied = True
            decision = drone.link.reply(now)
            if plan.shift_after_loss and (decision.dropped or drone._held is not None):
                # The lost reply is not lost: it waits and goes out in the next one's place.
                held, drone._held = drone._held, send
                if held is None:
                    continue
                send = held._replace(time_s=now)
                if decision.dropped:
                    decision = OutDecision((0.0,))
            if decision.dropped:
                drone.model.record.replies.append(
                    ReplyRecord(now, send.text, send.to, send.command_index, dropped=True)
                )
                continue
            if plan.takeoff_ok_twice and self._is_takeoff_ok(drone, send):
                again = decision.delays_s[0] + TAKEOFF_OK_GAP_S
                decision = OutDecision((*decision.delays_s, again))
            for copy, delay in enumerate(decision.delays_s):
                if delay <= 0:
                    self._put_reply(drone, send, now, copy > 0)
                else:
                    item = (now + delay, next(self._seq), drone, send, copy > 0)
                    heapq.heappush(self._heap, item)

    @staticmethod
    def _is_takeoff_ok(drone: SimDrone, send: Send) -> bool:
        i = send.command_index
        if i is None:
            return False
        rec = drone.model.record.commands[i]
        return rec.text.lower() == "takeoff" and rec.kind == "motion" and rec.reply == "ok"

    def _put_reply(self, drone: SimDrone, send: Send, now: float, duplicate: bool) -> None:
        # A reply held back (delay fault) dies with a drone that faulted meanwhile.
        up = drone.model.fault is None and drone.link.link_up(now)
        if up:
            self._sendto(drone, send.text, send.to)
        drone.model.record.replies.append(
            ReplyRecord(now, send.text, send.to, send.command_index, not up, duplicate)
        )

    @staticmethod
    def _sendto(drone: SimDrone, text: str, to: tuple[str, int]) -> None:
        # Nobody listening, or the buffer is full: the datagram is lost, as over the air.
        # (try/except, not contextlib.suppress: this runs for every datagram of every drone)
        try:  # noqa: SIM105
            drone.sock.sendto(text.encode(), to)
        except OSError:
            pass


class SimServer(SimCore):
    """Runs drones added with :meth:`add` on one I/O thread between :meth:`start` and
    :meth:`stop` (or as a context manager): UDP sockets and a selector around :class:`SimCore`."""

    def __init__(self, clock: Clock) -> None:
        # State packets are served in batches: one wake-up sends every packet due within
        # STATE_BATCH_WALL_S, which halves the wake-ups of a fast-clock swarm.
        super().__init__(clock, state_early_s=STATE_BATCH_WALL_S * clock.speed)
        self._sel: selectors.BaseSelector | None = None  # chosen in start()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._stopping = False
        self._thread: threading.Thread | None = None
        self._cond = threading.Condition()
        self._error: BaseException | None = None
        self._closed = False

    # ------------------------------------------------------------------ lifecycle
    def add(
        self, index: int, serial: str, address: tuple[str, int], model: SimTello, link: FaultLink
    ) -> SimDrone:
        """Bind a drone's command socket (port 0 = OS-assigned) and register it; before start."""
        if self._thread is not None:
            raise RuntimeError("add drones before start()")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(address)
        except OSError:
            sock.close()
            raise
        sock.setblocking(False)
        # A station that fires a burst (a swarm script's `*>` line, a test) must not lose
        # datagrams to a small default buffer; losses come from FaultPlan, not the kernel.
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        drone = SimDrone(index, serial, sock.getsockname(), model, link, sock)
        self.drones.append(drone)
        return drone

    def start(self) -> None:
        # select() takes its timeout in microseconds, epoll/poll in whole milliseconds: at
        # --speed 20 a millisecond is 20 simulated ms of reply lateness. select() only
        # handles descriptors below FD_SETSIZE (1024), so fall back to the default beyond.
        socks = [d.sock for d in self.drones if isinstance(d.sock, socket.socket)]
        fds = [self._wake_r.fileno()] + [sock.fileno() for sock in socks]
        self._sel = selectors.SelectSelector() if max(fds) < 1000 else selectors.DefaultSelector()
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
        for drone in self.drones:
            if isinstance(drone.sock, socket.socket):
                self._sel.register(drone.sock, selectors.EVENT_READ, drone)
        self.start_drones(self.clock.now())
        self._thread = threading.Thread(target=self._run, name="skylamp-sim", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop, join the thread, close every socket. Idempotent."""
        if self._closed:
            return
        self._stopping = True
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        for drone in self.drones:
            drone.sock.close()
        if self._sel is not None:
            self._sel.close()
        self._wake_r.close()
        self._wake_w.close()
        self._closed = True
        with self._cond:
            self._cond.notify_all()

    def __enter__(self) -> SimServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def error(self) -> BaseException | None:
        """An exception that stopped the I/O thread, if any."""
        return self._error

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Block until ``predicate()`` holds (re-checked after each loop pass) or ``timeout_s``
        *simulated* seconds pass; returns the predicate's last value."""
        deadline = self.clock.now() + timeout_s
        with self._cond:
            while True:
                if predicate():
                    return True
                remaining = deadline - self.clock.now()
                if remaining <= 0 or self._closed or self._error is not None:
                    return predicate()
                wall = self.clock.wall_timeout(remaining)
                self._cond.wait(min(wall if wall is not None else 0.05, 0.05))

    # ------------------------------------------------------------------ the loop
    def _run(self) -> None:
        sel = self._sel
        assert sel is not None
        try:
            while not self._stopping:
                self.run_due()
                due = self.next_deadline_s()
                if math.isfinite(due):
                    wait = self.clock.wall_timeout(max(0.0, due - self.clock.now()))
                else:
                    wait = None
                for key, _ in sel.select(wait):
                    if key.data is None:
                        with contextlib.suppress(OSError):
                            self._wake_r.recv(64)
                        continue
                    self._receive(key.data)
                with self._cond:
                    self._cond.notify_all()
        except BaseException as exc:  # surfaced via .error; a dead loop must not pass silently
            _LOG.exception("SITL I/O loop died")
            self._error = exc
            with self._cond:
                self._cond.notify_all()

    def _receive(self, drone: SimDrone) -> None:
        sock = drone.sock
        assert isinstance(sock, socket.socket)
        while True:
            try:
                data, addr = sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from an earlier send, etc.
                continue
            self.feed(drone, data, addr)
