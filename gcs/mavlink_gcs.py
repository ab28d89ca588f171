"""The station's MAVLink side, done as a ground station does it.

Theory of operation
-------------------
Three sans-I/O cores and one I/O edge live here.

* :class:`MissionUpload` is the GCS half of the MAVLink mission upload handshake
  (``reference/mavlink-vehicle.md`` §3): ``MISSION_COUNT`` → the vehicle asks for each item with
  ``MISSION_REQUEST_INT`` (or the deprecated ``MISSION_REQUEST``) → we answer with
  ``MISSION_ITEM_INT`` → the vehicle closes with ``MISSION_ACK``. ``mission_type`` is echoed in
  every message and replies of another type are ignored, as QGC and MAVProxy do. The machine
  is a table of (state, event) → handler; an unexpected message is ignored (a stale reply), a
  timeout re-sends what the vehicle last missed, and after ``max_retries`` silent periods the
  upload fails with a reason.
* :class:`CommandTransaction` is one ``COMMAND_LONG`` waiting for its ``COMMAND_ACK``: matched
  on the vehicle's sysid and ``ack.command``, re-sent with ``confirmation`` + 1 on timeout (the
  vehicle makes a retransmission idempotent), ``IN_PROGRESS`` stops the retries and waits for
  the final result.
* :class:`TelemetryCache` keeps the latest state of each vehicle (sysid) from its broadcasts:
  heartbeat (mode, armed, system status), battery, position, landed state, mission progress.

The cores take a clock value (seconds) with every call and return the messages to send; they
never read a clock or touch a socket. :class:`GcsLink` is the edge: one pymavlink connection
(``udpin:``/``udpout:``/``tcp:``/serial), one I/O thread that reads, feeds the cores, polls
their timeouts, sends the GCS heartbeat at 1 Hz and writes the ``.tlog``; all its times come
from the shared :class:`~sim.clock.Clock`, so under the SITL's accelerated clock every timeout
is in simulated seconds (with a floor in wall time so a loaded CPU does not cause spurious
retries).
"""

from __future__ import annotations

import enum
import math
import os
import struct
import threading
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Protocol

from planner.errors import SkylampError
from sim.clock import Clock

# pymavlink picks its wire protocol when mavutil is imported: MAVLink 2 only if this is set.
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink

__all__ = [
    "CommandOutcome",
    "CommandTransaction",
    "GcsLink",
    "MissionItemFields",
    "MissionUpload",
    "ParamSetTransaction",
    "PX4_MODES",
    "UploadOutcome",
    "UploadState",
    "TelemetryCache",
    "VehicleTelemetry",
    "arm_command",
    "land_command",
    "mission_start_command",
    "px4_custom_mode",
    "px4_mode_name",
    "rtl_command",
    "set_mode_command",
]

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190, as QGC
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1

# PX4 custom_mode = main << 16 | sub << 24 (reference §0).
PX4_MODES: dict[str, tuple[int, int]] = {
    "manual": (1, 0),
    "altctl": (2, 0),
    "posctl": (3, 0),
    "ready": (4, 1),
    "takeoff": (4, 2),
    "hold": (4, 3),
    "mission": (4, 4),
    "rtl": (4, 5),
    "land": (4, 6),
    "offboard": (6, 0),
    "stabilized": (7, 0),
}


def px4_custom_mode(main: int, sub: int) -> int:
    """PX4's ``custom_mode`` word for a (main, sub) mode pair."""
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    """The mode name of a PX4 ``custom_mode`` word, or ``unknown(<value>)``."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    for name, (m, s) in PX4_MODES.items():
        if m == main and (s == sub or (main != 4 and sub == 0)):
            return name
    return f"unknown({custom_mode})"


def _target_is_us(msg: Any, own_sysid: int) -> bool:
    target = getattr(msg, "target_system", 0)
    return target in (0, own_sysid)


# --------------------------------------------------------------------------------------------
# Mission upload


class MissionItemFields(Protocol):
    """What an uploadable item carries: the MISSION_ITEM_INT fields (x/y in degE7 for global
    frames, metres × 1e4 for local ones, as the wire has them)."""

    command: int
    frame: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


@dataclass(frozen=True)
class RawItem:
    """A plain item: the fields of :class:`MissionItemFields` and ``autocontinue``."""

    command: int
    frame: int = mavlink.MAV_FRAME_MISSION
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1


_GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})


def wire_position(item: Any) -> tuple[int, int, int, float]:
    """(frame, x, y, z) of an item as MISSION_ITEM_INT carries them.

    Takes either wire fields (``x``/``y`` integers) or ``planner.mission.MissionItem``'s
    ``x_lat``/``y_lon`` in degrees (and ``z_alt``): global frames are scaled to degE7, local
    frames to metres × 1e4, as the MAVLink spec encodes them.
    """
    frame = int(item.frame)
    if hasattr(item, "x_lat"):
        scale = 1e7 if frame in _GLOBAL_FRAMES else 1e4
        return frame, round(item.x_lat * scale), round(item.y_lon * scale), float(item.z_alt)
    return frame, int(item.x), int(item.y), float(item.z)


class UploadState(enum.Enum):
    IDLE = "idle"
    AWAIT_REQUEST = "await_request"  # COUNT sent, no request yet
    SENDING = "sending"  # answering requests, waiting for the next one or the ACK
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class UploadOutcome:
    """How an upload ended: ``ok`` iff the vehicle answered MAV_MISSION_ACCEPTED."""

    ok: bool
    result: int | None  # MAV_MISSION_RESULT, None if the vehicle never answered
    reason: str
    retries: int


class MissionUpload:
    """The GCS side of one mission upload to one vehicle (sans-I/O).

    ``start(now)`` returns the ``MISSION_COUNT``; feed every received message to
    ``on_message(msg, now)`` and call ``poll(now)`` regularly; both return the messages to send.
    ``outcome`` is set once the machine is DONE or FAILED.
    """

    def __init__(
        self,
        target_system: int,
        items: Sequence[MissionItemFields],
        *,
        target_component: int = AUTOPILOT_COMPID,
        mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
        own_sysid: int = GCS_SYSID,
        ack_timeout_s: float = 1.5,
        item_timeout_s: float = 1.5,
        max_retries: int = 5,
    ) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.mission_type = mission_type
        self.own_sysid = own_sysid
        self._items = list(items)
        self._ack_timeout_s = ack_timeout_s
        self._item_timeout_s = item_timeout_s
        self._max_retries = max_retries
        self.state = UploadState.IDLE
        self.outcome: UploadOutcome | None = None
        self.retries = 0
        self._deadline_s = math.inf
        self._last_sent: Any = None
        self._silent_periods = 0
        self.items_sent = 0

    # -- the table: which message types each state acts on
    _TABLE: dict[UploadState, dict[str, str]] = {
        UploadState.IDLE: {},
        UploadState.AWAIT_REQUEST: {
            "MISSION_REQUEST_INT": "_on_request",
            "MISSION_REQUEST": "_on_request",
            "MISSION_ACK": "_on_ack",
        },
        UploadState.SENDING: {
            "MISSION_REQUEST_INT": "_on_request",
            "MISSION_REQUEST": "_on_request",
            "MISSION_ACK": "_on_ack",
        },
        UploadState.DONE: {},
        UploadState.FAILED: {},
    }

    @property
    def finished(self) -> bool:
        return self.state in (UploadState.DONE, UploadState.FAILED)

    def start(self, now_s: float) -> list[Any]:
        if self.state is not UploadState.IDLE:
            raise RuntimeError(f"upload already started (state {self.state.value})")
        count = mavlink.MAVLink_mission_count_message(
            self.target_system, self.target_component, len(self._items), self.mission_type
        )
        self.state = UploadState.AWAIT_REQUEST
        return self._send(count, now_s, self._ack_timeout_s)

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        handler = self._TABLE[self.state].get(msg.get_type())
        if handler is None:
            return []
        if msg.get_srcSystem() != self.target_system or not _target_is_us(msg, self.own_sysid):
            return []
        if getattr(msg, "mission_type", 0) != self.mission_type:
            return []
        return getattr(self, handler)(msg, now_s)

    def poll(self, now_s: float) -> list[Any]:
        if self.finished or now_s < self._deadline_s:
            return []
        self._silent_periods += 1
        if self._silent_periods > self._max_retries:
            waiting = (
                "MISSION_COUNT"
                if self.state is UploadState.AWAIT_REQUEST
                else f"item {self.items_sent - 1}"
            )
            self._finish(
                False,
                None,
                f"vehicle {self.target_system} did not answer {waiting} "
                f"after {self._max_retries} retries",
            )
            return []
        self.retries += 1
        # Re-send what the vehicle last missed: the COUNT, or the item it asked for (if our
        # item was lost it re-requests; if its request was lost our item prompts it again).
        timeout = (
            self._ack_timeout_s if self.state is UploadState.AWAIT_REQUEST else self._item_timeout_s
        )
        return self._send(self._last_sent, now_s, timeout)

    # -- handlers

    def _on_request(self, msg: Any, now_s: float) -> list[Any]:
        seq = int(msg.seq)
        if not 0 <= seq < len(self._items):
            # A request beyond the count is the vehicle's error; PX4 would NACK. Stay put: the
            # vehicle times out or acks with an error.
            return []
        self.state = UploadState.SENDING
        self._silent_periods = 0
        self.items_sent = max(self.items_sent, seq + 1)
        return self._send(self._item_msg(seq), now_s, self._item_timeout_s)

    def _on_ack(self, msg: Any, now_s: float) -> list[Any]:
        result = int(msg.type)
        if result == mavlink.MAV_MISSION_ACCEPTED:
            if self.items_sent < len(self._items):
                self._finish(
                    False,
                    result,
                    f"vehicle {self.target_system} accepted after {self.items_sent} of "
                    f"{len(self._items)} items",
                )
            else:
                self._finish(True, result, "accepted")
        else:
            name = mavlink.enums["MAV_MISSION_RESULT"].get(result)
            label = name.name if name is not None else str(result)
            self._finish(False, result, f"vehicle {self.target_system} refused mission: {label}")
        return []

    # -- helpers

    def _item_msg(self, seq: int) -> Any:
        item = self._items[seq]
        frame, x, y, z = wire_position(item)
        return mavlink.MAVLink_mission_item_int_message(
            self.target_system,
            self.target_component,
            seq,
            frame,
            int(item.command),
            1 if seq == 0 else 0,
            int(getattr(item, "autocontinue", 1)),
            float(item.param1),
            float(item.param2),
            float(item.param3),
            float(item.param4),
            x,
            y,
            z,
            self.mission_type,
        )

    def _send(self, msg: Any, now_s: float, timeout_s: float) -> list[Any]:
        self._last_sent = msg
        self._deadline_s = now_s + timeout_s
        return [msg]

    def _finish(self, ok: bool, result: int | None, reason: str) -> None:
        self.state = UploadState.DONE if ok else UploadState.FAILED
        self.outcome = UploadOutcome(ok, result, reason, self.retries)
        self._deadline_s = math.inf


# --------------------------------------------------------------------------------------------
# Commands


@dataclass(frozen=True)
class CommandOutcome:
    """How a command ended: ``result`` is MAV_RESULT, or None when no ACK ever came."""

    command: int
    result: int | None
    attempts: int
    progress: int = 0

    @property
    def ok(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED

    @property
    def reason(self) -> str:
        name = mavlink.enums["MAV_CMD"].get(self.command)
        label = name.name if name is not None else str(self.command)
        if self.result is None:
            return f"{label}: no COMMAND_ACK after {self.attempts} attempts"
        res = mavlink.enums["MAV_RESULT"].get(self.result)
        return f"{label}: {res.name if res is not None else self.result}"


@dataclass(frozen=True)
class CommandSpec:
    """A COMMAND_LONG to send: the command id and its seven parameters."""

    command: int
    params: tuple[float, float, float, float, float, float, float] = (0, 0, 0, 0, 0, 0, 0)


class CommandTransaction:
    """One COMMAND_LONG to one vehicle and the wait for its COMMAND_ACK (sans-I/O)."""

    def __init__(
        self,
        target_system: int,
        spec: CommandSpec,
        *,
        target_component: int = AUTOPILOT_COMPID,
        own_sysid: int = GCS_SYSID,
        timeout_s: float = 1.0,
        in_progress_timeout_s: float = 30.0,
        max_attempts: int = 4,
    ) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.spec = spec
        self.own_sysid = own_sysid
        self._timeout_s = timeout_s
        self._in_progress_timeout_s = in_progress_timeout_s
        self._max_attempts = max_attempts
        self.attempts = 0
        self.in_progress = False
        self.progress = 0
        self.outcome: CommandOutcome | None = None
        self._deadline_s = math.inf

    @property
    def finished(self) -> bool:
        return self.outcome is not None

    def start(self, now_s: float) -> list[Any]:
        if self.attempts:
            raise RuntimeError("command already started")
        return self._transmit(now_s)

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        if self.finished or msg.get_type() != "COMMAND_ACK":
            return []
        if msg.get_srcSystem() != self.target_system or int(msg.command) != self.spec.command:
            return []
        if not _target_is_us(msg, self.own_sysid):
            return []
        result = int(msg.result)
        if result == mavlink.MAV_RESULT_IN_PROGRESS:
            # The vehicle is working on it: a retransmission now would be TEMPORARILY_REJECTED.
            self.in_progress = True
            self.progress = int(getattr(msg, "progress", 0))
            self._deadline_s = now_s + self._in_progress_timeout_s
            return []
        self.outcome = CommandOutcome(self.spec.command, result, self.attempts, self.progress)
        self._deadline_s = math.inf
        return []

    def poll(self, now_s: float) -> list[Any]:
        if self.finished or now_s < self._deadline_s:
            return []
        if self.in_progress or self.attempts >= self._max_attempts:
            self.outcome = CommandOutcome(self.spec.command, None, self.attempts, self.progress)
            self._deadline_s = math.inf
            return []
        return self._transmit(now_s)

    def _transmit(self, now_s: float) -> list[Any]:
        p = self.spec.params
        msg = mavlink.MAVLink_command_long_message(
            self.target_system,
            self.target_component,
            self.spec.command,
            min(self.attempts, 255),  # confirmation: 0 first, +1 per retransmission
            *(float(v) for v in p),
        )
        self.attempts += 1
        self._deadline_s = now_s + self._timeout_s
        return [msg]


class ParamSetTransaction:
    """PARAM_SET and the wait for the vehicle's PARAM_VALUE echo (sans-I/O, retried)."""

    def __init__(
        self,
        target_system: int,
        name: str,
        value: float,
        *,
        param_type: int = mavlink.MAV_PARAM_TYPE_REAL32,
        target_component: int = AUTOPILOT_COMPID,
        timeout_s: float = 1.0,
        max_attempts: int = 4,
    ) -> None:
        if len(name) > 16:
            raise SkylampError(f"parameter name {name!r} is longer than 16 characters")
        self.target_system = target_system
        self.target_component = target_component
        self.name = name
        self.value = float(value)
        self.param_type = param_type
        self._timeout_s = timeout_s
        self._max_attempts = max_attempts
        self.attempts = 0
        self._deadline_s = math.inf
        self.result: float | None = None  # the value the vehicle reports back
        self.finished = False

    def start(self, now_s: float) -> list[Any]:
        return self._transmit(now_s)

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        if self.finished or msg.get_type() != "PARAM_VALUE":
            return []
        if msg.get_srcSystem() != self.target_system:
            return []
        pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        if pid.rstrip("\x00") != self.name:
            return []
        self.result = float(msg.param_value)
        self.finished = True
        self._deadline_s = math.inf
        return []

    def poll(self, now_s: float) -> list[Any]:
        if self.finished or now_s < self._deadline_s:
            return []
        if self.attempts >= self._max_attempts:
            self.finished = True
            self._deadline_s = math.inf
            return []
        return self._transmit(now_s)

    def _transmit(self, now_s: float) -> list[Any]:
        self.attempts += 1
        self._deadline_s = now_s + self._timeout_s
        return [
            mavlink.MAVLink_param_set_message(
                self.target_system,
                self.target_component,
                self.name.encode(),
                self.value,
                self.param_type,
            )
        ]


def arm_command(arm: bool = True) -> CommandSpec:
    return CommandSpec(
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0)
    )


def set_mode_command(mode: str) -> CommandSpec:
    """DO_SET_MODE with PX4's encoding: p1 custom-mode flag, p2 main mode, p3 sub mode."""
    try:
        main, sub = PX4_MODES[mode]
    except KeyError:
        raise SkylampError(f"unknown flight mode {mode!r} (one of {sorted(PX4_MODES)})") from None
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return CommandSpec(mavlink.MAV_CMD_DO_SET_MODE, (float(flags), main, sub, 0, 0, 0, 0))


def mission_start_command(first_item: int = 0, last_item: int = 0) -> CommandSpec:
    return CommandSpec(mavlink.MAV_CMD_MISSION_START, (first_item, last_item, 0, 0, 0, 0, 0))


def land_command() -> CommandSpec:
    nan = math.nan
    return CommandSpec(mavlink.MAV_CMD_NAV_LAND, (0, 0, 0, nan, nan, nan, nan))


def rtl_command() -> CommandSpec:
    return CommandSpec(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)


# --------------------------------------------------------------------------------------------
# Telemetry


LANDED_STATES = {
    mavlink.MAV_LANDED_STATE_UNDEFINED: "undefined",
    mavlink.MAV_LANDED_STATE_ON_GROUND: "on_ground",
    mavlink.MAV_LANDED_STATE_IN_AIR: "in_air",
    mavlink.MAV_LANDED_STATE_TAKEOFF: "takeoff",
    mavlink.MAV_LANDED_STATE_LANDING: "landing",
}


@dataclass
class VehicleTelemetry:
    """The latest known state of one vehicle (one sysid), as its broadcasts told it."""

    sysid: int
    first_seen_s: float
    last_heartbeat_s: float = -math.inf
    custom_mode: int = 0
    mode: str = "unknown"
    armed: bool = False
    system_status: int = mavlink.MAV_STATE_UNINIT
    autopilot: int = 0
    battery_pct: float | None = None
    battery_at_s: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    relative_alt_m: float | None = None
    east_m: float | None = None
    north_m: float | None = None
    up_m: float | None = None
    yaw_deg: float | None = None
    landed_state: str = "undefined"
    mission_seq: int | None = None
    mission_total: int | None = None
    mission_state: int | None = None
    reached_seq: int | None = None
    reached: list[int] = field(default_factory=list)
    last_text: str | None = None
    texts: list[tuple[float, int, str]] = field(default_factory=list)
    # The vehicle says its own link to the aircraft is gone (the bridge's "Tello link lost"),
    # until it says it is back.
    link_lost: bool = False

    def heartbeat_age_s(self, now_s: float) -> float:
        return now_s - self.last_heartbeat_s

    @property
    def critical(self) -> bool:
        return self.system_status in (
            mavlink.MAV_STATE_CRITICAL,
            mavlink.MAV_STATE_EMERGENCY,
            mavlink.MAV_STATE_FLIGHT_TERMINATION,
        )


_GCS_TYPES = {
    mavlink.MAV_TYPE_GCS,
    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    mavlink.MAV_TYPE_GIMBAL,
    mavlink.MAV_TYPE_ADSB,
}


class TelemetryCache:
    """Per-sysid vehicle state, fed with every received message (sans-I/O)."""

    def __init__(self, *, max_texts: int = 50) -> None:
        self.vehicles: dict[int, VehicleTelemetry] = {}
        self._max_texts = max_texts

    def on_message(self, msg: Any, now_s: float) -> VehicleTelemetry | None:
        """Update from ``msg``; returns the vehicle it concerned (None if not a vehicle's)."""
        kind = msg.get_type()
        sysid = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            # Vehicles are the autopilot component of a non-GCS type (QGC's rule).
            if msg.get_srcComponent() != AUTOPILOT_COMPID or msg.type in _GCS_TYPES:
                return None
            v = self._vehicle(sysid, now_s)
            v.last_heartbeat_s = now_s
            v.custom_mode = int(msg.custom_mode)
            v.autopilot = int(msg.autopilot)
            v.mode = (
                px4_mode_name(v.custom_mode)
                if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                else "unknown"
            )
            v.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            v.system_status = int(msg.system_status)
            return v
        v = self.vehicles.get(sysid)
        if v is None or msg.get_srcComponent() != AUTOPILOT_COMPID:
            return None
        if kind == "BATTERY_STATUS":
            if msg.battery_remaining >= 0:
                v.battery_pct = float(msg.battery_remaining)
                v.battery_at_s = now_s
        elif kind == "SYS_STATUS":
            if msg.battery_remaining >= 0 and v.battery_at_s is None:
                v.battery_pct = float(msg.battery_remaining)
        elif kind == "GLOBAL_POSITION_INT":
            v.lat_deg = msg.lat / 1e7
            v.lon_deg = msg.lon / 1e7
            v.relative_alt_m = msg.relative_alt / 1000.0
            if msg.hdg != 65535:
                v.yaw_deg = msg.hdg / 100.0
        elif kind == "LOCAL_POSITION_NED":
            v.north_m, v.east_m, v.up_m = float(msg.x), float(msg.y), -float(msg.z)
        elif kind == "EXTENDED_SYS_STATE":
            v.landed_state = LANDED_STATES.get(msg.landed_state, "undefined")
        elif kind == "MISSION_CURRENT":
            v.mission_seq = int(msg.seq)
            v.mission_total = int(getattr(msg, "total", 0)) or None
            v.mission_state = int(getattr(msg, "mission_state", 0)) or None
        elif kind == "MISSION_ITEM_REACHED":
            v.reached_seq = int(msg.seq)
            v.reached.append(int(msg.seq))
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            text = text.rstrip("\x00")
            v.last_text = text
            v.texts.append((now_s, int(msg.severity), text))
            low = text.lower()
            if "link lost" in low:
                v.link_lost = True
            elif "link regained" in low or "link back" in low:
                v.link_lost = False
            del v.texts[: -self._max_texts]
        else:
            return None
        return v

    def _vehicle(self, sysid: int, now_s: float) -> VehicleTelemetry:
        v = self.vehicles.get(sysid)
        if v is None:
            v = VehicleTelemetry(sysid=sysid, first_seen_s=now_s)
            self.vehicles[sysid] = v
        return v


# --------------------------------------------------------------------------------------------
# The I/O edge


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

    def write(self, buf: bytes) -> None:
        with self._lock:
            # Stamped under the lock and never backwards: two threads write (sends, receives).
            usec = max(self._last_usec, int((self._epoch0_s + self._clock.now()) * 1e6))
            self._last_usec = usec
            if not self._file.closed:
                self._file.write(struct.pack(">Q", usec) + buf)

    def close(self) -> None:
        with self._lock:
            self._file.close()


MessageListener = Callable[[Any, float], None]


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
    ) -> None:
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
        self._next_heartbeat_s = -math.inf
        try:
            self._conn = mavutil.mavlink_connection(
                url, source_system=own_sysid, source_component=GCS_COMPID, autoreconnect=False
            )
        except Exception as exc:  # pymavlink raises bare OSError/ValueError/serial errors
            raise SkylampError(f"--mavlink {url!r}: cannot open link ({exc})") from None
        self._tlog = _TlogWriter(tlog_path, clock, epoch0_s) if tlog_path else None
        self._thread = threading.Thread(target=self._run, name=f"gcs-link {url}", daemon=True)
        self.messages_received = 0

    # -- lifecycle

    def __enter__(self) -> GcsLink:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self._conn.close()
        if self._tlog is not None:
            self._tlog.close()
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
        import copy

        with self._lock:
            return {k: copy.copy(v) for k, v in self.telemetry.vehicles.items()}

    def vehicle(self, sysid: int) -> VehicleTelemetry | None:
        import copy

        with self._lock:
            v = self.telemetry.vehicles.get(sysid)
            return copy.copy(v) if v is not None else None

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Wait (simulated seconds) until ``predicate()`` holds; re-checked on every message."""
        deadline = self.clock.now() + timeout_s
        with self._changed:
            while not predicate():
                left = deadline - self.clock.now()
                if left <= 0 or self._stop.is_set():
                    return predicate()
                self._changed.wait(min(self.clock.wall_timeout(left) or 0.0, 0.2))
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
        items: Sequence[MissionItemFields],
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
            out = up.start(self.clock.now())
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
                out = tx.start(self.clock.now())
        if old_fut is not None:
            old_fut.result()
            return self.command(sysid, spec)
        self._send_all(out)
        return fut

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
            out = tx.start(self.clock.now())
        self._send_all(out)
        return fut

    def send(self, msg: Any) -> None:
        self._send_all([msg])

    # -- the I/O thread

    def _send_all(self, msgs: Iterable[Any]) -> None:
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
            now = self.clock.now()
            out: list[Any] = []
            if msg is not None and msg.get_type() != "BAD_DATA":
                self.messages_received += 1
                if self._tlog is not None:
                    self._tlog.write(bytes(msg.get_msgbuf()))
                with self._lock:
                    self.telemetry.on_message(msg, now)
                    for up, _ in self._uploads.values():
                        out += up.on_message(msg, now)
                    for tx, _ in self._commands.values():
                        out += tx.on_message(msg, now)
                    for ptx, _ in self._params:
                        out += ptx.on_message(msg, now)
                    listeners = list(self._listeners)
                for listener in listeners:
                    listener(msg, now)
            with self._lock:
                for up, fut in list(self._uploads.values()):
                    out += up.poll(now)
                    if up.outcome is not None and not fut.done():
                        fut.set_result(up.outcome)
                for tx, cfut in list(self._commands.values()):
                    out += tx.poll(now)
                    if tx.outcome is not None and not cfut.done():
                        cfut.set_result(tx.outcome)
                for ptx, pfut in self._params:
                    out += ptx.poll(now)
                    if ptx.finished and not pfut.done():
                        pfut.set_result(ptx.result)
                self._params = [p for p in self._params if not p[1].done()]
                if msg is not None:
                    self._changed.notify_all()
            if now >= self._next_heartbeat_s:
                self._next_heartbeat_s = now + self._heartbeat_period_s
                out.append(self._heartbeat())
            self._send_all(out)
            if msg is None:
                try:
                    self._conn.select(self._poll_wall_s)
                except (OSError, ValueError):
                    if self._stop.is_set():
                        break


# --------------------------------------------------------------------------------------------
# The dashboard's view of MAVLink vehicles


def vehicle_phase(v: VehicleTelemetry, now_s: float, lost_after_s: float) -> str:
    """The dashboard phase of a vehicle from its telemetry alone (see ``gcs.dashboard``)."""
    if v.heartbeat_age_s(now_s) > lost_after_s or (v.critical and v.link_lost):
        return "lost"
    if v.landed_state == "takeoff":
        return "taking off"
    if v.landed_state == "landing" or (v.landed_state == "in_air" and v.mode in ("rtl", "land")):
        return "returning"
    if v.landed_state == "in_air":
        return "en route" if v.mode == "mission" else "hovering"
    return "landed" if v.reached else "idle"


def drone_views(
    vehicles: dict[int, VehicleTelemetry],
    now_s: float,
    *,
    lost_after_s: float = 5.0,
    phases: dict[int, str] | None = None,
    lighting_left_s: dict[int, float] | None = None,
    labels: dict[int, str] | None = None,
) -> list[Any]:
    """One ``gcs.dashboard.DroneView`` per vehicle; ``phases`` overrides (the run knows
    which vehicle is lighting)."""
    from gcs.dashboard import DroneView

    out = []
    for sysid in sorted(vehicles):
        v = vehicles[sysid]
        phase = (phases or {}).get(sysid) or vehicle_phase(v, now_s, lost_after_s)
        seq = "" if v.mission_seq is None else f"item {v.mission_seq}"
        out.append(
            DroneView(
                number=sysid,
                serial=(labels or {}).get(sysid, f"sysid {sysid}"),
                address=v.mode,
                phase=phase,
                battery_pct=v.battery_pct,
                height_m=v.up_m if v.up_m is not None else v.relative_alt_m,
                yaw_deg=v.yaw_deg,
                last_command=seq,
                last_reply=v.last_text or "",
                lighting_left_s=(lighting_left_s or {}).get(sysid),
            )
        )
    return out


class TelemetryEvents:
    """Event lines for the dashboard from what the vehicles say: STATUSTEXT, mode and
    landed-state changes, mission items reached. Fed by a :class:`GcsLink` listener."""

    def __init__(self, link: GcsLink, *, max_events: int = 200) -> None:
        self.link = link
        self._lock = threading.Lock()
        self._lines: list[tuple[float, str, str]] = []
        self._last: dict[int, tuple[str, str]] = {}
        self._max = max_events
        self._t0 = link.clock.now()

    def on_message(self, msg: Any, now_s: float) -> None:
        kind = msg.get_type()
        sysid = msg.get_srcSystem()
        t = now_s - self._t0
        line: tuple[float, str, str] | None = None
        if kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            level = "error" if msg.severity <= 2 else "warn" if msg.severity <= 4 else "info"
            line = (t, f"vehicle {sysid}: {text.rstrip(chr(0))}", level)
        elif kind == "MISSION_ITEM_REACHED":
            line = (t, f"vehicle {sysid}: reached item {msg.seq}", "info")
        elif kind in ("HEARTBEAT", "EXTENDED_SYS_STATE"):
            v = self.link.vehicle(sysid)
            if v is None:
                return
            now = (v.mode, v.landed_state)
            if self._last.get(sysid) != now:
                if sysid in self._last:
                    line = (t, f"vehicle {sysid}: {v.mode}, {v.landed_state}", "info")
                self._last[sysid] = now
        if line is not None:
            with self._lock:
                self._lines.append(line)
                del self._lines[: -self._max]

    def frame_source(self, title: str) -> Callable[[], Any]:
        from gcs.dashboard import DashboardFrame, EventLine

        def source() -> Any:
            now = self.link.clock.now()
            vehicles = self.link.vehicles()
            views = drone_views(vehicles, now)
            with self._lock:
                lines = [EventLine(t, text, level) for t, text, level in self._lines[-40:]]
            flying = sum(1 for d in views if d.phase not in ("idle", "landed", "lost"))
            totals = {"vehicles": str(len(views)), "flying": str(flying)}
            return DashboardFrame(title, now - self._t0, views, lines, totals)

        return source


def telemetry_events(link: GcsLink) -> TelemetryEvents:
    """A :class:`TelemetryEvents` listening on ``link``."""
    events = TelemetryEvents(link)
    link.add_listener(events.on_message)
    return events
