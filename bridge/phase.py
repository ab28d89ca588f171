"""A lighting drone's flight phase: one small state machine, shared by the runner and the bridge.

Theory of operation
-------------------
The phase is what an operator needs at a glance — is this drone on the ground, on its way,
giving light, coming home, or gone silent — derived from what the station *did and heard*,
not from the drone (a Tello reports no phase). Inputs are :class:`PhaseEvent` values: a
takeoff sent, the takeoff done (airborne), a move, the lamp switched on or off, a land sent,
touch-down confirmed, and the link lost. :func:`event_for_command` turns an SDK command into
its event, so any client of the Tello SDK (the flight-text runner, the MAVLink bridge) feeds
the same machine.

A move keeps the phase (repositioning while lit is still lighting); the lamp decides between
*en route* (before it first comes on) and *returning* (after it goes off); ``land`` makes any
airborne phase *returning* until touch-down. *Lost* is absorbing except for a confirmed
touch-down. Transitions are the table :data:`TRANSITIONS`; an event it does not list for the
current phase raises :class:`PhaseError` naming both — a bug in the caller, never ignored.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from planner.tello import CommandKind, SdkCommand

__all__ = [
    "TRANSITIONS",
    "Phase",
    "PhaseError",
    "PhaseEvent",
    "PhaseTracker",
    "event_for_command",
    "next_phase",
]


class Phase(enum.Enum):
    IDLE = "idle"
    TAKING_OFF = "taking off"
    EN_ROUTE = "en route"
    LIGHTING = "lighting"
    RETURNING = "returning"
    LANDED = "landed"
    LOST = "lost"

    @property
    def airborne(self) -> bool:
        return self in (Phase.TAKING_OFF, Phase.EN_ROUTE, Phase.LIGHTING, Phase.RETURNING)


class PhaseEvent(enum.Enum):
    TAKEOFF = "takeoff"  # takeoff sent
    AIRBORNE = "airborne"  # takeoff confirmed
    MOVE = "move"
    LAMP_ON = "lamp_on"
    LAMP_OFF = "lamp_off"
    LAND = "land"  # land sent (or the drone is landing itself)
    LANDED = "landed"  # touch-down confirmed
    LOST = "lost"


class PhaseError(RuntimeError):
    """An event the table does not allow in the current phase."""


P, E = Phase, PhaseEvent
# A takeoff or move the drone cannot do here (it answers an error) leaves the phase alone.
_AIR_COMMON = {
    E.LAND: P.RETURNING, E.LANDED: P.LANDED, E.LOST: P.LOST, E.AIRBORNE: None, E.TAKEOFF: None,
}  # fmt: skip
TRANSITIONS: dict[Phase, dict[PhaseEvent, Phase | None]] = {
    # None: the phase stays as it is.
    P.IDLE: {E.TAKEOFF: P.TAKING_OFF, E.MOVE: None, E.LANDED: P.LANDED, E.LOST: P.LOST,
             E.LAND: P.IDLE, E.LAMP_ON: None, E.LAMP_OFF: None},
    P.TAKING_OFF: {E.AIRBORNE: P.EN_ROUTE, E.MOVE: None, E.TAKEOFF: None, E.LAND: P.RETURNING,
                   E.LANDED: P.LANDED, E.LOST: P.LOST, E.LAMP_ON: None, E.LAMP_OFF: None},
    P.EN_ROUTE: {**_AIR_COMMON, E.MOVE: None, E.LAMP_ON: P.LIGHTING, E.LAMP_OFF: None},
    P.LIGHTING: {**_AIR_COMMON, E.MOVE: None, E.LAMP_ON: None, E.LAMP_OFF: P.RETURNING},
    P.RETURNING: {**_AIR_COMMON, E.MOVE: None, E.LAMP_ON: P.LIGHTING, E.LAMP_OFF: None},
    P.LANDED: {E.TAKEOFF: P.TAKING_OFF, E.MOVE: None, E.LANDED: None, E.LAND: None,
               E.LOST: P.LOST, E.LAMP_ON: None, E.LAMP_OFF: None},
    P.LOST: {E.LOST: None, E.LANDED: P.LANDED, E.LAND: None, E.TAKEOFF: None, E.MOVE: None,
             E.AIRBORNE: None, E.LAMP_ON: None, E.LAMP_OFF: None},
}  # fmt: skip
del P, E


def next_phase(phase: Phase, event: PhaseEvent) -> Phase:
    """The phase after ``event``; raises :class:`PhaseError` for a pair not in the table."""
    row = TRANSITIONS[phase]
    if event not in row:
        raise PhaseError(f"phase {phase.value!r} does not expect event {event.value!r}")
    after = row[event]
    return phase if after is None else after


def event_for_command(cmd: SdkCommand) -> PhaseEvent | None:
    """What sending ``cmd`` means for the phase (``None``: nothing, e.g. a read)."""
    if cmd.word in ("takeoff", "throwfly"):
        return PhaseEvent.TAKEOFF
    if cmd.kind is CommandKind.LAND:
        return PhaseEvent.LAND
    if cmd.word == "emergency":
        return PhaseEvent.LANDED
    if cmd.kind is CommandKind.MOTION:
        return PhaseEvent.MOVE
    if cmd.kind is CommandKind.EXT and len(cmd.args) >= 2 and str(cmd.args[0]).lower() == "led":
        values = [a for a in cmd.args[1:] if str(a).isdigit()]
        return (
            PhaseEvent.LAMP_OFF
            if values and all(int(v) == 0 for v in values)
            else (PhaseEvent.LAMP_ON)
        )
    return None


@dataclass
class PhaseTracker:
    """The phase of one drone plus when it last changed (clock seconds)."""

    phase: Phase = Phase.IDLE
    since_s: float = 0.0

    def apply(self, event: PhaseEvent, now_s: float) -> Phase:
        after = next_phase(self.phase, event)
        if after is not self.phase:
            self.phase = after
            self.since_s = now_s
        return after
