"""Flying by rc: the GCS's stick and setpoint streams, and what they ask of the drone (sans-I/O).

Position and Altitude fly by ``MANUAL_CONTROL`` sticks, Offboard by
``SET_POSITION_TARGET_LOCAL_NED`` setpoints
(``docs/mavlink-vehicle.md#manual-and-offboard-flight``).
:class:`Pilot` keeps the latest of each stream and when it was last heard, in link (wall)
seconds, the pace the GCS sends at. It answers what the vehicle asks: may the mode be entered
(PX4's entry conditions), has its stream been lost (then the vehicle holds), which ``rc`` is
wished now (:mod:`bridge.manual` turns sticks and velocities into it, :class:`RcThrottle`
paces it), and where an offboard position setpoint asks to go when it names a new place. The
vehicle checks that place against its geofence and flies it as legs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from bridge.manual import Rc, RcThrottle, StreamWatch, heading_rate_deg_s, sticks_rc, velocity_rc
from bridge.mavlink_dialect import mavlink
from bridge.modes import RC_MODES, STICK_MODES, Mode
from bridge.offboard import Setpoint, SetpointKind, decode_setpoint, position_enu, velocity_body

__all__ = ["REACHED_M", "Pilot"]

REACHED_M = 0.2  # an offboard position target that moved less than this is not re-planned
Enu = tuple[float, float, float]


@dataclass
class Pilot:
    """The rc streams of one vehicle, and what is flown from them."""

    sticks: Rc = field(default_factory=Rc)  # the latest MANUAL_CONTROL as rc
    sticks_watch: StreamWatch = field(default_factory=StreamWatch)
    setpoint: Setpoint | None = None  # the latest flyable offboard setpoint
    setpoint_watch: StreamWatch = field(default_factory=StreamWatch)
    throttle: RcThrottle = field(default_factory=RcThrottle)
    live: bool = False  # rc went out: leaving rc flight sends rc 0 0 0 0 and stop
    planned: tuple[Setpoint, Enu] | None = None  # the position setpoint flown, and its target
    _said: set[str] = field(default_factory=set)  # refusals said in this Offboard entry

    def on_sticks(self, msg: mavlink.MAVLink_message, link_s: float) -> None:
        self.sticks = sticks_rc(msg.x, msg.y, msg.z, msg.r)
        self.sticks_watch.feed(link_s)

    def on_setpoint(self, msg: mavlink.MAVLink_message, link_s: float) -> list[str]:
        """Keep a flyable setpoint; returns what to warn of (what was refused or ignored)."""
        sp = decode_setpoint(msg)
        if isinstance(sp, str):  # not flown, and not a stream that keeps Offboard alive
            return [f"Offboard setpoint refused: {sp}"]
        self.setpoint = sp
        self.setpoint_watch.feed(link_s)
        return [f"Offboard: ignored {why}" for why in sp.ignored]

    def first_time(self, text: str) -> bool:
        """A setpoint refusal arrives at 20 Hz: true once per Offboard entry."""
        if text in self._said:
            return False
        self._said.add(text)
        return True

    def entered_offboard(self) -> None:
        self._said.clear()
        self.planned = None

    def entry_refusal(
        self, mode: Mode, *, armed: bool, link_s: float, rc_loss_s: float, of_loss_s: float
    ) -> str | None:
        """Why Position/Altitude/Offboard cannot be entered now (PX4's entry conditions)."""
        if mode in STICK_MODES:
            if not self.sticks_watch.fresh(link_s, rc_loss_s):
                name = "Position" if mode is Mode.POSCTL else "Altitude"
                return f"{name} refused: no manual control (joystick) input"
        elif mode is Mode.OFFBOARD:
            if not armed:
                return "Offboard refused: not armed"
            if not self.setpoint_watch.fresh(link_s, of_loss_s):
                return "Offboard refused: no setpoint stream"
        return None

    def lost(self, mode: Mode, link_s: float, rc_loss_s: float, of_loss_s: float) -> str | None:
        """What to say when the stream ``mode`` flies by has gone silent (None: it has not, or
        ``mode`` is not flown by rc)."""
        if mode not in RC_MODES:
            return None
        if mode is Mode.OFFBOARD:
            if self.setpoint_watch.fresh(link_s, of_loss_s):
                return None
            return "Offboard setpoints lost: holding"
        if self.sticks_watch.fresh(link_s, rc_loss_s):
            return None
        return "Manual control lost: holding"

    def position_target(self, here_m: Enu, heading_deg: float) -> Enu | None:
        """Where the offboard position setpoint asks to go, when it names a new place (a
        stream repeats it); None otherwise."""
        sp = self.setpoint
        if sp is None or sp.kind is not SetpointKind.POSITION:
            return None
        planned = self.planned
        if planned is not None and (sp.offset and planned[0] == sp):
            return None  # the same offset again: it was relative to where the drone was then
        target = position_enu(sp, here_m, heading_deg)
        if (
            planned is not None
            and not sp.offset
            and math.dist(target, planned[1]) < REACHED_M
            and planned[0].yaw_deg == sp.yaw_deg
        ):
            return None
        return target

    def wish(self, mode: Mode, heading_deg: float) -> Rc | None:
        """The rc the mode wants now (None: not flying by rc)."""
        if mode in STICK_MODES:
            return self.sticks
        sp = self.setpoint
        if mode is not Mode.OFFBOARD or sp is None or sp.kind is not SetpointKind.VELOCITY:
            return None
        forward, right, up = velocity_body(sp, heading_deg)
        rate = sp.yaw_rate_deg_s or 0.0
        if sp.yaw_deg is not None:
            rate = heading_rate_deg_s(heading_deg, sp.yaw_deg)
        return velocity_rc(forward, right, up, rate)
