"""One MAVLink command and its acknowledgement (sans-I/O), and the commands the station sends.

Theory of operation
-------------------
:class:`CommandTransaction` is one ``COMMAND_LONG`` waiting for its ``COMMAND_ACK``: matched
on the vehicle's sysid and ``ack.command``, re-sent with ``confirmation`` + 1 on timeout (the
vehicle makes a retransmission idempotent), ``IN_PROGRESS`` stops the retries and waits for
the final result. The builders below (:func:`arm_command`, :func:`set_mode_command`, …) make
the :class:`CommandSpec` of each command the station uses.

It takes a clock value (seconds) with every call and returns the messages to send; it never
reads a clock or touches a socket (:class:`gcs.link.mavlink_gcs.GcsLink` is the edge).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from gcs.link.mavlink_ids import (
    AUTOPILOT_COMPID,
    GCS_SYSID,
    PX4_MODES,
    Px4Mode,
    mavlink,
    target_is_us,
)
from planner.errors import SkylampError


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

    @property
    def next_deadline_s(self) -> float:
        """When :meth:`poll` next has something to do (``inf``: waiting on the peer only)."""
        return self._deadline_s

    def start(self, now_s: float) -> list[Any]:
        if self.attempts:
            raise RuntimeError("command already started")
        return self._transmit(now_s)

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        if self.finished or msg.get_type() != "COMMAND_ACK":
            return []
        if msg.get_srcSystem() != self.target_system or int(msg.command) != self.spec.command:
            return []
        if not target_is_us(msg, self.own_sysid):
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


def arm_command(arm: bool = True) -> CommandSpec:
    return CommandSpec(
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0)
    )


def set_mode_command(mode: str) -> CommandSpec:
    """DO_SET_MODE with PX4's encoding: p1 custom-mode flag, p2 main mode, p3 sub mode."""
    try:
        main, sub = PX4_MODES[Px4Mode(mode)]
    except ValueError:
        raise SkylampError(f"unknown flight mode {mode!r} (one of {sorted(PX4_MODES)})") from None
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return CommandSpec(mavlink.MAV_CMD_DO_SET_MODE, (float(flags), main, sub, 0, 0, 0, 0))


def mission_start_command(first_item: int = 0, last_item: int = 0) -> CommandSpec:
    return CommandSpec(mavlink.MAV_CMD_MISSION_START, (first_item, last_item, 0, 0, 0, 0, 0))


def land_command() -> CommandSpec:
    nan = math.nan
    return CommandSpec(mavlink.MAV_CMD_NAV_LAND, (0, 0, 0, nan, nan, nan, nan))


def mission_current_command(seq: int) -> CommandSpec:
    """DO_SET_MISSION_CURRENT: the mission goes on from item ``seq`` (acked, unlike
    MISSION_SET_CURRENT)."""
    return CommandSpec(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, (float(seq), 0, 0, 0, 0, 0, 0))


def rtl_command() -> CommandSpec:
    return CommandSpec(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
