"""The vehicle's failsafes as small watchers that decide and do nothing (sans-I/O).

Each watcher is fed what it watches and returns a :class:`Failsafe`: what to tell the GCS and
which mode to enter, if any. :class:`bridge.vehicle.Vehicle` applies them.

* :class:`TelloLinkWatch`: no Tello state for the link-loss time → "Tello link lost" (once;
  at boot only once the time is overdue; CRITICAL, a WARNING on the pad disarmed), "Tello
  link regained" when it is back.
* :class:`GcsLossWatch`: GCS heartbeat silent for ``COM_DL_LOSS_T`` link seconds after one
  was seen, in flight → per ``NAV_DLL_ACT``: 1 hold, 2 hold then RTL after the same time
  again, 3 land (0: nothing). A heartbeat ends it.
* :func:`battery_failsafe`: battery at or below ``BAT_RESERVE_PCT`` in flight → RTL (once
  per flight; not while already returning or landing).
* :class:`FenceWatch`: the estimate outside the geofence in flight → per ``GF_ACTION``
  (PX4's values): 1 warn, 2 hold, 3 return (0: nothing); once per breach, again after the
  vehicle was back inside.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from bridge.mavlink_dialect import mavlink
from bridge.modes import Mode

__all__ = [
    "Failsafe",
    "FenceAction",
    "FenceWatch",
    "GcsLossWatch",
    "LossAction",
    "TelloLinkWatch",
    "battery_failsafe",
]

m = mavlink
_RETURNING = (Mode.RTL, Mode.LAND)


@dataclass(frozen=True)
class Failsafe:
    """A STATUSTEXT to say and the mode to enter (None: stay)."""

    severity: int
    text: str
    mode: Mode | None = None


class LossAction(enum.IntEnum):
    """``NAV_DLL_ACT``: what GCS silence makes the vehicle do."""

    NONE = 0
    HOLD = 1
    HOLD_THEN_RETURN = 2
    LAND = 3


@dataclass
class TelloLinkWatch:
    """Says when the Tello link goes and comes back; ``None`` until the first verdict."""

    said_ok: bool | None = None

    def update(self, ok: bool, overdue: bool, grounded: bool = False) -> Failsafe | None:
        """``ok``: the link is up now; ``overdue``: boot was longer ago than the loss time;
        ``grounded``: on its pad, disarmed, where a silent Tello endangers nothing (the crew
        switched it off, or it is not on yet; arming is refused): a WARNING, not the
        CRITICAL of a loss in the air (docs/bridge.md#a-tello-gone-silent-on-its-pad)."""
        if self.said_ok is None:  # first verdict: quiet until it is up or overdue
            if ok:
                self.said_ok = True
            elif overdue:
                self.said_ok = False
                return _lost(grounded)
            return None
        if ok == self.said_ok:
            return None
        self.said_ok = ok
        if ok:
            return Failsafe(m.MAV_SEVERITY_INFO, "Tello link regained")
        return _lost(grounded)


def _lost(grounded: bool) -> Failsafe:
    severity = m.MAV_SEVERITY_WARNING if grounded else m.MAV_SEVERITY_CRITICAL
    return Failsafe(severity, "Tello link lost")


@dataclass
class GcsLossWatch:
    """The GCS-loss stages: 0 heard, 1 first action taken, 2 second (RTL) taken."""

    last_heartbeat_s: float | None = None
    stage: int = 0
    stage_s: float = 0.0

    def heartbeat(self, link_s: float) -> Failsafe | None:
        self.last_heartbeat_s = link_s
        was, self.stage = self.stage, 0
        return Failsafe(m.MAV_SEVERITY_INFO, "GCS link regained") if was else None

    def update(
        self, link_s: float, action: LossAction, timeout_s: float, airborne: bool, mode: Mode
    ) -> Failsafe | None:
        if self.last_heartbeat_s is None or action is LossAction.NONE or not airborne:
            return None
        if self.stage == 0 and link_s - self.last_heartbeat_s >= timeout_s:
            self.stage, self.stage_s = 1, link_s
            if action is LossAction.LAND:
                return Failsafe(m.MAV_SEVERITY_CRITICAL, "GCS link lost: landing", Mode.LAND)
            if mode not in _RETURNING:
                return Failsafe(m.MAV_SEVERITY_CRITICAL, "GCS link lost: holding", Mode.HOLD)
        elif (
            self.stage == 1
            and action is LossAction.HOLD_THEN_RETURN
            and link_s - self.stage_s >= timeout_s
        ):
            self.stage = 2
            if mode not in _RETURNING:
                return Failsafe(m.MAV_SEVERITY_CRITICAL, "GCS link still lost: returning", Mode.RTL)
        return None


def battery_failsafe(
    battery_pct: float | None, reserve_pct: float, airborne: bool, taken: bool, mode: Mode
) -> Failsafe | None:
    """RTL once the battery is at the reserve in flight (``taken``: already, this flight)."""
    if battery_pct is None or battery_pct > reserve_pct or not airborne or taken:
        return None
    if mode in _RETURNING:
        return None
    return Failsafe(m.MAV_SEVERITY_CRITICAL, f"Battery {battery_pct:.0f}% at reserve: returning",
                    Mode.RTL)  # fmt: skip


class FenceAction(enum.IntEnum):
    """``GF_ACTION``: what a geofence breach makes the vehicle do (PX4's numbering; its 4,
    flight termination, and 5, land, are not offered)."""

    NONE = 0
    WARN = 1
    HOLD = 2
    RETURN = 3


_FENCE_MODE = {
    FenceAction.HOLD: (Mode.HOLD, "holding"),
    FenceAction.RETURN: (Mode.RTL, "returning"),
}


@dataclass
class FenceWatch:
    """Whether the current breach was already acted on."""

    breached: bool = False

    def update(
        self, why: str | None, action: FenceAction, airborne: bool, mode: Mode
    ) -> Failsafe | None:
        """``why``: how the vehicle is outside the fence now, or None when inside."""
        if why is None or not airborne:
            self.breached = False
            return None
        if self.breached or action is FenceAction.NONE:
            return None
        self.breached = True
        text = f"Geofence breached: {why}"
        if action is FenceAction.WARN or mode in _RETURNING:
            return Failsafe(m.MAV_SEVERITY_CRITICAL, text)
        target, verb = _FENCE_MODE[action]
        return Failsafe(m.MAV_SEVERITY_CRITICAL, f"{text}; {verb}", target)
