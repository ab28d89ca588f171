"""The MAVLink bridge: every Tello a PX4-like MAVLink vehicle, one I/O thread for all links.

Python API (stable; used by ``skylamp bridge``, ``skylamp run``/``demo`` and the tests)::

    from bridge.server import Bridge, BridgeConfig, LinkSpec
    cfg = BridgeConfig(
        tellos=[("127.0.0.11", 8889), ("127.0.0.12", 8889)],   # sysid 1, 2 in this order
        mavlink_urls=["udpout:127.0.0.1:14550",                 # every vehicle on this link
                      LinkSpec("udpin:127.0.0.1:0", sysids=(2,))],  # only vehicle 2 here
        home=(39.9929, 116.3964, 45.0),                         # lat, lon, alt AMSL of the base
        signing_key=None,                                       # or a key file path / 32 bytes
        params={"MPC_XY_CRUISE": 0.8})                          # initial parameter values
    with Bridge(cfg, clock=clock, transport=tp) as b:           # tp: a TelloTransport, or None
        b.links[1].address          # the bound (ip, port) of a udpin/tcpin link (port 0 = any)
        b.vehicle(2).snapshot(...)  # read a vehicle (call under ``with b.lock:``)
        b.wait_for(lambda b: b.vehicle(1).armed, timeout_s=10)

What a caller may read (under ``b.lock``): ``b.vehicles`` / ``b.vehicle(sysid)`` →
:class:`~bridge.vehicle.Vehicle` with ``armed``, ``mode`` (:class:`~bridge.modes.Mode`),
``phase``, ``position_m`` (east, north, up from home), ``battery_pct``, ``link_ok``,
``lamp_on``, ``mission`` (items, steps, current_seq), ``table[NAME]`` (parameters),
``statustexts`` and ``sdk_log`` (recent); ``b.gcs_texts`` (what ground stations said,
each relayed to the other links: :mod:`bridge.gcs_text`); ``b.errors``/``b.last_error``
(0/"" in a healthy run), ``b.signing_rejects``, ``b.links[i].bad_frames``. Parameters
that shape a run: ``GF_MAX_HOR_DIST`` (30 m) / ``GF_MAX_VER_DIST`` (8 m) refuse missions
beyond them, ``BAT_RESERVE_PCT`` (10) is the battery failsafe, ``COM_DL_LOSS_T`` (10 wall s)
the GCS-loss one (armed only once a GCS heartbeat was seen).

The MAVLink side of ``bridge/``: :mod:`bridge.mavlink_dialect` (MAVLink 2, ``Out``),
:mod:`bridge.mavlink_link` (links), :mod:`bridge.signing`, and the sans-I/O cores
:mod:`bridge.vehicle` (modes, phases, estimate, failsafes), :mod:`bridge.mission`,
:mod:`bridge.commands`, :mod:`bridge.params`, :mod:`bridge.telemetry`, :mod:`bridge.translate`.

``transport=None`` makes the bridge open its own :class:`~bridge.transport.TelloTransport`
on ``local_ip`` (state port ``state_port``, default the Tello's 8890) and close it on exit; a
given transport is shared and left open. ``clock`` defaults to the wall clock; pass the SITL's
shared :class:`~planner.clock.ScaledClock` so flight times, hovers and telemetry stamps are in the
drones' time.

Theory of operation: one thread waits in ``selectors`` on every link's descriptor and a wake-up
socket; a Tello reply resolves a transport future whose callback queues it and writes the
wake-up byte. Each pass: read and dispatch MAVLink (by ``target_system``: 0 = every vehicle;
a GCS HEARTBEAT feeds every vehicle's GCS-loss failsafe), hand replies to their vehicles, then
``tick`` each vehicle (state packet, failsafes, tasks, telemetry) and send what it returns —
replies only on the link they answer, everything else on every link that carries the
vehicle — and submit its SDK strings. Nothing else runs in that thread, so a vehicle's
heartbeat comes from the same loop that does its work (``docs/mavlink-vehicle.md#link``). On
the lockstep path (``start(thread=False)``, :meth:`Bridge.step`) a vehicle is ticked only when
an input reached it or its own deadline came (``docs/bridge.md#when-a-vehicle-ticks``). Any
exception while handling one message is kept (``last_error``), queued for the console
(``take_faults``) and told to the GCSs by STATUSTEXT, and the loop goes on. ``close()`` stops
the thread, joins it and closes the links (and the own transport); the signing timestamp is
already on disk.
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import math
import queue
import selectors
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence, Sized
from concurrent.futures import Future
from dataclasses import dataclass, field, replace
from typing import Any

from bridge.gcs_text import GcsText, TextAssembly
from bridge.mavlink_dialect import STATUSTEXT_MAX, Out, mavlink, statustext, statustext_chunks
from bridge.mavlink_link import Link
from bridge.params import ParamTable
from bridge.signing import SigningState, load_key
from bridge.tello_protocol import Framing, Reply
from bridge.vehicle import HOVER_RC_S, Vehicle
from planner.clock import Clock, WallClock
from planner.errors import SkylampError
from planner.geo import Origin
from planner.legs import WITNESS_CM

__all__ = ["Bridge", "BridgeConfig", "LinkSpec"]

DEFAULT_HOME = (39.9929, 116.3964, 45.0)
MAX_WAIT_WALL_S = 0.02  # the loop wakes at least this often (hover ends, keep-alives)
TICK_WALL_S = 0.005  # vehicles tick at most this often however busy the links are
REJECT_REPORT_S = 10.0  # at most one "refused frames" STATUSTEXT per this many wall seconds
FAULT_REPORT_S = 1.0  # at most one "Bridge fault" STATUSTEXT per this many wall seconds
_STATUSTEXT = mavlink.MAVLink_statustext_message  # the one message _send may chunk


@dataclass(frozen=True)
class LinkSpec:
    """A MAVLink URL and the system ids it carries (``None``: every vehicle)."""

    url: str
    sysids: tuple[int, ...] | None = None


@dataclass(frozen=True)
class BridgeConfig:
    tellos: Sequence[tuple[str, int]]
    mavlink_urls: Sequence[str | LinkSpec] = ("udpout:127.0.0.1:14550",)
    home: tuple[float, float, float] = DEFAULT_HOME
    # One home per Tello (where it stands: its launch pad); default every one at ``home``.
    homes: Sequence[tuple[float, float, float]] | None = None
    signing_key: bytes | str | None = None
    params: Mapping[str, float] = field(default_factory=dict)
    local_ip: str = "127.0.0.1"
    command_port: int = 0
    state_port: int = 8890
    first_sysid: int = 1
    max_wall_hz: float = 20.0
    # Mission pads on the floor, (number, lat, lon): each vehicle fixes its estimate over
    # them and re-centres on one before landing on it (docs/bridge.md#position-in-the-field).
    pads: Sequence[tuple[int, float, float]] = ()


class BridgeError(SkylampError):
    """A bridge configuration that cannot run."""


class Bridge:
    """Expose each Tello of ``config.tellos`` as MAVLink system 1..N on every link."""

    def __init__(
        self,
        config: BridgeConfig,
        clock: Clock | None = None,
        transport: Any | None = None,
        *,
        connect: Callable[[str], Any] | None = None,
    ) -> None:
        """``connect(url)``, if given, opens each link's connection instead of pymavlink (the
        lockstep path's network endpoints, :mod:`gcs.sitl.lockstep_edges`)."""
        if not config.tellos:
            raise BridgeError("no Tello given (--tello IP)")
        n = len(config.tellos)
        if not 1 <= config.first_sysid <= 255 - n:
            raise BridgeError(f"system ids {config.first_sysid}..{config.first_sysid + n - 1}")
        ParamTable(config.first_sysid, config.params)  # names and ranges: ParamError now
        self.config = config
        self.clock: Clock = clock or WallClock()
        self._own_transport = transport is None
        self.transport = transport
        self._connect = connect
        self._threaded = False
        self.lock = threading.RLock()
        self.vehicles: list[Vehicle] = []
        self.links: list[Link] = []
        self._links_of: dict[int, tuple[Link, ...]] = {}  # per system id, in links order
        self._text_ids: dict[int, int] = {}  # the last STATUSTEXT chunk id per vehicle
        self._gcs_texts = TextAssembly()
        # What ground stations said (recent), each told to the other links.
        self.gcs_texts: collections.deque[GcsText] = collections.deque(maxlen=100)
        self._errors = 0  # exceptions caught while handling one message or reply
        self._last_error = ""
        self._fault_lines: collections.deque[str] = collections.deque(maxlen=200)
        self._command_errors_seen: dict[int, int] = {}
        self._faults_total = 0  # every fault line ever queued
        self._transport_error_told = False
        self._faults_told = 0
        self._fault_told_s = -1e9
        self.received = 0
        self._signing: SigningState | None = None
        self._reported_s = -1e9
        self._reported_rejects = 0
        self._drones: dict[int, Any] = {}
        self._replies: queue.SimpleQueue[tuple[int, int, Future[Reply]]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._sel = selectors.DefaultSelector()
        self._fds: dict[int, int] = {}  # link index -> registered fd
        self._last_tick = 0.0
        self._due_s: float | None = None  # the lockstep deadline, cached between steps
        # Lockstep: each vehicle's own deadline (Vehicle.next_deadline_s, kept from its last
        # tick: a vehicle changes only inside step()) and the vehicles an input reached.
        self._vehicle_due_s: list[float] = []
        self._touched: set[int] = set()
        # Vehicles waiting for their next state packet (Vehicle.wants_state), by index.
        self._state_waiters: set[int] = set()
        self._link_inboxes: tuple[Sized, ...] = ()  # (lockstep: see start)
        self._polled_links: tuple[Link, ...] = ()

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> Bridge:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self, *, thread: bool = True) -> None:
        """Open the transport and the links; ``thread=False`` (the lockstep path) starts no
        I/O thread: the owner calls :meth:`step` when :meth:`next_deadline_s` comes."""
        cfg = self.config
        try:
            if self.transport is None:
                from bridge.transport import TelloTransport

                self.transport = TelloTransport(
                    local_ip=cfg.local_ip,
                    command_port=cfg.command_port,
                    state_port=cfg.state_port,
                    clock=self.clock,
                ).start()
            sysids = [cfg.first_sysid + i for i in range(len(cfg.tellos))]
            if cfg.homes is not None and len(cfg.homes) != len(cfg.tellos):
                raise BridgeError(f"homes: {len(cfg.homes)} for {len(cfg.tellos)} Tellos")
            homes = (
                [Origin(*h) for h in cfg.homes]
                if cfg.homes
                else [Origin(*cfg.home)] * len(cfg.tellos)
            )
            now = self.clock.now()
            for sysid, addr, home in zip(sysids, cfg.tellos, homes, strict=True):
                uid = int.from_bytes(hashlib.sha256(f"{addr[0]}:{addr[1]}".encode()).digest()[:8])
                self.vehicles.append(
                    Vehicle(sysid, home, boot_s=now, clock_speed=self.clock.speed,
                            params=cfg.params, uid=uid, max_wall_hz=cfg.max_wall_hz,
                            pads=tuple(cfg.pads))
                )  # fmt: skip
                fed = replace(self.transport.config, hover_rc_s=HOVER_RC_S)  # vehicle.py
                self._drones[sysid] = self.transport.drone((addr[0], addr[1]), fed)
            if cfg.signing_key is not None:
                try:
                    self._signing = SigningState(load_key(cfg.signing_key))
                except OSError as exc:
                    raise BridgeError(f"--signing-key: timestamp file: {exc.strerror}") from None
            for i, spec in enumerate(cfg.mavlink_urls):
                spec = spec if isinstance(spec, LinkSpec) else LinkSpec(spec)
                ids = list(spec.sysids) if spec.sysids is not None else sysids
                if not set(ids) <= set(sysids) or not ids:
                    raise BridgeError(f"link {spec.url}: system ids {ids} not in {sysids}")
                conn = self._connect(spec.url) if self._connect is not None else None
                self.links.append(Link(spec.url, ids, link_id=i, signing=self._signing, conn=conn))
        except BaseException:
            self._close_io()
            raise
        self._links_of = {
            sysid: tuple(link for link in self.links if sysid in link.encoders) for sysid in sysids
        }
        self._sel.register(self._wake_r, selectors.EVENT_READ, -1)
        for i, link in enumerate(self.links):
            self._register(i, link)
        # A lockstep endpoint's arrived datagrams (the deque its `pending` tests), read
        # directly in next_deadline_s, which runs every lockstep round; links without one
        # are asked `pending`, as before.
        inboxes = [getattr(link.conn, "inbox", None) for link in self.links]
        self._link_inboxes = tuple(q for q in inboxes if q is not None)
        self._polled_links = tuple(
            link for link, q in zip(self.links, inboxes, strict=True) if q is None
        )
        if not thread:
            self._vehicle_due_s = [-math.inf] * len(self.vehicles)  # each ticks at once
            return
        self._threaded = True
        self._thread = threading.Thread(target=self._loop, name="mavlink-bridge", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
        self._close_io()

    def _close_io(self) -> None:
        for link in self.links:
            link.close()
        if self._own_transport and self.transport is not None:
            self.transport.close()
            self.transport = None
        with contextlib.suppress(Exception):
            self._sel.close()
        self._wake_r.close()
        self._wake_w.close()

    # ------------------------------------------------------------------ queries

    def vehicle(self, sysid: int) -> Vehicle:
        return self.vehicles[sysid - self.config.first_sysid]

    def wait_for(self, predicate: Callable[[Bridge], bool], timeout_s: float = 10.0) -> bool:
        """Poll ``predicate(self)`` under the lock until true or ``timeout_s`` wall seconds."""
        deadline = time.monotonic() + timeout_s
        pause = threading.Event()
        while True:
            with self.lock:
                if predicate(self):
                    return True
            if time.monotonic() >= deadline:
                return False
            pause.wait(0.01)

    @property
    def errors(self) -> int:
        """Exceptions caught in the loop or in a command handler (0 in a healthy run)."""
        return self._errors + sum(len(v.commands.errors) for v in self.vehicles)

    @property
    def last_error(self) -> str:
        errs = [e for v in self.vehicles for e in v.commands.errors]
        return self._last_error or (errs[-1] if errs else "")

    @property
    def signing_rejects(self) -> int:
        """Incoming frames refused by signing (unsigned, bad signature, replayed)."""
        return sum(link.parser.signing.reject_count for link in self.links)

    # ------------------------------------------------------------------ loop

    def _wake(self) -> None:
        if not self._threaded:
            return  # the lockstep owner sees the queued reply in next_deadline_s()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"\0")

    def _register(self, index: int, link: Link) -> None:
        fd = link.fileno()
        old = self._fds.get(index)
        if fd == old:
            return
        if old is not None:
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(old)
            self._fds.pop(index, None)
        if fd is not None:
            self._sel.register(fd, selectors.EVENT_READ, index)
            self._fds[index] = fd

    def _link_s(self) -> float:
        return self.clock.now() / self.clock.speed

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._pass()
            except Exception:  # noqa: BLE001  (the heartbeats must outlive any one bug)
                if self._stop.is_set():
                    break
                with self.lock:
                    self._fault("loop")
                self._stop.wait(MAX_WAIT_WALL_S)  # no hot loop if it keeps failing

    def _pass(self) -> None:
        """One select, then everything that became due."""
        events = self._sel.select(self._wait_wall_s())
        with self.lock:
            for key, _ in events:
                index = key.data
                if index == -1:
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(4096)
                    continue
                self._read_link(index)
            self._drain_replies()
            now = time.monotonic()
            if now - self._last_tick >= TICK_WALL_S or not events:
                self._last_tick = now
                self._tick()
                self._housekeeping()

    # ------------------------------------------------------------------ lockstep (no thread)

    def next_deadline_s(self) -> float:
        """When :meth:`step` next has work: now if a link has a datagram or a Tello reply is
        queued, else the earliest vehicle deadline (docs/bridge.md#when-a-vehicle-ticks).
        Vehicles change only inside :meth:`step`, so their deadlines are kept from there."""
        # Asked every lockstep round: a plain loop, no generator to build.
        if not self._replies.empty():
            return -math.inf
        for inbox in self._link_inboxes:
            if inbox:
                return -math.inf
        for link in self._polled_links:
            if getattr(link.conn, "pending", False):
                return -math.inf
        for i in self._state_waiters:  # (rarely any: a leg waiting for a settled sample)
            v = self.vehicles[i]
            if v.is_new_state(self._drones[v.sysid].state):
                return -math.inf
        if self._due_s is None:
            due = math.inf
            for t in self._vehicle_due_s:
                if t < due:
                    due = t
            self._due_s = due
        return self._due_s

    def step(self, now_s: float) -> None:
        """One pass at ``now_s`` (``start(thread=False)``): read the links and the replies as a
        threaded pass does, then tick each vehicle an input reached (a message, a reply, a
        state packet it waits for: :attr:`Vehicle.wants_state`) or whose own deadline has come,
        and only those: a vehicle tells when its checks are next due
        (:meth:`Vehicle.next_deadline_s`), where the threaded loop ticks every vehicle on its
        select timeout."""
        self._due_s = None
        with self.lock:
            for index, link in enumerate(self.links):
                if _pending(link):
                    self._read_link(index)
            self._drain_replies()
            sim_s, link_s = self.clock.now(), self._link_s()
            touched, dues, waiters = self._touched, self._vehicle_due_s, self._state_waiters
            ticked = False
            for i, v in enumerate(self.vehicles):
                if (
                    dues[i] <= now_s
                    or v.sysid in touched
                    or (i in waiters and v.is_new_state(self._drones[v.sysid].state))
                ):
                    ticked = True
                    self._tick_vehicle(v, sim_s, link_s)
                    t = v.next_deadline_s()
                    dues[i] = math.inf if t is None else t
                    if v.wants_state:
                        waiters.add(i)
                    else:
                        waiters.discard(i)
            if touched or ticked:
                self._housekeeping()  # (as the threaded pass: after a tick, not every step)
            touched.clear()

    def _wait_wall_s(self) -> float:
        """Until the earliest vehicle deadline (a stream, a hover's end), at most
        MAX_WAIT_WALL_S: under a fast clock a hover then ends on time, not a tick late."""
        with self.lock:
            due = [t for v in self.vehicles if (t := v.next_deadline_s()) is not None]
        if not due:
            return MAX_WAIT_WALL_S
        left = (min(due) - self.clock.now()) / self.clock.speed
        return max(0.0, min(MAX_WAIT_WALL_S, left))

    def _read_link(self, index: int) -> None:
        link = self.links[index]
        msgs = link.read()
        self._register(index, link)  # tcpin: the descriptor changes on accept
        for msg in msgs:
            self.received += 1
            try:
                self._dispatch(index, msg)
            except Exception:  # noqa: BLE001
                self._fault(f"handling {msg.get_type()}")

    def _dispatch(self, index: int, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        link = self.links[index]
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS or msg.get_srcSystem() >= 200:
                link_s = self._link_s()
                for sysid in link.sysids:
                    v = self.vehicle(sysid)
                    v.on_gcs_heartbeat(link_s)
                    if v.has_output:  # "GCS link regained": said at once
                        self._touched.add(sysid)
            return
        if kind == "STATUSTEXT":
            self._relay_text(index, msg)
            return
        # TIMESYNC names no target: every vehicle of the link answers for its own clock.
        # MANUAL_CONTROL names its system in `target`.
        target: int | None = getattr(msg, "target_system", None)
        if kind == "TIMESYNC":
            target = 0
        elif kind == "MANUAL_CONTROL":
            target = msg.target
        if target is None:
            return
        compid = getattr(msg, "target_component", 0)
        if compid not in (0, 1):
            return
        sysids = link.sysids if target == 0 else ([target] if target in link.sysids else [])
        sim_s, link_s = self.clock.now(), self._link_s()
        for sysid in sysids:
            v = self.vehicle(sysid)
            outs = v.handle(msg, sim_s, link_s)
            self._send(sysid, outs, index)
            self._submit(v)  # a command's SDK string goes out now, not at the next tick
            self._touched.add(sysid)  # an input: its tasks and timers may have moved

    def _relay_text(self, index: int, msg: mavlink.MAVLink_message) -> None:
        """A ground station's STATUSTEXT (none of our vehicles sent it): once whole, said on
        every other link as the lowest-numbered vehicle that link carries
        (:mod:`bridge.gcs_text`). A vehicle's own text echoed back is not said again."""
        src = msg.get_srcSystem()
        if any(v.sysid == src for v in self.vehicles):
            return
        whole = self._gcs_texts.feed(index, src, msg.get_srcComponent(), msg.severity,
                                     msg.text, getattr(msg, "id", 0),
                                     getattr(msg, "chunk_seq", 0))  # fmt: skip
        if whole is None:
            return
        self.gcs_texts.append(whole)
        for k, link in enumerate(self.links):
            if k == index or not link.encoders:
                continue
            sysid = min(link.encoders)
            for part in self._chunked(sysid, statustext(whole.severity, whole.relayed()).msg):
                link.send(sysid, part)

    def _send(self, sysid: int, outs: list[Out], origin: int | None) -> None:
        # (Runs for every frame the bridge sends: the links of each system are listed once,
        # at start, and only a STATUSTEXT goes through _chunked.)
        links = self._links_of.get(sysid, ())
        for out in outs:
            msg = out.msg
            parts = self._chunked(sysid, msg) if isinstance(msg, _STATUSTEXT) else (msg,)
            to = (self.links[origin],) if out.reply and origin is not None else links
            for part in parts:
                for link in to:
                    link.send(sysid, part)

    def _chunked(self, sysid: int, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        """A long STATUSTEXT as MAVLink 2 chunks, each text of a vehicle with its own id."""
        # (A type test, not get_type(): this runs for every message; STATUSTEXT's own `id`
        # field is its chunk id, so `msg.id` cannot tell.)
        if (
            not isinstance(msg, mavlink.MAVLink_statustext_message)
            or len(msg.text) <= STATUSTEXT_MAX
        ):
            return [msg]
        text_id = self._text_ids.get(sysid, 0) % 65535 + 1
        self._text_ids[sysid] = text_id
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        return list(statustext_chunks(msg.severity, text, text_id))

    def _drain_replies(self) -> None:
        if self._replies.empty():  # (most passes: no queue.Empty raised to find that out)
            return
        sim_s = self.clock.now()
        while True:
            try:
                sysid, token, fut = self._replies.get_nowait()
            except queue.Empty:
                return
            try:
                reply = fut.result()
                v = self.vehicle(sysid)
                outs = v.on_reply(token, reply, sim_s) + v.advance(sim_s)
                self._send(sysid, outs, None)
                self._submit(v)  # the next leg leaves as soon as this one is answered
                self._touched.add(sysid)
            except Exception:  # noqa: BLE001
                self._fault(f"Tello reply to system {sysid}")

    def _tick(self) -> None:
        sim_s, link_s = self.clock.now(), self._link_s()
        self._touched.clear()
        for v in self.vehicles:
            self._tick_vehicle(v, sim_s, link_s)

    def _tick_vehicle(self, v: Vehicle, sim_s: float, link_s: float) -> None:
        drone = self._drones[v.sysid]
        try:
            state, framing = drone.heard()
            # Plain firmware (the probe found no "Re" framing): level legs carry a height
            # witness (docs/tello-link.md#the-height-witness).
            v.height_witness_cm = WITNESS_CM if framing is Framing.PLAIN else 0
            v.on_state(state, sim_s)
            v.fed_s = drone.sent_s  # the keep-alive counts from the last datagram sent
            outs = v.tick(sim_s, link_s)
            if outs:  # (most ticks of a landed vehicle send nothing)
                self._send(v.sysid, outs, None)
            for req in v.take_sdk():
                fut = drone.submit(req.text)
                fut.add_done_callback(lambda f, s=v.sysid, t=req.token: self._on_done(s, t, f))
        except Exception:  # noqa: BLE001
            self._fault(f"tick of system {v.sysid}")

    def _submit(self, v: Vehicle) -> None:
        drone = self._drones[v.sysid]
        for req in v.take_sdk():
            fut = drone.submit(req.text)
            fut.add_done_callback(lambda f, s=v.sysid, t=req.token: self._on_done(s, t, f))

    def _housekeeping(self) -> None:
        """Faults and signing refusals, told rate-limited. (The signing timestamp is persisted
        ahead of use by :class:`~bridge.signing.SigningState`, not here.)"""
        self._report_faults()
        if self._signing is None:
            return
        link_s = self._link_s()
        rejects = self.signing_rejects
        if rejects > self._reported_rejects and link_s - self._reported_s >= REJECT_REPORT_S:
            text = f"Signing: refused {rejects - self._reported_rejects} frames"
            self._reported_rejects, self._reported_s = rejects, link_s
            for v in self.vehicles:
                self._send(v.sysid, [statustext(mavlink.MAV_SEVERITY_WARNING, text)], None)

    def _fault(self, where: str) -> None:
        """An exception caught in the loop (call from its ``except``, under the lock): kept
        with its traceback, queued for the console (:meth:`take_faults`) and told to every
        GCS by STATUSTEXT, at most one per FAULT_REPORT_S wall seconds with a count."""
        kind, exc, _ = sys.exc_info()
        self._errors += 1
        self._last_error = traceback.format_exc(limit=5)
        self._note_fault(f"{where}: {kind.__name__ if kind else 'error'}: {exc}")
        self._report_faults()

    def _note_fault(self, line: str) -> None:
        self._fault_lines.append(line)
        self._faults_total += 1

    def _report_faults(self) -> None:
        seen_of = self._command_errors_seen
        for v in self.vehicles:  # a command handler's exceptions, answered FAILED
            errors = v.commands.errors
            seen = seen_of.get(v.sysid, 0)
            if len(errors) != seen:  # (after every tick: no slice while nothing is new)
                for err in errors[seen:]:
                    self._note_fault(f"system {v.sysid} command {err}")
                seen_of[v.sysid] = len(errors)
        for link in self.links:  # a pymavlink parser bug (the frame counts as bad)
            while link.faults:
                self._note_fault(link.faults.pop(0))
        tp_faults = getattr(self.transport, "listener_faults", None)
        while tp_faults:
            self._note_fault(tp_faults.pop(0))
        tp_error = getattr(self.transport, "error", None)
        if tp_error is not None and not self._transport_error_told:
            self._transport_error_told = True  # its I/O thread died: every drone is cut off
            self._note_fault(f"Tello transport stopped: {tp_error!r}")
        new = self._faults_total - self._faults_told
        now = self._link_s()  # the GCSs' pace (wall seconds), from the clock: no wall read
        if new <= 0 or now - self._fault_told_s < FAULT_REPORT_S:
            return
        self._faults_told, self._fault_told_s = self._faults_total, now
        last = self._fault_lines[-1] if self._fault_lines else "error"
        text = f"Bridge fault x{new}: {last}" if new > 1 else f"Bridge fault: {last}"
        for v in self.vehicles:
            with contextlib.suppress(Exception):  # reporting must not raise in an except
                self._send(v.sysid, [statustext(mavlink.MAV_SEVERITY_ERROR, text)], None)

    def take_faults(self) -> list[str]:
        """The faults caught since the last call, one line each (for the bridge console)."""
        with self.lock:
            self._report_faults()
            lines = list(self._fault_lines)
            self._fault_lines.clear()
        return lines

    def _on_done(self, sysid: int, token: int, fut: Future[Reply]) -> None:
        self._replies.put((sysid, token, fut))
        self._wake()


def _pending(link: Link) -> bool:
    """A lockstep link's endpoint has a datagram waiting (a socket link never says so)."""
    return bool(getattr(link.conn, "pending", False))
