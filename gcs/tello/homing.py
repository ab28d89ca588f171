"""Where a flying drone is relative to its takeoff spot, from the moves it completed, and the
legs that bring it back (sans-I/O, pure).

The flight text flies relative moves from each drone's pad, and a pad is where the plan put a
drone on the ground, clear of the people it lights. A landing forced in flight (battery below
``battery_check``, Ctrl-C, ``on-lost land-all``, a refused move, the end of the text) therefore
goes home first when the drone can still fly: its pose is known (every move since takeoff
completed and was of a kind whose displacement is known) and its battery is above
HOME_MIN_BATTERY_PCT. Otherwise it lands where it is. ``docs/security.md#safe-landings``.

Frames as :mod:`planner.tello`: east, north, up in metres from the takeoff spot; heading
clockwise from the heading at takeoff (the plan's drones take off facing north).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from planner.legs import moves, speed_cm_s
from planner.tello import TAKEOFF_HEIGHT_M, SdkCommand, body_to_world_m

__all__ = ["HOME_MIN_BATTERY_PCT", "Pose", "after", "legs_home"]

HOME_MIN_BATTERY_PCT = 15.0  # above the Tello's own 10 % auto-land, with a margin for the way
HOME_SPEED_MPS = 0.7
AT_HOME_M = 0.3  # closer than this horizontally: land where it is


@dataclass(frozen=True)
class Pose:
    east_m: float = 0.0
    north_m: float = 0.0
    up_m: float = 0.0
    yaw_deg: float = 0.0

    @property
    def from_home_m(self) -> float:
        return math.hypot(self.east_m, self.north_m)


def _moved(pose: Pose, forward_cm: float, left_cm: float, up_cm: float) -> Pose:
    de, dn = body_to_world_m(forward_cm / 100, left_cm / 100, pose.yaw_deg)
    return replace(pose, east_m=pose.east_m + de, north_m=pose.north_m + dn,
                   up_m=pose.up_m + up_cm / 100)  # fmt: skip


_BODY = {"forward": (1, 0, 0), "back": (-1, 0, 0), "left": (0, 1, 0), "right": (0, -1, 0),
         "up": (0, 0, 1), "down": (0, 0, -1)}  # fmt: skip


def after(pose: Pose | None, cmd: SdkCommand) -> Pose | None:
    """The pose once ``cmd`` completed; None when it cannot be known (pad-relative moves,
    flips, an unknown pose before)."""
    word = cmd.word
    if word in ("takeoff", "throwfly"):
        return Pose(up_m=TAKEOFF_HEIGHT_M)
    if pose is None:
        return None
    if word in _BODY:
        f, left, u = _BODY[word]
        x = float(cmd.args[0])
        return _moved(pose, f * x, left * x, u * x)
    if word in ("cw", "ccw"):
        turn = float(cmd.args[0]) * (1 if word == "cw" else -1)
        return replace(pose, yaw_deg=(pose.yaw_deg + turn + 180.0) % 360.0 - 180.0)
    if word == "go" and len(cmd.args) == 4:  # not `go x y z speed mN` (pad frame)
        x, y, z = (float(v) for v in cmd.args[:3])
        return _moved(pose, x, y, z)
    if word == "curve" and len(cmd.args) == 7:
        x, y, z = (float(v) for v in cmd.args[3:6])
        return _moved(pose, x, y, z)
    if word in ("jump", "flip", "curve", "go"):
        return None
    return pose  # reads, sets, EXT, stop: no motion


def legs_home(pose: Pose, witness_cm: int = 0) -> list[str]:
    """The SDK commands that fly back over the takeoff spot at the current height (none when
    already within AT_HOME_M); ``witness_cm`` (plain firmware) gives each level ``go`` its
    height witness (``docs/tello-link.md#the-height-witness``): the landing after takes it."""
    if pose.from_home_m < AT_HOME_M:
        return []
    psi = math.radians(pose.yaw_deg)
    east, north = -pose.east_m, -pose.north_m
    forward = east * math.sin(psi) + north * math.cos(psi)
    left = -east * math.cos(psi) + north * math.sin(psi)
    return [mv.text for mv in moves(round(forward * 100), round(left * 100), 0,
                                    speed_cm_s(HOME_SPEED_MPS), witness_cm=witness_cm)]  # fmt: skip
