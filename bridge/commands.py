"""COMMAND_LONG / COMMAND_INT for one vehicle: decode, act, acknowledge (sans-I/O).

Every command gets a COMMAND_ACK from component 1 addressed to its sender
(``docs/mavlink-vehicle.md#commands``): ACCEPTED, DENIED (with a STATUSTEXT saying why),
UNSUPPORTED for anything not in :data:`HANDLERS` (e.g. 31999), or
IN_PROGRESS followed later by the final ACK for the commands that wait on the drone: the
lamp (DO_SET_RELAY relay 0, ILLUMINATOR_ON_OFF), answered when ``EXT led`` replies, and a
mission jump in the air in Mission mode (DO_SET_MISSION_CURRENT), answered once the state
shows its first motion under way (docs/station.md#an-exit-answered-once-it-flies). Takeoff,
land, RTL and mission start are mode changes and are ACCEPTED at once, as PX4 does (QGC sends
NAV_TAKEOFF *before* arming and arms only after the ACK, so it cannot wait for the climb).

Retries: a COMMAND_LONG with ``confirmation`` > 0 (QGC and MAVSDK count it up when they
resend after a lost ACK) that repeats the same sender's previous command with the same
parameters within DEDUP_S link seconds gets the first ACK again and is not executed twice.
Beyond that every action is idempotent by state (takeoff while flying, arm while armed: ACK
ACCEPTED, nothing flown), which also covers COMMAND_INT, which has no ``confirmation``.
REQUEST_MESSAGE and SET_MESSAGE_INTERVAL are harmless to repeat and always run.

Decoding rules:

* Every parameter is checked before anything acts (:data:`RULES`): an infinite parameter is
  refused outright, a NaN only where the command defines NaN as "unset", and numbers outside
  their range; the refusal is a DENIED ACK and a STATUSTEXT naming the parameter.
* 400 ARM_DISARM: p1 1/0 (finite, rounding to 0 or 1, as PX4 requires). Arming is forced by
  p2 = 21196 (common.xml) or 2989 (QGC/MAVProxy). A disarm in flight is DENIED unless forced,
  and forcing it takes p1 exactly 0.0 and p2 exactly 21196 (PX4's only disarm magic): then the
  Tello gets ``emergency``, as PX4 kills the motors (``docs/security.md#force-disarm``).
* 22 NAV_TAKEOFF: p7 NaN → ``MIS_TAKEOFF_ALT``. COMMAND_INT frames 0/5 are AMSL, 3/6 relative.
  COMMAND_LONG p7 is read as AMSL (PX4, QGC) when home is higher than the geofence height and
  p7 is within a metre of home or above, else as relative (MAVProxy ``takeoff 3``).
* 176 DO_SET_MODE: PX4 encoding, p1 must carry CUSTOM_MODE_ENABLED, p2 main, p3 sub mode.
* 192 DO_REPOSITION: lat/lon (degrees in COMMAND_LONG, degE7 in COMMAND_INT; NaN/0 = here) and
  altitude (AMSL for LONG and frames 0/5, relative for 3/6; NaN = keep); p4 yaw in
  **radians** (PX4's navigator, MAVSDK's goto_location and QGC's PX4 plugin; the spec said
  degrees until mavlink/mavlink PR #2271), NaN = keep the heading.
* 512 REQUEST_MESSAGE p1 = id (AUTOPILOT_VERSION 148, HOME_POSITION 242, EXTENDED_SYS_STATE
  245, GPS_GLOBAL_ORIGIN 49, PROTOCOL_VERSION 300 and every streamed message; any other id
  UNSUPPORTED); 520, 410 and 519 send AUTOPILOT_VERSION / HOME_POSITION / PROTOCOL_VERSION
  (:mod:`bridge.protocol_version`).
* 511 SET_MESSAGE_INTERVAL p1 id, p2 µs (−1 stop, 0 default; finite only, faster than
  MIN_INTERVAL_US is clamped to it; the HEARTBEAT cannot be stopped).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from bridge.mavlink_dialect import Out, mavlink
from bridge.mission import AMSL_FRAMES, RELATIVE_FRAMES
from bridge.modes import Mode
from bridge.params import ParamTable
from bridge.protocol_version import PROTOCOL_VERSION_ID, protocol_version
from bridge.telemetry import MESSAGE_IDS, Streams
from planner.geo import Origin, geo_to_enu

__all__ = ["DEDUP_S", "HANDLERS", "RULES", "CommandDesk", "CommandTarget", "invalid_parameter"]

m = mavlink
DEDUP_S = 1.5
INT32_MAX = 2**31 - 1
FORCE_ARM_VALUES = (21196, 2989)
FORCE_DISARM_VALUE = 21196.0  # PX4 honours only this one for a disarm in flight
MSG_ID_MAX = 2**24 - 1
SEQ_MAX = 65535


@dataclass(frozen=True)
class Param:
    """What one parameter of a command may be (``index`` 0 = param1)."""

    index: int
    name: str
    unset_ok: bool = False  # NaN means "use the default / keep the current value"
    lo: float = -math.inf
    hi: float = math.inf


# The parameters each handled command reads; the others are ignored (but never infinite).
RULES: dict[int, tuple[Param, ...]] = {
    m.MAV_CMD_COMPONENT_ARM_DISARM: (Param(0, "arm", lo=-0.5, hi=1.49),
                                     Param(1, "force", unset_ok=True)),
    m.MAV_CMD_NAV_TAKEOFF: (Param(6, "altitude", unset_ok=True),),
    m.MAV_CMD_MISSION_START: (Param(0, "first item", unset_ok=True, lo=0, hi=SEQ_MAX),),
    m.MAV_CMD_DO_SET_MODE: (Param(0, "base mode", lo=0, hi=255),
                            Param(1, "main mode", lo=0, hi=255),
                            Param(2, "sub mode", unset_ok=True, lo=0, hi=255)),
    m.MAV_CMD_DO_SET_MISSION_CURRENT: (Param(0, "item", lo=-1, hi=SEQ_MAX),),
    m.MAV_CMD_DO_CHANGE_SPEED: (Param(1, "speed", unset_ok=True, lo=-2, hi=100),),
    m.MAV_CMD_CONDITION_YAW: (Param(0, "heading", lo=-360, hi=360),
                              Param(3, "relative", lo=0, hi=1)),
    m.MAV_CMD_DO_REPOSITION: (Param(3, "yaw", unset_ok=True, lo=-2 * math.pi, hi=2 * math.pi),
                              Param(4, "latitude", unset_ok=True),
                              Param(5, "longitude", unset_ok=True),
                              Param(6, "altitude", unset_ok=True)),
    m.MAV_CMD_DO_SET_RELAY: (Param(0, "relay", lo=0, hi=255), Param(1, "setting", lo=0, hi=1)),
    m.MAV_CMD_ILLUMINATOR_ON_OFF: (Param(0, "on", lo=0, hi=1),),
    m.MAV_CMD_REQUEST_MESSAGE: (Param(0, "message id", lo=0, hi=MSG_ID_MAX),),
    m.MAV_CMD_SET_MESSAGE_INTERVAL: (Param(0, "message id", lo=0, hi=MSG_ID_MAX),
                                     Param(1, "interval", lo=-1, hi=1e10)),
}  # fmt: skip
_REPEATABLE = {
    m.MAV_CMD_REQUEST_MESSAGE,
    m.MAV_CMD_REQUEST_PROTOCOL_VERSION,
    m.MAV_CMD_SET_MESSAGE_INTERVAL,
}


class CommandTarget(Protocol):
    """What a command acts on: the vehicle's control surface (:class:`bridge.vehicle.Vehicle`).

    Each action returns a MAV_RESULT; the vehicle says why it refused in its own STATUSTEXT.
    """

    home: Origin
    table: ParamTable
    streams: Streams

    def arm(self, force: bool = False) -> int: ...
    def disarm(self, force: bool = False) -> int: ...
    def takeoff(self, alt_m: float | None) -> int: ...
    def set_mode(self, custom: int) -> int: ...
    def start_mission(self, first: int | None = None) -> int: ...
    def set_mission_current(
        self, seq: int, sim_s: float | None = None, ack_to: tuple[int, int, int] | None = None
    ) -> int: ...
    def change_speed(self, speed_mps: float) -> int: ...
    def reposition(
        self, target: tuple[float | None, float | None, float | None], yaw_deg: float | None = None
    ) -> int: ...
    def turn_to(self, yaw_deg: float) -> int: ...
    def set_lamp(self, on: bool, ack_to: tuple[int, int, int] | None = None) -> int: ...
    def message(self, name: str, sim_s: float) -> mavlink.MAVLink_message: ...
    def say(self, severity: int, text: str) -> None: ...


Vehicle = CommandTarget  # the handlers' parameter type, read as "the vehicle"


@dataclass(frozen=True)
class Cmd:
    """A command from either message, normalised (p5/p6 in degrees, or None)."""

    command: int
    p: tuple[float, float, float, float, float, float, float]
    frame: int | None  # COMMAND_INT frame, None for COMMAND_LONG
    src: tuple[int, int]

    @property
    def latlon(self) -> tuple[float, float] | None:
        lat, lon = self.p[4], self.p[5]
        if self.frame is not None:  # degE7; 0/0 or INT32_MAX mean "unchanged"
            if (lat == 0 and lon == 0) or INT32_MAX in (lat, lon):
                return None
            return lat / 1e7, lon / 1e7
        if not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0 and lon == 0):
            return None
        return lat, lon

    def altitude_rel(self, home_alt_m: float, fence_m: float) -> float | None:
        alt = self.p[6]
        if not math.isfinite(alt):
            return None
        if self.frame is not None:
            if self.frame in AMSL_FRAMES:
                return alt - home_alt_m
            return alt if self.frame in RELATIVE_FRAMES else None
        if self.command == m.MAV_CMD_DO_REPOSITION:
            return alt - home_alt_m
        if home_alt_m > fence_m and alt >= home_alt_m - 1.0:
            return alt - home_alt_m
        return alt


def _decode(msg: mavlink.MAVLink_message) -> Cmd:
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    if msg.get_type() == "COMMAND_INT":
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        return Cmd(msg.command, p, msg.frame, src)
    p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    return Cmd(msg.command, p, None, src)


Result = tuple[int, list[Out]]


def _int(value: float, default: int = 0) -> int:
    """A parameter as an integer; NaN (MAVSDK's "unset") gives ``default``."""
    return round(value) if math.isfinite(value) else default


def invalid_parameter(c: Cmd) -> str | None:
    """Why ``c``'s parameters cannot be acted on, or None (see :data:`RULES`)."""
    for i, value in enumerate(c.p):
        if math.isinf(value):
            return f"param{i + 1} is infinite"
    for rule in RULES.get(c.command, ()):
        value = c.p[rule.index]
        label = f"param{rule.index + 1} ({rule.name})"
        if math.isnan(value):
            if not rule.unset_ok:
                return f"{label} is NaN"
        elif not rule.lo <= value <= rule.hi:
            return f"{label} {value:g} out of range"
    latlon = c.latlon if c.command == m.MAV_CMD_DO_REPOSITION else None
    if latlon is not None and not (-90 <= latlon[0] <= 90 and -180 <= latlon[1] <= 180):
        return f"position {latlon[0]:g}, {latlon[1]:g} is not on Earth"
    return None


def _arm(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    if round(c.p[0]) == 1:
        return v.arm(_int(c.p[1]) in FORCE_ARM_VALUES), []
    # Killing the motors in flight takes the exact values, never a rounded or NaN guess.
    return v.disarm(c.p[0] == 0.0 and c.p[1] == FORCE_DISARM_VALUE), []


def _takeoff(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    return v.takeoff(c.altitude_rel(v.home.alt_m, v.table["GF_MAX_VER_DIST"])), []


def _land(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    return v.set_mode(Mode.LAND), []


def _rtl(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    return v.set_mode(Mode.RTL), []


def _mission_start(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    return v.start_mission(_int(c.p[0])), []


def _set_mode(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    if not _int(c.p[0]) & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        v.say(m.MAV_SEVERITY_WARNING, "DO_SET_MODE: only PX4 custom modes")
        return m.MAV_RESULT_DENIED, []
    main, sub = _int(c.p[1]), _int(c.p[2])
    return v.set_mode((main << 16) | (sub << 24)), []


def _mission_current(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    return v.set_mission_current(_int(c.p[0], -1), sim_s, (*c.src, c.command)), []


def _change_speed(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    return v.change_speed(c.p[1]), []


def _reposition(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    latlon = c.latlon
    e = n = None
    if latlon is not None:
        e, n, _ = geo_to_enu(v.home, latlon[0], latlon[1], None)
    up = c.altitude_rel(v.home.alt_m, v.table["GF_MAX_VER_DIST"])
    # Radians, as PX4 reads it (MAVSDK 3.17 and 4.x send goto_location's yaw so); NaN keeps it.
    yaw = math.degrees(c.p[3]) if math.isfinite(c.p[3]) else None
    return v.reposition((e, n, up), yaw), []


def _yaw(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    if c.p[3] != 0:  # relative yaw: param4 1
        v.say(m.MAV_SEVERITY_WARNING, "CONDITION_YAW: only absolute headings (param4 0)")
        return m.MAV_RESULT_DENIED, []
    return v.turn_to(c.p[0]), []


def _lamp_relay(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    if _int(c.p[0]) != 0:
        v.say(m.MAV_SEVERITY_WARNING, f"Relay {c.p[0]:g}: only relay 0 (lamp)")
        return m.MAV_RESULT_DENIED, []
    return v.set_lamp(c.p[1] >= 0.5, (*c.src, c.command)), []


def _illuminator(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    return v.set_lamp(c.p[0] >= 0.5, (*c.src, c.command)), []


def _request_message(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    if _int(c.p[0], -1) == PROTOCOL_VERSION_ID:
        return _protocol_version(v, c, sim_s)
    name = MESSAGE_IDS.get(_int(c.p[0], -1))
    if name is None:
        return m.MAV_RESULT_UNSUPPORTED, []
    return m.MAV_RESULT_ACCEPTED, [Out(v.message(name, sim_s), reply=True)]


def _capabilities(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    return m.MAV_RESULT_ACCEPTED, [Out(v.message("AUTOPILOT_VERSION", sim_s), reply=True)]


def _protocol_version(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    return m.MAV_RESULT_ACCEPTED, [Out(protocol_version(), reply=True)]


def _home(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    return m.MAV_RESULT_ACCEPTED, [Out(v.message("HOME_POSITION", sim_s), reply=True)]


def _interval(v: Vehicle, c: Cmd, sim_s: float) -> Result:
    ok = v.streams.set_interval(_int(c.p[0], -1), c.p[1])
    return (m.MAV_RESULT_ACCEPTED if ok else m.MAV_RESULT_UNSUPPORTED), []


HANDLERS: dict[int, Callable[[Vehicle, Cmd, float], Result]] = {
    m.MAV_CMD_COMPONENT_ARM_DISARM: _arm,
    m.MAV_CMD_NAV_TAKEOFF: _takeoff,
    m.MAV_CMD_NAV_LAND: _land,
    m.MAV_CMD_NAV_RETURN_TO_LAUNCH: _rtl,
    m.MAV_CMD_MISSION_START: _mission_start,
    m.MAV_CMD_DO_SET_MODE: _set_mode,
    m.MAV_CMD_DO_SET_MISSION_CURRENT: _mission_current,
    m.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    m.MAV_CMD_DO_REPOSITION: _reposition,
    m.MAV_CMD_CONDITION_YAW: _yaw,
    m.MAV_CMD_DO_SET_RELAY: _lamp_relay,
    m.MAV_CMD_ILLUMINATOR_ON_OFF: _illuminator,
    m.MAV_CMD_REQUEST_MESSAGE: _request_message,
    m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _capabilities,
    m.MAV_CMD_GET_HOME_POSITION: _home,
    m.MAV_CMD_REQUEST_PROTOCOL_VERSION: _protocol_version,
    m.MAV_CMD_SET_MESSAGE_INTERVAL: _interval,
}


@dataclass
class CommandDesk:
    """One vehicle's command handling and its memory: the last of each sender's commands (for
    the ``confirmation`` retry rule) and the handler exceptions answered FAILED (for logs)."""

    errors: list[str] = field(default_factory=list)
    _seen: dict[tuple[tuple[int, int], int], tuple[tuple[float | None, ...], float, int]] = field(
        default_factory=dict
    )

    def handle(
        self, v: CommandTarget, msg: mavlink.MAVLink_message, sim_s: float, link_s: float
    ) -> list[Out]:
        """Act on one COMMAND_LONG/COMMAND_INT for ``v``; the ACK first, then any reply."""
        c = _decode(msg)
        key = (c.src, c.command)
        params = tuple(x if math.isfinite(x) else None for x in c.p)
        prev = self._seen.get(key)
        if (
            prev is not None
            and getattr(msg, "confirmation", 0) > 0
            and c.command not in _REPEATABLE
            and prev[0] == params
            and link_s - prev[1] < DEDUP_S
        ):
            return [_ack(c, prev[2])]
        handler = HANDLERS.get(c.command)
        why = invalid_parameter(c) if handler is not None else None
        extra: list[Out]
        if handler is None:
            result, extra = m.MAV_RESULT_UNSUPPORTED, []
        elif why is not None:
            v.say(m.MAV_SEVERITY_WARNING, f"{_name(c.command)} refused: {why}")
            result, extra = m.MAV_RESULT_DENIED, []
        else:
            try:
                result, extra = handler(v, c, sim_s)
            except Exception as exc:  # noqa: BLE001  (a bug here must still answer the GCS)
                self.errors.append(f"{_name(c.command)}: {exc!r}")
                v.say(m.MAV_SEVERITY_ERROR, f"{_name(c.command)} failed: {type(exc).__name__}")
                result, extra = m.MAV_RESULT_FAILED, []
        self._seen[key] = (params, link_s, result)
        return [_ack(c, result), *extra]


def _name(command: int) -> str:
    entry = m.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry else f"command {command}"


def _ack(c: Cmd, result: int) -> Out:
    ack = m.MAVLink_command_ack_message(c.command, result, 0, 0, c.src[0], c.src[1])
    return Out(ack, reply=True)
