"""The Tello transport: one command socket, one state socket, one I/O thread for all drones.

What a Tello client must get right at the socket level (``docs/tello-sdk.md#ports-and-transport``,
``#client-rules``): bind the command port locally (DJI: 8889) because the drone answers to the port
it was sent from; listen for state on 8890; demultiplex replies and state by the sender's address
(ip *and* port: a Tello sends both from its command socket, so state from any other pair is
dropped and counted in ``foreign_state``); never open a second listener. Everything about
*matching* replies lives in the sans-I/O
:class:`~bridge.tello_protocol.TelloMatcher` (one per drone); this module only moves datagrams
between the sockets and the matchers, feeds them the shared clock's time and turns their outputs
into sends and resolved futures.

Threads: callers submit from any thread (the send happens in the caller's thread under the
transport lock, so a command goes out without waiting for the I/O thread); one I/O thread
waits in ``selectors`` for datagrams or the earliest matcher deadline. ``close()`` (or leaving
the ``with`` block) stops the thread, completes every pending future as ``CANCELLED`` and
closes both sockets. Nothing is global: two transports on different ports coexist.

Replies are stamped with the clock (simulated seconds under a :class:`~planner.clock.ScaledClock`),
so timeouts are in the drone's time: under speed 20 a 20 s takeoff timeout is 1 s of wall.
"""

from __future__ import annotations

import contextlib
import errno
import math
import selectors
import socket
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, replace

from bridge.state import PairMemo, TelloState, parse_state
from bridge.tello_protocol import (
    Completed,
    Dropped,
    ErrorKind,
    Framing,
    MatcherConfig,
    Output,
    Reply,
    ReplyKind,
    Send,
    TelloMatcher,
)
from planner.clock import Clock, WallClock
from planner.errors import SkylampError
from planner.tello import COMMAND_PORT, STATE_PORT
from planner.tello_frame import frame

__all__ = [
    "Address",
    "ErrorKind",
    "ReplyKind",
    "Reply",
    "TelloDrone",
    "TelloTransport",
    "TransportCore",
    "TransportError",
    "TransportEvent",
]

Address = tuple[str, int]
_RECV_BYTES = 2048


class TransportError(SkylampError):
    """The transport could not bind its ports or was used after closing."""


@dataclass(frozen=True)
class TransportEvent:
    """What a listener hears (from the I/O thread or a caller's thread; keep it quick).

    ``kind`` is ``"send"`` (``text``, ``attempt``), ``"reply"`` (``reply``), ``"drop"``
    (``text``, ``reason``) or ``"state"`` (``state``).
    """

    kind: str
    address: Address
    at_s: float
    text: str = ""
    attempt: int = 0
    reply: Reply | None = None
    reason: str = ""
    state: TelloState | None = None
    keepalive: bool = False
    frame_index: int | None = None  # "send" of a framed command: its "Re" index


class TelloDrone:
    """One Tello as seen through the transport. Create with :meth:`TelloTransport.drone`."""

    def __init__(self, transport: TransportCore, address: Address, config: MatcherConfig):
        self._tp = transport
        self.address: Address = address
        self._matcher = TelloMatcher(config)
        self._state_changed = threading.Condition(transport._lock)
        self._state_waiters = 0  # threads in wait_state (under the lock): none, no notify
        self.dropped: list[Dropped] = []
        self._raw_state = b""  # the last state datagram and its parse (see _on_state)
        self._last_parsed: TelloState | None = None
        # The matcher's next_deadline_s, kept until the transport next feeds the matcher
        # anything (it is a function of the matcher's own state alone).
        self._due_s = math.inf
        self._due_known = False
        # When the last datagram went to this drone (clock seconds; a framed command's copies,
        # an `rc`): what its 15 s watchdog counts from, bar losses. The bridge's vehicle times
        # its keep-alive from it (bridge/vehicle.py, KEEPALIVE_S).
        self.sent_s = -math.inf

    # -- commands -------------------------------------------------------------------------

    def submit(self, text: str) -> Future[Reply]:
        """Queue ``text``; the future completes with its :class:`Reply`. Never blocks."""
        fut: Future[Reply] = Future()
        self._tp._run(self, lambda m, now: m.submit(text, now, fut))
        return fut

    def send(self, text: str) -> Reply:
        """Submit and wait for the reply (the matcher always completes: no timeout needed)."""
        return self.submit(text).result()

    def send_nowait(self, text: str) -> None:
        """Fire-and-forget (``rc``, ``emergency``): sent at once, no reply awaited."""
        self.submit(text)

    def preempt(self, text: str) -> Future[Reply]:
        """Abandon what is in flight or queued (completes CANCELLED) and send ``text``."""
        fut: Future[Reply] = Future()
        self._tp._run(self, lambda m, now: m.preempt(text, now, fut))
        return fut

    def cancel_all(self) -> None:
        self._tp._run(self, lambda m, now: m.cancel_all(now))

    # -- what the drone tells us -----------------------------------------------------------

    @property
    def state(self) -> TelloState | None:
        """The latest state packet (``received_at_s`` in clock seconds), or None."""
        with self._tp._lock:
            return self._matcher.last_state

    @property
    def battery_pct(self) -> float | None:
        """From the state stream or the last keep-alive ``battery?``."""
        with self._tp._lock:
            return self._matcher.battery_pct

    @property
    def busy(self) -> bool:
        with self._tp._lock:
            return self._matcher.busy

    def heard(self) -> tuple[TelloState | None, Framing]:
        """:attr:`state` and :attr:`framing` at once (one lock: the bridge reads both at
        every tick of its vehicle)."""
        with self._tp._lock:
            m = self._matcher
            return m.last_state, m.framing

    @property
    def framing(self) -> Framing:
        """Whether this drone speaks the "Re" framing (UNKNOWN until probed after ``command``)."""
        with self._tp._lock:
            return self._matcher.framing

    @property
    def keepalive(self) -> bool:
        return self._matcher.keepalive

    @keepalive.setter
    def keepalive(self, on: bool) -> None:
        def flip(m: TelloMatcher, now: float) -> list[Output]:
            m.keepalive = on
            return []

        self._tp._run(self, flip)

    def wait_state(
        self, predicate: Callable[[TelloState], bool], timeout_s: float
    ) -> TelloState | None:
        """Block until a state packet satisfies ``predicate`` (simulated ``timeout_s``)."""
        clock = self._tp.clock
        deadline = clock.now() + timeout_s
        with self._state_changed:
            while True:
                s = self._matcher.last_state
                if s is not None and predicate(s):
                    return s
                left = deadline - clock.now()
                if left <= 0 or self._tp._closed:
                    return None
                self._state_waiters += 1
                try:
                    self._state_changed.wait(clock.wall_timeout(min(left, 1.0)))
                finally:
                    self._state_waiters -= 1

    def __repr__(self) -> str:
        return f"TelloDrone({self.address[0]}:{self.address[1]})"


class TransportCore:
    """The transport's per-step logic, shared by the UDP edge (:class:`TelloTransport`) and the
    lockstep path (:mod:`gcs.sitl.lockstep_edges`): the drones and their matchers, what a reply or a
    state datagram does, which matchers are due, and carrying out their outputs. It sends
    through :meth:`_send_datagram` and never waits; the edge supplies both and the thread.
    """

    def __init__(self, clock: Clock | None = None, config: MatcherConfig | None = None) -> None:
        self.clock: Clock = clock or WallClock()
        # Every drone is probed once for the "Re" framing unless the caller's config says not.
        self.config = config or _floored(MatcherConfig(probe_framing=True), self.clock)
        self._lock = threading.RLock()
        self._drones: dict[Address, TelloDrone] = {}
        self._listeners: list[Callable[[TransportEvent], None]] = []
        self._closed = False
        self.error: BaseException | None = None  # what stopped the I/O thread, if anything
        self.listener_errors = 0
        self.listener_faults: list[str] = []  # what the listeners raised (the bridge tells it)
        self.foreign_state = 0  # state datagrams from no registered (ip, port): dropped
        # The earliest of the drones' cached deadlines (None: one of them moved): the loop asks
        # for it every round, and most rounds no matcher was fed anything.
        self._due_min: float | None = None
        self._state_memo: PairMemo = {}  # each distinct state pair parsed once (parse_state)

    # -- public ---------------------------------------------------------------------------

    def drone(self, address: Address, config: MatcherConfig | None = None) -> TelloDrone:
        """The handle for the drone at ``address`` (created on first use)."""
        address = (address[0], int(address[1]))
        with self._lock:
            if self._closed:
                raise TransportError("transport is closed")
            d = self._drones.get(address)
            if d is None:
                d = TelloDrone(self, address, config or self.config)
                self._drones[address] = d
                self._due_min = None
            return d

    def forget(self, address: Address) -> None:
        """Drop a handle (its pending commands complete CANCELLED)."""
        with self._lock:
            d = self._drones.pop((address[0], int(address[1])), None)
            self._due_min = None
        if d is not None:
            self._deliver(d, d._matcher.cancel_all(self.clock.now(), "forgotten"))

    @property
    def drones(self) -> list[TelloDrone]:
        with self._lock:
            return list(self._drones.values())

    def add_listener(self, fn: Callable[[TransportEvent], None]) -> None:
        """Hear every send, reply, dropped reply and state packet (for logs and dashboards)."""
        with self._lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[TransportEvent], None]) -> None:
        with self._lock, contextlib.suppress(ValueError):
            self._listeners.remove(fn)

    def next_deadline_s(self) -> float:
        """The earliest clock value at which a matcher has something due (``inf``: none)."""
        return self._matchers_due_s()

    def _matchers_due_s(self) -> float:
        with self._lock:
            due = self._due_min
            if due is None:
                due = math.inf
                for d in self._drones.values():
                    t = d._due_s if d._due_known else self._recompute_due(d)
                    if t < due:
                        due = t
                self._due_min = due
            return due

    def tick_due(self, now: float) -> None:
        """Tick the matchers that have something due at ``now`` and carry out their outputs."""
        with self._lock:
            if self._matchers_due_s() > now:
                return
            work = []
            for d in self._drones.values():
                if (d._due_s if d._due_known else self._recompute_due(d)) <= now:
                    work.append((d, d._matcher.tick(now)))
                    self._fed(d)
        for d, outs in work:
            self._deliver(d, outs)

    # -- what the edge provides -----------------------------------------------------------

    def _send_datagram(self, data: bytes, address: Address) -> None:
        raise NotImplementedError

    def _wake(self) -> None:
        """Tell the edge's loop that deadlines may have moved (no-op without a thread)."""

    # -- plumbing -------------------------------------------------------------------------

    def _fed(self, d: TelloDrone) -> None:
        """``d``'s matcher took an input (under the lock): its deadline may have moved."""
        d._due_known = False
        self._due_min = None

    @staticmethod
    def _recompute_due(d: TelloDrone) -> float:
        t = d._matcher.next_deadline_s()
        d._due_s = math.inf if t is None else t
        d._due_known = True
        return d._due_s

    def _cancel_all(self, why: str) -> None:
        now = self.clock.now()
        for d in self.drones:
            with self._lock:
                outs = d._matcher.cancel_all(now, why)
                self._fed(d)
                d._state_changed.notify_all()
            self._deliver(d, outs)

    def _run(self, d: TelloDrone, step: Callable[[TelloMatcher, float], list[Output]]) -> None:
        with self._lock:
            if self._closed or self.error is not None:
                # Queue it so its future exists in the matcher, then complete it CANCELLED.
                now = self.clock.now()
                why = "transport closed" if self._closed else f"transport failed: {self.error!r}"
                outs: list[Output] = [o for o in step(d._matcher, now) if not isinstance(o, Send)]
                outs += d._matcher.cancel_all(now, why)
            else:
                outs = step(d._matcher, self.clock.now())
            self._fed(d)
        self._deliver(d, outs)
        self._wake()

    def _deliver(self, d: TelloDrone, outs: list[Output]) -> None:
        """Carry out a matcher's outputs: send datagrams, resolve futures, tell listeners."""
        if not outs:
            return
        now = self.clock.now()
        # With no listener (a lockstep run's transport), no event is made to tell nobody:
        # a frozen TransportEvent per output was most of this call.
        tell = bool(self._listeners)
        events: list[TransportEvent] = []
        for out in outs:
            if isinstance(out, Send):
                if not self._closed and self.error is None:
                    for data in _datagrams(out):
                        self._send_datagram(data, d.address)
                    d.sent_s = now
                if tell:
                    events.append(
                        TransportEvent("send", d.address, now, text=out.text,
                                       attempt=out.attempt, keepalive=out.keepalive,
                                       frame_index=out.frame_index)
                    )  # fmt: skip
            elif isinstance(out, Completed):
                if isinstance(out.token, Future) and not out.token.done():
                    out.token.set_result(out.reply)
                if tell:
                    events.append(
                        TransportEvent("reply", d.address, now, text=out.reply.command,
                                       reply=out.reply, keepalive=out.token is None)
                    )  # fmt: skip
            elif isinstance(out, Dropped):
                d.dropped.append(out)
                if tell:
                    events.append(
                        TransportEvent("drop", d.address, now, text=out.text, reason=out.reason)
                    )
        if events:
            self._tell(events)

    def _tell(self, events: list[TransportEvent]) -> None:
        with self._lock:
            listeners = list(self._listeners)
        for ev in events:
            for fn in listeners:
                try:
                    fn(ev)
                except Exception as exc:  # a broken listener must not stop the I/O thread
                    self.listener_errors += 1
                    if len(self.listener_faults) < 100:  # kept for whoever reports them
                        self.listener_faults.append(f"transport listener: {exc!r}")

    def _on_reply(self, data: bytes, src: Address) -> None:
        with self._lock:
            d = self._drones.get(src)
            if d is None:
                return
            outs = d._matcher.receive_reply(data, self.clock.now())
            self._fed(d)
        self._deliver(d, outs)

    def _on_state(self, data: bytes, src: Address) -> None:
        now = self.clock.now()
        with self._lock:
            # Only the drone's own (ip, port), the pair its replies come from: a datagram
            # from the same ip but another port is not its state (issue 19: a forged bat:5).
            d = self._drones.get(src)
            if d is None:
                self.foreign_state += 1
                return
            m = d._matcher
            last = d._last_parsed
            if last is not None and data == d._raw_state:
                # A drone at rest repeats its state string: reuse the parsed (frozen) fields,
                # and an idle matcher takes it without moving its deadline.
                sample = last.at(now)
                if m.take_repeat(sample):
                    if not self._listeners and not d._state_waiters:
                        return  # (most packets of a seed: nothing else to do)
                    outs: list[Output] = []
                else:
                    outs = m.receive_state(sample)
                    self._fed(d)
            else:
                sample = parse_state(data, now, self._state_memo)
                d._raw_state, d._last_parsed = data, sample
                outs = m.receive_state(sample)
                self._fed(d)
            if d._state_waiters:  # (every packet of every drone: no Condition call for nobody)
                d._state_changed.notify_all()
            listeners = bool(self._listeners)
        if outs:
            self._deliver(d, outs)
        if listeners:
            self._tell([TransportEvent("state", d.address, now, state=sample)])


class TelloTransport(TransportCore):
    """Owns the two UDP sockets and the I/O thread; hands out :class:`TelloDrone` handles.

    ``command_port``/``state_port`` 0 let the OS choose (read the bound ports back from the
    attributes of the same names). With the SITL bind ``127.0.0.1``: a wildcard bind of 8889
    collides with the SITL drones' own 8889 binds on ``127.0.0.x``.
    """

    def __init__(
        self,
        local_ip: str = "127.0.0.1",
        command_port: int = COMMAND_PORT,
        state_port: int = STATE_PORT,
        clock: Clock | None = None,
        config: MatcherConfig | None = None,
    ) -> None:
        super().__init__(clock, config)
        self._cmd = _bind(local_ip, command_port, "command")
        try:
            self._state = _bind(local_ip, state_port, "state")
        except BaseException:
            self._cmd.close()
            raise
        self.local_ip = local_ip
        self.command_port: int = self._cmd.getsockname()[1]
        self.state_port: int = self._state.getsockname()[1]
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._selector = selectors.DefaultSelector()
        for sock in (self._cmd, self._state, self._wake_r):
            sock.setblocking(False)
            self._selector.register(sock, selectors.EVENT_READ)
        self._thread = threading.Thread(target=self._loop, name="tello-transport", daemon=True)

    def start(self) -> TelloTransport:
        """Start the I/O thread (``with`` does it on entry). Idempotent."""
        with self._lock:
            if not self._thread.is_alive() and not self._closed and self._thread.ident is None:
                self._thread.start()
        return self

    def close(self) -> None:
        """Stop the I/O thread, cancel pending commands, close the sockets. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._wake()
        started = self._thread.ident is not None
        if started and threading.current_thread() is not self._thread:
            self._thread.join(timeout=10)
        self._cancel_all("transport closed")
        self._selector.close()
        for sock in (self._cmd, self._state, self._wake_r, self._wake_w):
            sock.close()

    def __enter__(self) -> TelloTransport:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the edge -------------------------------------------------------------------------

    def _send_datagram(self, data: bytes, address: Address) -> None:
        with contextlib.suppress(OSError):
            self._cmd.sendto(data, address)

    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            self._wake_w.send(b"\0")

    def _next_timeout_wall(self) -> float:
        due = self.next_deadline_s()
        if not math.isfinite(due):
            return 1.0
        wait = self.clock.wall_timeout(due - self.clock.now()) or 0.0
        return min(1.0, max(0.0, wait))

    def _loop(self) -> None:
        try:
            self._serve()
        except BaseException as exc:  # a dead I/O thread must not leave callers waiting forever
            self.error = exc
            self._cancel_all(f"transport failed: {exc!r}")

    def _serve(self) -> None:
        while not self._closed:
            for key, _ in self._selector.select(self._next_timeout_wall()):
                sock = key.fileobj
                if sock is self._wake_r:
                    with contextlib.suppress(OSError):
                        while self._wake_r.recv(4096):
                            pass
                elif sock is self._cmd:
                    self._drain(self._cmd, self._on_reply)
                elif sock is self._state:
                    self._drain(self._state, self._on_state)
            if self._closed:
                break
            self.tick_due(self.clock.now())

    def _drain(self, sock: socket.socket, handle: Callable[[bytes, Address], None]) -> None:
        for _ in range(256):  # bounded so one flood cannot starve deadlines
            try:
                data, src = sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable from a closed peer: ignore, go on
                continue
            handle(data, (src[0], int(src[1])))


def _datagrams(out: Send) -> list[bytes]:
    """The datagrams of one send: the text, or its framed copies (``docs/tello-link.md``)."""
    if out.frame_index is None:
        return [out.text.encode("utf-8")]
    return [frame(out.frame_index, k, out.text).encode("utf-8") for k in range(out.copies)]


def _bind(ip: str, port: int, what: str) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((ip, port))
    except OSError as exc:
        sock.close()
        why = "address already in use" if exc.errno == errno.EADDRINUSE else exc.strerror
        raise TransportError(f"cannot bind the Tello {what} port {ip}:{port}: {why}") from None
    return sock


def _floored(config: MatcherConfig, clock: Clock) -> MatcherConfig:
    """Under an accelerated clock keep the short timeout ≥ 0.1 s of wall (a loaded CPU), but
    at most 3 s simulated: a read or ``EXT led`` whose reply is lost is re-sent well inside
    the 15 s watchdog (which counts from the last datagram the drone *received*), so it takes
    four lost copies in a row, not two, to let a hovering drone land itself.

    A spurious timeout costs little: reads are re-sent, and a motion whose ``ok`` is late goes
    to verification, where the state stream shows it ran."""
    short_s = max(config.short_timeout_s, min(0.1 * clock.speed, 3.0))
    resend_s = max(config.framed_resend_s, min(0.05 * clock.speed, 2.0))
    if short_s == config.short_timeout_s and resend_s == config.framed_resend_s:
        return config
    return replace(config, short_timeout_s=short_s, framed_resend_s=resend_s)
