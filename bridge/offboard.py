"""Offboard setpoints (``SET_POSITION_TARGET_LOCAL_NED``) as what a Tello can fly (pure).

:func:`decode_setpoint` reads one message by its ``type_mask`` (a set bit means "ignore this
field", the MAVLink ``POSITION_TARGET_TYPEMASK``) and ``coordinate_frame``, and returns a
:class:`Setpoint` or the reason it cannot be flown:

* a **velocity** (vx, vy, vz; with a yaw angle or a yaw rate) is flown as ``rc``
  (:mod:`bridge.manual`);
* a **position** (x, y, z; with a yaw angle) is flown as legs of ``go``/``up``/``cw``
  (:mod:`bridge.translate` over :mod:`planner.legs`), planned again only when the target moves;
* a position with a velocity flies the position (the velocity is a feed-forward a ``go``
  cannot take: said in ``ignored``); acceleration and force fields are ignored beside a
  position or velocity, and refused alone; so are a partial vector (some of x, y, z), NaN
  in a used field, and a frame outside the list below.

Frames (the MAVLink ``MAV_FRAME`` meanings): LOCAL_NED (1: x north, y east, z down from home,
the frame of LOCAL_POSITION_NED), LOCAL_OFFSET_NED (7: a position relative to the drone),
BODY_NED (8: velocity forward/right/down, position as LOCAL_NED), BODY_OFFSET_NED (9) and
BODY_FRD (12): velocity and position both forward/right/down from the drone.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from bridge.mavlink_dialect import mavlink

__all__ = ["Setpoint", "SetpointKind", "decode_setpoint", "position_enu", "velocity_body"]

m = mavlink
_POS = (
    m.POSITION_TARGET_TYPEMASK_X_IGNORE
    | m.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | m.POSITION_TARGET_TYPEMASK_Z_IGNORE
)
_VEL = (
    m.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | m.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | m.POSITION_TARGET_TYPEMASK_VZ_IGNORE
)
_ACC = (
    m.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | m.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | m.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)
# frame -> (velocity in body axes, position an offset from the drone, position in body axes)
_FRAMES = {
    m.MAV_FRAME_LOCAL_NED: (False, False, False),
    m.MAV_FRAME_LOCAL_OFFSET_NED: (False, True, False),
    m.MAV_FRAME_BODY_NED: (True, False, False),
    m.MAV_FRAME_BODY_OFFSET_NED: (True, True, True),
    m.MAV_FRAME_BODY_FRD: (True, True, True),
}


class SetpointKind(enum.Enum):
    VELOCITY = "velocity"
    POSITION = "position"


@dataclass(frozen=True)
class Setpoint:
    """What to fly: a NED (or, ``body``, forward/right/down) vector and the yaw wish."""

    kind: SetpointKind
    vector: tuple[float, float, float]
    body: bool  # the vector is forward, right, down of the drone's heading
    offset: bool  # a position relative to where the drone is
    yaw_deg: float | None = None  # clockwise from north
    yaw_rate_deg_s: float | None = None
    ignored: tuple[str, ...] = ()  # fields present but not flown, each with why


def _used(mask: int, bits: int) -> bool | None:
    """All of ``bits`` used (True), none (False), or some (None)."""
    if mask & bits == bits:
        return False
    return True if mask & bits == 0 else None


def _finite(names: str, *values: float) -> str | None:
    for name, value in zip(names.split(), values, strict=True):
        if not math.isfinite(value):
            return f"{name} is not a number"
    return None


def decode_setpoint(msg: mavlink.MAVLink_message) -> Setpoint | str:
    """A ``SET_POSITION_TARGET_LOCAL_NED`` as a :class:`Setpoint`, or why it is not flown."""
    frame = int(msg.coordinate_frame)
    if frame not in _FRAMES:
        return f"frame {frame} not supported (LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_FRD)"
    vel_body, pos_offset, pos_body = _FRAMES[frame]
    mask = int(msg.type_mask)
    pos, vel, acc = _used(mask, _POS), _used(mask, _VEL), _used(mask, _ACC)
    if pos is None or vel is None:
        return "a partial position or velocity (only some of x, y, z) cannot be flown"
    ignored: list[str] = []
    if acc is not False or mask & m.POSITION_TARGET_TYPEMASK_FORCE_SET:
        if not (pos or vel):
            return "acceleration/force setpoints cannot be flown (rc is velocity, go position)"
        ignored.append("acceleration (a Tello takes velocity or position only)")
    yaw = None if mask & m.POSITION_TARGET_TYPEMASK_YAW_IGNORE else float(msg.yaw)
    rate = None if mask & m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else float(msg.yaw_rate)
    bad = _finite("yaw", yaw) if yaw is not None else None
    bad = bad or (_finite("yaw_rate", rate) if rate is not None else None)
    if yaw is not None and rate is not None:
        ignored.append("yaw rate (a yaw angle is given)")
        rate = None
    if pos:
        bad = bad or _finite("x y z", msg.x, msg.y, msg.z)
        if vel:
            ignored.append("velocity feed-forward (go flies its own speed)")
        if rate is not None:
            ignored.append("yaw rate with a position (flown as a turn to an angle only)")
            rate = None
        kind, body, offset = SetpointKind.POSITION, pos_body, pos_offset
        vector = (msg.x, msg.y, msg.z)
    elif vel:
        bad = bad or _finite("vx vy vz", msg.vx, msg.vy, msg.vz)
        kind, body, offset = SetpointKind.VELOCITY, vel_body, False
        vector = (msg.vx, msg.vy, msg.vz)
    else:
        return "no position or velocity in the setpoint"
    if bad:
        return bad
    return Setpoint(
        kind,
        (float(vector[0]), float(vector[1]), float(vector[2])),
        body,
        offset,
        None if yaw is None else math.degrees(yaw),
        None if rate is None else math.degrees(rate),
        tuple(ignored),
    )


def velocity_body(sp: Setpoint, heading_deg: float) -> tuple[float, float, float]:
    """A velocity setpoint as forward, right, up (m/s) at ``heading_deg``."""
    a, b, down = sp.vector
    if sp.body:
        return a, b, -down
    psi = math.radians(heading_deg)
    north, east = a, b
    forward = north * math.cos(psi) + east * math.sin(psi)
    right = -north * math.sin(psi) + east * math.cos(psi)
    return forward, right, -down


def position_enu(
    sp: Setpoint, here_enu: tuple[float, float, float], heading_deg: float
) -> tuple[float, float, float]:
    """A position setpoint as east, north, up from home (metres)."""
    a, b, down = sp.vector
    if sp.body:  # forward, right, down of the drone
        psi = math.radians(heading_deg)
        north = a * math.cos(psi) - b * math.sin(psi)
        east = a * math.sin(psi) + b * math.cos(psi)
    else:
        north, east = a, b
    if sp.offset:
        e, n, u = here_enu
        return e + east, n + north, u - down
    return east, north, -down
