"""The SITL's own record of what a simulated Tello received, did and answered: the ground truth.

Tests and regression runs judge a flight by this record, not by what the station believes:
"no move executed twice" is ``len(record.motions("forward 100")) == 1`` however many times the
datagram arrived; "station reached at planned height for planned time" is read from the pose
samples of :class:`TraceSample`.

Entries are appended by the server thread and read by any thread. Lists only grow and each
entry is filled in place when its command completes (``reply``, ``completed``,
``pose_after``), so a reader may iterate at any time under the GIL.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import NamedTuple

__all__ = ["CommandRecord", "Pose", "ReplyRecord", "SimRecord", "TraceSample"]

Peer = tuple[str, int]


class Pose(NamedTuple):
    """Where a drone is: world metres (x east, y north, height above the base) and heading."""

    x_m: float
    y_m: float
    height_m: float
    yaw_deg: float  # clockwise from north, -180..180


class TraceSample(NamedTuple):
    """One pose sample, taken at the state rate (10 Hz simulated) whether or not in SDK mode."""

    time_s: float
    x_m: float
    y_m: float
    height_m: float
    yaw_deg: float
    battery_pct: float
    flying: bool
    lamp_on: bool


@dataclass
class CommandRecord:
    """One datagram the drone's command port received, and what became of it.

    ``delivered`` is False when a fault dropped it before the drone saw it. ``executed`` is
    True when it started a motion (takeoff, a move, a rotation, ``land``...) — the fact that
    decides whether a move ran twice. ``reply`` is what the drone answered (``None`` for none:
    ``rc``, ``emergency``, anything before ``command``, an interrupted move); whether that reply
    reached the client is in :attr:`SimRecord.replies`. A framed datagram keeps its header in
    ``frame``; a further copy of an index already seen has kind ``copy`` and never executes.
    """

    index: int
    time_s: float
    text: str
    peer: Peer | None
    kind: str  # planner.tello.CommandKind value, or "invalid" / "ignored" / "dropped"
    delivered: bool = True
    executed: bool = False
    completed: bool = False  # a motion ran to its end (not interrupted)
    reply: str | None = None
    reply_s: float | None = None
    pose_before: Pose | None = None
    pose_after: Pose | None = None  # when the motion ended or was cut short
    battery_after_pct: float | None = None  # battery then (unrounded)
    motor_time_after_s: float | None = None  # motor time then
    frame: str | None = None  # the "Re" header it came with (``text`` is what followed it)
    frame_key: tuple[int, int] | None = None  # its index bytes
    copy_of: int | None = None  # kind "copy": the record index of the first copy of its index


@dataclass(frozen=True)
class ReplyRecord:
    """One reply datagram the drone produced: sent, or ``dropped`` by a fault or a lost link."""

    time_s: float  # when it was (or would have been) put on the wire
    text: str
    to: Peer
    command_index: int | None
    dropped: bool = False
    duplicate: bool = False


@dataclass
class SimRecord:
    """All commands in arrival order (iterate, index, ``len``) plus every reply produced."""

    commands: list[CommandRecord] = field(default_factory=list)
    replies: list[ReplyRecord] = field(default_factory=list)
    # Set once if the drone's model faulted: why (exception and where) and at what clock time.
    # From then on it answers and streams nothing, and its trace ends.
    fault: str | None = None
    fault_s: float | None = None

    def __iter__(self) -> Iterator[CommandRecord]:
        return iter(list(self.commands))

    def __len__(self) -> int:
        return len(self.commands)

    def __getitem__(self, i: int) -> CommandRecord:
        return self.commands[i]

    def motions(self, text: str | None = None) -> list[CommandRecord]:
        """Commands that really ran as a motion, optionally only those with this exact text."""
        return [c for c in list(self.commands) if c.executed and (text is None or c.text == text)]

    def received(self, text: str | None = None) -> list[CommandRecord]:
        """Commands the drone saw (not dropped), optionally only this exact text; a framed
        index counts once (its further copies, kind ``copy``, are left out)."""
        return [
            c
            for c in list(self.commands)
            if c.delivered and c.kind != "copy" and (text is None or c.text == text)
        ]

    def sent_replies(self) -> list[ReplyRecord]:
        """Replies that went onto the wire."""
        return [r for r in list(self.replies) if not r.dropped]
