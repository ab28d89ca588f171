"""Welzl's minimum enclosing circle against brute force over all pairs and triples."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from planner.errors import SkylampError
from planner.mec import Circle, farthest_distance_m, minimum_enclosing_circle

pytestmark = pytest.mark.core


def _brute_force_radius(pts: np.ndarray) -> float:
    """Smallest circle through 1, 2 (diameter) or 3 points (circumcircle) enclosing all."""
    best = math.inf
    cands: list[tuple[float, float]] = [tuple(p) for p in pts]
    for a, b in itertools.combinations(pts, 2):
        cands.append(((a[0] + b[0]) / 2, (a[1] + b[1]) / 2))
    for a, b, c in itertools.combinations(pts, 3):
        d = 2 * (a[0] * (b[1] - c[1]) + b[0] * (c[1] - a[1]) + c[0] * (a[1] - b[1]))
        if abs(d) < 1e-12:
            continue
        ux = ((a @ a) * (b[1] - c[1]) + (b @ b) * (c[1] - a[1]) + (c @ c) * (a[1] - b[1])) / d
        uy = ((a @ a) * (c[0] - b[0]) + (b @ b) * (a[0] - c[0]) + (c @ c) * (b[0] - a[0])) / d
        cands.append((ux, uy))
    for c in cands:
        r = float(np.sqrt(((pts - c) ** 2).sum(axis=1)).max())
        best = min(best, r)
    assert best < math.inf
    return best


def _assert_encloses(circle: Circle, pts: np.ndarray) -> None:
    d = np.sqrt(((pts - np.asarray(circle.center)) ** 2).sum(axis=1))
    assert d.max() <= circle.radius_m * (1 + 1e-12) + 1e-12


@pytest.mark.parametrize("n", [3, 4, 5, 7, 10, 15, 20, 30])
def test_matches_brute_force_on_random_sets(n: int) -> None:
    rng = np.random.default_rng(1000 + n)
    for trial in range(25):
        if trial % 3 == 0:
            pts = rng.uniform(-10, 10, size=(n, 2))
        elif trial % 3 == 1:
            pts = rng.normal(0, 3, size=(n, 2))
        else:  # integer grid: many duplicates, collinear and cocircular points
            pts = rng.integers(0, 4, size=(n, 2)).astype(float)
        c = minimum_enclosing_circle(pts, seed=trial)
        _assert_encloses(c, pts)
        assert c.radius_m == pytest.approx(_brute_force_radius(pts), rel=1e-9, abs=1e-12)


def test_radius_equals_objective_at_centre() -> None:
    pts = np.random.default_rng(3).uniform(0, 50, size=(200, 2))
    c = minimum_enclosing_circle(pts)
    assert farthest_distance_m(c.center, pts) == pytest.approx(c.radius_m, rel=1e-12)
    # Any other centre is worse: the MEC centre minimises f.
    for dx, dy in [(0.01, 0), (0, -0.01), (0.02, 0.02)]:
        moved = (c.center[0] + dx, c.center[1] + dy)
        assert farthest_distance_m(moved, pts) > c.radius_m


def test_one_point() -> None:
    c = minimum_enclosing_circle([[3.5, -2.0]])
    assert c == Circle(center=(3.5, -2.0), radius_m=0.0)


def test_two_points() -> None:
    c = minimum_enclosing_circle([[0.0, 0.0], [6.0, 8.0]])
    assert c.center == pytest.approx((3.0, 4.0))
    assert c.radius_m == pytest.approx(5.0)


def test_duplicates_only() -> None:
    c = minimum_enclosing_circle([[1.0, 1.0]] * 50)
    assert c.center == pytest.approx((1.0, 1.0))
    assert c.radius_m == 0.0


def test_duplicates_of_two_points() -> None:
    c = minimum_enclosing_circle([[0.0, 0.0], [2.0, 0.0]] * 20)
    assert c.center == pytest.approx((1.0, 0.0))
    assert c.radius_m == pytest.approx(1.0)


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (3.0, -7.0)])
def test_collinear(direction: tuple[float, float]) -> None:
    t = np.random.default_rng(5).uniform(-4, 9, size=40)
    t[:2] = [-4.0, 9.0]
    pts = np.outer(t, direction) + np.array([2.0, -1.0])
    c = minimum_enclosing_circle(pts)
    half = 6.5 * math.hypot(*direction)
    assert c.radius_m == pytest.approx(half, rel=1e-12)
    mid = np.array([2.0, -1.0]) + 2.5 * np.asarray(direction)
    assert c.center == pytest.approx(tuple(mid), abs=1e-9)


def test_right_triangle_uses_hypotenuse() -> None:
    c = minimum_enclosing_circle([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]])
    assert c.radius_m == pytest.approx(2.5)
    assert c.center == pytest.approx((2.0, 1.5))


def test_points_on_a_circle() -> None:
    a = np.linspace(0, 2 * math.pi, 5000, endpoint=False)
    pts = np.column_stack([10 + 7 * np.cos(a), -3 + 7 * np.sin(a)])
    c = minimum_enclosing_circle(pts)
    assert c.radius_m == pytest.approx(7.0, rel=1e-12)
    assert c.center == pytest.approx((10.0, -3.0), abs=1e-9)


def test_huge_coordinates() -> None:
    rng = np.random.default_rng(8)
    local = rng.uniform(-5, 5, size=(12, 2))
    offset = np.array([3.0e8, -7.0e8])
    far = minimum_enclosing_circle(local + offset)
    near = minimum_enclosing_circle(local)
    assert far.radius_m == pytest.approx(near.radius_m, rel=1e-6)
    assert far.center[0] - offset[0] == pytest.approx(near.center[0], abs=1e-5)
    assert far.center[1] - offset[1] == pytest.approx(near.center[1], abs=1e-5)


def test_tiny_scene() -> None:
    pts = np.random.default_rng(9).uniform(0, 1e-6, size=(20, 2))
    c = minimum_enclosing_circle(pts)
    assert c.radius_m == pytest.approx(_brute_force_radius(pts), rel=1e-9)


def test_large_set_against_hull_brute_force() -> None:
    pts = np.random.default_rng(10).normal(0, 100, size=(10_000, 2))
    c = minimum_enclosing_circle(pts)
    _assert_encloses(c, pts)
    from scipy.spatial import ConvexHull

    hull = pts[ConvexHull(pts).vertices]
    assert c.radius_m == pytest.approx(_brute_force_radius(hull), rel=1e-9)


def test_seed_does_not_change_answer() -> None:
    pts = np.random.default_rng(11).uniform(0, 20, size=(300, 2))
    radii = {round(minimum_enclosing_circle(pts, seed=s).radius_m, 9) for s in range(5)}
    assert len(radii) == 1


@pytest.mark.parametrize(
    "bad", [[], [[0.0, math.nan]], [[1.0, 2.0, 3.0]], [[math.inf, 0.0], [0.0, 0.0]]]
)
def test_bad_input_is_a_user_error(bad: list) -> None:
    with pytest.raises(SkylampError):
        minimum_enclosing_circle(bad)
