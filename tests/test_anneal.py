"""The paper's simulated annealing: schedule, determinism, and gap to the exact optimum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.anneal import anneal, step_sigma_m, temperature_levels
from planner.mec import farthest_distance_m, minimum_enclosing_circle

pytestmark = pytest.mark.core


def _straightforward(points: np.ndarray, seed: int, t_end: float) -> tuple[float, list]:
    """The textbook loop: f over all points with numpy each iteration, same random stream."""
    rng = np.random.default_rng(seed)
    sigma = step_sigma_m(points)
    c = points.mean(axis=0)
    f_cur = farthest_distance_m(c, points)
    best = f_cur
    trace = []
    for t in temperature_levels(100.0, t_end, 0.99):
        steps = rng.normal(size=(100, 2)) * sigma
        u = rng.random(100)
        for k in range(100):
            cand = c + steps[k]
            f_new = farthest_distance_m(cand, points)
            delta = f_new - f_cur
            if delta <= 0 or u[k] < math.exp(-delta / t):
                c, f_cur = cand, f_new
                best = min(best, f_cur)
        trace.append((t, f_cur, best))
    return best, trace


def test_schedule_has_917_levels() -> None:
    levels = temperature_levels(100.0, 0.01, 0.99)
    assert len(levels) == 917
    assert levels[0] == 100.0 and levels[-1] > 0.01 and levels[-1] * 0.99 <= 0.01


@pytest.mark.parametrize(
    ("n", "side", "seed"), [(10, 2.0, 0), (50, 20.0, 1), (200, 20.0, 2), (2000, 200.0, 3)]
)
def test_within_a_tenth_of_a_percent_of_exact(n: int, side: float, seed: int) -> None:
    pts = np.random.default_rng(seed).uniform(0, side, size=(n, 2))
    exact = minimum_enclosing_circle(pts).radius_m
    res = anneal(pts, seed=seed)
    assert len(res.trace) == 917
    assert res.evaluations == 91_700
    assert exact <= res.radius_m <= exact * 1.001
    assert res.radius_m == pytest.approx(farthest_distance_m(res.center, pts), rel=1e-12)


def test_deterministic_per_seed() -> None:
    pts = np.random.default_rng(5).normal(0, 4, size=(300, 2))
    a, b = anneal(pts, seed=7), anneal(pts, seed=7)
    assert a == b
    assert anneal(pts, seed=8).trace != a.trace


def test_trace_is_consistent() -> None:
    pts = np.random.default_rng(6).uniform(0, 10, size=(100, 2))
    res = anneal(pts, seed=1)
    temps = [t for t, _, _ in res.trace]
    assert temps == temperature_levels(100.0, 0.01, 0.99)
    best = [b for _, _, b in res.trace]
    assert all(b2 <= b1 for b1, b2 in zip(best, best[1:], strict=False))
    assert all(b <= cur + 1e-12 for _, cur, b in res.trace)
    assert best[-1] == pytest.approx(res.radius_m, rel=1e-9)
    # Hot start: the walk wanders (current far above best); cold end: it has settled.
    assert res.trace[0][1] > res.trace[-1][1]


@pytest.mark.parametrize("kind", ["uniform", "cocircular", "collinear", "duplicates", "triangle"])
def test_same_walk_as_the_straightforward_loop(kind: str) -> None:
    rng = np.random.default_rng(9)
    if kind == "uniform":
        pts = rng.uniform(0, 10, size=(150, 2))
    elif kind == "cocircular":
        a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        pts = np.column_stack([3 * np.cos(a), 3 * np.sin(a)])
    elif kind == "collinear":
        pts = np.column_stack([np.linspace(0, 5, 30), np.linspace(1, 3, 30)])
    elif kind == "duplicates":
        pts = np.repeat(rng.uniform(0, 4, size=(5, 2)), 6, axis=0)
    else:
        pts = np.array([[0.0, 0.0], [4.0, 0.0], [1.0, 3.0]])
    best, trace = _straightforward(pts, seed=3, t_end=1.0)
    res = anneal(pts, seed=3, t_end=1.0)
    assert len(res.trace) == len(trace)
    assert res.radius_m == pytest.approx(best, rel=1e-9)
    for (t1, c1, b1), (t2, c2, b2) in zip(res.trace, trace, strict=True):
        assert t1 == t2
        assert c1 == pytest.approx(c2, rel=1e-9)
        assert b1 == pytest.approx(b2, rel=1e-9)


def test_degenerate_sets() -> None:
    one = anneal([[2.0, 3.0]])
    assert one.radius_m == 0.0  # starts on the point, and the best is kept
    two = anneal([[0.0, 0.0], [2.0, 0.0]])
    assert two.radius_m == pytest.approx(1.0, rel=1e-3)


def test_huge_coordinates() -> None:
    pts = np.random.default_rng(10).uniform(0, 20, size=(50, 2)) + [5.0e6, -3.0e6]
    exact = minimum_enclosing_circle(pts).radius_m
    assert anneal(pts).radius_m <= exact * 1.001
