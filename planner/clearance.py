"""Keep each station's hover point clear of the people under it (pure, no I/O).

A station is placed to light its users, so its centre is, by construction, close to them: a
single user's station hovers right above that user. A drone that lands where it hovers (its
link lost: the Tello lands itself after 15 s; its bridge killed) then lands on someone. So the
centre is moved, where the cover allows, to a point at least MIN_CLEARANCE_M horizontally from
*every* user of the scene, keeping every member within the disc the highest allowed hover
lights (``h_hi · tan α``), and, with the lux model, every member's target met. Among such
points the one needing the smallest lit radius is taken (the lowest, brightest hover), then
the one nearest the original centre. Where no such point exists the best clearance found is
kept and reported (``Station.clearance_m``; ``skylamp plan`` names it). See
``docs/security.md#station-clearance``.

The search is a fixed polar grid around the original centre (deterministic, 0.05 m rings, 72
angles), plenty at the metre scale of a Tello station; it stops two rings past the first
clear point, since the lit radius needed only grows farther out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

__all__ = ["MIN_CLEARANCE_M", "clear_center"]

MIN_CLEARANCE_M = 0.5
_RING_M = 0.05
_ANGLES = 72

Point = tuple[float, float]


def _clearance(p: Point, people: Sequence[Point]) -> float:
    return min((math.hypot(p[0] - x, p[1] - y) for x, y in people), default=math.inf)


def clear_center(
    center: Point,
    members: Sequence[Point],
    people: Sequence[Point],
    max_radius_m: float,
    lit_ok: Callable[[Point], bool] | None = None,
    min_clearance_m: float = MIN_CLEARANCE_M,
    toward: Point | None = None,
) -> tuple[Point, float]:
    """The hover point to use and its clearance (distance to the nearest person).

    ``members`` must stay within ``max_radius_m`` of it; ``lit_ok(point)`` (optional) says
    whether the members are still lit from there (the lux model); among equally good points
    the one nearest ``toward`` (the base: a shorter sortie) is taken."""
    here = _clearance(center, people)
    if here >= min_clearance_m:
        return center, here
    reach = max_radius_m + 2 * min_clearance_m + _RING_M  # nobody farther can matter
    people = [q for q in people if math.hypot(q[0] - center[0], q[1] - center[1]) <= reach]

    def farthest(p: Point) -> float:
        return max(math.hypot(p[0] - x, p[1] - y) for x, y in members)

    goal = toward if toward is not None else center
    best: tuple[float, float, float, Point] | None = None  # (radius, move, to goal, point)
    fallback: tuple[float, Point] = (here, center)
    rings = int((max_radius_m + min_clearance_m) / _RING_M) + 1
    found_at = None
    for k in range(1, rings + 1):
        if found_at is not None and k > found_at + 2:
            break  # the lit radius needed only grows farther out
        r = k * _RING_M
        for a in range(_ANGLES):
            t = 2 * math.pi * a / _ANGLES
            p = (center[0] + r * math.cos(t), center[1] + r * math.sin(t))
            need = farthest(p)
            if need > max_radius_m * (1 - 1e-9) or (lit_ok is not None and not lit_ok(p)):
                continue
            clear = _clearance(p, people)
            if clear >= min_clearance_m:
                key = (round(need, 9), r, round(math.dist(p, goal), 9), p)
                if best is None or key[:3] < best[:3]:
                    best = key
                found_at = k if found_at is None else found_at
            elif clear > fallback[0]:
                fallback = (clear, p)
    if best is not None:
        return best[3], _clearance(best[3], people)
    return fallback[1], fallback[0]
