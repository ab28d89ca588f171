"""Parse a flight text (DJI's swarm-script grammar, ``docs/design.md#flight-text``) completely,
before anything flies.

Grammar, one directive a line::

    scan N              find N drones (must come before any command line)
    correct_ip          ask every found drone its serial (``sn?``)
    N=SERIAL            drone number N is the drone with this serial
    battery_check PCT   every drone must have PCT % to go on; stays armed in flight
    N>cmd   *>cmd       an SDK command for drone N / every bound drone
    N>Re cmd            the same, sent in DJI's duplicate-safe "Re" framing (EDU/TT firmware)
    sync T              wait until every drone has finished its commands, at most T s
    delay T             let T seconds pass (the drones go on with their queues)
    // text             comment (also after a directive: the text before ``//`` is kept)

Where this parser is stricter than DJI's script, it is on purpose: DJI tests substrings
(``scan`` anywhere in a line), skips a whole line that contains ``//`` (so ``1>land // home``
silently does not land), reads a serial it never saw as a KeyError mid-flight, and hands a
drone any text after ``>``. Here an unknown directive, a drone number without a serial
binding (before its first use), a binding outside ``scan N``, a duplicate serial, a command the
SDK refuses (word or range, via :func:`planner.tello.parse_command`) or a bad number is a
:class:`FlightTextError` naming the file, the line and the value — and nothing has flown.

Comments written by ``skylamp plan`` (``// t=… UAV u -> S1 …, on station a-b s at h m``) are
read as :class:`StationHint` so the dashboard can show lighting time left; they change nothing.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from planner.errors import SkylampError
from planner.records import Frozen
from planner.tello import SdkCommand, SdkSyntaxError, parse_command

__all__ = [
    "ALL_DRONES",
    "BatteryCheck",
    "Bind",
    "Command",
    "CorrectIp",
    "Delay",
    "Directive",
    "FlightText",
    "FlightTextError",
    "Line",
    "Scan",
    "StationHint",
    "Sync",
    "load_flight_text",
    "parse_flight_text",
]

ALL_DRONES = 0  # `*>`: every bound drone


class FlightTextError(SkylampError):
    """A flight-text line that cannot be flown; the message names file, line and value."""


class Line(Frozen):
    """A directive, with the flight-text line it was read from (1-based)."""

    line: int


class Scan(Line):
    n: int


class CorrectIp(Line):
    pass


class Bind(Line):
    drone: int
    serial: str


class BatteryCheck(Line):
    pct: float


class Command(Line):
    """``drone`` is a drone number, or :data:`ALL_DRONES` for ``*>``."""

    drone: int
    command: SdkCommand
    framed: bool = False  # written `N>Re cmd`: the drone must speak the framing

    @property
    def text(self) -> str:
        return self.command.text


class Sync(Line):
    timeout_s: float


class Delay(Line):
    duration_s: float


Directive = Scan | CorrectIp | Bind | BatteryCheck | Command | Sync | Delay


@dataclass(frozen=True)
class StationHint:
    """From a ``skylamp plan`` comment: drone ``uav`` lights ``station`` from/until (s)."""

    uav: int
    station: str
    on_station_s: float
    off_station_s: float
    altitude_m: float


@dataclass(frozen=True)
class FlightText:
    source: str
    directives: tuple[Directive, ...]
    scan_n: int
    bindings: dict[int, str] = field(default_factory=dict)  # drone number -> serial
    hints: tuple[StationHint, ...] = ()

    @property
    def drones(self) -> list[int]:
        """Bound drone numbers, ascending."""
        return sorted(self.bindings)

    def commands_for(self, drone: int) -> list[Command]:
        return [
            d for d in self.directives if isinstance(d, Command) and d.drone in (drone, ALL_DRONES)
        ]


_HINT = re.compile(
    r"UAV\s+(\d+)\s*->\s*(\S+).*on station\s+([\d.]+)-([\d.]+)\s*s\s+at\s+([\d.]+)\s*m"
)
_SERIAL = re.compile(r"^[A-Za-z0-9_]+$")
_MAX_HINT = 300
# Bounds (docs/design.md#limits): a swarm script is a page, not a data file.
MAX_FILE_BYTES = 4 * 1024 * 1024
MAX_LINE = 4096  # characters
MAX_SCAN = 200  # drones
MAX_WAIT_S = 3600.0  # one `delay` or `sync`


def _station_hint(comment: str) -> StationHint | None:
    """A ``skylamp plan`` comment read back, or None: a comment is never an error.

    Ours are short; a long comment is not searched (the pattern backtracks on long text)."""
    if len(comment) > _MAX_HINT:
        return None
    hint = _HINT.search(comment)
    if hint is None:
        return None
    try:
        return StationHint(int(hint.group(1)), hint.group(2), float(hint.group(3)),
                           float(hint.group(4)), float(hint.group(5)))  # fmt: skip
    except ValueError:  # "1.2.3" matches [\d.]+ but is no number
        return None


def _number(text: str, what: str, err: _Err, *, integer: bool = False) -> float:
    if not text.isascii():
        raise err(f"{what}: {text!r} is not a number")
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        raise err(f"{what}: {text!r} is not a number") from None
    if value != value or value < 0 or value in (float("inf"),):
        raise err(f"{what}: {text!r} must be a non-negative number")
    return value


class _Err:
    def __init__(self, source: str, line: int, raw: str) -> None:
        self.where = f"{source}:{line}"
        self.raw = raw

    def __call__(self, message: str) -> FlightTextError:
        return FlightTextError(f"{self.where}: {message} (line: {self.raw.strip()!r})")


def parse_flight_text(text: str, source: str = "flight.txt") -> FlightText:
    """Parse every line or raise :class:`FlightTextError` at the first bad one."""
    directives: list[Directive] = []
    bindings: dict[int, str] = {}
    hints: list[StationHint] = []
    scan_n: int | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        if len(raw) > MAX_LINE:
            raise FlightTextError(f"{source}:{number}: line longer than {MAX_LINE} characters")
        body, _, comment = raw.partition("//")
        if comment:
            hint = _station_hint(comment)
            if hint is not None:
                hints.append(hint)
        line = body.strip()
        if not line:
            continue
        err = _Err(source, number, raw)
        if ">" in line:
            head, _, cmd_text = line.partition(">")
            head, cmd_text = head.strip(), cmd_text.strip()
            if scan_n is None:
                raise err("a command before `scan N`")
            if head == "*":
                drone = ALL_DRONES
                if not bindings:
                    raise err("`*>` before any drone is bound with N=SERIAL")
            else:
                if not (head.isascii() and head.isdigit()):
                    raise err(f"drone number {head!r} is not a number or '*'")
                drone = int(head)
                if drone not in bindings:
                    raise err(f"drone {drone} has no serial binding ({drone}=SERIAL) before use")
            framed = cmd_text.startswith("Re ")
            if framed:
                cmd_text = cmd_text[3:].strip()
            try:
                cmd = parse_command(cmd_text)
            except SdkSyntaxError as exc:
                raise err(f"SDK command {cmd_text!r} refused: {exc.reply}") from None
            directives.append(Command(number, drone, cmd, framed))
            continue
        if "=" in line:
            head, _, serial = line.partition("=")
            head, serial = head.strip(), serial.strip()
            if not (head.isascii() and head.isdigit()):
                raise err(f"drone number {head!r} is not a number")
            drone = int(head)
            if scan_n is None:
                raise err("a serial binding before `scan N`")
            if not 1 <= drone <= scan_n:
                raise err(f"drone {drone} is outside 1..{scan_n} (scan {scan_n})")
            if not serial or not _SERIAL.match(serial):
                raise err(f"serial {serial!r} is not a serial number")
            if drone in bindings:
                raise err(f"drone {drone} is bound twice ({bindings[drone]}, {serial})")
            if serial in bindings.values():
                raise err(f"serial {serial} is bound to two drones")
            bindings[drone] = serial
            directives.append(Bind(number, drone, serial))
            continue
        word, *args = line.split()
        word = word.lower()
        if word == "scan":
            if len(args) != 1:
                raise err("`scan` takes one number: scan N")
            if scan_n is not None:
                raise err("`scan` given twice")
            if directives:
                raise err("`scan N` must come first")
            scan_n = int(_number(args[0], "scan", err, integer=True))
            if not 1 <= scan_n <= MAX_SCAN:
                raise err(f"scan {scan_n}: a swarm is 1..{MAX_SCAN} drones")
            directives.append(Scan(number, scan_n))
        elif word == "correct_ip":
            if args:
                raise err("`correct_ip` takes no argument")
            if scan_n is None:
                raise err("`correct_ip` before `scan N`")
            directives.append(CorrectIp(number))
        elif word == "battery_check":
            if len(args) != 1:
                raise err("`battery_check` takes one percentage")
            pct = _number(args[0], "battery_check", err)
            if pct > 100:
                raise err(f"battery_check {args[0]}: a percentage is 0..100")
            if scan_n is None:
                raise err("`battery_check` before `scan N`")
            directives.append(BatteryCheck(number, pct))
        elif word in ("sync", "delay"):
            if len(args) != 1:
                raise err(f"`{word}` takes one number of seconds")
            seconds = _number(args[0], word, err)
            if seconds > MAX_WAIT_S:
                raise err(f"{word} {args[0]}: at most {MAX_WAIT_S:g} s")
            directives.append(Sync(number, seconds) if word == "sync" else Delay(number, seconds))
        else:
            raise err(f"unknown directive {word!r}")
    if scan_n is None:
        raise FlightTextError(f"{source}: no `scan N` line: nothing to fly")
    return FlightText(source, tuple(directives), scan_n, bindings, tuple(hints))


def load_flight_text(path: str | Path) -> FlightText:
    p = Path(path)
    try:
        with open(p, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise FlightTextError(f"{p}: cannot read: {exc.strerror}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise FlightTextError(f"{p}: larger than {MAX_FILE_BYTES // (1024 * 1024)} MB")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FlightTextError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    return parse_flight_text(text, str(p))
