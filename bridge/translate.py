"""Mission legs → Tello SDK strings, within the SDK's ranges (pure functions).

A leg is a displacement in the world frame (metres east, north, up). A Tello only moves in
its body frame, so the leg is rotated by the heading the bridge tracks (``yaw_deg``,
clockwise from north, :mod:`planner.tello` conventions) into ``go x y z speed`` with x forward,
y left, z up in centimetres. The SDK limits each axis to ±500 cm and refuses a ``go`` whose
three axes all lie within ±20 cm, so a long leg is cut into equal pieces (cumulative rounding:
the pieces add up to the leg to the centimetre) and a leg shorter than 20 cm on every axis is
not flown (it is inside any acceptance radius). A purely vertical leg becomes ``up``/``down``
(20–500 cm each); a heading change becomes ``cw``/``ccw`` the short way round.

Each :class:`Leg` carries the world displacement its command flies, so the vehicle can move
its position estimate when the drone answers ``ok`` (:mod:`bridge.vehicle`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planner.tello import (
    GO_DEADBAND_CM,
    GO_MAX_CM,
    MOVE_MAX_CM,
    MOVE_MIN_CM,
    SPEED_MAX_CM_S,
    SPEED_MIN_CM_S,
    body_to_world_m,
    parse_command,
)

__all__ = ["Leg", "lamp_command", "move_legs", "speed_cm_s", "yaw_legs"]


@dataclass(frozen=True)
class Leg:
    """One SDK command and what it does to the pose: world metres and degrees clockwise."""

    text: str
    delta_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_delta_deg: float = 0.0


def speed_cm_s(speed_mps: float) -> int:
    """A speed in m/s as the SDK's 10–100 cm/s."""
    return max(SPEED_MIN_CM_S, min(SPEED_MAX_CM_S, round(speed_mps * 100)))


def _pieces(total: tuple[int, ...], limit: int) -> list[tuple[int, ...]]:
    n = max(1, math.ceil(max(abs(v) for v in total) / limit))
    out, prev = [], (0,) * len(total)
    for i in range(1, n + 1):
        point = tuple(round(v * i / n) for v in total)
        out.append(tuple(p - q for p, q in zip(point, prev, strict=True)))
        prev = point
    return out


def move_legs(
    delta_enu_m: tuple[float, float, float], yaw_deg: float, speed_mps: float
) -> list[Leg]:
    """The SDK commands that fly a world displacement from heading ``yaw_deg``."""
    east, north, up = delta_enu_m
    psi = math.radians(yaw_deg)
    forward = east * math.sin(psi) + north * math.cos(psi)
    left = -east * math.cos(psi) + north * math.sin(psi)
    x, y, z = round(forward * 100), round(left * 100), round(up * 100)
    legs: list[Leg] = []
    if x == 0 and y == 0:
        if abs(z) < MOVE_MIN_CM:
            return []
        for (dz,) in _pieces((z,), MOVE_MAX_CM):
            word = "up" if dz > 0 else "down"
            legs.append(Leg(f"{word} {abs(dz)}", (0.0, 0.0, dz / 100)))
        return legs
    speed = speed_cm_s(speed_mps)
    for dx, dy, dz in _pieces((x, y, z), GO_MAX_CM):
        if all(abs(v) <= GO_DEADBAND_CM for v in (dx, dy, dz)):
            continue
        de, dn = body_to_world_m(dx / 100, dy / 100, yaw_deg)
        legs.append(Leg(f"go {dx} {dy} {dz} {speed}", (de, dn, dz / 100)))
    for leg in legs:
        parse_command(leg.text)  # never hand the drone a string it would refuse
    return legs


def yaw_legs(yaw_deg: float, target_deg: float) -> list[Leg]:
    """Turn from ``yaw_deg`` to ``target_deg`` the short way (nothing under 1°)."""
    turn = (target_deg - yaw_deg + 180.0) % 360.0 - 180.0
    degrees = round(abs(turn))
    if degrees < 1:
        return []
    word = "cw" if turn > 0 else "ccw"
    return [Leg(f"{word} {degrees}", yaw_delta_deg=degrees if turn > 0 else -degrees)]


def lamp_command(on: bool, level: int = 255) -> str:
    """The RoboMaster TT top LED as a white lamp: ``EXT led r g b``."""
    v = max(0, min(255, int(level))) if on else 0
    return f"EXT led {v} {v} {v}"
