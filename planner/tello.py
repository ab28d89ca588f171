"""What a Tello EDU / RoboMaster TT accepts: the SDK 2.0/3.0 command grammar and its limits.

One source of truth for the SDK's ranges (``docs/tello-sdk.md#commands``): the planner splits
legs to them, the flight-text parser rejects lines outside them before anything flies, the SITL
answers with the drone's reply strings, and the MAVLink bridge translates missions within them.
Pure data and pure functions; no I/O.

Frames, shared by the planner, the SITL and the bridge: the world is local metres with x east,
y north, z up, origin at the base. A drone's heading ``yaw_deg`` is measured clockwise from
north (``cw 90`` turns a north-facing drone east), as the state string's ``yaw`` reports it
(-180..180). Moves are body-frame: ``forward``/``back`` along the heading, ``left``/``right``
across it, and ``go x y z speed`` takes x forward, y left, z up (centimetres).
See :func:`body_to_world_m`.

Replies to a malformed command, as the SITL gives them (the SDK documents only ``error``):
an unknown command word → ``unknown command: <text>``; a known word with the wrong number or
form of arguments → ``error``; a number outside its range → ``out of range``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

__all__ = [
    "AUTO_LAND_BATTERY_PCT",
    "AUTO_LAND_SILENCE_S",
    "CommandKind",
    "SdkCommand",
    "SdkSyntaxError",
    "LAND_RATE_MPS",
    "MOVE_SETTLE_S",
    "TAKEOFF_HEIGHT_M",
    "body_to_world_m",
    "land_duration_s",
    "parse_command",
]

MOVE_MIN_CM = 20
MOVE_MAX_CM = 500
ROTATE_MIN_DEG = 1
ROTATE_MAX_DEG = 360
GO_MAX_CM = 500  # each of x, y, z in -500..500
GO_DEADBAND_CM = 20  # x, y, z may not all lie within -20..20 at once
SPEED_MIN_CM_S = 10
SPEED_MAX_CM_S = 100
CURVE_SPEED_MAX_CM_S = 60
RC_MAX = 100
DEFAULT_SPEED_CM_S = 100  # SDK mode default for `go`/moves until `speed x` is sent
TAKEOFF_HEIGHT_M = 0.8  # where `takeoff` leaves a Tello hovering
TAKEOFF_DURATION_S = 6.0  # measured on hardware: takeoff -> ok in 6.3 s
LAND_DURATION_S = 4.0  # measured: land -> ok in 3.7 s (from the 0.8 m takeoff height)
LAND_RATE_MPS = 0.5  # `land` from higher up descends at about this, after ~2 s of settling
MOVE_SETTLE_S = 0.5  # a move hovers this long on its target before it answers ok
AUTO_LAND_SILENCE_S = 15.0  # the drone lands itself after 15 s without a command
AUTO_LAND_BATTERY_PCT = 10.0  # ... and at this battery level (the SITL does the same)
STATE_RATE_HZ = 10.0
SERIAL_LENGTH = 14
COMMAND_PORT = 8889
STATE_PORT = 8890

MOVE_WORDS = ("up", "down", "left", "right", "forward", "back")
ROTATE_WORDS = ("cw", "ccw")


class CommandKind(enum.Enum):
    """How the drone answers a command, which decides how a client may wait and retry."""

    ENTER = "enter"  # `command`: enters SDK mode, idempotent
    MOTION = "motion"  # reply when the motion ends; never safe to re-send blindly
    LAND = "land"  # `land`: idempotent, safe to re-send
    STOP = "stop"  # `stop`: hover now, idempotent
    SET = "set"  # immediate ok/error
    READ = "read"  # immediate value
    EXT = "ext"  # TT expansion board (`EXT led …`): `led ok` / `matrix ok`
    NO_REPLY = "no_reply"  # `rc`, `emergency`, `reboot`: fire and forget


class SdkSyntaxError(ValueError):
    """A command the drone would refuse before doing anything; ``reply`` is what it answers."""

    def __init__(self, reply: str, text: str) -> None:
        super().__init__(f"{text!r}: {reply}")
        self.reply = reply
        self.text = text


@dataclass(frozen=True)
class SdkCommand:
    """One parsed SDK command: ``word`` plus integer or text ``args``."""

    text: str
    word: str
    args: tuple[int | str, ...]
    kind: CommandKind

    @property
    def is_idempotent(self) -> bool:
        """True where re-sending after a lost reply cannot do anything twice."""
        return self.kind in {
            CommandKind.ENTER,
            CommandKind.LAND,
            CommandKind.STOP,
            CommandKind.READ,
            CommandKind.EXT,
        }


def _int(text: str, raw: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise SdkSyntaxError("error", raw) from None


def _ranged(value: int, lo: int, hi: int, raw: str) -> int:
    if not lo <= value <= hi:
        raise SdkSyntaxError("out of range", raw)
    return value


_READS = {
    "speed?", "battery?", "time?", "wifi?", "sdk?", "sn?", "hardware?", "height?", "temp?",
    "attitude?", "baro?", "acceleration?", "tof?", "wifiversion?", "ap?", "ssid?",
}  # fmt: skip
_PLAIN = {
    "command": CommandKind.ENTER,
    "takeoff": CommandKind.MOTION,
    "land": CommandKind.LAND,
    "stop": CommandKind.STOP,
    "emergency": CommandKind.NO_REPLY,
    "reboot": CommandKind.NO_REPLY,
    "streamon": CommandKind.SET,
    "streamoff": CommandKind.SET,
    "mon": CommandKind.SET,
    "moff": CommandKind.SET,
    "motoron": CommandKind.SET,
    "motoroff": CommandKind.SET,
    "throwfly": CommandKind.MOTION,
    "keepalive": CommandKind.SET,  # djitellopy's keep-alive; not in the SDK tables
}


def parse_command(text: str) -> SdkCommand:
    """Parse one SDK command as the drone would; raise :class:`SdkSyntaxError` with its reply.

    Mission-pad forms (``go … mN``, ``curve … mN``, ``jump``) and ``flip`` are accepted;
    ``rc`` values must be -100..100.
    """
    raw = text.strip().strip("\x00")
    parts = raw.split()
    if not parts:
        raise SdkSyntaxError(f"unknown command: {raw}", raw)
    word, rest = parts[0], parts[1:]
    lword = word.lower()

    def need(n: int | tuple[int, ...]) -> None:
        allowed = (n,) if isinstance(n, int) else n
        if len(rest) not in allowed:
            raise SdkSyntaxError("error", raw)

    if lword in _PLAIN:
        need(0)
        return SdkCommand(raw, lword, (), _PLAIN[lword])
    if lword in _READS:
        need(0)
        return SdkCommand(raw, lword, (), CommandKind.READ)
    if lword in MOVE_WORDS:
        need(1)
        x = _ranged(_int(rest[0], raw), MOVE_MIN_CM, MOVE_MAX_CM, raw)
        return SdkCommand(raw, lword, (x,), CommandKind.MOTION)
    if lword in ROTATE_WORDS:
        need(1)
        x = _ranged(_int(rest[0], raw), ROTATE_MIN_DEG, ROTATE_MAX_DEG, raw)
        return SdkCommand(raw, lword, (x,), CommandKind.MOTION)
    if lword == "flip":
        need(1)
        if rest[0] not in ("l", "r", "f", "b"):
            raise SdkSyntaxError("error", raw)
        return SdkCommand(raw, lword, (rest[0],), CommandKind.MOTION)
    if lword == "go":
        need((4, 5))
        x, y, z = (_ranged(_int(v, raw), -GO_MAX_CM, GO_MAX_CM, raw) for v in rest[:3])
        speed = _ranged(_int(rest[3], raw), SPEED_MIN_CM_S, SPEED_MAX_CM_S, raw)
        if all(-GO_DEADBAND_CM <= v <= GO_DEADBAND_CM for v in (x, y, z)):
            raise SdkSyntaxError("out of range", raw)
        args: tuple[int | str, ...] = (x, y, z, speed, *rest[4:5])
        return SdkCommand(raw, lword, args, CommandKind.MOTION)
    if lword == "jump":  # jump x y z speed yaw mid1 mid2: pad to pad
        need(7)
        x, y, z = (_ranged(_int(v, raw), -GO_MAX_CM, GO_MAX_CM, raw) for v in rest[:3])
        speed = _ranged(_int(rest[3], raw), SPEED_MIN_CM_S, SPEED_MAX_CM_S, raw)
        yaw = _int(rest[4], raw)
        return SdkCommand(raw, lword, (x, y, z, speed, yaw, rest[5], rest[6]), CommandKind.MOTION)
    if lword == "curve":
        need((7, 8))
        coords = [_ranged(_int(v, raw), -GO_MAX_CM, GO_MAX_CM, raw) for v in rest[:6]]
        speed = _ranged(_int(rest[6], raw), SPEED_MIN_CM_S, CURVE_SPEED_MAX_CM_S, raw)
        return SdkCommand(raw, lword, (*coords, speed, *rest[7:8]), CommandKind.MOTION)
    if lword == "speed":
        need(1)
        x = _ranged(_int(rest[0], raw), SPEED_MIN_CM_S, SPEED_MAX_CM_S, raw)
        return SdkCommand(raw, lword, (x,), CommandKind.SET)
    if lword == "rc":
        need(4)
        vals = tuple(_ranged(_int(v, raw), -RC_MAX, RC_MAX, raw) for v in rest)
        return SdkCommand(raw, lword, vals, CommandKind.NO_REPLY)
    if lword in ("ap", "wifi", "multiwifi"):
        need(2)
        return SdkCommand(raw, lword, tuple(rest), CommandKind.SET)
    if lword == "port":
        need(2)
        ports = tuple(_ranged(_int(v, raw), 1025, 65535, raw) for v in rest)
        return SdkCommand(raw, lword, ports, CommandKind.SET)
    if lword in ("mdirection", "setfps", "setbitrate", "setresolution", "downvision",
                 "wifisetchannel"):  # fmt: skip
        need(1)
        return SdkCommand(raw, lword, tuple(rest), CommandKind.SET)
    if word == "EXT":
        if not rest:
            raise SdkSyntaxError("error", raw)
        return SdkCommand(raw, "EXT", tuple(rest), CommandKind.EXT)
    raise SdkSyntaxError(f"unknown command: {raw}", raw)


def body_to_world_m(forward_m: float, left_m: float, yaw_deg: float) -> tuple[float, float]:
    """World (east, north) displacement of a body-frame move made at heading ``yaw_deg``."""
    psi = math.radians(yaw_deg)
    east = forward_m * math.sin(psi) - left_m * math.cos(psi)
    north = forward_m * math.cos(psi) + left_m * math.sin(psi)
    return east, north


def land_duration_s(height_m: float) -> float:
    """How long ``land`` takes from ``height_m`` to the ground (the SITL flies it so)."""
    return max(LAND_DURATION_S, 2.0 + height_m / LAND_RATE_MPS)
