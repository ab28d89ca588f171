"""The GCS half of the MAVLink mission upload handshake (sans-I/O).

Theory of operation
-------------------
:class:`MissionUpload` is the GCS half of the MAVLink mission upload handshake
(``docs/mavlink-vehicle.md#missions``): ``MISSION_COUNT`` → the vehicle asks for each item with
``MISSION_REQUEST_INT`` (or the deprecated ``MISSION_REQUEST``) → we answer with
``MISSION_ITEM_INT`` → the vehicle closes with ``MISSION_ACK``. ``mission_type`` is echoed in
every message and replies of another type are ignored, as QGC and MAVProxy do. The machine
is a table of (state, event) → handler; an unexpected message is ignored (a stale reply), a
timeout re-sends what the vehicle last missed, and after ``max_retries`` silent periods the
upload fails with a reason.

It takes a clock value (seconds) with every call and returns the messages to send; it never
reads a clock or touches a socket (:class:`gcs.link.mavlink_gcs.GcsLink` is the edge).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from bridge.mission_wire import item_int_message
from gcs.link.mavlink_ids import AUTOPILOT_COMPID, GCS_SYSID, mavlink, target_is_us
from planner.mission import MissionItem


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
        items: Sequence[MissionItem],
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

    @property
    def next_deadline_s(self) -> float:
        """When :meth:`poll` next has something to do (``inf``: waiting on the peer only)."""
        return self._deadline_s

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
        if msg.get_srcSystem() != self.target_system or not target_is_us(msg, self.own_sysid):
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
        # The vehicle's numbering is the upload's: item k is seq k, the first one current.
        item = replace(
            self._items[seq], seq=seq, current=int(seq == 0), mission_type=self.mission_type
        )
        return item_int_message(item, self.target_system, self.target_component)

    def _send(self, msg: Any, now_s: float, timeout_s: float) -> list[Any]:
        self._last_sent = msg
        self._deadline_s = now_s + timeout_s
        return [msg]

    def _finish(self, ok: bool, result: int | None, reason: str) -> None:
        self.state = UploadState.DONE if ok else UploadState.FAILED
        self.outcome = UploadOutcome(ok, result, reason, self.retries)
        self._deadline_s = math.inf
