"""A vehicle's two states: the PX4 mode the GCS asked for, and the flight phase the drone is in.

PX4 packs a mode into ``custom_mode`` as ``main << 16 | sub << 24``: the automatic modes are
AUTO (main mode 4); Altitude (2), Position (3) and Offboard (6) fly by ``rc``
(:data:`RC_MODES`, :mod:`bridge.manual`). The command table (:mod:`bridge.commands`) and the vehicle
(:mod:`bridge.vehicle`) both speak in :class:`Mode`, so it lives below both.

The flight phase is what the drone physically does, driven only by the SDK commands sent and
their replies; :data:`PHASE_TABLE` is every transition (an event in a phase it does not list
leaves the phase as it is: a late reply to a command already overtaken):

=========== ============================================ ===========
phase       event                                        next phase
=========== ============================================ ===========
LANDED      TAKEOFF_SENT                                 TAKING_OFF
any         TAKEOFF_DONE (``ok``, or the state shows it) AIRBORNE
any         TAKEOFF_FAILED (error, timeout, never rose)  LANDED
AIRBORNE    LAND_SENT                                    LANDING
LANDING     LAND_FAILED                                  AIRBORNE
any         DOWN (``land`` ok, ``emergency``, landed     LANDED
            by itself)
=========== ============================================ ===========
"""

from __future__ import annotations

import enum

from bridge.mavlink_dialect import mavlink

__all__ = [
    "LANDED_STATE",
    "PHASE_TABLE",
    "RC_MODES",
    "STICK_MODES",
    "Mode",
    "Phase",
    "PhaseEvent",
    "custom_mode",
    "next_phase",
]


def custom_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode encoding (``docs/mavlink-vehicle.md#identity``)."""
    return (main << 16) | (sub << 24)


class Mode(enum.IntEnum):
    ALTCTL = custom_mode(2)  # sticks fly rc; the Tello's vision holds it where centred
    POSCTL = custom_mode(3)
    OFFBOARD = custom_mode(6)
    READY = custom_mode(4, 1)
    TAKEOFF = custom_mode(4, 2)
    HOLD = custom_mode(4, 3)
    MISSION = custom_mode(4, 4)
    RTL = custom_mode(4, 5)
    LAND = custom_mode(4, 6)


STICK_MODES = frozenset({Mode.ALTCTL, Mode.POSCTL})  # flown by MANUAL_CONTROL
RC_MODES = STICK_MODES | {Mode.OFFBOARD}  # flown by `rc` (Offboard: its velocity setpoints)


class Phase(enum.Enum):
    LANDED = "landed"
    TAKING_OFF = "taking_off"
    AIRBORNE = "airborne"
    LANDING = "landing"


class PhaseEvent(enum.Enum):
    TAKEOFF_SENT = "takeoff sent"
    TAKEOFF_DONE = "takeoff done"
    TAKEOFF_FAILED = "takeoff failed"
    LAND_SENT = "land sent"
    LAND_FAILED = "land failed"
    DOWN = "down"


_ANY = tuple(Phase)
PHASE_TABLE: dict[tuple[Phase, PhaseEvent], Phase] = {
    (Phase.LANDED, PhaseEvent.TAKEOFF_SENT): Phase.TAKING_OFF,
    **{(p, PhaseEvent.TAKEOFF_DONE): Phase.AIRBORNE for p in _ANY},
    **{(p, PhaseEvent.TAKEOFF_FAILED): Phase.LANDED for p in _ANY},
    (Phase.AIRBORNE, PhaseEvent.LAND_SENT): Phase.LANDING,
    (Phase.LANDING, PhaseEvent.LAND_FAILED): Phase.AIRBORNE,
    **{(p, PhaseEvent.DOWN): Phase.LANDED for p in _ANY},
}


def next_phase(phase: Phase, event: PhaseEvent) -> Phase:
    """The phase after ``event`` (unchanged where the table lists no transition)."""
    return PHASE_TABLE.get((phase, event), phase)


LANDED_STATE = {  # EXTENDED_SYS_STATE.landed_state of each phase
    Phase.LANDED: mavlink.MAV_LANDED_STATE_ON_GROUND,
    Phase.TAKING_OFF: mavlink.MAV_LANDED_STATE_TAKEOFF,
    Phase.AIRBORNE: mavlink.MAV_LANDED_STATE_IN_AIR,
    Phase.LANDING: mavlink.MAV_LANDED_STATE_LANDING,
}
