"""PARAM_SET and the wait for the vehicle's PARAM_VALUE echo (sans-I/O).

Theory of operation
-------------------
:class:`ParamSetTransaction` sends one ``PARAM_SET`` and waits for the ``PARAM_VALUE`` of the
same name from the same vehicle; a timeout re-sends it, up to ``max_attempts``; ``result`` is
the value the vehicle reports back (None: it never answered). Integer types travel bytewise,
as the PX4-style bridge expects (:mod:`bridge.param_codec`). It takes a clock value with
every call and returns the messages to send; it never reads a clock or touches a socket.
"""

from __future__ import annotations

import math
from typing import Any

from bridge import param_codec
from gcs.link.mavlink_ids import AUTOPILOT_COMPID, mavlink
from planner.errors import SkylampError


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

    @property
    def next_deadline_s(self) -> float:
        """When :meth:`poll` next has something to do (``inf``: waiting on the peer only)."""
        return self._deadline_s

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
        self.result = param_codec.decode(float(msg.param_value), int(msg.param_type))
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
                param_codec.encode(self.value, self.param_type),
                self.param_type,
            )
        ]
