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

import numpy as np
from numpy.typing import NDArray

__all__ = ["MIN_CLEARANCE_M", "clear_center"]

MIN_CLEARANCE_M = 0.5
_RING_M = 0.05
_ANGLES = 72

Point = tuple[float, float]


def _clearance(p: Point, people: NDArray[np.float64]) -> float:
    if len(people) == 0:
        return math.inf
    return float(np.min(np.hypot(people[:, 0] - p[0], people[:, 1] - p[1])))


def clear_center(
    center: Point,
    members: Sequence[Point],
    people: Sequence[Point] | NDArray[np.float64],
    max_radius_m: float,
    lit_ok: Callable[[Point], bool] | None = None,
    min_clearance_m: float = MIN_CLEARANCE_M,
    toward: Point | None = None,
) -> tuple[Point, float]:
    """The hover point to use and its clearance (distance to the nearest person).

    ``members`` must stay within ``max_radius_m`` of it; ``lit_ok(point)`` (optional) says
    whether the members are still lit from there (the lux model); among equally good points
    the one nearest ``toward`` (the base: a shorter sortie) is taken.

    The whole grid is judged at once with numpy (a plan of 20,000 users has ~1,000 stations
    to clear); the rule is the ring-by-ring one of the module docstring."""
    crowd = np.asarray(people, dtype=np.float64).reshape(-1, 2)
    here = _clearance(center, crowd)
    if here >= min_clearance_m:
        return center, here
    reach = max_radius_m + 2 * min_clearance_m + _RING_M  # nobody farther can matter
    near = crowd[np.hypot(crowd[:, 0] - center[0], crowd[:, 1] - center[1]) <= reach]
    mem = np.asarray(members, dtype=np.float64).reshape(-1, 2)
    goal = toward if toward is not None else center

    rings = int((max_radius_m + min_clearance_m) / _RING_M) + 1
    ring = np.repeat(np.arange(1, rings + 1), _ANGLES)
    theta = 2 * math.pi * np.tile(np.arange(_ANGLES), rings) / _ANGLES
    r = ring * _RING_M
    px = center[0] + r * np.cos(theta)
    py = center[1] + r * np.sin(theta)
    need = np.max(np.hypot(px[:, None] - mem[None, :, 0], py[:, None] - mem[None, :, 1]), axis=1)
    ok = need <= max_radius_m * (1 - 1e-9)
    if lit_ok is not None:
        for i in np.flatnonzero(ok):
            ok[i] = lit_ok((float(px[i]), float(py[i])))
    if len(near):
        clear = np.min(
            np.hypot(px[:, None] - near[None, :, 0], py[:, None] - near[None, :, 1]), axis=1
        )
    else:
        clear = np.full(len(px), math.inf)
    valid = ok & (clear >= min_clearance_m)
    if valid.any():
        found_at = int(ring[np.flatnonzero(valid)[0]])
        best: tuple[float, float, float, Point] | None = None
        for i in np.flatnonzero(valid & (ring <= found_at + 2)):
            p = (float(px[i]), float(py[i]))
            key = (round(float(need[i]), 9), float(r[i]), round(math.dist(p, goal), 9), p)
            if best is None or key[:3] < best[:3]:
                best = key
        assert best is not None
        return best[3], _clearance(best[3], near)
    fallback: tuple[float, Point] = (here, center)
    candidates = np.flatnonzero(ok)
    if len(candidates):
        j = int(candidates[np.argmax(clear[candidates])])
        if clear[j] > fallback[0]:
            fallback = (float(clear[j]), (float(px[j]), float(py[j])))
    return fallback[1], fallback[0]
