"""The Tello state string (UDP 8890, ~10 Hz) as a typed snapshot.

The drone sends ``key:value;`` pairs (``docs/tello-sdk.md#state-string``). The parser is generic:
every pair is kept, integers become ``int``, decimals ``float``, ``mpry`` a 3-tuple, anything
else stays text, so a firmware that adds a key loses nothing. It tolerates what the SDK PDFs
and real firmware disagree on: the documented ``vgy%d`` with no colon, spaces inside values
(``baro:% .2f; time:%d``), a trailing ``\\r\\n`` or NUL, and a pair that is not ``key:value``
at all (skipped rather than failing the whole packet: one bad field must not hide the battery).

Pure functions and a frozen dataclass; the transport stamps ``received_at_s`` from its clock.
"""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import NamedTuple

__all__ = [
    "PairMemo",
    "StateGate",
    "StateValue",
    "TelloState",
    "implausible_jumps",
    "parse_state",
]

StateValue = int | float | str | tuple[int, ...]

# `vgy0` (the PDF's typo): a known key glued to its number.
_GLUED = re.compile(r"^([A-Za-z]+?)(-?\d+(?:\.\d+)?)$")
_INT = re.compile(r"^[+-]?\d+$")
_FLOAT = re.compile(r"^[+-]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?$")
_GLUABLE_KEYS = frozenset({"vgx", "vgy", "vgz", "pitch", "roll", "yaw", "h", "bat", "tof", "time"})


def _value(text: str) -> StateValue:
    if " " in text:
        text = text.replace(" ", "")
    # The common shapes first, by str methods (what the regexes below accept, as quickly:
    # ``isdecimal`` is ``\d``): ``87``, ``-2``, ``45.20``, ``-1000.00``. This runs for every
    # field of every state string that is not a repeat (about 20 a packet).
    body = text[1:] if text[:1] in ("-", "+") else text
    if body.isdecimal():
        return int(text)
    head, dot, tail = body.partition(".")
    if dot and head.isdecimal() and (not tail or tail.isdecimal()):
        return float(text)
    if _INT.match(text):
        return int(text)
    if _FLOAT.match(text):
        return float(text)
    if "," in text:
        parts = text.split(",")
        if all(_INT.match(p) for p in parts):
            return tuple(int(p) for p in parts)
    return text


PairMemo = dict[str, tuple[str, StateValue]]
MEMO_PAIRS = 4096  # a memo holding more is emptied (bounded memory; hits are what matter)


def _fields(text: str, memo: PairMemo | None = None) -> dict[str, StateValue]:
    """The pairs of ``text``; ``memo`` (the caller's) remembers what each ``key:value`` pair
    as sent parsed to: a pair is a pure function of its text, and most pairs of a flying
    drone's new string are the same as in its last one (``mid:-1``, ``bat:87``, ``templ:63``)."""
    out: dict[str, StateValue] = {}
    if memo is None:
        for pair in text.split(";"):
            _parse_pair(out, pair, None)
        return out
    # (About 4k new strings a seed, some 20 pairs each, nearly all of them hits: the memo's
    # lookup held, and a miss parsed out of line; an empty pair, as after the closing ";",
    # gives nothing either way.)
    get = memo.get
    for pair in text.split(";"):
        hit = get(pair)
        if hit is not None:
            out[hit[0]] = hit[1]
        elif pair:
            _parse_pair(out, pair, memo)
    return out


def _parse_pair(out: dict[str, StateValue], sent: str, memo: PairMemo | None) -> None:
    """One pair as sent into ``out`` (nothing if it is blank or unreadable), remembered in
    ``memo`` if it is ``key:value``."""
    pair = sent.strip()
    if not pair:
        return
    key, sep, raw = pair.partition(":")
    key = key.strip()
    if not sep:
        glued = _GLUED.match(pair.replace(" ", ""))
        if glued and glued.group(1) in _GLUABLE_KEYS:
            out[glued.group(1)] = _value(glued.group(2))
        return
    if key:
        value = out[key] = _value(raw)
        if memo is not None:
            memo[sent] = (key, value)


def _num(fields: Mapping[str, StateValue], key: str) -> float | None:
    value = fields.get(key)
    # The parser makes exact ints and floats (never bool): a type test is the cheap one, and
    # this runs several times per state packet.
    kind = type(value)
    if kind is int or kind is float:
        return float(value)  # type: ignore[arg-type]
    return None


class _Named(NamedTuple):
    """The named fields of one state string, read once per distinct string."""

    height_cm: float | None
    tof_cm: float | None
    yaw_deg: float | None
    battery_pct: float | None
    motor_time_s: float | None
    velocity: tuple[float, float, float] | None


def _named(f: Mapping[str, StateValue]) -> _Named:
    x, y, z = _num(f, "vgx"), _num(f, "vgy"), _num(f, "vgz")
    velocity = None if x is None or y is None or z is None else (x, y, z)
    return _Named(_num(f, "h"), _num(f, "tof"), _num(f, "yaw"), _num(f, "bat"), _num(f, "time"),
                  velocity)  # fmt: skip


@dataclass(frozen=True)
class TelloState:
    """One state packet: every field as sent, plus the named ones the station reasons on.

    Named accessors return ``None`` when the drone did not send the field. Units are the
    SDK's: centimetres, degrees, percent, seconds of motor time. They are read from ``fields``
    once, when the sample is made; a drone at rest repeats its string ten times a second, and
    :meth:`at` stamps a repeat without reading it again (the matcher, the state gate, the
    estimate and the telemetry each ask for several of them per packet).
    """

    fields: Mapping[str, StateValue] = field(default_factory=dict)
    received_at_s: float = 0.0
    _named: _Named = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_named", _named(self.fields))

    def at(self, received_at_s: float) -> TelloState:
        """The same fields received again at ``received_at_s``."""
        again = object.__new__(TelloState)
        d = again.__dict__
        d["fields"], d["received_at_s"], d["_named"] = self.fields, received_at_s, self._named
        return again

    def get(self, key: str) -> StateValue | None:
        return self.fields.get(key)

    @property
    def height_cm(self) -> float | None:
        return self._named.height_cm

    @property
    def tof_cm(self) -> float | None:
        return self._named.tof_cm

    @property
    def yaw_deg(self) -> float | None:
        return self._named.yaw_deg

    @property
    def battery_pct(self) -> float | None:
        return self._named.battery_pct

    @property
    def motor_time_s(self) -> float | None:
        return self._named.motor_time_s

    @property
    def velocity(self) -> tuple[float, float, float] | None:
        """``(vgx, vgy, vgz)`` in the drone's units (the SDK does not state them)."""
        return self._named.velocity

    @property
    def pad_id(self) -> int | None:
        """Mission pad in view (``mid``); ``None`` when absent, negative when none is seen."""
        value = self.fields.get("mid")
        return value if isinstance(value, int) else None

    @property
    def pad_position_cm(self) -> tuple[float, float, float] | None:
        """``(x, y, z)`` relative to the pad in view, only when a pad is seen."""
        # (pad_id's test and _num's of x, y, z written out: the matcher's evidence asks this
        # of every sample while a move is in flight, of the sample and of its baseline.)
        f = self.fields
        pad = f.get("mid")
        if not isinstance(pad, int) or pad < 0:
            return None
        x, y, z = _num(f, "x"), _num(f, "y"), _num(f, "z")
        if x is None or y is None or z is None:
            return None
        return (x, y, z)

    @property
    def mpry(self) -> tuple[int, ...] | None:
        value = self.fields.get("mpry")
        return value if isinstance(value, tuple) else None


def _state(fields: Mapping[str, StateValue], received_at_s: float) -> TelloState:
    """``TelloState(fields, received_at_s)``, made as :meth:`TelloState.at` makes a repeat:
    the same attributes in the same order, without the frozen dataclass's ``__init__`` (one
    ``object.__setattr__`` per field) for each new string."""
    made = object.__new__(TelloState)
    d = made.__dict__
    d["fields"], d["received_at_s"], d["_named"] = fields, received_at_s, _named(fields)
    return made


def parse_state(
    data: bytes | str, received_at_s: float = 0.0, memo: PairMemo | None = None
) -> TelloState:
    """Parse one state datagram; never raises on content (unreadable pairs are skipped).

    ``memo``: a dict the caller keeps from packet to packet (the transport keeps one) to
    parse each distinct ``key:value`` pair once; the result is the same without it."""
    text = data.decode("ascii", errors="replace") if isinstance(data, bytes) else data
    text = text.replace("\x00", "").strip()
    if memo is not None and len(memo) > MEMO_PAIRS:
        memo.clear()
    return _state(MappingProxyType(_fields(text, memo)), received_at_s)


# How far a field may move between two packets before the move is not believed: a slack for
# the firmware's own steps and noise, plus a rate. A Tello drains about 0.1-0.3 %/s in flight
# (docs/models.md) and climbs or sinks at most about 1 m/s under SDK control; a state packet
# saying the battery lost 50 % in a second, or gained charge in flight, or the drone moved
# 5 m vertically in 0.1 s, is a sensor glitch or a forgery, not a reason to land.
JUMP_LIMITS: Mapping[str, tuple[float, float, float]] = MappingProxyType({
    # key: (slack, max fall per s, max rise per s)
    "bat": (5.0, 2.0, 0.0),
    "h": (50.0, 300.0, 300.0),
})  # fmt: skip
WINDOW_S = 2.0  # how far back each packet is compared
ADOPT_S = 3.0  # a new level that persists this long is believed (a real step), and said


def implausible_jumps(prev: TelloState, new: TelloState) -> list[str]:
    """The fields of ``new`` that moved implausibly far from ``prev``, described."""
    dt = max(0.0, new.received_at_s - prev.received_at_s)
    out = []
    for key, (slack, fall, rise) in JUMP_LIMITS.items():
        a, b = _num(prev.fields, key), _num(new.fields, key)
        if a is None or b is None:
            continue
        if a - b > slack + fall * dt or b - a > slack + rise * dt:
            out.append(f"{key} {a:g} -> {b:g} in {dt:.1f} s")
    return out


def _window_jumps(history: deque[TelloState], new: TelloState) -> dict[str, str]:
    """Each field's first implausible jump of ``new`` against the packets of ``history``,
    oldest first: what :func:`implausible_jumps` of each in turn gives, keyed by field, with
    ``new``'s own values read once for the whole window, not once per packet."""
    now = new.received_at_s
    limits = [(key, *limit, _num(new.fields, key)) for key, limit in JUMP_LIMITS.items()]
    jumps: dict[str, str] = {}
    for before in history:
        dt = max(0.0, now - before.received_at_s)
        for key, slack, fall, rise, b in limits:
            if b is None or key in jumps:
                continue
            a = _num(before.fields, key)
            if a is None:
                continue
            if a - b > slack + fall * dt or b - a > slack + rise * dt:
                jumps[key] = f"{key} {a:g} -> {b:g} in {dt:.1f} s"
    return jumps


class StateGate:
    """Passes state packets on, holding a field that jumps implausibly at its last believed
    value (and saying so) until the new level has persisted for ADOPT_S.

    Each packet is checked against every believed packet of the last WINDOW_S, not only the
    previous one, so small steps at 10 Hz cannot add up to a fall no battery makes. Sans-I/O:
    ``feed`` takes each packet (stamped ``received_at_s``) and returns the packet to act on
    plus the warnings to show. The packet always passes (its arrival keeps the link alive);
    only the suspect fields are replaced.
    """

    def __init__(self) -> None:
        self._history: deque[TelloState] = deque()
        self._suspect_since: dict[str, float] = {}
        self._clean = False  # the last packet fed showed no jump at all
        self._judged: tuple[float | None, ...] = ()  # its values of the JUMP_LIMITS fields

    def feed(self, sample: TelloState) -> tuple[TelloState, list[str]]:
        now = sample.received_at_s
        while self._history and now - self._history[0].received_at_s > WINDOW_S:
            if len(self._history) == 1:
                break  # keep the last believed packet however old
            self._history.popleft()
        named = sample._named  # (JUMP_LIMITS' "bat" and "h", read once per distinct string)
        judged = (named.battery_pct, named.height_cm)
        if self._clean and self._history:
            last = self._history[-1]
            if judged == self._judged and now >= last.received_at_s:
                # The judged fields as in the last packet (a drone at rest, or level on a
                # steady battery): that one showed no jump against any packet before it, a
                # later time only widens each limit, and against it the change is none, so
                # this one shows none either. (The common case: skip the comparisons.)
                self._history.append(sample)
                return sample, []
        self._judged = judged
        jumps = _window_jumps(self._history, sample)
        notes: list[str] = []
        held: dict[str, StateValue] = {}
        for key, text in jumps.items():
            since = self._suspect_since.setdefault(key, now)
            if now - since >= ADOPT_S:
                notes.append(f"Tello state {key} believed after {ADOPT_S:g} s: {sample.get(key)}")
                self._history.clear()  # the new level is the reference from now on
                continue
            if since == now:
                notes.append(f"Tello state implausible, ignored: {text}")
            value = self._history[-1].fields.get(key) if self._history else None
            if value is not None:
                held[key] = value
        for key in list(self._suspect_since):
            if key not in held:
                self._suspect_since.pop(key)  # plausible again, or adopted above
        if held:
            merged = dict(sample.fields)
            merged.update(held)
            sample = TelloState(MappingProxyType(merged), now)
        self._history.append(sample)
        self._clean = not jumps
        return sample, notes
