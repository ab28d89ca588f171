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

__all__ = [
    "CURVE_RADIUS_M",
    "REACHED_CM",
    "Leg",
    "arc_plan",
    "circle_legs",
    "lamp_command",
    "move_legs",
    "speed_cm_s",
    "yaw_legs",
]

REACHED_CM = round(ACCEPT_RADIUS_M * 100)
CURVE_RADIUS_M = (0.5, 10.0)  # the SDK refuses a `curve` whose arc radius is outside this
CURVE_CHORD_MAX_M = 5.0  # each `curve` point within ±500 cm: keep every chord under 5 m
CURVE_SPEED_CM_S = (10, 60)
CURVE_MID_MIN_M = 0.3  # the mid point clear of the SDK's ±20 cm "too short" box


@dataclass(frozen=True)
class Leg:
    """One SDK command and what it does to the pose: world metres and degrees clockwise."""

    text: str
    delta_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_delta_deg: float = 0.0


def move_legs(
    delta_enu_m: tuple[float, float, float],
    yaw_deg: float,
    speed_mps: float,
    *,
    witness_cm: int = 0,
    restore: bool = False,
) -> list[Leg]:
    """The SDK commands that fly a world displacement from heading ``yaw_deg``; on plain
    firmware ``witness_cm`` gives each level ``go`` a height witness (:func:`planner.legs.moves`,
    ``docs/tello-link.md#the-height-witness``), ``restore`` ends it at the leg's height."""
    east, north, up = delta_enu_m
    psi = math.radians(yaw_deg)
    forward = east * math.sin(psi) + north * math.cos(psi)
    left = -east * math.cos(psi) + north * math.sin(psi)
    x, y, z = round(forward * 100), round(left * 100), round(up * 100)
    legs = []
    flown = moves(x, y, z, speed_cm_s(speed_mps), reached_cm=REACHED_CM, witness_cm=witness_cm,
                  restore=restore)  # fmt: skip
    for mv in flown:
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


def arc_plan(radius_m: float, turns: float) -> tuple[int, float]:
    """How many ``curve`` arcs fly ``turns`` turns of radius ``radius_m``, and each arc's
    angle (radians): at most a half turn each (three points define the circle), and each
    chord within the SDK's ±5 m."""
    total = 2 * math.pi * turns
    widest = min(math.pi, 2 * math.asin(min(1.0, CURVE_CHORD_MAX_M / (2 * radius_m))))
    count = max(1, math.ceil(total / widest - 1e-9))
    return count, total / count


def circle_legs(
    start_m: tuple[float, float],
    centre_m: tuple[float, float],
    turns: float,
    clockwise: bool,
    yaw_deg: float,
    speed_mps: float,
) -> list[Leg]:
    """``curve`` commands that fly ``turns`` turns round ``centre_m`` from ``start_m`` (on
    the circle), level, seen from above clockwise or not; world metres east, north.

    Each arc is planned from where the previous one's rounded centimetres end, so the
    rounding does not add up round the circle.
    """
    radius = math.dist(start_m, centre_m)
    count, step = arc_plan(radius, turns)
    sign = -1.0 if clockwise else 1.0  # maths angles grow anticlockwise
    a0 = math.atan2(start_m[1] - centre_m[1], start_m[0] - centre_m[0])
    psi = math.radians(yaw_deg)
    speed = round(min(CURVE_SPEED_CM_S[1], max(CURVE_SPEED_CM_S[0], speed_mps * 100)))
    here = start_m
    legs = []

    def body_cm(east: float, north: float) -> tuple[int, int]:
        return (round((east * math.sin(psi) + north * math.cos(psi)) * 100),
                round((-east * math.cos(psi) + north * math.sin(psi)) * 100))  # fmt: skip

    for k in range(count):
        points = []
        for f in (0.5, 1.0):
            a = a0 + sign * (k + f) * step
            e = centre_m[0] + radius * math.cos(a) - here[0]
            n = centre_m[1] + radius * math.sin(a) - here[1]
            points.append(body_cm(e, n))
        (x1, y1), (x2, y2) = points
        de, dn = body_to_world_m(x2 / 100, y2 / 100, yaw_deg)
        legs.append(Leg(f"curve {x1} {y1} 0 {x2} {y2} 0 {speed}", (de, dn, 0.0)))
        here = (here[0] + de, here[1] + dn)
    return legs
