"""The station's MAVLink I/O edge: one link, one I/O thread, the sans-I/O cores fed from it.

Theory of operation
-------------------
The protocol cores live in their own modules: :class:`~gcs.link.mission_upload.MissionUpload`
(mission upload handshake), :class:`~gcs.link.command_tx.CommandTransaction` (COMMAND_LONG →
COMMAND_ACK), :class:`~gcs.link.param_set.ParamSetTransaction` (PARAM_SET → PARAM_VALUE) and
:class:`~gcs.link.telemetry.TelemetryCache` (per-vehicle state). They take a clock value (seconds)
with every call and return the messages to send; they never read a clock or touch a socket.
:class:`GcsLink` is the edge: one pymavlink connection (``udpin:``/``udpout:``/``tcp:``/serial),
one I/O thread that reads, feeds the cores, polls their timeouts, sends the GCS heartbeat at
1 Hz and writes the ``.tlog``; all its times come from the shared :class:`~planner.clock.Clock`,
so under the SITL's accelerated clock every timeout is in simulated seconds (with a floor in
wall time so a loaded CPU does not cause spurious retries).
"""

from __future__ import annotations

import contextlib
import math
import struct
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Future
from pathlib import Path
from typing import Any, BinaryIO

from bridge.mavlink_dialect import statustext_chunks
from gcs.link.command_tx import CommandOutcome, CommandSpec, CommandTransaction
from gcs.link.mavlink_ids import AUTOPILOT_COMPID, GCS_COMPID, GCS_SYSID, mavlink, mavutil
from gcs.link.mission_upload import MissionUpload, UploadOutcome
from gcs.link.param_set import ParamSetTransaction
from gcs.link.telemetry import (
    IDLE_AFTER_S,
    IDLE_RATE_HZ,
    STREAM_RATES_HZ,
    LandedState,
    TelemetryCache,
    VehicleTelemetry,
    stream_requests,
)
from planner.clock import Clock
from planner.errors import SkylampError
from planner.mission import MissionItem
from planner.stopping import ThreadGroup

__all__ = ["GcsLink", "MessageListener"]


_STAMP = struct.Struct(">Q")


class _TlogWriter:
    """A ``.tlog`` as MAVProxy writes it: 8-byte big-endian µs timestamp + the raw frame.

    Stamps are ``epoch0_s + clock.now()``: simulated time anchored at the run's wall start,
    so a replay shows the simulated pace and durations read from it are the drones' own.
    """

    def __init__(self, path: Path, clock: Clock, epoch0_s: float) -> None:
        self._file: BinaryIO = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._clock = clock
        self._epoch0_s = epoch0_s
        self._lock = threading.Lock()
        self._last_usec = 0

    def write(self, buf: bytes | bytearray) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.write(self._stamp() + buf)

    def write_all(self, bufs: Sequence[bytes | bytearray]) -> None:
        """:meth:`write` each of ``bufs`` in turn, with one stamp: for frames read at one
        instant of a clock that stands still meanwhile (a lockstep step), where each
        :meth:`write` would stamp the same."""
        with self._lock:
            if not self._file.closed:
                stamp = self._stamp()
                self._file.write(stamp + stamp.join(bufs))

    def _stamp(self) -> bytes:
        """Now's stamp, under the lock and never backwards: two threads write (sends,
        receives)."""
        usec = int((self._epoch0_s + self._clock.now()) * 1e6)
        if usec < self._last_usec:
            usec = self._last_usec
        self._last_usec = usec
        return _STAMP.pack(usec)

    def close(self) -> None:
        with self._lock:
            self._file.close()


MessageListener = Callable[[Any, float], None]


def _stream_requests(sysid: int, requests: Iterable[tuple[str, float]]) -> list[Any]:
    """SET_MESSAGE_INTERVAL for each ``(stream, interval µs)`` (−1: off):
    :func:`gcs.link.telemetry.stream_requests`."""
    return [
        mavlink.MAVLink_command_long_message(
            sysid,
            AUTOPILOT_COMPID,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            0,
            getattr(mavlink, f"MAVLINK_MSG_ID_{name}"),
            interval_us,
            0,
            0,
            0,
            0,
            0,
        )  # fmt: skip
        for name, interval_us in requests
    ]


def _poll_each(table: dict[Any, tuple[Any, Future[Any]]], now: float) -> list[Any]:
    """Poll every transaction of ``table`` (a mission upload or a command and its future) at
    ``now``; a finished one is settled and forgotten: it answers nothing more, and every message
    would otherwise be offered to each transaction of the run."""
    out: list[Any] = []
    for key, (tx, fut) in list(table.items()):
        out += tx.poll(now)
        if tx.outcome is not None:
            del table[key]
            if not fut.done():
                fut.set_result(tx.outcome)
    return out


class GcsLink:
    """A ground station on one MAVLink link: discovery, missions, commands, telemetry.

    ``url`` is pymavlink's: ``udpin:127.0.0.1:14550`` (port 0 = any; see ``local_port``),
    ``udpout:127.0.0.1:14550``, ``tcp:127.0.0.1:5760``, or a serial device. Use as a context
    manager; the I/O thread starts on entry and is joined on exit.
    """

    def __init__(
        self,
        url: str,
        clock: Clock,
        *,
        tlog_path: Path | None = None,
        epoch0_s: float = 0.0,
        own_sysid: int = GCS_SYSID,
        heartbeat_period_s: float = 1.0,
        min_wall_timeout_s: float = 0.3,
        poll_wall_s: float = 0.01,
        conn: Any = None,
        set_rates: bool = True,
    ) -> None:
        """``conn``, if given, replaces the pymavlink connection ``url`` would open (the
        lockstep path's network endpoint, :mod:`gcs.sitl.lockstep`); then no thread runs and the
        owner calls :meth:`step` when :meth:`next_deadline_s` comes. ``set_rates`` (on every
        path) asks every vehicle, once when first heard, for the streams the station reads at
        the rates it needs and for none of the others
        (:data:`gcs.link.telemetry.STREAM_RATES_HZ`; a dashboard asks for what it shows
        besides with :meth:`ask_streams`): packing and parsing what nobody reads was a third
        of a simulated run's MAVLink work. ``False`` keeps the vehicle's own defaults (a test
        that wants to hear every stream)."""
        self.url = url
        self.clock = clock
        self.own_sysid = own_sysid
        self.telemetry = TelemetryCache()
        self._heartbeat_period_s = heartbeat_period_s
        self._min_wall_timeout_s = min_wall_timeout_s
        self._poll_wall_s = poll_wall_s
        self._lock = threading.RLock()
        self._send_lock = threading.Lock()
        self._uploads: dict[tuple[int, int], tuple[MissionUpload, Future[UploadOutcome]]] = {}
        self._commands: dict[
            tuple[int, int], tuple[CommandTransaction, Future[CommandOutcome]]
        ] = {}
        self._listeners: list[MessageListener] = []
        self._params: list[tuple[ParamSetTransaction, Future[float | None]]] = []
        self._stop = threading.Event()
        self._changed = threading.Condition(self._lock)
        self._waiters = 0  # threads in wait_for: a message wakes them (none on lockstep)
        self._next_heartbeat_s = -math.inf
        self._due_s: float | None = None  # next_deadline_s, cached (lockstep)
        self._text_id = 0  # the last STATUSTEXT chunk id said
        if conn is None:
            from bridge.link_url import check_link_url, check_port_free

            check_port_free(check_link_url(url))
        try:
            self._conn = conn or mavutil.mavlink_connection(
                url, source_system=own_sysid, source_component=GCS_COMPID, autoreconnect=False
            )
        except Exception as exc:  # pymavlink raises bare OSError/ValueError/serial errors
            raise SkylampError(f"--mavlink {url!r}: cannot open link ({exc})") from None
        self._threaded = conn is None
        self._tlog = _TlogWriter(tlog_path, clock, epoch0_s) if tlog_path else None
        self._threads = ThreadGroup(f"gcs-link {url}")
        self._closed = False
        self.messages_received = 0
        self._set_rates = set_rates
        self._rates: dict[str, float] = dict(STREAM_RATES_HZ)  # what every vehicle is asked
        self._asked: dict[int, set[str]] = {}  # per vehicle heard: the streams asked on
        # On the ground, disarmed and with no transaction this long: the idle rates (None:
        # never; gcs.link.telemetry.IDLE_RATE_HZ).
        self.idle_after_s: float | None = IDLE_AFTER_S
        self._idle: set[int] = set()  # vehicles asked for the idle rates
        self._active_s: dict[int, float] = {}  # when each was last seen busy

    # -- lifecycle

    def __enter__(self) -> GcsLink:
        self.start()
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc is None:
            self.close()
            return
        with contextlib.suppress(Exception):  # the body's own error is the one to see
            self.close()

    def start(self) -> None:
        """Start the I/O thread (``with`` does it on entry; the lockstep path has none)."""
        if self._threaded and not self._threads.alive:
            self._threads.spawn(self._serve, name=f"gcs-link {self.url}")

    def close(self) -> None:
        """Stop the I/O thread, close the link, settle every pending transaction; an error
        the I/O thread died of is raised here (after the closing is done). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        try:
            self._threads.join(timeout_s=5)
        finally:
            self._conn.close()
            if self._tlog is not None:
                self._tlog.close()
            self._settle_pending()

    def _serve(self) -> None:
        try:
            self._run()
        except BaseException:
            # A dead I/O thread must not leave the run waiting for replies for ever.
            self._settle_pending()
            raise

    def _settle_pending(self) -> None:
        with self._lock:
            for _, fut in self._uploads.values():
                if not fut.done():
                    fut.set_result(UploadOutcome(False, None, "link closed", 0))
            for tx, cfut in self._commands.values():
                if not cfut.done():
                    cfut.set_result(CommandOutcome(tx.spec.command, None, tx.attempts))
            for _, pfut in self._params:
                if not pfut.done():
                    pfut.set_result(None)
            self._uploads.clear()
            self._commands.clear()
            self._params.clear()

    @property
    def local_port(self) -> int | None:
        """The bound UDP/TCP port (useful with ``udpin:127.0.0.1:0``)."""
        sock = getattr(self._conn, "port", None)
        try:
            return int(sock.getsockname()[1]) if sock is not None else None
        except (OSError, AttributeError, TypeError):
            return None

    # -- timeouts: simulated seconds, but never shorter than a wall floor

    def sim_timeout(self, spec_s: float) -> float:
        return max(spec_s, self._min_wall_timeout_s * self.clock.speed)

    # -- public API

    def add_listener(self, listener: MessageListener) -> None:
        """Call ``listener(msg, now_s)`` from the I/O thread for every received message."""
        with self._lock:
            self._listeners.append(listener)

    def vehicles(self) -> dict[int, VehicleTelemetry]:
        """A snapshot copy of every vehicle seen so far."""
        with self._lock:
            return {k: v.copy() for k, v in self.telemetry.vehicles.items()}

    def vehicle(self, sysid: int) -> VehicleTelemetry | None:
        with self._lock:
            v = self.telemetry.vehicles.get(sysid)
            return v.copy() if v is not None else None

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Wait (simulated seconds) until ``predicate()`` holds; re-checked on every message."""
        deadline = self.clock.now() + timeout_s
        with self._changed:
            while not predicate():
                left = deadline - self.clock.now()
                if left <= 0 or self._stop.is_set():
                    return predicate()
                self._waiters += 1
                try:
                    self._changed.wait(min(self.clock.wall_timeout(left) or 0.0, 0.2))
                finally:
                    self._waiters -= 1
        return True

    def wait_vehicles(self, count: int, timeout_s: float, *, settle_s: float = 0.0) -> list[int]:
        """Sysids of the vehicles heard within ``timeout_s``; waits until ``count`` are seen."""
        self.wait_for(lambda: len(self.telemetry.vehicles) >= count, timeout_s)
        if settle_s > 0:
            self.clock.sleep(settle_s)
        with self._lock:
            return sorted(self.telemetry.vehicles)

    def upload_mission(
        self,
        sysid: int,
        items: Sequence[MissionItem],
        *,
        mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
    ) -> Future[UploadOutcome]:
        fut: Future[UploadOutcome] = Future()
        up = MissionUpload(
            sysid,
            items,
            mission_type=mission_type,
            own_sysid=self.own_sysid,
            ack_timeout_s=self.sim_timeout(1.5),
            item_timeout_s=self.sim_timeout(1.5),
        )
        with self._lock:
            key = (sysid, mission_type)
            old = self._uploads.get(key)
            if old is not None and not old[1].done():
                raise RuntimeError(f"an upload to vehicle {sysid} is already running")
            self._uploads[key] = (up, fut)
            now = self.clock.now()
            out = self._wake(sysid, now) + up.start(now)
        self._send_all(out)
        return fut

    def command(self, sysid: int, spec: CommandSpec) -> Future[CommandOutcome]:
        """Send a COMMAND_LONG; the future gives its outcome. One per (vehicle, command)."""
        fut: Future[CommandOutcome] = Future()
        tx = CommandTransaction(
            sysid,
            spec,
            own_sysid=self.own_sysid,
            timeout_s=self.sim_timeout(1.0),
            in_progress_timeout_s=self.sim_timeout(60.0),
        )
        with self._lock:
            key = (sysid, spec.command)
            old = self._commands.get(key)
            # ACKs carry only the command id: two of a kind in flight would be ambiguous.
            old_fut = old[1] if old is not None and not old[1].done() else None
            if old_fut is None:
                self._commands[key] = (tx, fut)
                now = self.clock.now()
                out = self._wake(sysid, now) + tx.start(now)
        if old_fut is not None:
            # Start this one when the earlier one is over, from a callback: neither the
            # caller nor the lockstep loop may block on it.
            old_fut.add_done_callback(lambda _f: self._chain(sysid, spec, fut))
            return fut
        self._send_all(out)
        return fut

    def _chain(self, sysid: int, spec: CommandSpec, fut: Future[CommandOutcome]) -> None:
        self.command(sysid, spec).add_done_callback(lambda f: fut.set_result(f.result()))

    def set_param(
        self, sysid: int, name: str, value: float, *, param_type: int | None = None
    ) -> Future[float | None]:
        """PARAM_SET; the future gives the value the vehicle echoes (None: no answer)."""
        fut: Future[float | None] = Future()
        ptype = mavlink.MAV_PARAM_TYPE_REAL32 if param_type is None else param_type
        tx = ParamSetTransaction(
            sysid, name, value, param_type=ptype, timeout_s=self.sim_timeout(1.0)
        )
        with self._lock:
            self._params.append((tx, fut))
            now = self.clock.now()
            out = self._wake(sysid, now) + tx.start(now)
        self._send_all(out)
        return fut

    def send(self, msg: Any) -> None:
        self._send_all([msg])

    def ask_streams(self, rates: Mapping[str, float]) -> None:
        """Ask every vehicle for these streams too (name → Hz), as a view that shows them does
        (:data:`gcs.link.telemetry.DASHBOARD_STREAMS_HZ`): a vehicle already heard is asked
        when its next message comes, in the link's own thread or step (so any thread may
        call this), one heard later when first heard. Idempotent; nothing without
        ``set_rates``."""
        with self._lock:
            self._rates.update(rates)

    def say(self, severity: int, text: str) -> None:
        """A STATUSTEXT from the station (MAVLink 2 chunks beyond 50 characters): a bridge
        tells it to every other ground station linked to it
        (docs/mavlink-vehicle.md#ground-station-texts)."""
        with self._lock:
            self._text_id = self._text_id % 65535 + 1
            text_id = self._text_id
        self._send_all(statustext_chunks(severity, text, text_id))

    # -- the I/O thread

    def _send_all(self, msgs: Iterable[Any]) -> None:
        self._due_s = None  # every new transaction sends first: its timeout is a deadline
        for msg in msgs:
            with self._send_lock:
                try:
                    self._conn.mav.send(msg)
                except OSError:
                    continue
                if self._tlog is not None:
                    self._tlog.write(bytes(msg.get_msgbuf()))

    def _heartbeat(self) -> Any:
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
        )

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self._conn.recv_msg()
            except (OSError, ValueError):
                msg = None
                if self._stop.is_set():
                    break
            self._handle(msg, self.clock.now())
            if msg is None:
                try:
                    self._conn.select(self._poll_wall_s)
                except (OSError, ValueError):
                    if self._stop.is_set():
                        break

    # -- the per-step logic, shared by the I/O thread and the lockstep path

    def next_deadline_s(self) -> float:
        """When :meth:`step` next has work: now if a frame is waiting, else the next GCS
        heartbeat or transaction timeout (cached until a step or a new transaction)."""
        if getattr(self._conn, "pending", False):
            return -math.inf
        if self._due_s is None:
            with self._lock:
                due = self._next_heartbeat_s
                for up, _ in self._uploads.values():
                    due = min(due, up.next_deadline_s)
                for tx, _ in self._commands.values():
                    due = min(due, tx.next_deadline_s)
                for ptx, _ in self._params:
                    due = min(due, ptx.next_deadline_s)
            self._due_s = due
        return self._due_s

    def step(self, now_s: float) -> None:
        """Everything due at ``now_s`` (no thread): every frame that arrived, then timeouts."""
        conn = self._conn
        recv_all = getattr(conn, "recv_all", None)  # the lockstep endpoint's: all at once
        if recv_all is not None and conn.pending:
            self._receive(recv_all(), now_s)
        while getattr(conn, "pending", False):
            msg = conn.recv_msg()
            if msg is not None:
                self._handle(msg, now_s)
        self._handle(None, now_s)

    def _receive(self, msgs: Sequence[Any], now: float) -> None:
        """:meth:`_handle` each of ``msgs`` in turn. A vehicle's stream message with nothing
        else to do (no transaction open, no listener, no thread waiting, the vehicle asked
        for its streams already: most messages of a run) is taken here, without the calls
        and lists each ``_handle`` makes; it does what ``_handle`` would, in the same order:
        the count, the ``.tlog``, the cache, the idle rates, the heartbeat.
        ``tests/test_mavlink_gcs.py`` replays a run's frames both ways."""
        self._due_s = None
        tlog = self._tlog
        on_message = self.telemetry.on_message
        asked_of = self._asked
        rates = self._rates
        idle = self._idle
        active_s = self._active_s
        pace = self.idle_after_s is not None and self._set_rates
        on_ground = LandedState.ON_GROUND
        n = len(msgs)
        i = 0
        while i < n:
            out: list[Any] = []
            frames: list[bytes | bytearray] = []  # for the .tlog, written before anything sent
            msg = msgs[i]
            with self._lock:
                # (None of these changes but under the lock, and nothing below opens one.)
                quick = pace and not (
                    self._uploads or self._commands or self._params or self._listeners
                    or self._waiters
                )  # fmt: skip
                n_rates = len(rates)
                while quick and i < n:
                    msg = msgs[i]
                    asked = asked_of.get(msg.get_srcSystem())
                    if asked is None or len(asked) != n_rates or msg.get_type() == "BAD_DATA":
                        break  # a vehicle first heard, or asked for more: the long way
                    i += 1
                    self.messages_received += 1
                    frames.append(msg.get_msgbuf())
                    v = on_message(msg, now)
                    if v is not None:
                        sysid = v.sysid
                        if v.armed or v.landed_state != on_ground:
                            if sysid in idle:
                                out += self._wake(sysid, now)
                            else:
                                active_s[sysid] = now
                        elif sysid not in idle:
                            out += self._pace(v, now, False)
                    if now >= self._next_heartbeat_s:
                        self._next_heartbeat_s = now + self._heartbeat_period_s
                        out.append(self._heartbeat())
                    if out:
                        break
                if frames and tlog is not None:
                    tlog.write_all(frames)
            if out:
                self._send_all(out)
            elif i < n:  # one the long way
                self._handle(msg, now)
                i += 1

    def _handle(self, msg: Any, now: float) -> None:
        """Feed one received message (or none) to the cores, poll their timeouts, send what
        they return and the 1 Hz heartbeat."""
        self._due_s = None
        out: list[Any] = []
        listeners: Sequence[MessageListener] = ()
        with self._lock:
            # Most messages arrive with no transaction open: only a stream's update.
            busy = bool(self._uploads or self._commands or self._params)
            if msg is not None and msg.get_type() != "BAD_DATA":
                self.messages_received += 1
                if self._tlog is not None:
                    self._tlog.write(msg.get_msgbuf())
                v = self.telemetry.on_message(msg, now)
                if self._set_rates and v is not None:
                    asked = self._asked.get(v.sysid)
                    if asked is None:
                        self._asked[v.sysid] = set(self._rates)
                        out += _stream_requests(v.sysid, stream_requests(self._rates))
                    elif len(asked) != len(self._rates):  # a view asked for more since
                        idle = v.sysid in self._idle
                        more = [(k, 1e6 / (IDLE_RATE_HZ if idle else hz))
                                for k, hz in self._rates.items() if k not in asked]  # fmt: skip
                        asked.update(self._rates)
                        out += _stream_requests(v.sysid, more)
                    if self.idle_after_s is not None:
                        out += self._pace(v, now, busy)
                if busy:
                    for up, _ in self._uploads.values():
                        out += up.on_message(msg, now)
                    for tx, _ in self._commands.values():
                        out += tx.on_message(msg, now)
                    for ptx, _ in self._params:
                        out += ptx.on_message(msg, now)
                if self._listeners:
                    listeners = list(self._listeners)
            if not listeners:  # nothing of ours runs before the polling: one lock section
                if busy:
                    out += self._poll(now)
                if msg is not None and self._waiters:
                    self._changed.notify_all()
        if listeners:
            for listener in listeners:
                listener(msg, now)
            with self._lock:  # a listener may have opened a transaction
                if self._uploads or self._commands or self._params:
                    out += self._poll(now)
                if self._waiters:
                    self._changed.notify_all()
        if now >= self._next_heartbeat_s:
            self._next_heartbeat_s = now + self._heartbeat_period_s
            out.append(self._heartbeat())
        if out:
            self._send_all(out)

    def _wake(self, sysid: int, now: float) -> list[Any]:
        """``sysid`` is busy now (under the lock): its streams at their own rates again if it
        was asked for the idle ones."""
        self._active_s[sysid] = now
        if sysid not in self._idle:
            return []
        self._idle.discard(sysid)
        return _stream_requests(sysid, [(k, 1e6 / hz) for k, hz in self._rates.items()])

    def _pace(self, v: VehicleTelemetry, now: float, busy: bool = True) -> list[Any]:
        """The rates ``v`` streams at, from what its last message says (under the lock): idle
        once it has stood on the ground, disarmed, with no transaction, for ``idle_after_s``
        (``busy``: some transaction is open, with any vehicle)."""
        sysid = v.sysid
        if (
            v.armed
            or v.landed_state != LandedState.ON_GROUND
            or (busy and self._in_transaction(sysid))
        ):
            return self._wake(sysid, now)
        since = self._active_s.setdefault(sysid, now)
        assert self.idle_after_s is not None
        if sysid in self._idle or now - since < self.idle_after_s:
            return []
        self._idle.add(sysid)
        return _stream_requests(sysid, [(k, 1e6 / IDLE_RATE_HZ) for k in self._rates])

    def _in_transaction(self, sysid: int) -> bool:
        return (
            any(k[0] == sysid for k in self._uploads)
            or any(k[0] == sysid for k in self._commands)
            or any(tx.target_system == sysid for tx, _ in self._params)
        )

    def _poll(self, now: float) -> list[Any]:
        """Every transaction's timeouts at ``now``; the finished ones settled (under the lock)."""
        out = _poll_each(self._uploads, now) + _poll_each(self._commands, now)
        for ptx, pfut in self._params:
            out += ptx.poll(now)
            if ptx.finished and not pfut.done():
                pfut.set_result(ptx.result)
        self._params = [p for p in self._params if not p[1].done()]
        return out
