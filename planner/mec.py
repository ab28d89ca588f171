"""Minimum enclosing circle (the Euclidean 1-centre), exactly, by Welzl's algorithm.

The paper places one lighting drone at the point minimising ``f(X, Y) = max_i ‖(X, Y) − u_i‖``
(its farthest user). That point is the centre of the minimum enclosing circle (MEC) of the
users and ``f`` there is its radius.

How (theory of operation):

1. Shift the points so their bounding box is centred on the origin: circle arithmetic on
   coordinates like 1e6 m would otherwise lose the digits that matter.
2. Keep only the convex-hull vertices (``planner.hull``): the MEC is fixed by at most three
   of them, and a hull of 10,000 random users has a few dozen.
3. Welzl's randomised incremental algorithm, in its iterative form (shuffle with a seeded
   RNG, then the classic triple loop), expected O(m). Its inner "is this point inside?" scan
   is a numpy search for the next point outside the current circle, so a hull with many
   vertices (users on a circle) costs a few vectorised passes, not m Python iterations.
4. Verify against *all* points; a point outside (a hull that Qhull could not build, or
   round-off) joins the support set and step 3 runs again. The reported radius is the
   farthest distance from the centre to any point, so every point is always inside it.

Inside-tests use a tolerance relative to the scene's extent (1e-12 × span), so duplicate and
cocircular points do not make the loops thrash. A collinear triple has no circumcircle; its
circle is the one on its farthest pair.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.hull import as_points, hull_indices

__all__ = ["Circle", "farthest_distance_m", "minimum_enclosing_circle"]

_REL_TOL = 1e-12
_COLLINEAR_TOL = 1e-12
_MAX_ROUNDS = 4  # Welzl runs over a growing support set; one is the rule, more is round-off


@dataclass(frozen=True)
class Circle:
    """A disc in the local plane: ``center`` (x east, y north) in metres, ``radius_m`` ≥ 0."""

    center: tuple[float, float]
    radius_m: float


def farthest_distance_m(center: ArrayLike, points: ArrayLike) -> float:
    """The paper's objective f: the largest distance (m) from ``center`` (x, y) to any point."""
    pts = as_points(points)
    c = np.asarray(center, dtype=np.float64).reshape(2)
    d2 = np.einsum("ij,ij->i", pts - c, pts - c)
    return float(math.sqrt(float(d2.max())))


def minimum_enclosing_circle(points: ArrayLike, *, seed: int = 0) -> Circle:
    """The smallest circle containing every point of ``points`` (shape (n, 2), metres).

    Exact up to floating-point round-off; deterministic for a given ``seed`` (the seed only
    changes the order Welzl visits the hull vertices, never the answer beyond round-off).
    Raises ``planner.hull.PointSetError`` for an empty set or non-finite coordinates.
    """
    pts = as_points(points)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    origin = (lo + hi) / 2.0
    local = pts - origin
    span = float((hi - lo).max())
    tol = _REL_TOL * span if span > 0 else 0.0

    support = local[hull_indices(local)]
    rng = np.random.default_rng(seed)
    for _ in range(_MAX_ROUNDS):
        cx, cy, r = _welzl(support[rng.permutation(len(support))], tol)
        d2 = (local[:, 0] - cx) ** 2 + (local[:, 1] - cy) ** 2
        outside = d2 > (r + tol) ** 2
        if not outside.any():
            break
        # Only reachable through Qhull failure or round-off: grow the support set and redo.
        support = np.unique(np.vstack([support, local[outside]]), axis=0)
    # The farthest distance, so every point is inside whatever round-off did above.
    radius = math.sqrt(float(d2.max()))
    return Circle(center=(float(cx + origin[0]), float(cy + origin[1])), radius_m=radius)


def _welzl(p: NDArray[np.float64], tol: float) -> tuple[float, float, float]:
    """Iterative Welzl over already-shuffled points ``p``; returns (cx, cy, r)."""
    n = len(p)
    xs, ys = p[:, 0], p[:, 1]
    cx, cy, r = float(xs[0]), float(ys[0]), 0.0
    i = _next_outside(xs, ys, cx, cy, r, tol, 1, n)
    while i < n:
        # p[i] lies outside the circle of p[:i]: it is on the boundary of the MEC of p[:i+1].
        px, py = float(xs[i]), float(ys[i])
        cx, cy, r = px, py, 0.0
        j = _next_outside(xs, ys, cx, cy, r, tol, 0, i)
        while j < i:
            qx, qy = float(xs[j]), float(ys[j])
            cx, cy, r = _circle2(px, py, qx, qy)
            k = _next_outside(xs, ys, cx, cy, r, tol, 0, j)
            while k < j:
                cx, cy, r = _circle3(px, py, qx, qy, float(xs[k]), float(ys[k]))
                k = _next_outside(xs, ys, cx, cy, r, tol, k + 1, j)
            j = _next_outside(xs, ys, cx, cy, r, tol, j + 1, i)
        i = _next_outside(xs, ys, cx, cy, r, tol, i + 1, n)
    return cx, cy, r


def _next_outside(
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    cx: float,
    cy: float,
    r: float,
    tol: float,
    start: int,
    stop: int,
) -> int:
    """Index of the first point in ``[start, stop)`` outside circle (cx, cy, r), else ``stop``."""
    if start >= stop:
        return stop
    d2 = (xs[start:stop] - cx) ** 2 + (ys[start:stop] - cy) ** 2
    out = d2 > (r + tol) ** 2
    hit = int(out.argmax())
    return start + hit if out[hit] else stop


def _circle2(ax: float, ay: float, bx: float, by: float) -> tuple[float, float, float]:
    """The circle with segment ab as diameter."""
    cx, cy = (ax + bx) / 2.0, (ay + by) / 2.0
    return cx, cy, max(math.hypot(ax - cx, ay - cy), math.hypot(bx - cx, by - cy))


def _circle3(
    ax: float, ay: float, bx: float, by: float, qx: float, qy: float
) -> tuple[float, float, float]:
    """The circumcircle of a, b, q; for a (nearly) collinear triple, the farthest pair's circle."""
    ux, uy = bx - ax, by - ay
    vx, vy = qx - ax, qy - ay
    cross = ux * vy - uy * vx
    u2, v2 = ux * ux + uy * uy, vx * vx + vy * vy
    if abs(cross) <= _COLLINEAR_TOL * math.sqrt(u2 * v2):
        pairs = [(ax, ay, bx, by), (ax, ay, qx, qy), (bx, by, qx, qy)]
        far = max(pairs, key=lambda s: (s[0] - s[2]) ** 2 + (s[1] - s[3]) ** 2)
        return _circle2(*far)
    d = 2.0 * cross
    ox = (vy * u2 - uy * v2) / d
    oy = (ux * v2 - vx * u2) / d
    cx, cy = ax + ox, ay + oy
    r = max(
        math.hypot(ax - cx, ay - cy), math.hypot(bx - cx, by - cy), math.hypot(qx - cx, qy - cy)
    )
    return cx, cy, r
