"""Mission legs → Tello SDK strings, within the SDK's ranges (pure functions).

A leg is a displacement in the world frame (metres east, north, up). A Tello only moves in
its body frame, so the leg is rotated by the heading the bridge tracks (``yaw_deg``,
clockwise from north, :mod:`planner.tello` conventions) into x forward, y left, z up in
centimetres, and handed to the one translator the flight text uses too
(:func:`planner.legs.moves`: splitting to ±500 cm, the dead-band rule). The bridge flies
closed loop on a position estimate, so a leg within :data:`REACHED_CM` on every axis (the
mission acceptance radius) counts as reached and is not flown; a longer one the SDK would
refuse as too short is flown out past the minimum and back. A heading change becomes
``cw``/``ccw`` the short way round.

Each :class:`Leg` carries the world displacement its command flies, so the vehicle can move
its position estimate when the drone answers ``ok`` (:mod:`bridge.vehicle`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planner.legs import lamp_command, moves, speed_cm_s
from planner.mission import ACCEPT_RADIUS_M
from planner.tello import body_to_world_m

__all__ = ["REACHED_CM", "Leg", "lamp_command", "move_legs", "speed_cm_s", "yaw_legs"]

REACHED_CM = round(ACCEPT_RADIUS_M * 100)


@dataclass(frozen=True)
class Leg:
    """One SDK command and what it does to the pose: world metres and degrees clockwise."""

    text: str
    delta_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_delta_deg: float = 0.0


def move_legs(
    delta_enu_m: tuple[float, float, float], yaw_deg: float, speed_mps: float
) -> list[Leg]:
    """The SDK commands that fly a world displacement from heading ``yaw_deg``."""
    east, north, up = delta_enu_m
    psi = math.radians(yaw_deg)
    forward = east * math.sin(psi) + north * math.cos(psi)
    left = -east * math.cos(psi) + north * math.sin(psi)
    x, y, z = round(forward * 100), round(left * 100), round(up * 100)
    legs = []
    for mv in moves(x, y, z, speed_cm_s(speed_mps), reached_cm=REACHED_CM):
        dx, dy, dz = mv.body_cm
        de, dn = body_to_world_m(dx / 100, dy / 100, yaw_deg) if (dx or dy) else (0.0, 0.0)
        legs.append(Leg(mv.text, (de, dn, dz / 100)))
    return legs


def yaw_legs(yaw_deg: float, target_deg: float) -> list[Leg]:
    """Turn from ``yaw_deg`` to ``target_deg`` the short way (nothing under 1°)."""
    turn = (target_deg - yaw_deg + 180.0) % 360.0 - 180.0
    degrees = round(abs(turn))
    if degrees < 1:
        return []
    word = "cw" if turn > 0 else "ccw"
    return [Leg(f"{word} {degrees}", yaw_delta_deg=degrees if turn > 0 else -degrees)]
