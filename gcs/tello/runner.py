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
* a drone that stops answering (a command comes back ``TIMEOUT`` *and* nothing, not even a
  state packet, came from it for LOST_SILENCE_S; a lossy link that still carries its 10 Hz
  state is not a lost drone): it is marked *lost*, its lane is emptied, an event is logged
  and it stays on the dashboard as a hazard; the others go on — or, with
  ``on_lost="land-all"``, every airborne drone is landed; the run exits non-zero. A command
  unanswered while the state stream is fresh is a warning (a move of unknown outcome empties
  the lane and lands the drone where it is);
* a move the drone refuses (``error …``): that drone's lane is emptied and it is landed
  (flying the rest of its legs from the wrong place would light the wrong spot);
* ``battery_check P`` gates takeoff (a drone below P before any takeoff stops the run before
  anything flies) and stays armed: a drone whose state stream shows less than P in flight is
  brought home and landed at once (its move is pre-empted) and the event logged;
* Ctrl-C / SIGTERM (the CLI's :class:`~planner.stopping.StopToken`, or :meth:`FlightRunner.stop`
  from any thread): the walk stops at its next step, every lane is emptied and every airborne
  drone landed before :meth:`FlightRunner.run` returns. (A ``KeyboardInterrupt`` in the thread
  calling :meth:`~FlightRunner.run`, for a caller without a token, is handled the same way.)

Landing in a hurry (:meth:`_land_now`) sends ``stop`` (works at any time), flies back over the
takeoff spot when the drone can (:mod:`gcs.tello.homing`: its pose known from its completed moves,
battery above HOME_MIN_BATTERY_PCT), since its station is above the people it lights, then
``land``,
re-sent while the drone answers ``error Not joystick`` (still taking off); ``error Motor stop``
means it is already down, ``error Auto Land`` that it is landing itself — then the runner waits
for the state stream to show it on the ground. Before :meth:`FlightRunner.run` returns, every
drone whose fresh state still shows it in the air is landed again and waited for; one that
stays up (or went silent in the air) is an error event and a non-zero exit, never a silent exit.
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
from gcs.tello.flight_text import (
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
from gcs.tello.flightlog import FlightLog
from gcs.tello.homing import HOME_MIN_BATTERY_PCT, Pose, after, legs_home
from gcs.views.dashboard import DashboardFrame, DroneView, EventLine
from planner.errors import SkylampError
from planner.legs import WITNESS_CM
from planner.stopping import StopToken, ThreadGroup
from planner.tello import CommandKind, SdkCommand
from planner.tello import parse_command as lane_command

__all__ = ["FlightRunner", "LOST_POLICIES", "RunResult", "RunnerError"]

LOST_POLICIES = ("continue", "land-all")
_LAND_DEADLINE_S = 60.0  # simulated seconds a hurried landing may take before giving up
_STATE_LOG_PERIOD_S = 1.0
# Silence that no loss rate explains: 10 Hz state for 3 s all lost is 0.5**30 ~ 1e-9 at 50 %
# loss. Never less than 0.5 wall seconds: a loaded CPU under a fast clock delays the state
# stream (3 simulated s at 20x was seen, 0.15 s of wall), which is not a lost drone.
LOST_SILENCE_S = 3.0
LOST_SILENCE_WALL_S = 0.5
_EXIT_WAIT_S = 30.0  # simulated seconds to see a drone still airborne at the end come down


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
    pose: Pose | None = None  # from its completed moves (gcs.tello.homing); None: unknown
    airborne_at_exit: bool = False
    judging: bool = False  # a command timed out: deciding between lossy and lost

    @property
    def address(self) -> Address:
        return self.drone.address

    @property
    def idle(self) -> bool:
        return self.current is None and not self.queue and not self.landing and not self.judging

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
            self._ensure_down()
            self.tp.remove_listener(self._on_transport)
            for text in getattr(self.tp, "listener_faults", ())[:5]:  # a bug of ours, told
                self._event("error", f"caught in the runner: {text}", kind="runner_fault")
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
            self._judge_silence(lane, line, cmd, reply)
            return  # the judge pumps the lane once it has decided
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
        with self._cond:
            lane.pose = None if cmd.kind is CommandKind.LAND else after(lane.pose, cmd)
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

    def _silence_limit_s(self) -> float:
        return max(LOST_SILENCE_S, LOST_SILENCE_WALL_S * self.clock.speed)

    def _alive(self, lane: _Lane) -> bool:
        """Heard from recently enough that a missing reply is loss, not a lost drone."""
        s = lane.drone.state
        return s is not None and self.clock.now() - s.received_at_s <= self._silence_limit_s()

    def _judge_silence(self, lane: _Lane, line: int, cmd: SdkCommand, reply: Reply) -> None:
        """A command went unanswered: lost only if nothing at all comes from the drone for
        the silence limit; a fresh state packet in that time makes it a lossy link."""
        with self._cond:
            lane.judging = True
        since = self.clock.now()
        last = lane.drone.state
        # Silence counts from the last packet heard, so a link dead for a while is judged
        # at once and a lossy one as soon as its next state packet arrives.
        heard_s = last.received_at_s if last is not None else since
        wait_s = max(0.0, heard_s + self._silence_limit_s() - since)

        def judge() -> None:
            try:
                fresh = lane.drone.wait_state(lambda s: s.received_at_s >= since, wait_s)
                if fresh is not None:
                    self._unanswered(lane, line, cmd, reply)
                else:
                    self._lost(lane, line, cmd, reply)
            finally:
                with self._cond:
                    lane.judging = False
                    self._cond.notify_all()
            self._pump(lane)

        self._landers.spawn(judge, name=f"judge-{lane.number}")

    def _unanswered(self, lane: _Lane, line: int, cmd: SdkCommand, reply: Reply) -> None:
        """No reply, but the drone's state keeps coming: a lossy link, not a lost drone."""
        with self._cond:
            self._errors += 1
        motion = cmd.kind is CommandKind.MOTION
        self._event("warn", f"drone {lane.number} line {line}: no answer to {cmd.text!r} but its "
                    "state is fresh: a lossy link, not lost"
                    + ("; the move's outcome is unknown: landing it" if motion else ""),
                    kind="unanswered", drone=lane.number)  # fmt: skip
        if motion:
            with self._cond:
                lane.pose = None  # where it is now is not known: no flying home
                lane.failed = True
                lane.active = False
                lane.queue.clear()
            if lane.airborne:
                self._start_landing(lane, f"{cmd.text!r} unanswered")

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
                    f"below battery_check {self._threshold_pct:g}: bringing it home to land",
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
            if stop.ok:
                self._fly_home(lane, why)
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

    def _fly_home(self, lane: _Lane, why: str) -> None:
        """Back over the takeoff spot before landing, when the drone can (gcs.tello.homing): its
        station is above people; its pad is where the plan put it on the ground."""
        with self._cond:
            pose = lane.pose
        pct = lane.drone.battery_pct
        if pose is None or pct is None or pct < HOME_MIN_BATTERY_PCT:
            reason = "position unknown" if pose is None else f"battery {pct} %"
            self._event("warn", f"drone {lane.number}: landing where it is ({reason})",
                        kind="land_in_place", drone=lane.number)  # fmt: skip
            return
        # Plain firmware: the way home is a level move like any other (a witness each).
        legs = legs_home(pose, WITNESS_CM if lane.drone.framing is Framing.PLAIN else 0)
        if not legs:
            return
        self._event("info", f"drone {lane.number}: flying home {pose.from_home_m:.1f} m to land "
                    f"({why})", kind="going_home", drone=lane.number)  # fmt: skip
        for text in legs:
            reply = lane.drone.send(text)
            self._log_command(lane, None, reply)
            if not reply.ok:
                self._event("warn", f"drone {lane.number}: {text!r} -> {reply.text!r} on the way "
                            "home: landing where it is", kind="land_in_place",
                            drone=lane.number)  # fmt: skip
                return
            with self._cond:
                lane.pose = after(lane.pose, lane_command(text))

    def _ensure_down(self) -> None:
        """Nothing returns with a drone in the air: land again what the state shows up, wait
        for it, and report (as an error) any drone still up or silent in the air."""
        with self._cond:
            lanes = list(self._lanes.values())

        def up(lane: _Lane) -> bool:
            s = lane.drone.state
            return s is not None and (s.height_cm or 0) > 0

        for lane in lanes:
            if lane.tracker.phase.airborne and up(lane) and self._alive(lane):
                self._event("warn", f"drone {lane.number} still airborne at the end: landing it",
                            kind="airborne_at_end", drone=lane.number)  # fmt: skip
                with self._cond:
                    lane.pose = None  # whatever happened, do not wander now: straight down
                self._land_now(lane, "still airborne at the end")
        deadline = self.clock.now() + _EXIT_WAIT_S
        for lane in lanes:
            while up(lane) and self._alive(lane) and self.clock.now() < deadline:
                lane.drone.wait_state(lambda s: (s.height_cm or 0) <= 0, 1.0)
            if up(lane):
                lane.airborne_at_exit = True
                with self._cond:
                    self._errors += 1
                s = lane.drone.state
                h = (s.height_cm or 0) / 100 if s else 0.0
                self._event("error", f"drone {lane.number} ({lane.serial}) is still in the air "
                            f"({h:.1f} m, {'silent' if not self._alive(lane) else 'answering'}):"
                            " a hazard where it is", kind="airborne_at_exit",
                            drone=lane.number)  # fmt: skip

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
        up = any(lane.airborne_at_exit for lane in lanes)
        code = 130 if interrupted else (1 if (lost or failed or low or up or self._errors) else 0)
        return RunResult(code, lost, failed, low, interrupted, self._commands, self._errors,
                         self.clock.now() - self._start_s)  # fmt: skip
