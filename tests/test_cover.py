"""Minimum station cover against brute force (all subsets) on tiny scenes, plus structure."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from planner.cover import FEASIBILITY_REL_TOL, Cover, CoverUser, UnservableUserError, cover
from planner.mec import minimum_enclosing_circle

pytestmark = pytest.mark.core

TAN30 = math.tan(math.radians(30.0))
LEVELS = {1: (0.8, 1.6), 2: (1.6, 2.8), 3: (2.8, 4.0)}


def _users(xy: np.ndarray, levels: list[int]) -> list[CoverUser]:
    return [
        CoverUser(float(x), float(y), *LEVELS[lv]) for (x, y), lv in zip(xy, levels, strict=True)
    ]


def _feasible(users: list[CoverUser], group: tuple[int, ...], tan_alpha: float) -> bool:
    h = min(users[i].h_hi_m for i in group)
    if max(users[i].h_lo_m for i in group) > h:
        return False
    radius = minimum_enclosing_circle([(users[i].x_m, users[i].y_m) for i in group]).radius_m
    return radius <= h * tan_alpha * (1 + FEASIBILITY_REL_TOL)


def _brute_force_count(users: list[CoverUser], tan_alpha: float) -> int:
    """Fewest feasible groups partitioning the users: DP over all 2^n subsets."""
    n = len(users)
    ok = [
        mask > 0 and _feasible(users, tuple(i for i in range(n) if mask >> i & 1), tan_alpha)
        for mask in range(1 << n)
    ]

    @cache
    def best(mask: int) -> int:
        if mask == 0:
            return 0
        low = mask & -mask
        sub, result = mask, n + 1
        while sub:
            if sub & low and ok[sub]:
                result = min(result, 1 + best(mask & ~sub))
            sub = (sub - 1) & mask
        return result

    return best((1 << n) - 1)


def _check_valid(c: Cover, users: list[CoverUser], tan_alpha: float) -> None:
    flat = sorted(i for g in c.groups for i in g)
    assert flat == list(range(len(users))), "every user in exactly one group"
    for g in c.groups:
        assert _feasible(users, g, tan_alpha), g
    assert c.lower_bound <= len(c.groups)
    assert c.optimal == (c.lower_bound == len(c.groups))


@pytest.mark.parametrize("seed", range(40))
def test_matches_brute_force_on_tiny_scenes(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    side = float(rng.choice([1.5, 3.0, 5.0]))
    xy = rng.uniform(0, side, size=(n, 2))
    levels = [int(v) for v in rng.integers(1, 4, size=n)] if seed % 2 else [1] * n
    users = _users(xy, levels)
    c = cover(users, TAN30)
    _check_valid(c, users, TAN30)
    assert len(c.groups) == _brute_force_count(users, TAN30)
    assert c.optimal and c.method == "exact"


def test_two_far_groups_with_different_levels() -> None:
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 0.8, size=(6, 2))
    b = rng.uniform(0, 1.5, size=(6, 2)) + [30.0, 0.0]
    users = _users(np.vstack([a, b]), [1] * 6 + [3] * 6)
    c = cover(users, TAN30)
    _check_valid(c, users, TAN30)
    assert sorted(c.groups) == [tuple(range(6)), tuple(range(6, 12))]
    assert c.optimal and c.lower_bound == 2


def test_same_place_different_disjoint_levels_need_two_stations() -> None:
    users = [CoverUser(0.0, 0.0, 0.8, 1.5), CoverUser(0.1, 0.0, 2.0, 3.0)]
    c = cover(users, TAN30)
    assert len(c.groups) == 2 and c.optimal


def test_touching_levels_share_at_the_boundary() -> None:
    # Level 1 tops out at 1.6 m, level 2 starts there: one station at 1.6 m lights both.
    users = _users(np.array([[0.0, 0.0], [0.9, 0.0]]), [1, 2])
    c = cover(users, TAN30)
    assert c.groups == ((0, 1),)


def test_wide_same_level_area_needs_two() -> None:
    # A 4 m strip at level 3: r = 4.0·tan30 = 2.31 m, so the 4.8 m span needs two discs.
    xy = np.column_stack([np.linspace(0, 4.8, 9), np.zeros(9)])
    users = _users(xy, [3] * 9)
    c = cover(users, TAN30)
    _check_valid(c, users, TAN30)
    assert len(c.groups) == 2 and c.optimal


def test_components_are_independent() -> None:
    rng = np.random.default_rng(4)
    clusters = [rng.uniform(0, 3, size=(7, 2)) + [40.0 * k, 0.0] for k in range(6)]
    levels = [int(v) for v in rng.integers(1, 4, size=42)]
    users = _users(np.vstack(clusters), levels)
    whole = cover(users, TAN30)
    _check_valid(whole, users, TAN30)
    alone = [cover(users[7 * k : 7 * k + 7], TAN30) for k in range(6)]
    assert len(whole.groups) == sum(len(c.groups) for c in alone)
    assert whole.lower_bound == sum(c.lower_bound for c in alone)
    for k in range(6):
        assert len(alone[k].groups) == _brute_force_count(users[7 * k : 7 * k + 7], TAN30)


def test_duplicate_and_collinear_users() -> None:
    xy = np.array([[0.0, 0.0]] * 4 + [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    users = _users(xy, [1] * 8)
    c = cover(users, TAN30)
    _check_valid(c, users, TAN30)
    assert len(c.groups) == _brute_force_count(users, TAN30)


def test_medium_clustered_scene_is_valid_and_bounded() -> None:
    rng = np.random.default_rng(12)
    centres = rng.uniform(0, 200, size=(20, 2))
    xy = np.vstack([c + rng.normal(0, 1.2, size=(10, 2)) for c in centres])
    levels = [int(v) for v in rng.integers(1, 4, size=len(xy))]
    users = _users(xy, levels)
    c = cover(users, TAN30)
    _check_valid(c, users, TAN30)
    assert c.optimal and c.method == "exact"


def test_no_time_left_gives_the_greedy_cover_and_packing_bound() -> None:
    rng = np.random.default_rng(13)
    xy = rng.uniform(0, 12, size=(120, 2))
    users = _users(xy, [1] * len(xy))
    quick = cover(users, TAN30, total_time_limit_s=0.0)
    _check_valid(quick, users, TAN30)
    assert quick.method == "heuristic" and not quick.optimal
    full = cover(users, TAN30)
    _check_valid(full, users, TAN30)
    assert quick.lower_bound <= len(full.groups) <= len(quick.groups)


def test_unservable_user_is_named() -> None:
    users = [CoverUser(0, 0, 0.8, 1.6), CoverUser(1, 1, 2.0, 1.0)]
    with pytest.raises(UnservableUserError, match=r"users\[1\]"):
        cover(users, TAN30)


@pytest.mark.parametrize("tan_alpha", [0.0, -1.0, math.nan])
def test_bad_tan_alpha(tan_alpha: float) -> None:
    with pytest.raises(UnservableUserError, match="tan_alpha"):
        cover([CoverUser(0, 0, 0.8, 1.6)], tan_alpha)


def test_exact_beats_greedy_on_a_uniform_crowd() -> None:
    # A 10 m square of 100 level-1 users: the greedy cover takes 26 stations, the optimum 23.
    from planner.cover import _candidates, _Field, _greedy

    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 10, size=(100, 2))
    users = _users(xy, [1] * 100)
    c = cover(users, TAN30)
    _check_valid(c, users, TAN30)
    lo, hi = np.full(100, 0.8), np.full(100, 1.6)
    greedy = _greedy(
        list(range(100)), _candidates(np.arange(100), _Field(xy, lo, hi, TAN30)).members
    )
    assert c.optimal and c.method == "exact"
    assert len(c.groups) < len(greedy)


def test_local_search_improves_the_greedy_cover_and_keeps_it_valid() -> None:
    from planner.cover import _arrays, _Field, _improve_locally, _open, _settle

    rng = np.random.default_rng(22)
    xy = rng.uniform(0, 12, size=(200, 2))
    users = _users(xy, [1] * 200)
    field = _Field(*_arrays(users, TAN30), TAN30)
    part = _open(np.arange(200), field)
    _settle(part, field)  # the greedy cover
    greedy = len(part.groups)
    _improve_locally(part, field, deadline=math.inf)
    assert len(part.groups) < greedy
    assert sorted(i for g in part.groups for i in g) == list(range(200))
    assert all(_feasible(users, g, TAN30) for g in part.groups)


@pytest.mark.parametrize("seed", range(12))
def test_arbitrary_ranges_match_brute_force(seed: int) -> None:
    # Per-user ranges (more than the three levels, so the coarse component pass runs too).
    rng = np.random.default_rng(500 + seed)
    n = 8
    xy = rng.uniform(0, 4, size=(n, 2))
    lo = rng.uniform(0.5, 3.0, size=n)
    hi = lo + rng.uniform(0.0, 2.0, size=n)
    users = [
        CoverUser(float(x), float(y), float(a), float(b))
        for (x, y), a, b in zip(xy, lo, hi, strict=True)
    ]
    c = cover(users, TAN30)
    _check_valid(c, users, TAN30)
    assert len(c.groups) == _brute_force_count(users, TAN30)
    assert c.optimal


@pytest.mark.parametrize("seed", range(4))
def test_components_match_all_pairs(seed: int) -> None:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from planner.cover import _arrays, _components, _Field

    rng = np.random.default_rng(700 + seed)
    xy = rng.uniform(0, 60, size=(300, 2))
    xy[:20] = xy[0]  # duplicates
    xy[20:40, 1] = 5.0  # a collinear row
    levels = [int(v) for v in rng.integers(1, 4, size=300)]
    users = _users(xy, levels)
    pts, lo, hi = _arrays(users, TAN30)
    i, j = np.triu_indices(300, k=1)
    top = np.minimum(hi[i], hi[j])
    share = (np.linalg.norm(pts[i] - pts[j], axis=1) <= 2 * top * TAN30) & (
        np.maximum(lo[i], lo[j]) <= top
    )
    graph = coo_matrix((np.ones(share.sum()), (i[share], j[share])), shape=(300, 300))
    _, label = connected_components(graph, directed=False)
    expected = sorted(sorted(np.flatnonzero(label == k).tolist()) for k in set(label))
    got = sorted(sorted(c.tolist()) for c in _components(_Field(pts, lo, hi, TAN30)))
    assert got == expected
