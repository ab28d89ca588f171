"""Fly a parsed flight text over the Tello transport: the paper's flight-control module.

Theory of operation
-------------------
The main thread walks the directives in order, as DJI's script does. ``N>cmd`` / ``*>cmd``
only *queue* a command on that drone's lane; each lane sends its queue one command at a time
(the next one leaves from the completion callback of the last, so a lane costs no thread and
adds no polling delay), so consecutive single-drone lines run in parallel across drones and in
order per drone. ``sync T`` waits until every lane is empty or T seconds; ``delay T`` lets T
seconds pass on the shared clock while the lanes go on. At the end the runner waits for every
lane, and lands any drone the text left in the air.

What may go wrong, and what the runner does:

* a reply lost, a command lost, a move that ran but whose ``ok`` vanished: the transport's
  matcher (:mod:`bridge.tello_protocol`) — never a blind re-send of a move;
* a drone that stops answering (a command comes back ``TIMEOUT``): it is marked *lost*, its
  lane is emptied, an event is logged and shown, the others go on — or, with
  ``on_lost="land-all"``, every airborne drone is landed; the run exits non-zero;
* a move the drone refuses (``error …``): that drone's lane is emptied and it is landed
  (flying the rest of its legs from the wrong place would light the wrong spot);
* ``battery_check P`` gates takeoff (a drone below P before any takeoff stops the run before
  anything flies) and stays armed: a drone whose state stream shows less than P in flight is
  landed at once (its move is pre-empted) and the event logged;
* Ctrl-C / SIGTERM (the CLI's :class:`~planner.stopping.StopToken`, or :meth:`FlightRunner.stop`
  from any thread): the walk stops at its next step, every lane is emptied and every airborne
  drone landed before :meth:`FlightRunner.run` returns. (A ``KeyboardInterrupt`` in the thread
  calling :meth:`~FlightRunner.run`, for a caller without a token, is handled the same way.)

Landing in a hurry (:meth:`_land_now`) sends ``stop`` (works at any time) then ``land``,
re-sent while the drone answers ``error Not joystick`` (still taking off); ``error Motor stop``
means it is already down, ``error Auto Land`` that it is landing itself — then the runner waits
for the state stream to show it on the ground.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

from bridge.discovery import FoundDrone, scan
from bridge.phase import Phase, PhaseError, PhaseEvent, PhaseTracker, event_for_command
from bridge.tello_protocol import ErrorKind, Framing, Reply, ReplyKind
from bridge.transport import Address, TelloDrone, TelloTransport, TransportEvent
from gcs.dashboard import DashboardFrame, DroneView, EventLine
from gcs.flight_text import (
    ALL_DRONES,
    BatteryCheck,
    Bind,
    Command,
    CorrectIp,
    Delay,
    FlightText,
    Scan,
    StationHint,
    Sync,
)
from gcs.flightlog import FlightLog
from planner.errors import SkylampError
from planner.stopping import StopToken, ThreadGroup
from planner.tello import CommandKind, SdkCommand

__all__ = ["FlightRunner", "LOST_POLICIES", "RunResult", "RunnerError"]

LOST_POLICIES = ("continue", "land-all")
_LAND_DEADLINE_S = 60.0  # simulated seconds a hurried landing may take before giving up
_STATE_LOG_PERIOD_S = 1.0


class RunnerError(SkylampError):
    """The flight cannot start or go on (scan, binding, battery gate)."""


class _Halt(Exception):
    """The walk stops because every drone is being landed (``on_lost="land-all"``)."""


class _Interrupted(Exception):
    """The walk stops because a stop was asked for (the token, :meth:`FlightRunner.stop`)."""


@dataclass
class _Lane:
    number: int
    serial: str
    drone: TelloDrone
    queue: deque[tuple[int, SdkCommand]] = field(default_factory=deque)
    current: tuple[int, SdkCommand] | None = None
    tracker: PhaseTracker = field(default_factory=PhaseTracker)
    active: bool = True  # False: lane emptied (lost, failed, landing in a hurry)
    lost: bool = False
    failed: bool = False
    battery_landed: bool = False
    landing: bool = False  # a hurried landing is under way
    last_command: str = ""
    last_reply: str = ""
    reply_time_s: float | None = None
    last_state_log_s: float = -1e9
    framed_lines: bool = False  # the text has `N>Re` lines for this drone

    @property
    def address(self) -> Address:
        return self.drone.address

    @property
    def idle(self) -> bool:
        return self.current is None and not self.queue and not self.landing

    @property
    def airborne(self) -> bool:
        """In the air as far as the station knows (the state stream speaks for an idle one)."""
        phase = self.tracker.phase
        if phase.airborne:
            return True
        s = self.drone.state
        return phase is Phase.IDLE and s is not None and (s.height_cm or 0) > 0


@dataclass(frozen=True)
class RunResult:
    """How the flight went; ``exit_code`` 0 only when every command did what it was asked."""

    exit_code: int
    lost: tuple[int, ...] = ()
    failed: tuple[int, ...] = ()
    battery_landed: tuple[int, ...] = ()
    interrupted: bool = False
    commands: int = 0
    errors: int = 0
    duration_s: float = 0.0


class FlightRunner:
    """Runs one :class:`FlightText` over ``transport``.

    ``candidates``: the addresses ``scan N`` probes. ``sim_bind``: bind drone numbers to the
    found drones in scan order instead of by serial (``skylamp fly --sim``: the SITL's
    serials are its own). ``on_event(EventLine)`` hears every event as it happens.
    """

    def __init__(
        self,
        flight: FlightText,
        transport: TelloTransport,
        candidates: Sequence[Address],
        *,
        log: FlightLog | None = None,
        on_lost: str = "continue",
        sim_bind: bool = False,
        scan_timeout_s: float = 15.0,
        on_event: Callable[[EventLine], None] | None = None,
        stop: StopToken | None = None,
    ) -> None:
        if on_lost not in LOST_POLICIES:
            raise RunnerError(f"on_lost: {on_lost!r} is not one of {', '.join(LOST_POLICIES)}")
        self.flight = flight
        self.tp = transport
        self.clock = transport.clock
        self.candidates = list(candidates)
        self.log = log
        self.on_lost = on_lost
        self.sim_bind = sim_bind
        self.scan_timeout_s = scan_timeout_s
        self._on_event = on_event
        self._cond = threading.Condition(threading.RLock())
        self._lanes: dict[int, _Lane] = {}
        self._by_address: dict[Address, _Lane] = {}
        self._found: list[FoundDrone] = []
        self._threshold_pct: float | None = None
        self._events: list[EventLine] = []
        self._landers = ThreadGroup("landing")
        self._start_s = self.clock.now()
        self._first_takeoff_s: float | None = None
        self._commands = 0
        self._errors = 0
        self._stopping = False  # stop(): an operator's interrupt from another thread
        self._halted = False  # land-all after a lost drone: the walk ends, not an interrupt
        if stop is not None:
            stop.on_stop(self.stop)

    # -- public ---------------------------------------------------------------------------

    def run(self) -> RunResult:
        """Fly the text; lands everything on the way out, whatever happens."""
        self.tp.add_listener(self._on_transport)
        interrupted = False
        try:
            for d in self.flight.directives:
                self._directive(d)
            self._wait_lanes(None)
            airborne = [lane for lane in self._lanes.values() if lane.airborne and not lane.lost]
            for lane in airborne:
                self._event("warn", f"drone {lane.number} still airborne at the end: landing it")
                self._land_now(lane, "end of flight text")
        except _Halt:
            self._land_all("a drone was lost (on-lost land-all)")
        except (_Interrupted, KeyboardInterrupt):
            interrupted = True
            self._event("warn", "interrupted: landing every airborne drone", kind="interrupted")
            self._land_all("interrupted")
        except BaseException as exc:
            why = str(exc) if isinstance(exc, SkylampError) else f"{type(exc).__name__}: {exc}"
            self._event("error", f"stopped ({why}): landing every airborne drone", kind="abort")
            self._land_all("runner error")
            raise
        finally:
            self._join_landers()
            self.tp.remove_listener(self._on_transport)
        return self._result(interrupted)

    def stop(self) -> None:
        """Ask a running flight to stop at the next directive (from another thread)."""
        self._stopping = True
        with self._cond:
            self._cond.notify_all()

    @property
    def lanes(self) -> list[_Lane]:
        with self._cond:
            return [self._lanes[k] for k in sorted(self._lanes)]

    def frame(self, title: str = "skylamp fly") -> DashboardFrame:
        """A dashboard frame of the run as it is now (safe from any thread)."""
        now = self.clock.now()
        views: list[DroneView] = []
        with self._cond:
            lanes = [self._lanes[k] for k in sorted(self._lanes)]
            events = list(self._events)
        for lane in lanes:
            s = lane.drone.state
            views.append(
                DroneView(
                    number=lane.number,
                    serial=lane.serial,
                    address=f"{lane.address[0]}:{lane.address[1]}",
                    phase=lane.tracker.phase.value,
                    battery_pct=lane.drone.battery_pct,
                    height_m=(s.height_cm / 100.0) if s and s.height_cm is not None else None,
                    yaw_deg=s.yaw_deg if s else None,
                    last_command=lane.last_command,
                    last_reply=lane.last_reply,
                    reply_time_s=lane.reply_time_s,
                    lighting_left_s=self._lighting_left(lane, now),
                )
            )
        phases = [v.phase for v in views]
        totals = {
            "drones": str(len(views)),
            "airborne": str(
                sum(p in ("taking off", "en route", "lighting", "returning") for p in phases)
            ),  # fmt: skip
            "lighting": str(phases.count("lighting")),
            "lost": str(phases.count("lost")),
            "commands": str(self._commands),
            "errors": str(self._errors),
        }
        return DashboardFrame(title, now - self._start_s, views, events, totals)

    # -- directives -----------------------------------------------------------------------

    def _check_stop(self) -> None:
        if self._stopping:
            raise _Interrupted
        if self._halted:
            raise _Halt

    def _directive(self, d: Any) -> None:
        self._check_stop()
        if isinstance(d, Scan):
            self._scan(d)
        elif isinstance(d, CorrectIp):
            for f in self._found:
                self._event("info", f"correct_ip: {f.serial} at {f.address[0]}:{f.address[1]}")
        elif isinstance(d, Bind):
            self._bind(d)
        elif isinstance(d, BatteryCheck):
            self._battery_check(d)
        elif isinstance(d, Command):
            numbers = sorted(self._lanes) if d.drone == ALL_DRONES else [d.drone]
            for n in numbers:
                if d.framed:
                    self._lanes[n].framed_lines = True
                self._enqueue(self._lanes[n], d.line, d.command)
        elif isinstance(d, Sync):
            if not self._wait_lanes(d.timeout_s):
                self._event("warn", f"line {d.line}: sync {d.timeout_s:g} s timed out, going on",
                            kind="sync_timeout")  # fmt: skip
        elif isinstance(d, Delay):
            self._sleep(d.duration_s)

    def _scan(self, d: Scan) -> None:
        self._found = scan(self.tp, self.candidates, d.n, self.scan_timeout_s)
        names = ", ".join(f"{f.serial}@{f.address[0]}:{f.address[1]}" for f in self._found)
        self._event("info", f"scan {d.n}: found {names}", kind="scan")

    def _bind(self, d: Bind) -> None:
        if self.sim_bind:
            index = sorted(self.flight.bindings).index(d.drone)
            if index >= len(self._found):
                raise RunnerError(f"line {d.line}: drone {d.drone}: only {len(self._found)} found")
            found = self._found[index]
        else:
            match = [f for f in self._found if f.serial == d.serial]
            if not match:
                seen = ", ".join(f.serial for f in self._found) or "none"
                hint = (
                    " (a placeholder from `skylamp plan`: put the drone's `sn?` serial there, "
                    "or fly with --sim)"
                    if d.serial.startswith("SERIAL_UAV")
                    else ""
                )
                raise RunnerError(
                    f"line {d.line}: drone {d.drone}: serial {d.serial} is not among the drones "
                    f"found ({seen}){hint}"
                )
            found = match[0]
        lane = _Lane(d.drone, found.serial, self.tp.drone(found.address))
        with self._cond:
            self._lanes[d.drone] = lane
            self._by_address[found.address] = lane
        self._event("info", f"drone {d.drone} = {found.serial} at "
                    f"{found.address[0]}:{found.address[1]}", kind="bind")  # fmt: skip

    def _battery_check(self, d: BatteryCheck) -> None:
        self._wait_lanes(None)
        self._threshold_pct = d.pct
        # Before the bindings (DJI's order: scan, battery_check, correct_ip), check every
        # drone found; the unbound ones are logged by serial, not by a drone number.
        lanes = list(self._lanes.values()) or [
            _Lane(0, f.serial, self.tp.drone(f.address)) for f in self._found
        ]
        futures = [(lane, lane.drone.submit("battery?")) for lane in lanes if not lane.lost]
        low: list[str] = []
        for lane, fut in futures:
            reply = fut.result()
            pct = reply.value if isinstance(reply.value, int | float) else None
            if lane.number:
                self._log_command(lane, None, reply)
            else:
                self._event("info", f"{lane.serial}: battery {reply.text}", kind="battery",
                            serial=lane.serial, battery_pct=pct)  # fmt: skip
            if pct is None or pct < d.pct:
                low.append(f"{lane.serial} at {lane.address[0]} has "
                           f"{'no answer' if pct is None else f'{pct:g} %'}")  # fmt: skip
                if lane.airborne:
                    self._land_for_battery(lane, pct)
        if not low:
            self._event("info", f"battery_check {d.pct:g}: pass", kind="battery_check")
            return
        if self._first_takeoff_s is None:
            raise RunnerError(f"line {d.line}: battery_check {d.pct:g}: " + "; ".join(low))
        self._event("warn", f"line {d.line}: battery_check {d.pct:g}: " + "; ".join(low),
                    kind="battery_check")  # fmt: skip

    # -- lanes ----------------------------------------------------------------------------

    def _enqueue(self, lane: _Lane, line: int, cmd: SdkCommand) -> None:
        with self._cond:
            if not lane.active:
                return
            lane.queue.append((line, cmd))
        self._pump(lane)

    def _pump(self, lane: _Lane) -> None:
        with self._cond:
            if lane.current is not None or not lane.queue or not lane.active:
                self._cond.notify_all()
                return
            line, cmd = lane.queue.popleft()
            lane.current = (line, cmd)
            lane.last_command = cmd.text
            lane.last_reply = "…"
            lane.reply_time_s = None
            self._phase(lane, event_for_command(cmd))
            if cmd.word == "takeoff" and self._first_takeoff_s is None:
                self._first_takeoff_s = self.clock.now()
        fut = lane.drone.submit(cmd.text)
        fut.add_done_callback(lambda f: self._done(lane, line, cmd, f))

    def _done(self, lane: _Lane, line: int, cmd: SdkCommand, fut: Future[Reply]) -> None:
        reply = fut.result()
        self._log_command(lane, line, reply)
        if reply.kind is ReplyKind.CANCELLED:
            with self._cond:
                if lane.current == (line, cmd):
                    lane.current = None
                self._cond.notify_all()
            return
        with self._cond:
            lane.current = None
            self._commands += 1
            lane.last_reply = reply.text
            if reply.replied_at_s is not None and reply.sent_at_s is not None:
                lane.reply_time_s = reply.replied_at_s - reply.sent_at_s
        if reply.ok:
            self._succeeded(lane, cmd)
        elif reply.kind is ReplyKind.TIMEOUT:
            self._lost(lane, line, cmd, reply)
        elif cmd.kind is CommandKind.LAND and reply.error is ErrorKind.MOTOR_STOP:
            self._phase(lane, PhaseEvent.LANDED)  # already on the ground
        elif cmd.kind is CommandKind.LAND and reply.error is ErrorKind.AUTO_LAND:
            # Landing by itself (watchdog, low battery): what was asked happens; see it down.
            self._event("warn", f"drone {lane.number} line {line}: landing by itself "
                        f"({reply.text!r})", kind="auto_land", drone=lane.number)  # fmt: skip
            self._start_landing(lane, "auto land")
        else:
            self._refused(lane, line, cmd, reply)
        self._pump(lane)

    def _succeeded(self, lane: _Lane, cmd: SdkCommand) -> None:
        if cmd.word in ("takeoff", "throwfly"):
            self._phase(lane, PhaseEvent.AIRBORNE)
            lane.drone.keepalive = True
        elif cmd.kind is CommandKind.LAND or cmd.word == "emergency":
            self._phase(lane, PhaseEvent.LANDED)
            lane.drone.keepalive = False

    def _lost(self, lane: _Lane, line: int, cmd: SdkCommand, reply: Reply) -> None:
        with self._cond:
            lane.lost = True
            lane.active = False
            lane.queue.clear()
            self._errors += 1
        lane.drone.keepalive = False
        self._phase(lane, PhaseEvent.LOST)
        self._event("error", f"drone {lane.number} ({lane.serial}) stopped answering at line "
                    f"{line} ({cmd.text!r}: {reply.text})", kind="lost",
                    drone=lane.number)  # fmt: skip
        if self.on_lost == "land-all":
            self._event("warn", "on-lost land-all: landing every airborne drone",
                        kind="landing_all")  # fmt: skip
            with self._cond:
                self._halted = True  # the main thread lands everyone (see run())
                self._cond.notify_all()

    def _refused(self, lane: _Lane, line: int, cmd: SdkCommand, reply: Reply) -> None:
        with self._cond:
            self._errors += 1
        # No mission pad in view: the drone hovers where it is (SDK 3.0), so the text goes on.
        motion = cmd.kind in (CommandKind.MOTION, CommandKind.LAND) and (
            reply.error is not ErrorKind.NO_VALID_MARKER
        )
        self._event("error" if motion else "warn",
                    f"drone {lane.number} line {line}: {cmd.text!r} -> {reply.text!r}",
                    kind="refused", drone=lane.number)  # fmt: skip
        if motion:
            with self._cond:
                lane.failed = True
                lane.active = False
                lane.queue.clear()
            if lane.airborne:
                self._start_landing(lane, f"{cmd.text!r} refused")

    def _wait_lanes(self, timeout_s: float | None) -> bool:
        """Until every lane is idle (True) or ``timeout_s`` passes (False)."""
        deadline = None if timeout_s is None else self.clock.now() + timeout_s
        with self._cond:
            while True:
                if all(lane.idle for lane in self._lanes.values()):
                    return True
                self._check_stop()
                if deadline is not None:
                    left = deadline - self.clock.now()
                    if left <= 0:
                        return False
                    self._cond.wait(self.clock.wall_timeout(min(left, 5.0)))
                else:
                    self._cond.wait(self.clock.wall_timeout(5.0))

    def _sleep(self, duration_s: float) -> None:
        deadline = self.clock.now() + duration_s
        with self._cond:
            while (left := deadline - self.clock.now()) > 0:
                self._check_stop()
                self._cond.wait(self.clock.wall_timeout(min(left, 5.0)))

    # -- landing in a hurry ---------------------------------------------------------------

    def _land_for_battery(self, lane: _Lane, pct: float | None) -> None:
        with self._cond:
            if lane.battery_landed or lane.lost:
                return
            lane.battery_landed = True
        self._event("warn", f"drone {lane.number} battery {pct if pct is not None else '?'} % "
                    f"below battery_check {self._threshold_pct:g}: landing it",
                    kind="battery_low", drone=lane.number)  # fmt: skip
        self._start_landing(lane, "battery below battery_check")

    def _start_landing(self, lane: _Lane, why: str) -> None:
        with self._cond:
            if lane.landing:
                return
            lane.landing = True
            lane.active = False
            lane.queue.clear()
        self._landers.spawn(self._land_now, lane, why, name=f"land-{lane.number}")

    def _land_all(self, why: str) -> None:
        with self._cond:
            lanes = list(self._lanes.values())
            for lane in lanes:
                lane.active = False
                lane.queue.clear()
        for lane in lanes:
            if lane.airborne and not lane.lost:
                self._start_landing(lane, why)
        self._join_landers()

    def _join_landers(self) -> None:
        """Wait for every landing helper; the first one's error is raised here."""
        self._landers.join(self.clock.wall_timeout(_LAND_DEADLINE_S + 10.0))

    def _land_now(self, lane: _Lane, why: str) -> None:
        """stop, then land until the drone is down (see the module docstring)."""
        d = lane.drone
        try:
            self._phase(lane, PhaseEvent.LAND)
            stop = d.preempt("stop").result()
            self._log_command(lane, None, stop)
            deadline = self.clock.now() + _LAND_DEADLINE_S
            while self.clock.now() < deadline:
                reply = d.send("land")
                self._log_command(lane, None, reply)
                if reply.ok or reply.error is ErrorKind.MOTOR_STOP:
                    break
                if reply.kind is ReplyKind.TIMEOUT:
                    self._event("error", f"drone {lane.number}: no answer to land ({why})",
                                kind="land_failed", drone=lane.number)  # fmt: skip
                    return
                if reply.error is ErrorKind.AUTO_LAND:
                    d.wait_state(lambda s: (s.height_cm or 0) <= 0, deadline - self.clock.now())
                    break
                d.wait_state(lambda s: False, 1.0)  # taking off still: try again in 1 s
            d.keepalive = False
            self._phase(lane, PhaseEvent.LANDED)
            self._event("info", f"drone {lane.number} landed ({why})", kind="landed",
                        drone=lane.number)  # fmt: skip
        finally:
            with self._cond:
                lane.landing = False
                self._cond.notify_all()

    # -- telemetry, log, events -----------------------------------------------------------

    def _on_transport(self, ev: TransportEvent) -> None:
        lane = self._by_address.get(ev.address)
        if lane is None:
            return
        if ev.kind == "send" and self.log is not None:
            self.log.send(ev.at_s, drone=lane.number, text=ev.text, attempt=ev.attempt,
                          keepalive=ev.keepalive, frame_index=ev.frame_index)  # fmt: skip
        if ev.kind == "reply" and lane.framed_lines and lane.drone.framing is Framing.PLAIN:
            lane.framed_lines = False  # said once
            self._event("warn", f"drone {lane.number} ({lane.serial}) does not speak the Re "
                        "framing: its `Re` lines fly plain, under the plausibility rules",
                        kind="framing")  # fmt: skip
        elif ev.kind == "reply" and ev.keepalive and ev.reply is not None:
            self._log_command(lane, None, ev.reply)
        elif ev.kind == "state" and ev.state is not None:
            s = ev.state
            if self.log is not None and ev.at_s - lane.last_state_log_s >= _STATE_LOG_PERIOD_S:
                lane.last_state_log_s = ev.at_s
                self.log.state(ev.at_s, drone=lane.number, battery_pct=s.battery_pct,
                               height_cm=s.height_cm, yaw_deg=s.yaw_deg,
                               motor_time_s=s.motor_time_s)  # fmt: skip
            pct = s.battery_pct
            if (
                self._threshold_pct is not None
                and pct is not None
                and pct < self._threshold_pct
                and lane.tracker.phase.airborne
                and not lane.battery_landed
            ):
                self._land_for_battery(lane, pct)

    def _log_command(self, lane: _Lane, line: int | None, reply: Reply) -> None:
        if self.log is None:
            return
        s = lane.drone.state
        self.log.command(
            self.clock.now(), drone=lane.number, serial=lane.serial, address=lane.address,
            line=line, reply=reply, battery_pct=lane.drone.battery_pct,
            height_cm=s.height_cm if s else None,
        )  # fmt: skip

    def _phase(self, lane: _Lane, event: PhaseEvent | None) -> None:
        if event is None:
            return
        with self._cond:
            try:
                lane.tracker.apply(event, self.clock.now())
            except PhaseError as exc:
                self._event("warn", f"drone {lane.number}: {exc}")

    def _event(self, level: str, text: str, *, kind: str = "note", **fields: Any) -> None:
        now = self.clock.now()
        line = EventLine(now - self._start_s, text, level)
        with self._cond:
            self._events.append(line)
        if self.log is not None:
            self.log.event(now, kind, level=level, text=text, **fields)
        if self._on_event is not None:
            self._on_event(line)

    def _lighting_left(self, lane: _Lane, now: float) -> float | None:
        if lane.tracker.phase is not Phase.LIGHTING or self._first_takeoff_s is None:
            return None
        elapsed = now - self._first_takeoff_s
        hints: list[StationHint] = [h for h in self.flight.hints if h.uav == lane.number]
        ahead = [h for h in hints if h.off_station_s >= elapsed]
        if not ahead:
            return None
        return max(0.0, min(h.off_station_s for h in ahead) - elapsed)

    def _result(self, interrupted: bool) -> RunResult:
        lanes = list(self._lanes.values())
        lost = tuple(lane.number for lane in lanes if lane.lost)
        failed = tuple(lane.number for lane in lanes if lane.failed)
        low = tuple(lane.number for lane in lanes if lane.battery_landed)
        code = 130 if interrupted else (1 if (lost or failed or low or self._errors) else 0)
        return RunResult(code, lost, failed, low, interrupted, self._commands, self._errors,
                         self.clock.now() - self._start_s)  # fmt: skip
