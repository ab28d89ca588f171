"""The smallest number of lighting stations that light every user (unit-disc cover with levels).

A station hovering at altitude ``h`` lights the disc of radius ``h·tan α`` below it, and may
light user ``i`` only if ``h`` lies in the user's range ``[h_lo_i, h_hi_i]`` (its brightness
level). Minimising the number of stations is geometric set cover, NP-hard in general, but the
scenes here split into small independent pieces. Theory of operation:

1. **Altitudes.** A group that can share a station at some altitude can share it at the
   lowest ``h_hi`` of its members (the largest disc still inside every range), so only the
   distinct ``h_hi`` values are candidate altitudes (``docs/models.md#several-stations``).
2. **Components.** Users ``i, j`` *could share* a station iff their ranges overlap and they are
   at most ``2·min(h_hi_i, h_hi_j)·tan α`` apart. Every station's group is a clique of this
   graph, so its connected components are solved independently. The graph is found without
   listing all close pairs (a dense crowd has millions): per pair of distinct ranges, the
   Delaunay edges of their users no longer than the threshold connect exactly the same
   components, because the Euclidean minimum spanning tree is a Delaunay subgraph.
3. **Candidates.** Per altitude, the canonical centres: every eligible user and the ≤ 2
   intersections of the radius-``r`` circles of every eligible pair within ``2r``. If a set
   of users fits one disc, the intersection region of their circles is non-empty and one of
   its vertices (or a user) is such a candidate, so an optimal cover uses candidates only.
   Candidates covering the same users are merged.
4. **Solve.** Trivial components (one user, or all in one disc) take one station. The rest
   go to set-cover ILPs (``scipy.optimize.milp``, HiGHS), small components batched into one
   block-diagonal model because HiGHS costs ~20 ms a call however small the problem is.
   Each ILP has a time limit; HiGHS's dual bound is a proven lower bound even when it stops
   early. A component the ILP does not prove keeps the better of its incumbent and the
   greedy set cover, and a packing bound (users pairwise unable to share a station).
5. **Local search.** A component still not proven (too large for the ILP in time, or with
   thinned candidates because it has too many close pairs) is improved by large-neighbourhood
   search until the time budget is spent: windows of a few neighbouring stations are
   re-covered exactly by small ILPs and replaced when they need fewer stations.

Determinism: a component solved exactly always gives the same groups; one cut short by the
time budget may come out differently on a faster or busier machine (never invalid).

Every group is feasible within a relative ``FEASIBILITY_REL_TOL``: some altitude ``h`` in every
member's range has all members within ``h·tan α·(1 + tol)`` of one point, hence their minimum
enclosing circle is that small too.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, QhullError, cKDTree

from planner.errors import SkylampError
from planner.mec import minimum_enclosing_circle

__all__ = ["FEASIBILITY_REL_TOL", "Cover", "CoverUser", "UnservableUserError", "cover"]

FEASIBILITY_REL_TOL = 1e-9
_MAX_CANONICAL_PAIRS = 60_000  # per component: beyond this, candidates are thinned (heuristic)
_THIN_NEIGHBOURS = 12  # intersections with this many nearest neighbours when thinned
_BATCH_COLUMNS = 3_000  # small components share one ILP up to this many columns
_MAX_ILP_COLUMNS = 60_000  # a component with more candidates gets local search only
_LNS_WINDOWS = ((3.0, 0.0), (3.0, 0.5), (4.5, 0.0), (4.5, 0.5), (6.0, 0.0), (6.0, 0.5))
_MAX_RANGE_CLASSES = 8  # distinct (h_lo, h_hi) pairs handled pairwise for the components


class UnservableUserError(SkylampError):
    """A user no station can light (empty altitude range) or a non-physical cover input."""


@dataclass(frozen=True)
class CoverUser:
    """A user to light: position (m, local x east / y north) and its level's altitude range (m)."""

    x_m: float
    y_m: float
    h_lo_m: float
    h_hi_m: float


@dataclass(frozen=True)
class Cover:
    """Users grouped into stations (indices into the input, each user in exactly one group).

    ``lower_bound`` is a proven lower bound on the number of stations, ``optimal`` says
    ``len(groups) == lower_bound``. ``method`` is ``"exact"`` when every component was solved
    exactly (trivially, by a matching bound, or by the ILP to optimality), ``"heuristic"`` when
    none was and ``"mixed"`` otherwise. ``time_ms`` is the wall time spent.
    """

    groups: tuple[tuple[int, ...], ...]
    lower_bound: int
    optimal: bool
    method: str
    time_ms: float
    # How many independent components each step decided: "one disc" (trivial), "ILP" (proven
    # optimal), "greedy = bound" / "local search = bound" (met a proven bound), "greedy" and
    # "greedy + local search" (not proven).
    decided: tuple[tuple[str, int], ...] = ()


@dataclass(frozen=True)
class _Field:
    """Every user's position and altitude range, and the lamp's tan α: what each step reads."""

    xy: NDArray[np.float64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    tan_alpha: float


@dataclass(frozen=True)
class _Candidates:
    members: list[tuple[int, ...]]  # global user indices per candidate, sorted
    canonical: bool  # True: contains an optimal cover, so an ILP over it is exact


@dataclass(eq=False)  # compared by identity
class _Part:
    """Working solution of one component (mutable scratch, never returned)."""

    users: NDArray[np.intp]
    groups: list[tuple[int, ...]]
    lower_bound: int
    exact: bool
    candidates: _Candidates | None = None
    how: str = "greedy"  # which step decided it (see Cover.decided)


def cover(
    users: Sequence[CoverUser],
    tan_alpha: float,
    *,
    exact_time_limit_s: float = 1.0,
    total_time_limit_s: float = 4.0,
) -> Cover:
    """The fewest stations lighting every user; see the module docstring for the method.

    ``tan_alpha`` is the tangent of the lamp's half-angle (lit radius = altitude · tan α).
    ``exact_time_limit_s`` bounds each ILP (s); ``total_time_limit_s`` bounds the whole call
    roughly (s): the local search stops there and ILPs not yet started are skipped. Raises
    ``UnservableUserError`` naming the first user whose range is empty or values not finite.
    """
    t_start = time.perf_counter()
    field = _Field(*_arrays(users, tan_alpha), tan_alpha)
    parts = [_open(idx, field) for idx in _components(field)]
    deadline = t_start + total_time_limit_s
    open_parts = [p for p in parts if not p.exact]
    dual_bounds = _solve_ilps(
        [p for p in open_parts if _canonical(p)], exact_time_limit_s, deadline
    )
    for p in open_parts:  # not proven by an ILP: greedy cover, packing bound
        if not p.exact:
            _settle(p, field)
    for batch, bound in dual_bounds:
        _spread_bound(batch, bound)
    for p in sorted(open_parts, key=lambda p: p.lower_bound - len(p.groups)):  # widest gap first
        if not p.exact:
            before = len(p.groups)
            _improve_locally(p, field, deadline)
            p.exact = len(p.groups) == p.lower_bound
            if len(p.groups) < before or p.exact:
                p.how = "local search = bound" if p.exact else "greedy + local search"

    groups = sorted(tuple(sorted(g)) for p in parts for g in p.groups)
    lower_bound = sum(p.lower_bound for p in parts)
    n_exact = sum(p.exact for p in parts)
    method = "exact" if n_exact == len(parts) else "heuristic" if n_exact == 0 else "mixed"
    decided: dict[str, int] = {}
    for p in parts:
        decided[p.how] = decided.get(p.how, 0) + 1
    return Cover(
        groups=tuple(groups),
        lower_bound=lower_bound,
        optimal=lower_bound == len(groups),
        method=method,
        time_ms=(time.perf_counter() - t_start) * 1000.0,
        decided=tuple(sorted(decided.items())),
    )


def _arrays(
    users: Sequence[CoverUser], tan_alpha: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    if not (math.isfinite(tan_alpha) and tan_alpha > 0):
        raise UnservableUserError(f"tan_alpha: must be finite and > 0, got {tan_alpha}")
    if not users:
        raise UnservableUserError("users: no users to cover")
    for i, u in enumerate(users):
        vals = (u.x_m, u.y_m, u.h_lo_m, u.h_hi_m)
        if not all(math.isfinite(v) for v in vals):
            raise UnservableUserError(f"users[{i}]: non-finite value in {vals}")
        if u.h_hi_m <= 0 or u.h_lo_m > u.h_hi_m:
            raise UnservableUserError(
                f"users[{i}]: no altitude can light it (h_lo_m={u.h_lo_m}, h_hi_m={u.h_hi_m})"
            )
    arr = np.array([(u.x_m, u.y_m, u.h_lo_m, u.h_hi_m) for u in users], dtype=np.float64)
    return arr[:, :2].copy(), arr[:, 2].copy(), arr[:, 3].copy()


# --- 2. components -----------------------------------------------------------------------


def _components(field: _Field) -> list[NDArray[np.intp]]:
    """Connected components of the could-share graph (a coarser partition is also correct)."""
    xy, lo, hi, tan_alpha = field.xy, field.lo, field.hi, field.tan_alpha
    n = len(xy)
    classes, cls_of = np.unique(np.column_stack([lo, hi]), axis=0, return_inverse=True)
    cls_of = cls_of.ravel()
    edges: list[NDArray[np.intp]] = []
    if len(classes) <= _MAX_RANGE_CLASSES:
        for a in range(len(classes)):
            for b in range(a, len(classes)):
                if max(classes[a, 0], classes[b, 0]) > min(classes[a, 1], classes[b, 1]):
                    continue  # disjoint ranges: never the same station
                idx = np.flatnonzero((cls_of == a) | (cls_of == b))
                reach = 2.0 * min(classes[a, 1], classes[b, 1]) * tan_alpha
                edges.append(_short_edges(xy, idx, reach))
    else:  # many distinct ranges: one coarse pass (over-connecting only merges components)
        edges.append(_short_edges(xy, np.arange(n), 2.0 * float(hi.max()) * tan_alpha))
    e = np.vstack(edges) if edges else np.empty((0, 2), dtype=np.intp)
    graph = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    order = np.argsort(label, kind="stable")
    cuts = np.flatnonzero(np.diff(label[order])) + 1
    return list(np.split(order, cuts))


def _short_edges(
    xy: NDArray[np.float64], idx: NDArray[np.intp], reach_m: float
) -> NDArray[np.intp]:
    """Edges (global indices) connecting ``idx`` exactly as the pairs within ``reach_m`` do."""
    reach = reach_m * (1.0 + FEASIBILITY_REL_TOL)
    pts = xy[idx]
    if len(idx) < 2:
        return np.empty((0, 2), dtype=np.intp)
    try:
        if len(idx) < 4:
            raise QhullError("too few points for a triangulation")
        tri = Delaunay(pts)
    except (QhullError, ValueError):  # collinear or tiny: list the close pairs directly
        pairs = cKDTree(pts).query_pairs(reach, output_type="ndarray")
        return np.asarray(idx[pairs], dtype=np.intp)
    s = tri.simplices
    e = np.vstack([s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]])
    if len(tri.coplanar):  # (near-)duplicates Qhull left out: tie each to its close points
        tree = cKDTree(pts)
        extra = [(p, q) for p in tri.coplanar[:, 0] for q in tree.query_ball_point(pts[p], reach)]
        if extra:
            e = np.vstack([e, np.asarray(extra, dtype=np.intp)])
    length = np.linalg.norm(pts[e[:, 0]] - pts[e[:, 1]], axis=1)
    return np.asarray(idx[e[length <= reach]], dtype=np.intp)


# --- 3. candidates -----------------------------------------------------------------------


def _candidates(
    idx: NDArray[np.intp],
    field: _Field,
) -> _Candidates:
    """Distinct user sets coverable by one station, over every candidate altitude."""
    xy, lo, hi, tan_alpha = field.xy, field.lo, field.hi, field.tan_alpha
    seen: set[tuple[int, ...]] = set()
    canonical = True
    origin = xy[idx].mean(axis=0)  # local frame: circle intersections keep their digits
    for h in np.unique(hi[idx]):
        elig = idx[(lo[idx] <= h) & (hi[idx] >= h)]
        r = float(h) * tan_alpha
        pts = xy[elig] - origin
        tree = cKDTree(pts)
        pairs = _close_pairs(tree, pts, 2.0 * r)
        if pairs is None:
            canonical = False
            pairs = _near_pairs(tree, pts, 2.0 * r)
        centres = np.vstack([pts, _intersections(pts, pairs, r)])
        covered = tree.query_ball_point(
            centres, r * (1.0 + FEASIBILITY_REL_TOL), return_sorted=True
        )
        # Deduplicate while still local (cheap tuples), then map the survivors to user ids;
        # ``elig`` is ascending, so sorted local indices give sorted global ones.
        to_global = elig.tolist().__getitem__
        seen.update(tuple(map(to_global, m)) for m in {tuple(c) for c in covered})
    return _Candidates(members=sorted(seen, key=lambda m: (-len(m), m)), canonical=canonical)


def _close_pairs(tree: cKDTree, pts: NDArray[np.float64], reach: float) -> NDArray[np.intp] | None:
    """All pairs within ``reach``, or None if there are too many to list."""
    n_pairs = (int(tree.count_neighbors(tree, reach)) - len(pts)) // 2
    if n_pairs > _MAX_CANONICAL_PAIRS:
        return None
    pairs = tree.query_pairs(reach * (1.0 + FEASIBILITY_REL_TOL), output_type="ndarray")
    return np.asarray(pairs, dtype=np.intp)


def _near_pairs(tree: cKDTree, pts: NDArray[np.float64], reach: float) -> NDArray[np.intp]:
    """Pairs of each point with its nearest neighbours within ``reach`` (thinned candidates)."""
    k = min(_THIN_NEIGHBOURS + 1, len(pts))
    dist, nb = tree.query(pts, k=k, distance_upper_bound=reach)
    rows = np.repeat(np.arange(len(pts)), k).reshape(len(pts), k)
    ok = np.isfinite(dist) & (nb != rows) & (rows < nb)
    return np.column_stack([rows[ok], nb[ok]])


def _intersections(
    pts: NDArray[np.float64], pairs: NDArray[np.intp], r: float
) -> NDArray[np.float64]:
    """The ≤ 2 intersection points of the radius-``r`` circles around each pair."""
    if len(pairs) == 0:
        return np.empty((0, 2))
    a, b = pts[pairs[:, 0]], pts[pairs[:, 1]]
    d = b - a
    dist = np.linalg.norm(d, axis=1)
    keep = dist > 0  # coincident users: the user itself is already a candidate
    a, d, dist = a[keep], d[keep], dist[keep]
    mid = a + d / 2.0
    half = np.sqrt(np.maximum(r * r - (dist / 2.0) ** 2, 0.0))
    perp = np.column_stack([-d[:, 1], d[:, 0]]) / dist[:, None] * half[:, None]
    return np.vstack([mid + perp, mid - perp])


# --- 4. solving --------------------------------------------------------------------------


def _open(
    idx: NDArray[np.intp],
    field: _Field,
) -> _Part:
    """A component: solved if trivial, else with its candidates and no cover yet."""
    if len(idx) == 1 or _one_disc(idx, field):
        return _Part(users=idx, groups=[tuple(int(i) for i in idx)], lower_bound=1, exact=True,
                     how="one disc")  # fmt: skip
    # Not one disc, so at least two stations.
    return _Part(idx, [], 2, False, _candidates(idx, field))


def _settle(
    part: _Part,
    field: _Field,
) -> None:
    """Give ``part`` the better of its cover and the greedy one, and a packing lower bound."""
    assert part.candidates is not None
    greedy = _greedy([int(u) for u in part.users], part.candidates.members)
    if not part.groups or len(greedy) < len(part.groups):
        part.groups = greedy
    part.lower_bound = max(part.lower_bound, _packing_bound(part.users, field))
    part.exact = len(part.groups) == part.lower_bound
    part.how = "greedy = bound" if part.exact else "greedy"


def _one_disc(
    idx: NDArray[np.intp],
    field: _Field,
) -> bool:
    xy, lo, hi, tan_alpha = field.xy, field.lo, field.hi, field.tan_alpha
    h = float(hi[idx].min())
    if float(lo[idx].max()) > h:
        return False
    radius = minimum_enclosing_circle(xy[idx]).radius_m
    return radius <= h * tan_alpha * (1.0 + FEASIBILITY_REL_TOL)


def _greedy(users: list[int], candidates: list[tuple[int, ...]]) -> list[tuple[int, ...]]:
    """Greedy set cover (largest uncovered gain first, lazily), then drop redundant picks."""
    uncovered = set(users)
    heap = [(-len(m), k) for k, m in enumerate(candidates)]
    heapq.heapify(heap)
    chosen: list[int] = []
    while uncovered:
        neg_gain, k = heapq.heappop(heap)
        gain = sum(1 for u in candidates[k] if u in uncovered)
        if gain == -neg_gain:
            chosen.append(k)
            uncovered.difference_update(candidates[k])
        elif gain > 0:
            heapq.heappush(heap, (-gain, k))
    return _assign(users, [candidates[k] for k in _drop_redundant(chosen, candidates)])


def _drop_redundant(chosen: list[int], candidates: list[tuple[int, ...]]) -> list[int]:
    """Remove picks whose users are all covered by other picks (latest, smallest first)."""
    count: dict[int, int] = {}
    for k in chosen:
        for u in candidates[k]:
            count[u] = count.get(u, 0) + 1
    kept = []
    for k in reversed(chosen):
        if all(count[u] > 1 for u in candidates[k]):
            for u in candidates[k]:
                count[u] -= 1
        else:
            kept.append(k)
    return kept[::-1]


def _assign(users: list[int], picks: list[tuple[int, ...]]) -> list[tuple[int, ...]]:
    """Each user to the first pick covering it; a subset of a feasible group stays feasible."""
    owner: dict[int, int] = {}
    for k, members in enumerate(picks):
        for u in members:
            owner.setdefault(u, k)
    groups: list[list[int]] = [[] for _ in picks]
    for u in users:
        groups[owner[u]].append(u)
    return [tuple(g) for g in groups if g]


def _packing_bound(
    idx: NDArray[np.intp],
    field: _Field,
) -> int:
    """Size of a greedy set of users pairwise unable to share a station (a lower bound).

    Min-degree greedy independent set of the could-share graph. The graph is listed when it
    is small enough; for a dense crowd, each picked user's neighbours are looked up instead
    (ordered by the count of users within the largest reach, which needs no list).
    """
    xy, lo, hi, tan_alpha = field.xy, field.lo, field.hi, field.tan_alpha
    pts = xy[idx]
    tree = cKDTree(pts)
    reach = 2.0 * float(hi[idx].max()) * tan_alpha * (1.0 + FEASIBILITY_REL_TOL)
    n = len(idx)

    def shares(a: NDArray[np.intp], b: NDArray[np.intp]) -> NDArray[np.bool_]:
        """Which local pairs (a[k], b[k]) could share a station."""
        top = np.minimum(hi[idx[a]], hi[idx[b]])
        gap = np.linalg.norm(pts[a] - pts[b], axis=1)
        near = gap <= 2.0 * top * tan_alpha * (1.0 + FEASIBILITY_REL_TOL)
        return np.asarray(near & (np.maximum(lo[idx[a]], lo[idx[b]]) <= top), dtype=np.bool_)

    blocked = np.zeros(n, dtype=bool)
    size = 0
    if (int(tree.count_neighbors(tree, reach)) - n) // 2 <= _MAX_CANONICAL_PAIRS:
        pairs = tree.query_pairs(reach, output_type="ndarray")
        pairs = pairs[shares(pairs[:, 0], pairs[:, 1])]
        i, j = pairs[:, 0], pairs[:, 1]
        adj = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
        adj = (adj + adj.T).tocsr()
        for v in np.argsort(np.diff(adj.indptr), kind="stable"):
            if not blocked[v]:
                size += 1
                blocked[v] = True
                blocked[adj.indices[adj.indptr[v] : adj.indptr[v + 1]]] = True
        return size
    degree = tree.query_ball_point(pts, reach, return_length=True)
    for v in np.argsort(degree, kind="stable"):
        if not blocked[v]:
            size += 1
            blocked[v] = True
            nb = np.asarray(tree.query_ball_point(pts[v], reach), dtype=np.intp)
            blocked[nb[shares(np.full(len(nb), v), nb)]] = True
    return size


def _solve_ilps(
    parts: list[_Part], time_limit_s: float, deadline: float
) -> list[tuple[list[_Part], float]]:
    """Set-cover ILPs over the open components, small ones batched; updates ``parts``.

    HiGHS costs ~20 ms a call however small the model, so small components share one
    block-diagonal model; a large one gets its own, because branch and bound does not split a
    model into blocks and one hard block would stall the others. Batches run smallest first,
    each for ``time_limit_s`` or half its fair share of the time left before ``deadline``
    (``time.perf_counter()``), whichever is longer; once the deadline has passed the rest are
    skipped. Returns, per batch not solved to optimality, its parts and HiGHS's dual bound
    on their total.
    """
    pending = sorted(parts, key=_n_candidates)
    batches: list[list[_Part]] = []
    while pending:
        batch = [pending.pop(0)]
        n_cols = _n_candidates(batch[0])
        while pending and n_cols + _n_candidates(pending[0]) <= _BATCH_COLUMNS:
            n_cols += _n_candidates(pending[0])
            batch.append(pending.pop(0))
        if n_cols > _MAX_ILP_COLUMNS:
            break
        batches.append(batch)
    bounds: list[tuple[list[_Part], float]] = []
    for k, batch in enumerate(batches):
        left_s = deadline - time.perf_counter()
        if left_s <= 0:
            break
        # At least ``time_limit_s``, or half a fair share of what is left, so a lone hard
        # component can earn a useful dual bound and still leave time for the local search.
        share_s = left_s / (2.0 * (len(batches) - k))
        bound = _solve_batch(batch, min(left_s, max(time_limit_s, share_s)))
        if bound is not None:
            bounds.append((batch, bound))
    return bounds


def _n_candidates(p: _Part) -> int:
    return len(p.candidates.members) if p.candidates else 0


def _canonical(p: _Part) -> bool:
    return p.candidates is not None and p.candidates.canonical


def _improve_locally(
    part: _Part,
    field: _Field,
    deadline: float,
) -> None:
    """Large-neighbourhood search: re-solve windows of neighbouring stations exactly.

    The plane is cut into square windows (side = scale × the largest lit radius, shifted by
    a fraction of the side); the users of the stations whose group centre falls in one window
    are re-covered by the exact ILP, and the window's stations are replaced if it needs
    fewer. Every replacement keeps the cover valid, so it can stop at any ``deadline``.
    """
    xy = field.xy
    r_max = float(field.hi[part.users].max()) * field.tan_alpha
    stale = 0  # window layouts tried in a row without a gain
    for attempt in itertools.count():
        if stale >= len(_LNS_WINDOWS) or len(part.groups) <= part.lower_bound:
            return
        scale, shift = _LNS_WINDOWS[attempt % len(_LNS_WINDOWS)]
        shift = (shift + 0.31 * (attempt // len(_LNS_WINDOWS))) % 1.0  # new cuts each cycle
        side = scale * r_max
        centres = np.array([xy[list(g)].mean(axis=0) for g in part.groups])
        windows: dict[tuple[int, int], list[int]] = {}
        for k, key in enumerate(np.floor(centres / side - shift).astype(np.int64).tolist()):
            windows.setdefault((key[0], key[1]), []).append(k)
        subs: list[tuple[_Part, list[int]]] = []
        for ks in windows.values():
            if time.perf_counter() >= deadline:
                return
            if len(ks) < 2:
                continue
            idx = np.array(sorted(u for k in ks for u in part.groups[k]), dtype=np.intp)
            cands = _candidates(idx, field)
            if cands.canonical:
                groups = [part.groups[k] for k in ks]
                subs.append((_Part(idx, groups, 0, False, cands), ks))
        _solve_ilps([sub for sub, _ in subs], 0.5, deadline)
        better = [(sub, ks) for sub, ks in subs if len(sub.groups) < len(ks)]
        replaced = {k for _, ks in better for k in ks}
        kept = [g for k, g in enumerate(part.groups) if k not in replaced]
        part.groups = kept + [g for sub, _ in better for g in sub.groups]
        stale = 0 if better else stale + 1


def _solve_batch(batch: list[_Part], time_limit_s: float) -> float | None:
    """One block-diagonal set-cover ILP over ``batch``; keeps each block's better cover.

    Returns None when solved to optimality (the parts are then exact), else HiGHS's dual
    bound on the batch total (``-inf`` if it has none).
    """
    rows: list[int] = []
    cols: list[int] = []
    col_of_part: list[int] = []
    row_of: dict[int, int] = {}
    for p in batch:
        for u in p.users:
            row_of[int(u)] = len(row_of)
    col = 0
    for p in batch:
        assert p.candidates is not None
        col_of_part.append(col)
        for members in p.candidates.members:
            rows.extend(row_of[u] for u in members)
            cols.extend([col] * len(members))
            col += 1
    a = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(row_of), col))
    res = milp(
        np.ones(col),
        constraints=LinearConstraint(a, lb=1.0, ub=np.inf),
        integrality=np.ones(col),
        bounds=Bounds(0.0, 1.0),
        options={"time_limit": max(time_limit_s, 0.05), "disp": False},
    )
    if res.x is not None:
        for p, start in zip(batch, col_of_part, strict=True):
            assert p.candidates is not None
            cand = p.candidates.members
            x = res.x[start : start + len(cand)]
            picks = [cand[k] for k in np.flatnonzero(x > 0.5)]
            groups = _assign([int(u) for u in p.users], picks)
            if not p.groups or len(groups) < len(p.groups):
                p.groups = groups
    if res.status == 0:  # proven optimal: every block is at its own optimum
        for p in batch:
            p.lower_bound = len(p.groups)
            p.exact = True
            p.how = "ILP"
        return None
    dual = getattr(res, "mip_dual_bound", None)
    return float(dual) if dual is not None and math.isfinite(dual) else -math.inf


def _spread_bound(batch: list[_Part], bound: float) -> None:
    """Raise the parts' own bounds by what a bound on their total proves (only sums count)."""
    extra = math.ceil(bound - 1e-6) - sum(p.lower_bound for p in batch) if bound > 0 else 0
    for p in batch:
        if extra <= 0:
            break
        lift = min(extra, len(p.groups) - p.lower_bound)
        p.lower_bound += lift
        extra -= lift
