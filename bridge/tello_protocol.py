"""The Tello command/reply matcher: one per drone, sans-I/O.

Rules of this file
------------------
Everything that decides *what a reply answers*, *when to give up waiting* and *whether a
command may be sent again* lives here, and nowhere else. This file never touches a socket,
a thread or a clock: callers feed it datagrams, state samples and a clock value (``now_s``,
simulated seconds) and get back a list of :class:`Output` events (a datagram to send, a
command completed, a reply dropped). :mod:`bridge.transport` is the I/O edge that does the
sending and resolves futures.

Theory of operation
-------------------
A Tello runs one command at a time and answers a motion when it *ends* (takeoff ≈ 6 s). Its
replies carry no tag, so a reply can only be matched by *when* it arrives. The matcher
therefore keeps exactly one command in flight and queues the rest. Three things go wrong on
a real link (``docs/tello-sdk.md#client-rules``) and each has a rule:

1. *A late or doubled reply answers the next command* (djitellopy, DJI's swarm script). A
   reply that arrives while nothing is in flight is stale and dropped. A reply whose shape
   does not fit the command in flight (a number for ``forward``, ``ok`` for ``battery?``, a
   number for ``sn?``) is stale. An ``ok`` to a motion (or a first ``land``) that arrives
   long before the motion could have ended (``early_ok_fraction`` of its modelled duration)
   is the late or duplicate answer of an earlier command, not this one's. What this cannot
   catch: a stale ``ok`` answering a *set* (``speed``, ``mon``) sent right after another
   ``ok``; the set's own ``ok`` then turns up stale and is dropped by the rules above.
2. *A lost reply.* Each command has a timeout by kind: reads and sets are short; ``takeoff``
   is at least 20 s; a move is its length over the current speed, plus a margin
   (:func:`expected_duration_s`, :meth:`MatcherConfig.timeout_s`). On timeout an idempotent
   command (``command``, reads, ``stop``, ``land``, ``EXT``, and sets of a value) is sent
   again, up to ``max_attempts``.
3. *A motion is never re-sent blindly*: the drone may have flown it and lost only the
   ``ok``; sending it again flies it twice. While a motion (or ``land``) waits for its reply
   the matcher watches the state stream: a drone that is still, with no gap in the stream,
   ``early_check_s`` after the send never got the command, and it is sent again at once (the
   15 s watchdog counts from the last datagram the drone *received*); a drone that moved and
   has then been still for ``done_still_s`` has finished, and the command completes as done
   (``Reply.inferred``) without waiting for the timeout. On the timeout itself the matcher goes to
   ``VERIFYING``: it watches the state stream until the drone is still (or a short deadline)
   and compares what the stream shows since the command was sent (height, yaw, velocity,
   mission-pad position, motor time) with what the motion should have done. Evidence that it
   ran → the command completes as done (``Reply.inferred``); fresh state showing the drone
   never moved, with no gap long enough to hide it → it is sent again (after
   ``max_motion_attempts`` sends an ERROR with ``Reply.not_run``: safe to fly again); a stream
   too sparse to tell (or a ``flip``, which ends where it began) → assumed done, *not*
   re-sent (``Reply.unconfirmed``); no fresh state → it waits for the stream, and only after
   ``verify_silent_s`` of silence is it a ``TIMEOUT``, not re-sent (a drone that stopped
   talking is lost, not retried). Evidence is read on the command's own axis (height for a
   climb, heading for a turn, ground speed for a level move, a descent for a landing).
   A reply that finally arrives while verifying is the motion's own and is accepted. An
   ``error Not joystick`` to a re-sent copy means the drone is busy with the first copy (the
   stream was too stale to show it): it is dropped, the first copy's ``ok`` awaited, and
   nothing is sent again.

``rc`` and ``emergency`` (and ``reboot``) get no reply on a real drone: they are sent at once,
ahead of the queue, and complete immediately as ``NO_REPLY``. A drone lands by itself after
15 s without a command; with ``keepalive`` on, an idle matcher sends ``battery?`` after
``keepalive_interval_s`` of silence (re-sent on half the short timeout, so two losses in a
row still beat the watchdog), which also samples the battery. With ``hover_rc_s`` set, an idle
matcher whose fresh state shows the drone up and still sends ``rc 0 0 0 0`` (one datagram, no
reply) after that long without a send, and at once when the state comes back after a silence.

State machine (``_TRANSITIONS``): states ``IDLE``, ``AWAITING``, ``VERIFYING``; an input the
table does not list for a state raises :class:`ProtocolError` naming both.
"""

from __future__ import annotations

import enum
import functools
import math
import re
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

from bridge.state import TelloState
from planner import tello_frame
from planner.tello import (
    AUTO_LAND_SILENCE_S,
    DEFAULT_SPEED_CM_S,
    LAND_DURATION_S,
    MOVE_WORDS,
    ROTATE_WORDS,
    TAKEOFF_DURATION_S,
    CommandKind,
    SdkCommand,
    SdkSyntaxError,
    parse_command,
)

__all__ = [
    "Completed",
    "Dropped",
    "ErrorKind",
    "Framing",
    "MatcherConfig",
    "MatcherState",
    "Output",
    "ProtocolError",
    "Reply",
    "ReplyKind",
    "Send",
    "TelloMatcher",
    "classify_reply",
    "expected_duration_s",
    "minimum_duration_s",
    "normalise_reply",
]


_F = TypeVar("_F", bound=Callable[..., Any])


class ProtocolError(RuntimeError):
    """An input the state machine does not expect in its current state (a bug, not a user error)."""


class MatcherState(enum.Enum):
    # Hashed by identity, in C (members are singletons, equal only to themselves): Enum's own
    # __hash__ is a Python call, and this one is hashed at every input the matcher takes
    # (its transition table is keyed by it).
    __hash__ = object.__hash__

    IDLE = "idle"  # nothing in flight
    AWAITING = "awaiting"  # one command sent, waiting for its reply or timeout
    VERIFYING = "verifying"  # a motion timed out; reading the state stream to see if it ran


class Framing(enum.Enum):
    """Whether a drone speaks the "Re" sequence framing (``docs/tello-link.md``)."""

    UNKNOWN = "unknown"  # not probed yet (the probe goes out after the first `command` ok)
    PROBING = "probing"
    FRAMED = "framed"  # every command goes framed; replies are matched by index
    PLAIN = "plain"  # plain text; replies matched by time, shape and plausibility


class ReplyKind(enum.Enum):
    OK = "ok"
    VALUE = "value"  # the answer to a read
    ERROR = "error"
    TIMEOUT = "timeout"  # no reply and (for a motion) no way to tell it ran
    NO_REPLY = "no_reply"  # fire-and-forget command sent
    CANCELLED = "cancelled"  # pre-empted or the transport closed


class ErrorKind(enum.Enum):
    """The drone's error replies (``docs/tello-sdk.md#replies``)."""

    OUT_OF_RANGE = "out of range"
    NOT_JOYSTICK = "not joystick"
    NO_VALID_IMU = "no valid imu"
    NO_VALID_MARKER = "no valid marker"
    MOTOR_STOP = "motor stop"
    AUTO_LAND = "auto land"
    HIGH_TEMP = "high temp"
    UNKNOWN_COMMAND = "unknown command"
    GENERIC = "error"


@dataclass(frozen=True)
class Reply:
    """What a command came to.

    ``text`` is the normalised reply (or a note for TIMEOUT/CANCELLED); ``value`` the parsed
    answer to a read (int, float or text); ``attempts`` how many times it was sent;
    ``inferred`` that no reply came and the state stream showed the motion ran;
    ``unconfirmed`` that no reply came and the stream could not tell (plain firmware, a level
    move hidden in a state gap): taken as done so it is never flown twice, and flagged so the
    caller can say so (``docs/tello-link.md#plain-firmware-plausibility``); ``not_run`` (an
    ERROR) that no send got through and the state proves the motion never ran: safe to fly
    again.
    """

    kind: ReplyKind
    text: str
    command: str = ""
    value: int | float | str | None = None
    error: ErrorKind | None = None
    attempts: int = 1
    sent_at_s: float | None = None
    replied_at_s: float | None = None
    inferred: bool = False
    unconfirmed: bool = False
    not_run: bool = False

    @property
    def ok(self) -> bool:
        """The command did what was asked (an ``ok``, a value, or a fire-and-forget send)."""
        return self.kind in (ReplyKind.OK, ReplyKind.VALUE, ReplyKind.NO_REPLY)


@dataclass(frozen=True)
class Send:
    """Send ``text`` to the drone now (``attempt`` counts from 1)."""

    text: str
    attempt: int
    keepalive: bool = False
    frame_index: int | None = None  # framed: send ``copies`` copies behind this index's header
    copies: int = 1


@dataclass(frozen=True)
class Completed:
    """The command submitted with ``token`` is finished (``token`` None: a keep-alive)."""

    token: object
    reply: Reply


@dataclass(frozen=True)
class Dropped:
    """A reply that answered nothing in flight, and why it was dropped."""

    text: str
    reason: str
    at_s: float


Output = Send | Completed | Dropped


# --- replies -----------------------------------------------------------------------------

_OK_FORMS = ("led ok", "matrix ok")
_ERRORS: tuple[tuple[str, ErrorKind], ...] = (
    ("not joystick", ErrorKind.NOT_JOYSTICK),
    ("no valid imu", ErrorKind.NO_VALID_IMU),
    ("no valid marker", ErrorKind.NO_VALID_MARKER),
    ("not valid marker", ErrorKind.NO_VALID_MARKER),
    ("motor stop", ErrorKind.MOTOR_STOP),
    ("auto land", ErrorKind.AUTO_LAND),
    ("high temp", ErrorKind.HIGH_TEMP),
    ("out of range", ErrorKind.OUT_OF_RANGE),
)
# A number with one of the units reads answer in (`12s`, `801mm`, `8dm`); a serial such as
# `0TQDGABCDEFGHJ` must stay text.
_NUMBER = re.compile(r"^(-?\d+(?:\.\d+)?)\s*(s|ms|mm|cm|dm|m|%)?$")


def normalise_reply(data: bytes | str) -> str:
    """Decode, drop NUL and surrounding whitespace (``\\r\\n``); keep the case for display."""
    text = data.decode("utf-8", errors="replace") if isinstance(data, bytes) else data
    return text.replace("\x00", "").strip()


def classify_reply(text: str) -> tuple[ReplyKind, ErrorKind | None, int | float | str | None]:
    """Type a normalised reply: ``(kind, error kind, value)``; compares case-insensitively."""
    low = text.lower()
    if low == "ok" or low.startswith("ok,") or low.startswith("ok ") or low in _OK_FORMS:
        return ReplyKind.OK, None, None
    if low.startswith(("unknown command", "unknow command")):
        return ReplyKind.ERROR, ErrorKind.UNKNOWN_COMMAND, None
    if low == "out of range":
        return ReplyKind.ERROR, ErrorKind.OUT_OF_RANGE, None
    if low.startswith(("error", "command error")):
        for needle, kind in _ERRORS:
            if needle in low:
                return ReplyKind.ERROR, kind, None
        return ReplyKind.ERROR, ErrorKind.GENERIC, None
    match = _NUMBER.match(low)
    if match:
        number = match.group(1)
        value: int | float = float(number) if "." in number else int(number)
        return ReplyKind.VALUE, None, value
    return ReplyKind.VALUE, None, text


# Reads whose answer is a number (`battery?` → `63`, `time?` → `10s`, `tof?` → `801mm`).
_NUMERIC_READS = frozenset(
    {"battery?", "speed?", "time?", "wifi?", "sdk?", "height?", "tof?", "baro?", "temp?"}
)


# What the TT answers its expansion-board commands (docs/tello-sdk.md#replies): a bare `ok`
# to `EXT led` is another command's (a motion's owed `ok` once completed a lamp command that
# never arrived: whole-stack fuzz, plain firmware, the users never lit).
_EXT_OK = {"led": "led ok", "mled": "matrix ok"}


def _fits(cmd: SdkCommand, kind: ReplyKind, value: object, text: str = "") -> bool:
    """Could a reply of this shape be the answer to ``cmd``? (Errors fit anything.)"""
    if kind is ReplyKind.ERROR:
        return True
    if cmd.kind is CommandKind.EXT and cmd.args and kind is ReplyKind.OK:
        want = _EXT_OK.get(str(cmd.args[0]).lower())
        return want is None or text.lower() == want
    if kind is ReplyKind.OK and text.lower() in _OK_FORMS:
        # `led ok` / `matrix ok` answer the TT's lamp and matrix only: a late or doubled one
        # once completed a level move that never ran (harsh plain fuzz seed 51).
        return False
    if cmd.kind is CommandKind.READ:
        if kind is not ReplyKind.VALUE:
            return False
        if text.lower().endswith("dm") and cmd.word != "height?":
            return False  # a gap read's late `12dm` answers no `battery?`
        if cmd.word in _NUMERIC_READS and cmd.word != "temp?":
            return isinstance(value, int | float)
        if cmd.word == "sn?":
            return isinstance(value, str)
        return True
    return kind is ReplyKind.OK


# --- durations ---------------------------------------------------------------------------


def expected_duration_s(
    cmd: SdkCommand, speed_cm_s: float = DEFAULT_SPEED_CM_S, rotate_deg_s: float = 90.0
) -> float:
    """How long the drone should take to answer ``cmd`` when all goes well (seconds)."""
    word = cmd.word
    if word == "takeoff":
        return TAKEOFF_DURATION_S
    if word == "land":
        return LAND_DURATION_S
    if word in MOVE_WORDS:
        return float(cmd.args[0]) / speed_cm_s + 1.0
    if word in ROTATE_WORDS:
        return float(cmd.args[0]) / rotate_deg_s + 1.0
    if word == "go":
        x, y, z, speed = (float(a) for a in cmd.args[:4])
        return math.sqrt(x * x + y * y + z * z) / speed + 1.0
    if word == "curve":
        nums = [float(a) for a in cmd.args[:7]]
        chord = math.dist((0.0, 0.0, 0.0), nums[3:6]) + math.dist(nums[0:3], nums[3:6])
        return 1.6 * chord / nums[6] + 1.0
    if word == "jump":
        x, y, z, speed = (float(a) for a in cmd.args[:4])
        return math.sqrt(x * x + y * y + z * z) / speed + 6.0
    if word in ("flip", "throwfly"):
        return 3.0
    return 0.1


TAKEOFF_MIN_S = 3.0  # fastest takeoff -> ok seen on hardware is 3.9 s (docs/tello-link.md)
LAND_MIN_S = 1.0  # ... and land -> ok 1.7 s
# ... from 0.8 m (0.5 m/s with the touch-down): a landing descends no faster than this, so from
# higher up its `ok` takes at least height / this (our bound, twice the measured rate).
LAND_DESCENT_MAX_M_S = 1.0
PHYSICAL_SPEED_SLACK = 0.9  # a drone may beat distance / set speed by this little


def minimum_duration_s(
    cmd: SdkCommand, speed_cm_s: float = DEFAULT_SPEED_CM_S, rotate_deg_s: float = 90.0
) -> float:
    """The least time in which the drone can *physically* finish ``cmd``: distance over the
    SDK speed (the set ``speed``, or the command's own), a few seconds for a takeoff. An
    ``ok`` sooner than this after the send is not this command's."""
    word = cmd.word
    slack = PHYSICAL_SPEED_SLACK
    if word in ("takeoff", "throwfly"):
        return TAKEOFF_MIN_S
    if word == "land":
        return LAND_MIN_S
    if word in MOVE_WORDS:
        return slack * float(cmd.args[0]) / speed_cm_s
    if word in ROTATE_WORDS:
        return slack * float(cmd.args[0]) / (2.0 * rotate_deg_s)
    if word in ("go", "jump"):
        x, y, z, speed = (float(a) for a in cmd.args[:4])
        return slack * math.sqrt(x * x + y * y + z * z) / speed
    if word == "curve":
        nums = [float(a) for a in cmd.args[:7]]
        return slack * math.dist((0.0, 0.0, 0.0), nums[3:6]) / nums[6]
    if word == "flip":
        return 1.0
    return 0.0


# --- configuration -----------------------------------------------------------------------


@dataclass(frozen=True)
class MatcherConfig:
    """Timing and retry policy, in simulated seconds."""

    short_timeout_s: float = 2.0  # reads, sets, `command`, EXT (a read answers in ~50 ms)
    takeoff_timeout_s: float = 20.0  # at least; DJI/djitellopy use 20
    land_timeout_s: float = 20.0  # the SITL lands at 0.5 m/s after 2 s: 12 s from 5 m
    motion_margin_s: float = 5.0  # added to 1.5 x the modelled duration
    max_attempts: int = 5  # sends of an idempotent command (10 % loss each way: 2e-4 fail)
    # ... and while fresh state shows the drone alive, up to this many: a plain drone gets one
    # datagram per send, and five lost in a row (30 % loss: 1 in 400) left it unheard past
    # the 15 s watchdog (whole-stack fuzz, plain firmware: a lamp command)
    max_attempts_alive: int = 15
    max_motion_attempts: int = 5  # sends of a motion the state showed never ran
    keepalive_interval_s: float = 7.0  # well under the 15 s auto-land, room for two retries
    early_check_s: float = 1.5  # after this, a motion the stream shows never started is re-sent
    done_still_s: float = 2.0  # a motion seen moving, then still this long, is over
    verify_settle_s: float = 0.6  # stillness that ends VERIFYING early
    verify_timeout_s: float = 4.0
    # ... but with no fresh state then, keep watching until the stream has been silent this
    # long: a state gap (the are up to 5 s) is not a lost drone.
    verify_silent_s: float = 12.0
    # Plain firmware, verifying with no fresh state: `height?` this often. Its answer is a
    # datagram the drone got (the 15 s watchdog restarts) and, for a climb or a witnessed
    # level move, the height the state gap hides (docs/tello-link.md, "reading the height").
    gap_read_every_s: float = 1.0
    gap_reads: int = 3  # ... and a silent drone is given up only once this many went unanswered
    state_fresh_s: float = 1.0  # newest sample no older than this to judge a motion by
    early_ok_fraction: float = 0.3  # an `ok` to a motion before this x its duration is stale
    velocity_cm_s_per_unit: float = 10.0  # vgx/vgy/vgz are dm/s on a Tello
    moving_cm_s: float = 15.0  # above this the drone is moving
    height_noise_cm: float = 8.0  # height changes within this are hover jitter, not a move
    yaw_noise_deg: float = 3.0
    rotate_deg_s: float = 90.0
    # Plain firmware, a level move whose start the state does not show (no sample since its
    # onset this long after it): one more copy, while the first would still fly, at most
    # this fraction of its physical minimum after the send (_copy_at).
    travel_copy: bool = True
    travel_copy_look_s: float = 0.2
    travel_copy_fraction: float = 0.6
    # "Re" framing. The transport turns the probe on; a bare matcher talks plain text.
    probe_framing: bool = False
    probe_attempts: int = 5  # framed `sdk?` sends (4 copies each) before a silent drone is plain
    framed_resend_s: float = 1.0  # a framed command unanswered this long is sent again
    # ... the first time, a read, a set or a lamp command (answered at once: `command` -> `ok`
    # in 28-60 ms, docs/tello-sdk.md#timing) after this long: a motion queued behind it (a
    # relief's move-in behind its keep-alive or its lamp, three-stations seeds 125, 436)
    # waited the 2 s `short_timeout_s` when all four answers were lost. (The probe keeps
    # `short_timeout_s`: a plain drone is found by silence.)
    framed_answer_s: float = 0.5
    framed_give_up_s: float = 30.0  # ... until this long past its modelled duration,
    # ... or this long past it with no state either: it is lost. Long enough to ride out an
    # outage or a state gap the drone survives (it lands itself after 15 s without a datagram,
    # and only a copy that gets through resets that): a keep-alive or a lamp command keeps
    # going out until the link is back.
    framed_silent_s: float = 12.0
    # A framed motion the fresh state shows still this long after its copies went out (a
    # Tello starts moving about 0.3 s after the command, docs/tello-field.md#positioning;
    # the rest is the copy's way out and the sample's way back) never got a copy: its copies
    # go again at once, same index, instead of a whole duration later; at most
    # ``framed_start_resends`` times per command (a drone that stays still for a reason the
    # state cannot show gets the ordinary re-sends). Three-stations seed 877: a relief's
    # move-in lost all four copies, re-sent 4.3 s later while its incumbent's exit flew.
    framed_start_s: float = 0.5
    framed_start_resends: int = 3
    # A state packet after this long without one: the link is back. A framed command whose
    # last copies went out in the silence goes again at once, not at its next re-send: the
    # drone's 15 s watchdog may be due before that (three-stations seed 101: a keep-alive
    # re-sent 15.0 s after the last one the drone got, the link back 0.7 s earlier, landed
    # it on station).
    link_back_gap_s: float = 1.0
    # A flying drone with nothing of ours in flight: `rc 0 0 0 0` (one datagram, no reply;
    # hovering it means "hover") once nothing has been sent for this long, while fresh state
    # shows it still, and at once with the first sample after a silence. The watchdog lands
    # a drone 15 s after the last datagram it got, so an outage that begins s seconds after
    # it is ridden out only when shorter than 15 - s: with the vehicle's `battery?` every 5 s
    # alone, 10.5-14 s outages landed hovering drones on station (three-stations seeds 165,
    # 264, 295, 329, 421, 596, 623, 710, 804). None (a bare matcher): off; the transport
    # turns it on, as it does the probe.
    hover_rc_s: float | None = None
    # Plain firmware: no motion is sent until the state has shown the drone still this long,
    # and longer than the largest reply delay seen on the link (a late `ok` of the last
    # motion must arrive while nothing is in flight, where it is dropped).
    gate_still_s: float = 1.0
    gate_cap_s: float = 10.0  # ... but never more than this
    # ... and only while the stream flows (newest sample no older than this), so the
    # baseline is a still sample and the move's start shows; with no state at all, send
    # this long after the last sample (plus the need): longer than a 5 s state gap.
    gate_flowing_s: float = 0.3
    gate_no_state_s: float = 6.0
    owed_wait_s: float = 3.0  # a motion completed by inference still owes its `ok`: wait this
    # long after the inference too, so the late `ok` arrives while nothing is in flight

    def __post_init__(self) -> None:
        if not self.keepalive_interval_s < AUTO_LAND_SILENCE_S:
            raise ValueError("keepalive_interval_s must be below the 15 s auto-land")

    def timeout_s(self, cmd: SdkCommand, speed_cm_s: float) -> float:
        """How long to wait for ``cmd``'s reply before acting on its absence."""
        if cmd.word == "takeoff":
            return max(self.takeoff_timeout_s, 1.5 * TAKEOFF_DURATION_S + self.motion_margin_s)
        if cmd.kind is CommandKind.LAND:
            return self.land_timeout_s
        if cmd.kind is CommandKind.MOTION:
            duration = expected_duration_s(cmd, speed_cm_s, self.rotate_deg_s)
            return 1.5 * duration + self.motion_margin_s
        return self.short_timeout_s


# Sets whose repetition leaves the drone as one send would (not `ap`/`wifi`: they reboot it).
_REPEATABLE_SETS = frozenset(
    {"speed", "mon", "moff", "mdirection", "streamon", "streamoff", "keepalive",
     "setfps", "setbitrate", "setresolution", "downvision", "port"}
)  # fmt: skip


def _watched(cmd: SdkCommand) -> bool:
    """Commands whose progress the state stream shows (and so is recorded while in flight)."""
    return cmd.kind in (CommandKind.MOTION, CommandKind.LAND)


# Motions whose start the state cannot show in time: a takeoff spins its motors up first, a
# flip ends where it began (and a throw-fly waits to be thrown).
_NO_START_TRACE = frozenset({"takeoff", "throwfly", "flip"})


def _retryable(cmd: SdkCommand) -> bool:
    return cmd.is_idempotent or (cmd.kind is CommandKind.SET and cmd.word in _REPEATABLE_SETS)


# --- motion evidence ---------------------------------------------------------------------


# A Tello's first non-zero `vgx` comes about 0.3 s after `forward 100` (djitellopy #96,
# docs/tello-field.md#positioning). From this long after the send until the move's physical
# minimum duration, a drone that got a level move is surely moving: one still sample in that
# window proves the move never started.
MOTION_ONSET_S = 0.35
LANDED_HEIGHT_CM = 5.0  # a height at or below this after a `land` is sent: it is down
# ... and above this (in a sample at most 0.3 s old) it is not: a `land` is answered on the
# ground (the SITL answers at touch-down; a 0.3 s old sample of a drone landing at 0.5 m/s
# is 15 cm off).
AIRBORNE_HEIGHT_CM = 40.0
CLIMB_MIN_CM = 20.0  # a `go`/`curve` climbing this much is judged by the height


@dataclass
class _Stillness:
    """When the drone became still, judged from consecutive state samples.

    Still means no speed above ``moving_cm_s`` and no height (3 cm) or heading (2°) change from
    the first sample of the still stretch. One sample proves nothing (a turn shows no speed;
    a lone sample taken mid-turn looks still): ``since_s`` is set only once a second sample
    agrees with the first, and is the second one's time (the later, so the safer).
    """

    moving_cm_s: float
    since_s: float | None = None
    _anchor: tuple[float, float] | None = None  # (height, yaw) at the stretch's start
    # The same sample again (other than its time) would change nothing: every branch but a
    # new anchor leaves a state that the same speed, height and heading keep as it is.
    settled: bool = False

    def add(self, t: float, speed_cm_s: float, height_cm: float, yaw_deg: float) -> None:
        a = self._anchor
        self.settled = True
        if speed_cm_s > self.moving_cm_s:
            self.since_s, self._anchor = None, None
            return
        drifted = a is not None and (
            abs(height_cm - a[0]) > 3.0 or abs((yaw_deg - a[1] + 180.0) % 360.0 - 180.0) > 2.0
        )
        if a is None or drifted:
            self.since_s, self._anchor = None, (height_cm, yaw_deg)
            self.settled = False  # the next sample, if still, sets since_s
        elif self.since_s is None:
            self.since_s = t


def _speeds_cm_s(s: TelloState, config: MatcherConfig) -> tuple[float, float]:
    """(horizontal, total) speed of a sample; 0 without velocity fields."""
    v = s.velocity
    if v is None:
        return 0.0, 0.0
    k = config.velocity_cm_s_per_unit  # (no generator: this runs for every state packet)
    vx, vy, vz = v[0] * k, v[1] * k, v[2] * k
    return math.hypot(vx, vy), math.sqrt(vx * vx + vy * vy + vz * vz)


def _climb_cm(cmd: SdkCommand) -> float:
    """The height change ``cmd`` asks for (cm, up positive); 0 for a level move."""
    if cmd.word == "up":
        return float(cmd.args[0])
    if cmd.word == "down":
        return -float(cmd.args[0])
    # From the SDK's smallest climb: a plain-firmware level `go` carries one of exactly
    # this much as its height witness (planner.legs.WITNESS_CM).
    if cmd.word in ("go", "jump") and abs(float(cmd.args[2])) >= CLIMB_MIN_CM:
        return float(cmd.args[2])
    if cmd.word == "curve" and abs(float(cmd.args[5])) >= CLIMB_MIN_CM:
        return float(cmd.args[5])
    return 0.0


def _level_cm(cmd: SdkCommand) -> float:
    """The horizontal distance ``cmd`` asks for (cm); 0 for a climb, turn, takeoff or land."""
    if cmd.word in MOVE_WORDS and cmd.word not in ("up", "down"):
        return float(cmd.args[0])
    if cmd.word in ("go", "jump"):
        return math.hypot(float(cmd.args[0]), float(cmd.args[1]))
    if cmd.word == "curve":
        return math.hypot(float(cmd.args[3]), float(cmd.args[4]))
    return 0.0


@dataclass
class _Evidence:
    """What the state stream showed between a command's send and now.

    Evidence is read per axis: a climb is judged by the height, a turn by the heading, a level
    move by the ground speed (a plain Tello's state has no position), a landing by a descent.
    Any other change is not this command's (a previous turn still ending when a lone stale
    sample was the baseline once made ``up 46`` look flown, link fuzz seed 855).
    ``moving_cm_s`` is the speed above which the drone counts as moving: the lower of the
    config's threshold and half the commanded speed (a ``go … 10`` crawls at 1 dm/s);
    ``min_travel_s`` the command's physical minimum duration (:func:`minimum_duration_s`).
    """

    baseline: TelloState | None
    sent_s: float
    moving_cm_s: float
    height_noise_cm: float = 8.0
    yaw_noise_deg: float = 3.0
    min_travel_s: float = 0.0
    samples: int = 0
    first_s: float | None = None
    last_s: float | None = None
    max_gap_s: float = 0.0  # longest stretch without a sample since the send
    max_speed_cm_s: float = 0.0
    max_ground_cm_s: float = 0.0  # horizontal
    path_cm: float = 0.0  # integrated horizontal speed
    turned_deg: float = 0.0  # summed |Δyaw| (a full turn returns to the same heading)
    turn_signed_deg: float = 0.0  # summed signed Δyaw (cw positive)
    max_cw_deg: float = 0.0  # farthest the heading went clockwise from the baseline ...
    max_ccw_deg: float = 0.0  # ... and counter-clockwise
    max_dh_cm: float = 0.0
    max_up_cm: float = 0.0  # highest above the baseline ...
    max_down_cm: float = 0.0  # ... and lowest below it
    motor_dt_s: float = 0.0
    min_height_cm: float = math.inf
    pad_moved_cm: float = 0.0
    still_in_onset_window: bool = False  # a still sample where a level move must be moving
    onset_from_s: float = -math.inf  # the window opens an onset after this (the last copy)
    still: _Stillness | None = None
    read: tuple[float, float] | None = None  # (time, height cm) of the newest height read
    _prev: TelloState | None = None

    def __post_init__(self) -> None:
        if self.still is None:
            self.still = _Stillness(self.moving_cm_s)
        self.onset_from_s = max(self.onset_from_s, self.sent_s)

    def copied(self, now_s: float) -> None:
        """A copy went out at ``now_s``: only from its onset is any copy surely moving."""
        self.onset_from_s = now_s
        self.still_in_onset_window = False

    def seen_since_onset(self) -> bool:
        """A sample came from when the motion, had it started, would show."""
        return self.last_s is not None and self.last_s >= self.onset_from_s + MOTION_ONSET_S

    @property
    def still_since_s(self) -> float | None:
        """No speed, height or heading change since then (None: not still)."""
        return self.still.since_s if self.still is not None else None

    def add(
        self,
        s: TelloState,
        config: MatcherConfig,
        speeds: tuple[float, float] | None = None,
    ) -> None:
        """Take sample ``s``; ``speeds`` is its ``_speeds_cm_s`` if the caller has it.

        (Every state packet passes here while a command is watched: the running maxima are
        compares, each keeping the old value on a tie as ``max`` does, and each field is
        read once.)"""
        t = s.received_at_s
        if t < self.sent_s:
            return
        if self.baseline is None:
            self.baseline = s  # no sample before the send: compare with the first one after
        prev = self._prev or self.baseline
        before = self.last_s if self.last_s else self.sent_s
        gap = t - before
        if gap > self.max_gap_s:
            self.max_gap_s = gap
        self.samples += 1
        if self.first_s is None:
            self.first_s = t
        self.last_s = t
        ground, speed = _speeds_cm_s(s, config) if speeds is None else speeds
        if speed > self.max_speed_cm_s:
            self.max_speed_cm_s = speed
        if ground > self.max_ground_cm_s:
            self.max_ground_cm_s = ground
        if prev is not None and s.velocity is not None:
            self.path_cm += ground * min(max(0.0, t - prev.received_at_s), 0.5)
        if self.onset_from_s + MOTION_ONSET_S <= t < self.sent_s + self.min_travel_s:
            self.still_in_onset_window |= ground <= self.moving_cm_s
        yaw = s.yaw_deg
        if prev is not None and yaw is not None:
            prev_yaw = prev.yaw_deg
            if prev_yaw is not None:
                d = (yaw - prev_yaw + 180.0) % 360.0 - 180.0
                self.turned_deg += abs(d)
                signed = self.turn_signed_deg + d
                self.turn_signed_deg = signed
                if signed > self.max_cw_deg:
                    self.max_cw_deg = signed
                if -signed > self.max_ccw_deg:
                    self.max_ccw_deg = -signed
        height = s.height_cm
        if height is not None and height < self.min_height_cm:
            self.min_height_cm = height
        base = self.baseline
        if base is not None:
            base_height = base.height_cm
            if height is not None and base_height is not None:
                dh = height - base_height
                if abs(dh) > self.max_dh_cm:
                    self.max_dh_cm = abs(dh)
                if dh > self.max_up_cm:
                    self.max_up_cm = dh
                if -dh > self.max_down_cm:
                    self.max_down_cm = -dh
            motor, base_motor = s.motor_time_s, base.motor_time_s
            if motor is not None and base_motor is not None:
                motor_dt = motor - base_motor
                if motor_dt > self.motor_dt_s:
                    self.motor_dt_s = motor_dt
            p0, p1 = base.pad_position_cm, s.pad_position_cm
            if p0 is not None and p1 is not None:
                moved = math.dist(p0, p1)
                if moved > self.pad_moved_cm:
                    self.pad_moved_cm = moved
        assert self.still is not None
        self.still.add(t, speed, height or 0.0, yaw or 0.0)
        self._prev = s

    def add_height_read(self, t: float, height_cm: float) -> bool:
        """A ``height?`` answer at ``t`` (a state gap): the height only (whole dm, the same
        height as the state's ``h``: within 5 cm of it), against the baseline's; False if
        there is no baseline to compare it with."""
        base = self.baseline
        if t < self.sent_s or base is None or base.height_cm is None:
            return False
        height = height_cm
        dh = height - base.height_cm
        self.max_dh_cm = max(self.max_dh_cm, abs(dh))
        self.max_up_cm = max(self.max_up_cm, dh)
        self.max_down_cm = max(self.max_down_cm, -dh)
        self.read = (t, height)
        return True

    def _newest_s(self) -> float | None:
        """The newest sample's or height read's time."""
        if self.read is None:
            return self.last_s
        return self.read[0] if self.last_s is None else max(self.last_s, self.read[0])

    def fresh(self, now_s: float, config: MatcherConfig) -> bool:
        newest = self._newest_s()
        return newest is not None and now_s - newest <= config.state_fresh_s

    def _turn_progress_deg(self, cmd: SdkCommand) -> float:
        """How far the heading went the way ``cmd`` turns (a turn's own evidence)."""
        return self.max_cw_deg if cmd.word == "cw" else self.max_ccw_deg

    def moved(self, cmd: SdkCommand) -> bool:
        """A sign beyond hover jitter, on this command's own axis, that it started."""
        word = cmd.word
        noise = self.height_noise_cm
        if word in ("takeoff", "throwfly"):
            return self.max_up_cm > noise or self.motor_dt_s >= 1.0
        if cmd.kind is CommandKind.LAND:
            return self.max_down_cm > noise or self.min_height_cm <= LANDED_HEIGHT_CM
        if word in ROTATE_WORDS:
            return self._turn_progress_deg(cmd) > self.yaw_noise_deg
        if word == "flip":  # ends where it began: only its speed on the way shows
            return self.max_speed_cm_s > self.moving_cm_s or self.max_dh_cm > noise
        climb = _climb_cm(cmd)
        if climb and (self.max_up_cm if climb > 0 else self.max_down_cm) > noise:
            return True
        if _level_cm(cmd):
            return self.max_ground_cm_s > self.moving_cm_s or self.pad_moved_cm > noise
        return False

    def covered(self, now_s: float, window_s: float) -> bool:
        """Samples all the way from the send to now, none more than ``window_s`` apart."""
        if self.last_s is None:
            return False
        return max(self.max_gap_s, now_s - self.last_s) <= window_s

    def _net(self) -> tuple[float, float] | None:
        """(height change, heading change) from the baseline to the newest sample (the
        height from a newer height read if there is one; the heading then from the sample)."""
        base, last = self.baseline, self._prev
        read = self.read
        if read is not None and base is not None and (self.last_s or -math.inf) < read[0]:
            # A read tells no heading: NaN, so no turn is ever judged by it.
            return read[1] - (base.height_cm or 0.0), math.nan
        if base is None or last is None or base is last:
            return None
        dh = (last.height_cm or 0.0) - (base.height_cm or 0.0)
        dyaw = ((last.yaw_deg or 0.0) - (base.yaw_deg or 0.0) + 180.0) % 360.0 - 180.0
        return dh, dyaw

    def never_ran(self, cmd: SdkCommand, now_s: float, travel_s: float) -> bool:
        """Proof from the stream that ``cmd`` has not run (so sending it again is safe).

        A climb, a descent, a turn or a takeoff changes the height or heading for good, so the
        newest sample against the one before the send settles it however sparse the stream.
        A level move leaves only velocity samples while it travels: it counts as not run if a
        still sample came between :data:`MOTION_ONSET_S` after the send and its physical
        minimum duration (it would surely have been moving then), or if no gap in the stream
        since the send was long enough to hide its whole travel. A level move shorter than
        the onset (20–35 cm at 100 cm/s) can never be proven not run this way.
        """
        newest = self._newest_s()  # a height read counts for a climb (_net), nothing else
        if newest is None or self.moved(cmd):
            return False
        if newest < self.sent_s + min(travel_s, 1.0):
            return False  # no sample yet from when the motion would have been under way
        net = self._net()
        word = cmd.word
        if net is not None and _climb_cm(cmd):
            return abs(net[0]) < self.height_noise_cm
        if net is not None and word in ROTATE_WORDS and float(cmd.args[0]) < 300:
            return abs(net[1]) < self.yaw_noise_deg
        if net is not None and word in ("takeoff", "throwfly"):
            return abs(net[0]) < self.height_noise_cm and self.motor_dt_s < 1.0
        if net is not None and cmd.kind is CommandKind.LAND:
            return abs(net[0]) < self.height_noise_cm
        if not _level_cm(cmd):
            return False  # a flip ends where it began; the stream cannot tell
        if self.still_in_onset_window:
            return True
        return self.covered(now_s, max(0.15, 0.9 * travel_s))

    def verdict(self, cmd: SdkCommand, now_s: float, travel_s: float, config: MatcherConfig) -> str:
        """``"ran"``, ``"not_run"``, ``"unconfirmed"`` (fresh state that cannot tell) or
        ``"unknown"`` (no fresh state: the drone is silent)."""
        if not self.fresh(now_s, config):
            return "unknown"
        word = cmd.word
        climb, level = _climb_cm(cmd), _level_cm(cmd)
        if climb and (self.max_up_cm if climb > 0 else self.max_down_cm) >= 0.5 * abs(climb):
            return "ran"
        if word in ROTATE_WORDS:
            if self._turn_progress_deg(cmd) >= 0.5 * min(float(cmd.args[0]), 180.0):
                return "ran"
        elif word == "takeoff":
            if self.max_up_cm >= 30.0 or self.motor_dt_s >= 1.0:
                return "ran"
        elif level and (self.path_cm >= 0.3 * level or self.pad_moved_cm >= 0.3 * level):
            return "ran"
        # Any movement on its axis at all: it ran (or ran partly); re-sending would repeat it.
        if self.moved(cmd):
            return "ran"
        if self.never_ran(cmd, now_s, travel_s):
            return "not_run"
        return "unconfirmed"


# --- the matcher -------------------------------------------------------------------------


@dataclass
class _InFlight:
    cmd: SdkCommand
    token: object
    keepalive: bool
    first_sent_s: float
    sent_s: float
    attempt: int
    deadline_s: float
    evidence: _Evidence
    verify_deadline_s: float = math.inf
    early_s: float = math.inf  # when to look whether a motion (or landing) has started
    copy_s: float = math.inf  # plain: when a travel copy goes if the state cannot show a start
    frame_index: int | None = None  # framed: the index every copy of it carries
    probe: bool = False  # the framing probe: its outcome sets Framing, no caller waits
    live_copies: int = 1  # copies sent and not refused: one of them may be flying
    refused_s: float | None = None  # plain: answered "Not joystick"; re-sent once still
    running: bool = False  # a refused copy proved an earlier copy runs, whatever the state says
    read_s: float = -math.inf  # plain, verifying in a state gap: the last `height?` sent
    reads_unheard: int = 0  # ... and how many since the drone last answered
    start_resends: int = 0  # framed: copies sent again because the state showed no start


@dataclass
class _Pending:
    cmd: SdkCommand
    token: object
    probe: bool = False


# (state, input) -> what may follow. The methods below implement each row; `_check` makes an
# input the table does not list an error naming the state and the input.
_TRANSITIONS: dict[tuple[MatcherState, str], tuple[MatcherState, ...]] = {
    (MatcherState.IDLE, "submit"): (MatcherState.AWAITING, MatcherState.IDLE),  # or refused
    (MatcherState.IDLE, "reply"): (MatcherState.IDLE,),  # stale: dropped
    (MatcherState.IDLE, "tick"): (MatcherState.IDLE, MatcherState.AWAITING),  # keep-alive
    (MatcherState.AWAITING, "submit"): (MatcherState.AWAITING,),  # queued
    (MatcherState.AWAITING, "reply"): (MatcherState.IDLE, MatcherState.AWAITING),
    (MatcherState.AWAITING, "tick"): (
        MatcherState.AWAITING,  # still waiting; or re-sent (idempotent, or never started)
        MatcherState.VERIFYING,  # a motion timed out
        MatcherState.IDLE,  # gave up (TIMEOUT), or the stream shows the motion done
    ),
    (MatcherState.VERIFYING, "submit"): (MatcherState.VERIFYING,),  # queued
    (MatcherState.VERIFYING, "reply"): (MatcherState.IDLE, MatcherState.VERIFYING),
    (MatcherState.VERIFYING, "tick"): (
        MatcherState.VERIFYING,
        MatcherState.AWAITING,  # the stream shows it never ran: re-sent
        MatcherState.IDLE,  # ran (inferred) or cannot tell (TIMEOUT)
    ),
}
for _s in MatcherState:
    # A state sample may open the stillness gate (IDLE -> AWAITING) or trigger a re-send.
    _TRANSITIONS[(_s, "state")] = (_s, MatcherState.AWAITING)
    _TRANSITIONS[(_s, "preempt")] = (MatcherState.AWAITING, MatcherState.IDLE)
    _TRANSITIONS[(_s, "cancel_all")] = (MatcherState.IDLE,)
    _TRANSITIONS[(_s, "fire")] = (_s,)  # rc / emergency: sent beside whatever is in flight


def _transition(event: str) -> Callable[[_F], _F]:
    """Check an input against ``_TRANSITIONS`` before the handler runs and after it."""

    def wrap(fn: _F) -> _F:
        @functools.wraps(fn)
        def inner(self: TelloMatcher, *args: Any, **kwargs: Any) -> list[Output]:
            # _check and _checked, their tests written out (every input the matcher takes
            # passes here); each raises as they do.
            before = self.state
            allowed = _TRANSITIONS.get((before, event))
            if allowed is None:
                self._check(event)
            out = fn(self, *args, **kwargs)
            if self.state not in allowed:  # type: ignore[operator]
                self._checked(event, before, out)
            return out

        return inner  # type: ignore[return-value]

    return wrap


@dataclass
class TelloMatcher:
    """Per-drone command/reply matcher. Feed it; act on the outputs it returns.

    ``submit(text, now_s, token)`` queues a command (``token`` comes back in
    :class:`Completed`); ``receive_reply``/``receive_state`` feed datagrams; ``tick(now_s)``
    fires timeouts and keep-alives; ``next_deadline_s()`` says when ``tick`` is next needed.
    """

    config: MatcherConfig = field(default_factory=MatcherConfig)
    keepalive: bool = False
    state: MatcherState = MatcherState.IDLE
    speed_cm_s: float = DEFAULT_SPEED_CM_S
    battery_pct: float | None = None
    last_state: TelloState | None = None
    last_activity_s: float = -math.inf  # last send or completion (the watchdog's view)
    framing: Framing = Framing.PLAIN  # UNKNOWN when config.probe_framing (see __post_init__)
    max_reply_delay_s: float = 0.0  # the latest any reply came after it could have, so far
    _inflight: _InFlight | None = None
    _queue: deque[_Pending] = field(default_factory=deque)
    _index: int = 0  # the last framed index used
    _still: _Stillness | None = None  # plain gate: since when the state shows the drone still
    _motion_done_s: float = -math.inf  # when a motion (or landing) last completed
    _gate_armed: bool = False  # a motion completed since the last one was sent
    _seen_s: float = -math.inf  # the latest clock value any input brought
    _inferred_s: float = -math.inf  # when a motion last completed by inference (its ok owed)
    _heard_s: float = -math.inf  # when the drone last answered a command (it got that one)
    _rc_sent_s: float = -math.inf
    _sticks: bool = False  # the last command submitted was an ``rc`` (a pilot's sticks)

    def __post_init__(self) -> None:
        if self.config.probe_framing and self.framing is Framing.PLAIN:
            self.framing = Framing.UNKNOWN
        if self._still is None:
            self._still = _Stillness(self.config.moving_cm_s)

    @property
    def _still_since_s(self) -> float | None:
        return self._still.since_s if self._still is not None else None

    # -- inputs ---------------------------------------------------------------------------

    @_transition("submit")
    def submit(self, text: str, now_s: float, token: object = None) -> list[Output]:
        """Queue ``text``; sends it now if nothing is in flight.

        A command the SDK grammar refuses completes at once as the ERROR the drone would
        answer (nothing is sent). ``rc``/``emergency``/``reboot`` go out at once.
        """
        self._seen_s = max(self._seen_s, now_s)
        try:
            cmd = parse_command(text)
        except SdkSyntaxError as exc:
            kind, err, _ = classify_reply(exc.reply)
            reply = Reply(ReplyKind.ERROR, exc.reply, exc.text, error=err, attempts=0)
            return [Completed(token, reply)]
        self._sticks = cmd.word == "rc"  # a caller's rc stream keeps the drone fed itself
        if cmd.kind is CommandKind.NO_REPLY:
            self._check("fire")
            self.last_activity_s = now_s
            reply = Reply(ReplyKind.NO_REPLY, "", cmd.text, sent_at_s=now_s, replied_at_s=now_s)
            return [Send(cmd.text, 1), Completed(token, reply)]
        self._check("submit")
        self._queue.append(_Pending(cmd, token))
        return self._start_next(now_s)

    @_transition("preempt")
    def preempt(self, text: str, now_s: float, token: object = None) -> list[Output]:
        """Abandon what is in flight and queued (each completes CANCELLED) and send ``text``.

        For landing in a hurry (Ctrl-C, low battery). The abandoned command's reply may still
        come; the stale-reply rules keep it from answering ``text``.
        """
        self._check("preempt")
        out = self.cancel_all(now_s, "pre-empted by " + text)
        return out + self.submit(text, now_s, token)

    @_transition("cancel_all")
    def cancel_all(self, now_s: float, why: str = "cancelled") -> list[Output]:
        """Complete everything in flight or queued as CANCELLED."""
        self._check("cancel_all")
        out: list[Output] = []
        if self._inflight is not None:
            f = self._inflight
            out.append(Completed(f.token, self._reply(f, ReplyKind.CANCELLED, why, now_s)))
            self._inflight = None
        while self._queue:
            p = self._queue.popleft()
            out.append(Completed(p.token, Reply(ReplyKind.CANCELLED, why, p.cmd.text, attempts=0)))
        self.state = MatcherState.IDLE
        return out

    @_transition("reply")
    def receive_reply(self, data: bytes | str, now_s: float) -> list[Output]:
        """A datagram from the drone's command port."""
        self._check("reply")
        self._seen_s = max(self._seen_s, now_s)
        framed = tello_frame.unframe(data)
        if framed is not None:
            return self._framed_reply(framed, now_s)
        text = normalise_reply(data)
        kind, err, value = classify_reply(text)
        f = self._inflight
        if f is None:
            return [Dropped(text, "nothing in flight", now_s)]
        if f.probe:
            if kind is ReplyKind.ERROR:  # `unknown command: Re…`: plain firmware
                return self._probed(Framing.PLAIN, now_s)
            return [Dropped(text, "unframed reply to the framing probe", now_s)]
        if f.frame_index is not None:
            return [Dropped(text, f"unframed reply while framed {f.cmd.text!r} waits", now_s)]
        if text.lower().startswith(("unknown command: re", "unknow command: re")):
            return [Dropped(text, "plain firmware refusing an earlier framed copy", now_s)]
        if kind is ReplyKind.VALUE and text.lower().endswith("dm") and _watched(f.cmd):
            return self._height_read(f, value, text, now_s)
        if not _fits(f.cmd, kind, value, text):
            return [Dropped(text, f"does not answer {f.cmd.text!r}", now_s)]
        if kind is ReplyKind.OK and f.refused_s is not None:
            # Refused and not yet sent again: nothing of ours runs, the `ok` is another's.
            return [Dropped(text, f"{f.cmd.text!r} was refused, not yet sent again", now_s)]
        if kind is ReplyKind.OK and self._too_early(f, now_s):
            return [Dropped(text, f"too early to answer {f.cmd.text!r}", now_s)]
        if kind is ReplyKind.OK and f.cmd.kind is CommandKind.LAND and self._airborne(now_s):
            # A Tello answers `land` on the ground: this is a late `ok` of the last motion.
            return [Dropped(text, "the state shows the drone still in the air", now_s)]
        if kind is ReplyKind.OK and self._proven_not_run(f, now_s):
            return [Dropped(text, f"the state shows {f.cmd.text!r} never ran", now_s)]
        if err is ErrorKind.NOT_JOYSTICK and _watched(f.cmd) and f.running:
            # A copy was refused because an earlier one runs; no copy has gone since.
            return [Dropped(text, f"doubled refusal while {f.cmd.text!r} runs", now_s)]
        if err is ErrorKind.NOT_JOYSTICK and _watched(f.cmd):
            f.live_copies -= 1  # this copy was refused: it will never run
            if f.live_copies > 0 and f.cmd.kind is CommandKind.MOTION:
                return self._busy_with_first_copy(f, text, now_s)
            return self._refused(f, text, now_s)
        self._learn_delay(f, kind, now_s)
        self._heard_s = max(self._heard_s, now_s)
        return self._answered(f, kind, text, now_s, value, err)

    @_transition("state")
    def receive_state(self, sample: TelloState) -> list[Output]:
        """A parsed state packet (stamped with its arrival time)."""
        # (The table check is the `_transition` wrapper's.)
        self._seen_s = max(self._seen_s, sample.received_at_s)
        prev = self.last_state
        self.last_state = sample
        if sample.battery_pct is not None:
            self.battery_pct = sample.battery_pct
        speeds = _speeds_cm_s(sample, self.config)  # once: the gate and the evidence take it
        self._track_stillness(sample, speeds[1])
        f = self._inflight
        if f is not None and _watched(f.cmd):
            f.evidence.add(sample, self.config, speeds)
        if f is not None and f.refused_s is not None:
            return self._retry_refused(f, sample.received_at_s)
        if f is None and self._queue:
            return self._start_next(sample.received_at_s)
        if (
            f is None
            and prev is not None
            and self.config.hover_rc_s is not None
            and sample.received_at_s - prev.received_at_s >= self.config.link_back_gap_s
            and (sample.height_cm or 0.0) > 0.0
            and speeds[1] < self.config.moving_cm_s
        ):
            return self._rc_keepalive(sample.received_at_s)  # the link is back: feed it now
        if (
            f is not None
            and f.frame_index is not None
            and not f.probe
            and prev is not None
            and sample.received_at_s - prev.received_at_s >= self.config.link_back_gap_s
            and f.sent_s > prev.received_at_s
            and f.deadline_s > sample.received_at_s
        ):
            f.deadline_s = sample.received_at_s  # the link is back: the copies go now
            return self._framed_tick(f, sample.received_at_s)
        if f is not None and f.frame_index is not None and self._framed_unstarted(f, sample):
            return self._framed_start_resend(f, sample.received_at_s)
        return []

    def take_repeat(self, sample: TelloState) -> bool:
        """Take ``sample`` at once if it carries ``last_state``'s very fields (a drone at rest
        repeating its string) and :meth:`receive_state` would do nothing with it but note
        its time: nothing in flight or queued and the stillness already settled for these
        fields. Then :meth:`next_deadline_s` is unchanged too (idle, it reads neither).
        False: nothing was taken; feed it to :meth:`receive_state`.

        (Most packets of a seed are such repeats; the transition table allows ``state`` in
        every state and this one changes none.)"""
        last = self.last_state
        if (
            last is None
            or sample.fields is not last.fields
            or self._inflight is not None
            or self._queue
            or self._still is None
            or not self._still.settled
            or sample.received_at_s - last.received_at_s >= self.config.link_back_gap_s
        ):
            return False
        t = sample.received_at_s
        if t > self._seen_s:
            self._seen_s = t
        self.last_state = sample
        battery = sample.battery_pct
        if battery is not None:
            self.battery_pct = battery  # (a keep-alive's answer may have set it since)
        return True

    @_transition("tick")
    def tick(self, now_s: float) -> list[Output]:
        """Act on the clock: timeouts, motion verification, keep-alive."""
        self._check("tick")
        self._seen_s = max(self._seen_s, now_s)
        f = self._inflight
        if f is None:
            if self._queue and (out := self._start_next(now_s)):
                return out  # a motion the stillness gate held
            # Held or idle: the watchdog still counts, so keep-alives go on.
            # Compared as the deadline was computed (last + interval), not as a difference:
            # in floating point now - last can fall a hair short and the loop would spin.
            if self._keeps_alive() and now_s >= self._keepalive_due_s():
                cmd = parse_command("battery?")
                return self._send_new(_Pending(cmd, None), now_s, keepalive=True)
            at = self._hover_rc_at_s()
            if at is not None and now_s >= at:
                st = self.last_state
                if st is not None and now_s - st.received_at_s <= self.config.state_fresh_s:
                    return self._rc_keepalive(now_s)
                self._rc_sent_s = now_s  # no fresh state (a gap, an outage): skip this one
            return []
        if f.refused_s is not None:
            return self._retry_refused(f, now_s)
        if f.frame_index is not None or f.probe:
            return self._framed_tick(f, now_s) if now_s >= f.deadline_s else []
        if self._rc_due(now_s):
            return self._rc_keepalive(now_s) + self.tick(now_s)
        if self.state is MatcherState.AWAITING and f.copy_s <= now_s:
            return self._travel_copy(f, now_s)
        if self.state is MatcherState.AWAITING and f.early_s <= now_s < f.deadline_s:
            return self._early_check(f, now_s)
        if self.state is MatcherState.AWAITING and now_s >= f.deadline_s:
            if f.cmd.kind is CommandKind.MOTION:
                self.state = MatcherState.VERIFYING
                f.verify_deadline_s = now_s + self.config.verify_timeout_s
                return self._verify(now_s)
            if _retryable(f.cmd) and f.attempt < self._max_attempts(now_s):
                return self._resend(f, now_s)
            if f.cmd.kind is CommandKind.LAND and self._proven_not_run(f, now_s):
                note = f"no reply; state shows it never landed ({f.attempt} sends)"
                reply = replace(self._reply(f, ReplyKind.ERROR, note, now_s), not_run=True)
                return self._finish(reply, now_s)
            return self._finish(self._reply(f, ReplyKind.TIMEOUT, "no reply", now_s), now_s)
        if self.state is MatcherState.VERIFYING:
            return self._verify(now_s)
        return []

    def next_deadline_s(self) -> float | None:
        """The next clock value at which :meth:`tick` has something to do (None: never)."""
        f = self._inflight
        if f is None:
            due: list[float] = []
            if self._queue and self._gate_armed:
                due.append(max(self._gate_open_at(), self.last_activity_s))
            if self._keeps_alive():
                due.append(self._keepalive_due_s())
            if (rc := self._hover_rc_at_s()) is not None:
                due.append(rc)
            return min(due) if due else None
        if f.refused_s is not None:
            return max(self._gate_open_at(f.refused_s), f.refused_s)
        if f.frame_index is not None or f.probe:
            return f.deadline_s
        rc = self._rc_next_s()
        if rc is not None and rc <= self._seen_s:
            rc = self._seen_s + 0.25  # due but the drone is not still: look again soon
        keep = math.inf if rc is None else rc
        if self.state is MatcherState.VERIFYING:
            # Re-check with each state sample's worth of time; the deadline bounds it. Never a
            # time already past: in a state gap that would spin the I/O loop until a sample.
            recheck = max((f.evidence.last_s or f.deadline_s), self._seen_s) + 0.1
            return min(f.verify_deadline_s, recheck, keep)
        return min(f.early_s, f.copy_s, f.deadline_s, keep)

    @property
    def busy(self) -> bool:
        """Something is in flight or queued."""
        return self._inflight is not None or bool(self._queue)

    @property
    def reply_deadline_s(self) -> float | None:
        """When the command in flight times out (None: nothing in flight)."""
        return self._inflight.deadline_s if self._inflight is not None else None

    @property
    def in_flight(self) -> str | None:
        return self._inflight.cmd.text if self._inflight is not None else None

    # -- internals ------------------------------------------------------------------------

    def _check(self, event: str) -> None:
        if (self.state, event) not in _TRANSITIONS:
            raise ProtocolError(f"matcher in state {self.state.value} cannot take {event!r}")

    def _checked(self, event: str, before: MatcherState, out: list[Output]) -> list[Output]:
        """The table is the law: a handler that lands in a state it does not list is a bug."""
        if self.state not in _TRANSITIONS[(before, event)]:
            raise ProtocolError(
                f"matcher went {before.value} -> {self.state.value} on {event!r}, "
                "which the transition table does not allow"
            )
        return out

    def _too_early(self, f: _InFlight, now_s: float) -> bool:
        """An ``ok`` this soon cannot be the end of the motion (or first landing) in flight."""
        if f.cmd.kind is CommandKind.MOTION or (f.cmd.kind is CommandKind.LAND and f.attempt == 1):
            cfg = self.config
            duration = expected_duration_s(f.cmd, self.speed_cm_s, cfg.rotate_deg_s)
            least = minimum_duration_s(f.cmd, self.speed_cm_s, cfg.rotate_deg_s)
            st = self.last_state
            if f.cmd.kind is CommandKind.LAND and st is not None and st.height_cm is not None:
                # A landing is not gated: the last motion's late `ok` may come while it runs
                # (harsh plain fuzz, seed 70: taken for it 2 s into a 2.9 m descent).
                least = max(least, st.height_cm / 100.0 / LAND_DESCENT_MAX_M_S)
            return now_s - f.sent_s < max(cfg.early_ok_fraction * duration, least)
        return False

    def _max_attempts(self, now_s: float) -> int:
        """Sends of an idempotent command: more while fresh state shows the drone alive."""
        st = self.last_state
        if st is not None and now_s - st.received_at_s <= self.config.state_fresh_s:
            return max(self.config.max_attempts, self.config.max_attempts_alive)
        return self.config.max_attempts

    def _keeps_alive(self) -> bool:
        """Whether an idle matcher sends keep-alives: when asked to, and (plain firmware)
        whenever a motion is held by the stillness gate on a flying drone, since the caller's
        own keep-alives queue behind it (in a state gap the gate can hold it 16 s: harsh
        plain fuzz seed 137, the drone landed itself on station)."""
        if self.keepalive:
            return True
        st = self.last_state
        flying = st is not None and (st.height_cm or 0.0) > 0.0
        return flying and bool(self._queue) and _watched(self._queue[0].cmd)

    def _keepalive_due_s(self) -> float:
        """A keep-alive is due a keep-alive interval after the last datagram the drone surely
        got (a command it answered), if that is earlier than the last send or completion: a
        motion whose datagram was lost, then completed by inference, left the drone unheard."""
        heard = self._heard_s if self._heard_s > -math.inf else self.last_activity_s
        return min(self.last_activity_s, heard) + self.config.keepalive_interval_s

    def _rc_next_s(self) -> float | None:
        """Plain firmware, a command waiting for its reply: when an ``rc 0 0 0 0`` keep-alive
        is due (None: not needed). The wait can outlast the 15 s watchdog when the command's
        datagrams are lost (a motion's one send; a lamp command's five, whole-stack fuzz);
        ``rc`` has no reply, so it cannot be mistaken for one."""
        f = self._inflight
        if f is None or f.frame_index is not None or f.probe:
            return None
        st = self.last_state
        if not self.keepalive and (st is None or (st.height_cm or 0.0) <= 0.0):
            return None  # the caller keeps no watch and the drone is not flying
        heard = self._heard_s if self._heard_s > -math.inf else f.first_sent_s
        return max(heard + self.config.keepalive_interval_s, self._rc_sent_s + 2.0)

    def _rc_due(self, now_s: float) -> bool:
        """While the fresh state shows the drone still: hovering, ``rc 0 0 0 0`` is a hover;
        it is never sent over a motion the stream shows running. In a state gap only as a
        last resort, 3 s before the watchdog would land a drone that got none of the sends
        (a drone flying a command it got is not at risk; the SITL ignores ``rc`` then, as we
        assume a Tello does: unverified on hardware)."""
        at = self._rc_next_s()
        if at is None or now_s < at:
            return False
        st = self.last_state
        fresh = st is not None and now_s - st.received_at_s <= self.config.state_fresh_s
        f = self._inflight
        assert f is not None
        if fresh:  # still by the command's own threshold too (a `go … 10` crawls at 1 dm/s)
            crawling = _watched(f.cmd) and f.evidence.still_since_s is None
            return self._still_since_s is not None and not crawling
        heard = self._heard_s if self._heard_s > -math.inf else f.first_sent_s
        return now_s >= heard + AUTO_LAND_SILENCE_S - 3.0

    def _hover_rc_at_s(self) -> float | None:
        """Nothing in flight or queued: when ``rc 0 0 0 0`` next feeds a flying drone's
        watchdog (None: not flying, not still, after a pilot's ``rc``, or off). One datagram
        with no reply, ``hover_rc_s`` after the last thing sent
        (docs/tello-link.md#the-watchdog-of-a-hovering-drone)."""
        every = self.config.hover_rc_s
        st = self.last_state
        if every is None or st is None or (st.height_cm or 0.0) <= 0.0:
            return None
        if self._queue or self._sticks or self._still_since_s is None:
            return None
        return max(self.last_activity_s, self._rc_sent_s) + every

    def _rc_keepalive(self, now_s: float) -> list[Output]:
        self._rc_sent_s = now_s
        return [Send("rc 0 0 0 0", 1, True)]

    def _airborne(self, now_s: float) -> bool:
        """Fresh state (a stream-period or so old) shows the drone well above the ground."""
        st = self.last_state
        if st is None or now_s - st.received_at_s > self.config.gate_flowing_s:
            return False
        return (st.height_cm or 0.0) > AIRBORNE_HEIGHT_CM

    def _proven_not_run(self, f: _InFlight, now_s: float) -> bool:
        """An ``ok`` for a motion whose effect fresh state contradicts (no climb, no turn, no
        start) is the late or doubled answer of an earlier command."""
        if f.cmd.kind not in (CommandKind.MOTION, CommandKind.LAND) or f.running:
            return False
        if not f.evidence.fresh(now_s, self.config):
            return False
        duration = expected_duration_s(f.cmd, self.speed_cm_s, self.config.rotate_deg_s)
        return f.evidence.never_ran(f.cmd, now_s, max(0.1, duration - 1.0))

    def _answered(
        self,
        f: _InFlight,
        kind: ReplyKind,
        text: str,
        now_s: float,
        value: int | float | str | None,
        err: ErrorKind | None,
    ) -> list[Output]:
        """The command in flight is answered by ``text``: keep what it tells (a speed set, the
        battery a keep-alive read) and finish it."""
        reply = self._reply(f, kind, text, now_s, value=value, error=err)
        if kind is ReplyKind.OK and f.cmd.word == "speed":
            self.speed_cm_s = float(f.cmd.args[0])
        if f.keepalive and isinstance(value, int | float):
            self.battery_pct = float(value)
        return self._finish(reply, now_s)

    def _reply(
        self,
        f: _InFlight,
        kind: ReplyKind,
        text: str,
        now_s: float,
        *,
        value: int | float | str | None = None,
        error: ErrorKind | None = None,
        inferred: bool = False,
    ) -> Reply:
        return Reply(
            kind, text, f.cmd.text, value=value, error=error, attempts=f.attempt,
            sent_at_s=f.first_sent_s, replied_at_s=now_s, inferred=inferred,
        )  # fmt: skip

    def _timeout_s(self, cmd: SdkCommand, keepalive: bool) -> float:
        timeout = self.config.timeout_s(cmd, self.speed_cm_s)
        return timeout / 2 if keepalive else timeout

    def _send_new(self, p: _Pending, now_s: float, *, keepalive: bool = False) -> list[Output]:
        timeout = self._timeout_s(p.cmd, keepalive)
        framed = p.probe or (self.framing is Framing.FRAMED and p.cmd.kind is not CommandKind.ENTER)
        self._inflight = f = _InFlight(
            p.cmd, p.token, keepalive, now_s, now_s, 1, now_s + timeout,
            self._evidence(p.cmd, now_s), early_s=self._early_at(p.cmd, now_s), probe=p.probe,
        )  # fmt: skip
        self.state = MatcherState.AWAITING
        self.last_activity_s = now_s
        if p.cmd.kind is CommandKind.MOTION:
            self._gate_armed = False
        if framed:
            f.early_s = math.inf
            f.frame_index = self._index = tello_frame.next_index(self._index)
            f.deadline_s = now_s + self._framed_wait_s(f)
            return [Send(p.cmd.text, 1, keepalive, f.frame_index, tello_frame.COPIES)]
        f.copy_s = self._copy_at(p.cmd, now_s)
        return [Send(p.cmd.text, 1, keepalive)]

    def _copy_at(self, cmd: SdkCommand, now_s: float) -> float:
        """Plain firmware, a level move: when to send one more copy if by then no sample has
        come from when the move would show (a state gap right after the send).

        The copy goes while the first, had it arrived, would still be flying (at most
        ``travel_copy_fraction`` of the move's physical minimum after the send): the drone
        then refuses it ("Not joystick", and the first's own ``ok`` is awaited), or, the
        first lost, flies it. Either way the move flies once, and a lost command no longer
        needs the state to show it never started. Shorter moves get no copy.
        """
        cfg = self.config
        if not cfg.travel_copy or not _level_cm(cmd) or _climb_cm(cmd):
            return math.inf
        at = now_s + MOTION_ONSET_S + cfg.travel_copy_look_s
        least = minimum_duration_s(cmd, self.speed_cm_s, cfg.rotate_deg_s)
        return at if at <= now_s + cfg.travel_copy_fraction * least else math.inf

    def _travel_copy(self, f: _InFlight, now_s: float) -> list[Output]:
        f.copy_s = math.inf
        if f.running or f.evidence.moved(f.cmd) or f.evidence.seen_since_onset():
            return []  # the state shows it (or the early check will prove it did not start)
        if f.attempt >= self.config.max_motion_attempts:
            return []
        f.attempt += 1
        f.live_copies += 1
        f.evidence.copied(now_s)
        self.last_activity_s = now_s
        return [Send(f.cmd.text, f.attempt, f.keepalive)]

    def _gap_read(self, f: _InFlight, now_s: float) -> list[Output]:
        """Plain firmware, a motion verified in a state gap: ask for the height (``height?``,
        SDK 1.3, ``8dm``; not ``tof?``, the distance to whatever is below: a level move ends
        over another floor). Its answer cannot be taken for the motion's (``ok``): a number in
        dm answers only ``height?``. Verifying starts past the motion's timeout, so the drone,
        had it run the motion, is done and idle: the read is an ordinary one."""
        if now_s < f.read_s + self.config.gap_read_every_s:
            return []
        f.read_s = now_s
        f.reads_unheard += 1
        self.last_activity_s = now_s
        return [Send("height?", 1, True)]

    def _height_read(
        self, f: _InFlight, value: int | float | str | None, text: str, now_s: float
    ) -> list[Output]:
        """An answer to a gap read (``height?``) while a motion is verified: the drone heard us
        (its watchdog restarts), and a climb's (or a witnessed level move's) height shows.
        Only in the read's own verification, and only past the longest reply delay since the
        send: a late answer to a read sent before a re-send must not judge the re-sent copy."""
        late_s = max(self.max_reply_delay_s, 3.0) + 1.0
        if (
            self.state is not MatcherState.VERIFYING
            or f.read_s < f.sent_s
            or now_s < f.sent_s + late_s
        ):
            return [Dropped(text, f"a height read older than {f.cmd.text!r}'s send", now_s)]
        self._heard_s = max(self._heard_s, now_s)
        f.reads_unheard = 0
        if _climb_cm(f.cmd) and isinstance(value, int | float):
            f.evidence.add_height_read(now_s, float(value) * 10.0)
        return [
            Dropped(text, f"height read while {f.cmd.text!r} is verified in a state gap", now_s)
        ]

    def _busy_with_first_copy(self, f: _InFlight, text: str, now_s: float) -> list[Output]:
        """``error Not joystick`` to a re-sent motion: the drone refuses the copy because it is
        still flying the first one (a stream too stale to show it made us re-send). That is
        proof the motion runs: wait for the first copy's own reply, never send it again."""
        f.early_s = math.inf
        f.running = True
        f.attempt = self.config.max_motion_attempts  # no further copies, whatever follows
        f.deadline_s = max(f.deadline_s, f.first_sent_s + self._timeout_s(f.cmd, f.keepalive))
        return [Dropped(text, f"refused copy of {f.cmd.text!r}: the first is running", now_s)]

    # -- framing --------------------------------------------------------------------------

    def _framed_reply(self, framed: tello_frame.Frame, now_s: float) -> list[Output]:
        """A reply behind a "Re" header: it answers the command with that index, or nothing."""
        text = normalise_reply(framed.payload)
        kind, err, value = classify_reply(text)
        f = self._inflight
        if f is None or f.frame_index is None or tello_frame.frame_key(f.frame_index) != framed.key:
            hi, lo = framed.key
            return [Dropped(text, f"framed reply {hi}:{lo} answers nothing in flight", now_s)]
        self._heard_s = max(self._heard_s, now_s)
        if f.probe:
            return self._probed(Framing.FRAMED, now_s)
        if err is ErrorKind.NOT_JOYSTICK and _watched(f.cmd):
            return self._refused(f, text, now_s)  # this index never ran: a new one will
        return self._answered(f, kind, text, now_s, value, err)

    def _probed(self, framing: Framing, now_s: float) -> list[Output]:
        f = self._inflight
        assert f is not None and f.probe
        self.framing = framing
        return self._finish(self._reply(f, ReplyKind.OK, framing.value, now_s), now_s)

    def _framed_wait_s(self, f: _InFlight) -> float:
        """How long a framed command waits before its copies go out again (same index: the
        drone runs an index once, so a re-send is always safe)."""
        cfg = self.config
        if f.probe:
            return cfg.short_timeout_s if f.attempt == 1 else cfg.framed_resend_s
        if not _watched(f.cmd):
            return cfg.framed_answer_s if f.attempt == 1 else cfg.framed_resend_s
        if f.attempt == 1:
            duration = expected_duration_s(f.cmd, self.speed_cm_s, cfg.rotate_deg_s)
            return duration + cfg.framed_resend_s
        return cfg.framed_resend_s

    def _framed_unstarted(self, f: _InFlight, sample: TelloState) -> bool:
        """A framed motion that ``sample`` (fresh: it just came) shows not started, well
        after its last copies went out: still on every axis and nothing on its own."""
        cfg = self.config
        ev = f.evidence
        return (
            not f.probe
            and f.cmd.kind is CommandKind.MOTION
            and f.cmd.word not in _NO_START_TRACE
            and f.start_resends < cfg.framed_start_resends
            and sample.received_at_s >= ev.onset_from_s + cfg.framed_start_s
            and _speeds_cm_s(sample, cfg)[1] <= ev.moving_cm_s
            and not ev.moved(f.cmd)
        )

    def _framed_start_resend(self, f: _InFlight, now_s: float) -> list[Output]:
        """No copy of the framed motion got through (the state shows no start): the copies go
        again now, same index. Had one arrived after all, the drone absorbs these (it runs
        an index once); either way the motion flies once, and the ordinary re-send waits the
        motion's duration from now."""
        f.start_resends += 1
        f.attempt += 1
        f.sent_s = now_s
        f.evidence.copied(now_s)
        cfg = self.config
        duration = expected_duration_s(f.cmd, self.speed_cm_s, cfg.rotate_deg_s)
        f.deadline_s = now_s + duration + cfg.framed_resend_s
        self.last_activity_s = now_s
        return [Send(f.cmd.text, f.attempt, f.keepalive, f.frame_index, tello_frame.COPIES)]

    def _framed_tick(self, f: _InFlight, now_s: float) -> list[Output]:
        cfg = self.config
        if f.probe:
            if f.attempt >= cfg.probe_attempts:
                return self._probed(Framing.PLAIN, now_s)
        else:
            duration = expected_duration_s(f.cmd, self.speed_cm_s, cfg.rotate_deg_s)
            late_s = now_s - f.first_sent_s - duration
            st = self.last_state
            silent = st is None or now_s - st.received_at_s > cfg.framed_silent_s
            if late_s > cfg.framed_give_up_s or (silent and late_s > cfg.framed_silent_s):
                note = "no reply to any framed copy" + (" and no state" if silent else "")
                return self._finish(self._reply(f, ReplyKind.TIMEOUT, note, now_s), now_s)
        f.attempt += 1
        f.sent_s = now_s
        f.deadline_s = now_s + self._framed_wait_s(f)
        self.last_activity_s = now_s
        return [Send(f.cmd.text, f.attempt, f.keepalive, f.frame_index, tello_frame.COPIES)]

    # -- "Not joystick": something is running ------------------------------------------------

    def _refused(self, f: _InFlight, text: str, now_s: float) -> list[Output]:
        """The drone refused this command because something else runs (a takeoff still
        climbing, a motion whose stale ``ok`` completed it here). The refusal proves it never
        ran: send it again once the state shows the drone still; never assume it done."""
        if f.attempt >= self.config.max_motion_attempts:
            err = ErrorKind.NOT_JOYSTICK
            reply = self._reply(f, ReplyKind.ERROR, text, now_s, error=err)
            return self._finish(reply, now_s)
        f.refused_s = now_s
        f.early_s = math.inf
        f.deadline_s = math.inf
        return [Dropped(text, f"{f.cmd.text!r} refused, drone busy: again once it is still", now_s)]

    def _retry_refused(self, f: _InFlight, now_s: float) -> list[Output]:
        if now_s < self._gate_open_at(f.refused_s) or not self._gate_open(now_s, f.refused_s):
            return []
        f.refused_s = None
        if f.frame_index is None and f.evidence.moved(f.cmd):
            # The state shows it flying after all: the refusal was a stale or doubled one.
            # Never fly it again; its own `ok` (or the state) completes it.
            f.running = True
            f.attempt = self.config.max_motion_attempts
            f.early_s = self._seen_s
            f.deadline_s = max(f.first_sent_s + self._timeout_s(f.cmd, f.keepalive), now_s)
            return []
        if f.frame_index is None:
            return self._resend(f, now_s)
        f.frame_index = self._index = tello_frame.next_index(self._index)
        f.attempt += 1
        f.sent_s = now_s
        f.live_copies = 1
        f.evidence = self._evidence(f.cmd, now_s)
        f.deadline_s = now_s + self._framed_wait_s(replace(f, attempt=1))
        self.state = MatcherState.AWAITING
        self.last_activity_s = now_s
        return [Send(f.cmd.text, f.attempt, f.keepalive, f.frame_index, tello_frame.COPIES)]

    # -- the stillness gate (plain firmware) -------------------------------------------------

    def _track_stillness(self, sample: TelloState, speed: float) -> None:
        """``speed``: the sample's total speed (``_speeds_cm_s``)."""
        assert self._still is not None
        self._still.add(sample.received_at_s, speed, sample.height_cm or 0.0, sample.yaw_deg or 0.0)

    def _gate_need_s(self) -> float:
        cfg = self.config
        return min(cfg.gate_cap_s, max(cfg.gate_still_s, self.max_reply_delay_s + 0.2))

    def _owed_until_s(self) -> float:
        return self._inferred_s + self.config.owed_wait_s

    def _gate_fallback_s(self, since: float | None) -> float:
        """With no fresh state at all, when to send anyway (the drone may have no stream)."""
        st = self.last_state
        # From the last motion's end, not any completion: a held motion's own keep-alives
        # complete too, and would put it off for ever.
        last = max(self._motion_done_s, -math.inf if st is None else st.received_at_s)
        if since is not None:
            last = max(last, since)
        return last + self._gate_need_s() + self.config.gate_no_state_s

    def _gate_open_at(self, since: float | None = None) -> float:
        """The earliest time the stillness gate may open (re-checked on every state sample);
        never a past time while it is shut, which would spin the I/O loop."""
        at = self._gate_estimate(since)
        if at <= self._seen_s and not self._gate_open(self._seen_s, since):
            return self._seen_s + 0.1
        return at

    def _gate_estimate(self, since: float | None) -> float:
        if self.framing is Framing.FRAMED and since is None:
            return -math.inf
        return max(self._owed_until_s(), self._gate_estimate_still(since))

    def _gate_estimate_still(self, since: float | None) -> float:
        fallback = self._gate_fallback_s(since)
        st = self.last_state
        if self._still_since_s is None or st is None:
            return fallback
        start = self._still_since_s if since is None else max(self._still_since_s, since)
        at = max(start + self._gate_need_s(), self._seen_s)  # it cannot open in the past
        if at > st.received_at_s + self.config.gate_flowing_s:
            return fallback  # by then that sample is stale: the next one re-checks
        return min(fallback, at)

    def _gate_open(self, now_s: float, since: float | None = None) -> bool:
        if self.framing is Framing.FRAMED and since is None:
            return True
        if now_s < self._owed_until_s():
            return False
        st = self.last_state
        flowing = st is not None and now_s - st.received_at_s <= self.config.gate_flowing_s
        if not flowing:
            return now_s >= self._gate_fallback_s(since)
        if self._still_since_s is None:
            return False
        start = self._still_since_s if since is None else max(self._still_since_s, since)
        return now_s >= start + self._gate_need_s()

    def _learn_delay(self, f: _InFlight, kind: ReplyKind, now_s: float) -> None:
        """How late this reply came after it could have (a motion: after the drone stopped)."""
        if f.attempt != 1 or kind is ReplyKind.ERROR:
            return
        if _watched(f.cmd):
            ev = f.evidence
            if ev.still_since_s is None or not ev.moved(f.cmd):
                return
            delay = now_s - ev.still_since_s
        else:
            delay = now_s - f.sent_s
        self.max_reply_delay_s = max(self.max_reply_delay_s, delay)

    def _resend(self, f: _InFlight, now_s: float) -> list[Output]:
        timeout = self._timeout_s(f.cmd, f.keepalive)
        f.attempt += 1
        f.sent_s = now_s
        f.deadline_s = now_s + timeout
        f.evidence = self._evidence(f.cmd, now_s)
        f.early_s = self._early_at(f.cmd, now_s)
        f.copy_s = self._copy_at(f.cmd, now_s) if _watched(f.cmd) else math.inf
        f.reads_unheard = 0
        f.live_copies += 1
        self.state = MatcherState.AWAITING
        self.last_activity_s = now_s
        return [Send(f.cmd.text, f.attempt, f.keepalive)]

    def _evidence(self, cmd: SdkCommand, now_s: float) -> _Evidence:
        speed = self.speed_cm_s
        if cmd.word in ("go", "jump"):
            speed = float(cmd.args[3])
        elif cmd.word == "curve":
            speed = float(cmd.args[6])
        moving = min(self.config.moving_cm_s, 0.5 * speed)
        cfg = self.config
        least = minimum_duration_s(cmd, self.speed_cm_s, cfg.rotate_deg_s)
        base = self.last_state
        if cmd.kind is CommandKind.LAND and base is not None:
            # A landing waits for no stillness gate: a sample from before the last motion's
            # end (a state gap) would make that motion's descent look like this landing's.
            base = base if base.received_at_s >= self._motion_done_s else None
        return _Evidence(base, now_s, moving, cfg.height_noise_cm, cfg.yaw_noise_deg, least)

    def _early_at(self, cmd: SdkCommand, now_s: float) -> float:
        if not _watched(cmd) or cmd.word in ("flip", "throwfly"):
            return math.inf  # a flip leaves no trace in the stream to tell it started
        return now_s + self.config.early_check_s

    def _early_check(self, f: _InFlight, now_s: float) -> list[Output]:
        """No reply yet: watch the stream. A drone that stays still (and well sampled) never
        got the command: send it again. One that moved and has been still for a while has
        finished and only its ``ok`` was lost: done, without waiting for the timeout."""
        ev = f.evidence
        limit = (
            self.config.max_attempts
            if f.cmd.kind is CommandKind.LAND
            else self.config.max_motion_attempts
        )
        f.early_s = now_s + 0.25 if now_s + 0.25 < f.deadline_s else math.inf
        if ev.moved(f.cmd):
            duration = expected_duration_s(f.cmd, self.speed_cm_s, self.config.rotate_deg_s)
            still = ev.still_since_s is not None and ev.fresh(now_s, self.config)
            if (
                still
                and now_s - ev.still_since_s >= self.config.done_still_s  # type: ignore[operator]
                and now_s - f.sent_s >= 0.5 * duration
            ):
                note = "no reply; state shows it ran and stopped"
                return self._finish(self._reply(f, ReplyKind.OK, note, now_s, inferred=True), now_s)
            return []
        if now_s - f.sent_s < self.config.early_check_s:
            return []
        duration = expected_duration_s(f.cmd, self.speed_cm_s, self.config.rotate_deg_s)
        if ev.fresh(now_s, self.config) and ev.never_ran(f.cmd, now_s, max(0.1, duration - 1.0)):
            if f.attempt < limit:
                return self._resend(f, now_s)
            f.early_s = math.inf
        return []

    def _start_next(self, now_s: float) -> list[Output]:
        if self._inflight is not None or not self._queue:
            return []
        head = self._queue[0].cmd
        if _watched(head) and self._gate_armed and not self._gate_open(now_s):
            # Plain firmware: not until the drone has been still long enough. A landing too:
            # the last motion's late or doubled `ok` must find nothing in flight, not the
            # landing (harsh plain seed 129: one landed a drone still 2 m up).
            return []
        return self._send_new(self._queue.popleft(), now_s)

    def _finish(self, reply: Reply, now_s: float) -> list[Output]:
        f = self._inflight
        assert f is not None
        self._inflight = None
        self.state = MatcherState.IDLE
        self.last_activity_s = now_s
        if f.cmd.kind is CommandKind.MOTION:
            self._gate_armed = True
        if _watched(f.cmd):
            self._motion_done_s = now_s
        if reply.inferred and f.cmd.kind is CommandKind.MOTION:
            self._inferred_s = now_s
        if reply.inferred and f.evidence.still_since_s is not None:
            # Its `ok` is at least this late, if it comes at all: wait that long next time.
            self.max_reply_delay_s = max(self.max_reply_delay_s, now_s - f.evidence.still_since_s)
        out: list[Output] = []
        # Probe once SDK mode is known: after `command`'s ok, or after any answer if that ok
        # was lost (a drone left unprobed would fly the whole mission plain).
        if reply.ok and reply.kind is not ReplyKind.NO_REPLY and self.framing is Framing.UNKNOWN:
            self.framing = Framing.PROBING
            self._queue.appendleft(_Pending(parse_command("sdk?"), None, probe=True))
        if not f.probe:
            out.append(Completed(f.token, reply))
        return out + self._start_next(now_s)

    def _verify(self, now_s: float) -> list[Output]:
        f = self._inflight
        assert f is not None
        ev = f.evidence
        settled = (
            ev.still_since_s is not None and now_s - ev.still_since_s >= self.config.verify_settle_s
        )
        if not settled and now_s < f.verify_deadline_s:
            return []
        duration = expected_duration_s(f.cmd, self.speed_cm_s, self.config.rotate_deg_s)
        verdict = ev.verdict(f.cmd, now_s, max(0.1, duration - 1.0), self.config)
        st = self.last_state
        # Silent: no state sample, and no answer to the gap reads either.
        heard_s = max(f.sent_s, self._heard_s, -math.inf if st is None else st.received_at_s)
        silent = now_s >= heard_s + self.config.verify_silent_s
        if verdict == "unknown" and (not silent or f.reads_unheard < self.config.gap_reads):
            # The next sample or read answer decides.
            f.verify_deadline_s = max(heard_s + self.config.verify_silent_s, now_s + 0.1)
            return self._gap_read(f, now_s)
        if verdict in ("ran", "unconfirmed"):
            note = (
                "no reply; state shows it ran"
                if verdict == "ran"
                else "no reply; the state stream cannot tell: assumed done, not re-sent"
            )
            reply = self._reply(f, ReplyKind.OK, note, now_s, inferred=True)
            if verdict == "unconfirmed":
                reply = replace(reply, unconfirmed=True)
            return self._finish(reply, now_s)
        if verdict == "not_run" and f.attempt < self.config.max_motion_attempts:
            return self._resend(f, now_s)
        if verdict == "not_run":
            # Every send lost, and the state proves it: an error (safe to fly again), not a
            # silent drone.
            note = f"no reply; state shows it never ran ({f.attempt} sends)"
            reply = replace(self._reply(f, ReplyKind.ERROR, note, now_s), not_run=True)
            return self._finish(reply, now_s)
        note = "no reply and no fresh state to tell whether it ran"
        return self._finish(self._reply(f, ReplyKind.TIMEOUT, note, now_s), now_s)
