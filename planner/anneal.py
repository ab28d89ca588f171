"""The paper's simulated annealing for one station: minimise f(X, Y) = max_i ‖(X, Y) − u_i‖.

Schedule exactly as the paper: temperature from ``t0`` = 100 down to ``t_end`` = 0.01 by a factor
``cooling`` = 0.99 per level (917 levels), ``inner_loops`` = 100 proposals per level, Metropolis
acceptance (a worse point is taken with probability exp(−Δf/T), Δf in metres). The best point
ever visited is kept and returned; the trace records, per level, (T, current f, best f).

Neighbourhood: a fixed Gaussian step, σ = ``STEP_FRACTION`` × the scene's span (largest
bounding-box side), from the mean of the users. This family was measured
(``docs/models.md#annealing``) at a 0.01–0.1 % gap to the exact optimum, whereas a step shrinking
with T (σ ∝ T/T0) stalls at gaps of 5–10 % because T is in metres and, on a small scene, collapses
long before the walk is near the centre. ``STEP_FRACTION`` = 0.01 rather than the 0.1 measured
there: 91,700 proposals are plenty for a small step to cross the scene in the hot phase, and the
cold phase then lands closer to the optimum. Measured here (8 seeds per cell, uniform users,
mean/max gap in %):

    ==========  =================  =================  ===================
    step        2 m scene          20 m scene         2 km scene
    ==========  =================  =================  ===================
    0.1 × span  0.01–0.04 / 0.14   0.01–0.04 / 0.13   0.006–0.02 / 0.05
    0.03        0.005–0.02 / 0.06  0.004–0.01 / 0.03  0.002–0.007 / 0.03
    0.01        0.002–0.01 / 0.04  0.001–0.004 / 0.01  0.0005–0.003 / 0.01
    ==========  =================  =================  ===================

(n = 10, 50, 200 and 2,000 users in each cell; the spread is over n.)

Why it is fast although the schedule is unchanged (theory of operation):

* **Hull only.** The farthest user from any point is a convex-hull vertex, so f is evaluated
  on the hull (a few dozen points) instead of all n users, exactly.
* **Farthest-point Voronoi walk.** ``|c − p_j|² = |c|² + (|p_j|² − 2 p_j·c)``: f² is |c|²
  plus the upper envelope of one plane per hull vertex. The planes adjacent on that envelope
  (the farthest-point Delaunay triangulation: the upper hull of the lifted points
  (p, |p|²)) are known up front, so the farthest vertex of a proposal is found by walking from
  the current farthest vertex to better neighbours — about five planes instead of all of them.
  Local optimality on the envelope is global because its cells are convex.
* **Early rejection.** A proposal's distance to the current farthest vertex is already a
  lower bound of its f; if even that is worse than the Metropolis threshold, the proposal is
  rejected without the walk (it could not have been accepted, nor be a new best).
* **Hot levels in one go.** f is 1-Lipschitz (|f(c + δ) − f(c)| ≤ |δ|), so a step shorter
  than its threshold is accepted whatever f does. When all 100 steps of a level are that
  short (early, hot levels), the level's path is a cumulative sum and its f values, farthest
  vertices and best point come from one numpy expression over the hull.
* **Per-level random numbers.** Each level draws its 100 Gaussian steps and 100 uniforms in
  one numpy call and turns the uniforms into thresholds ``−T·ln u`` (accept iff Δf < that),
  so the inner loop is a tight loop of float arithmetic on Python scalars.

The random stream (per level: ``normal(size=(inner, 2))`` then ``random(inner)``) is part of the
contract: a per-iteration numpy implementation drawing the same numbers (``bench/planner.py``)
visits the same points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, QhullError

from planner.hull import as_points, hull_indices
from planner.mec import farthest_distance_m

__all__ = ["STEP_FRACTION", "AnnealResult", "anneal", "temperature_levels"]

STEP_FRACTION = 0.01
_MAX_VECTOR_HULL = 256  # beyond this many hull vertices the envelope walk beats a full scan


@dataclass(frozen=True)
class AnnealResult:
    """Best centre found (m), its objective f (m) over all users, and the convergence trace.

    ``trace`` has one ``(temperature, current_f_m, best_f_m)`` per temperature level;
    ``evaluations`` is the number of proposals scored (levels × inner loops).
    """

    center: tuple[float, float]
    radius_m: float
    trace: tuple[tuple[float, float, float], ...]
    evaluations: int


def temperature_levels(t0: float, t_end: float, cooling: float) -> list[float]:
    """The temperatures of the schedule: t0, t0·cooling, … while still above ``t_end``."""
    if not (t0 > 0 and t_end > 0 and 0 < cooling < 1):
        raise ValueError(f"bad schedule: t0={t0}, t_end={t_end}, cooling={cooling}")
    levels, t = [], t0
    while t > t_end:
        levels.append(t)
        t *= cooling
    return levels


def step_sigma_m(points: NDArray[np.float64]) -> float:
    """The Gaussian step's standard deviation (m) for this scene."""
    span = float(np.ptp(points, axis=0).max())
    return STEP_FRACTION * span if span > 0 else 1.0


def anneal(
    points: ArrayLike,
    *,
    seed: int = 0,
    t0: float = 100.0,
    t_end: float = 0.01,
    cooling: float = 0.99,
    inner_loops: int = 100,
) -> AnnealResult:
    """Simulated annealing of the paper on ``points`` (shape (n, 2), m); deterministic per seed."""
    pts = as_points(points)
    origin = pts.mean(axis=0)  # start point, and the frame origin for well-scaled arithmetic
    local = pts - origin
    env = _Envelope.of(local[hull_indices(local)])
    farthest, planes = env.farthest, env.planes
    sigma = step_sigma_m(pts)
    rng = np.random.default_rng(seed)

    x = y = 0.0
    v, j = farthest(x, y, 0)
    f_cur = math.sqrt(max(v, 0.0))
    best = (x, y, f_cur)
    trace: list[tuple[float, float, float]] = []
    levels = temperature_levels(t0, t_end, cooling)
    for t in levels:
        steps = rng.normal(size=(inner_loops, 2)) * sigma
        with np.errstate(divide="ignore"):
            thresholds = -t * np.log(rng.random(inner_loops))
        # f is 1-Lipschitz, so a step shorter than its threshold is accepted whatever f does;
        # a hot level where every step is that short is one numpy walk.
        short = np.hypot(steps[:, 0], steps[:, 1]) < thresholds * (1.0 - 1e-9)  # round-off margin
        if env.vectorised and bool(short.all()):
            px, py, f_run, far = env.walk(x, y, steps)
            i = int(f_run.argmin())
            if f_run[i] < best[2]:
                best = (float(px[i]), float(py[i]), float(f_run[i]))
            x, y, f_cur, j = float(px[-1]), float(py[-1]), float(f_run[-1]), int(far[-1])
            trace.append((t, f_cur, best[2]))
            continue
        for (dx, dy), thr in zip(steps.tolist(), thresholds.tolist(), strict=True):
            nx, ny = x + dx, y + dy
            r2 = nx * nx + ny * ny
            w, ax, ay = planes[j]
            # Distance to the current farthest vertex: a lower bound of the proposal's f.
            if math.sqrt(max(r2 + w - ax * nx - ay * ny, 0.0)) - f_cur >= thr:
                continue
            v, nj = farthest(nx, ny, j)
            f_new = math.sqrt(max(r2 + v, 0.0))
            if f_new - f_cur < thr:
                x, y, f_cur, j = nx, ny, f_new, nj
                if f_cur < best[2]:
                    best = (x, y, f_cur)
        trace.append((t, f_cur, best[2]))

    center = (float(best[0] + origin[0]), float(best[1] + origin[1]))
    return AnnealResult(
        center=center,
        radius_m=farthest_distance_m(center, pts),
        trace=tuple(trace),
        evaluations=len(levels) * inner_loops,
    )


@dataclass(frozen=True)
class _Envelope:
    """``f(c)² − |c|²`` as the upper envelope of one plane ``|p|² − 2 p·c`` per hull vertex p.

    ``planes`` holds (|p|², 2·p_x, 2·p_y) per vertex, ``neighbours`` the envelope adjacency
    (farthest-point Delaunay edges), the arrays the same planes for numpy.
    """

    planes: list[tuple[float, float, float]]
    neighbours: list[tuple[int, ...]]
    w: NDArray[np.float64]
    ax: NDArray[np.float64]
    ay: NDArray[np.float64]

    @classmethod
    def of(cls, hull: NDArray[np.float64]) -> _Envelope:
        planes = [(float(px * px + py * py), 2.0 * float(px), 2.0 * float(py)) for px, py in hull]
        w, ax, ay = (np.array(col) for col in zip(*planes, strict=True))
        return cls(planes, _envelope_neighbours(hull), w, ax, ay)

    @property
    def vectorised(self) -> bool:
        """Whether whole-level numpy walks pay off (a scan of every vertex per point)."""
        return len(self.planes) <= _MAX_VECTOR_HULL

    def farthest(self, x: float, y: float, j: int) -> tuple[float, int]:
        """(max_k |p_k|² − 2 p_k·c, k) at c = (x, y), walking the envelope from vertex j."""
        planes, neighbours = self.planes, self.neighbours
        w, ax, ay = planes[j]
        v = w - ax * x - ay * y
        while True:
            best_k = -1
            for k in neighbours[j]:
                w, ax, ay = planes[k]
                vk = w - ax * x - ay * y
                if vk > v:
                    v, best_k = vk, k
            if best_k < 0:
                return v, j
            j = best_k

    def walk(
        self, x: float, y: float, steps: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
        """Every point of the walk from (x, y) by ``steps``: (x's, y's, f's, farthest vertex).

        The same float operations in the same order as the scalar loop, so the same numbers.
        """
        px = np.cumsum(np.concatenate(([x], steps[:, 0])))[1:]
        py = np.cumsum(np.concatenate(([y], steps[:, 1])))[1:]
        vals = self.w[None, :] - self.ax[None, :] * px[:, None] - self.ay[None, :] * py[:, None]
        far = vals.argmax(axis=1)
        f = np.sqrt(np.maximum(px * px + py * py + vals[np.arange(len(px)), far], 0.0))
        return px, py, f, far


def _envelope_neighbours(hull: NDArray[np.float64]) -> list[tuple[int, ...]]:
    """Per hull vertex, a superset of its neighbours in the farthest-point Voronoi diagram.

    Edges of the upper hull of the lifted points (p, |p|²); where Qhull cannot build it (≤ 3
    vertices, all cocircular, collinear), every vertex neighbours every other, which is slower
    but still exact.
    """
    m = len(hull)
    everyone = [tuple(k for k in range(m) if k != i) for i in range(m)]
    if m <= 3:
        return everyone
    lifted = np.column_stack([hull, (hull**2).sum(axis=1)])
    try:
        h3 = ConvexHull(lifted)
    except (QhullError, ValueError):
        return everyone
    # Outward normal pointing up (or nearly vertical, to stay a superset under round-off).
    upper = h3.simplices[h3.equations[:, 2] > -1e-9]
    adj: list[set[int]] = [set() for _ in range(m)]
    for a, b, c in upper.tolist():
        adj[a].update((b, c))
        adj[b].update((a, c))
        adj[c].update((a, b))
    if any(not s for s in adj):
        return everyone
    return [tuple(sorted(s)) for s in adj]
