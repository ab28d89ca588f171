"""Drones have bodies: the separation rule, sortie paths in space and time, and their checks.

Pure functions on frozen dataclasses; plan building (:mod:`planner.plan`), the run's
dispatcher (:mod:`gcs.run.dispatch`) and the verdict (:mod:`gcs.sitl.verdict`, from the SITL's
truth) all judge with the same :class:`SeparationRule`. The model and its sources are in
``docs/separation.md``.

The rule, for two *airborne* drones at a moment: they are never within
``horizontal_m`` (1.0 m) of each other horizontally unless at least ``vertical_m`` (1.0 m)
apart vertically, and neither is inside the other's downwash column (within
``downwash_radius_m`` = 0.5 m horizontally and up to ``downwash_depth_m`` = 1.5 m below).

A sortie's path (:func:`sortie_track`), from the drone's own pad:

1. ``takeoff`` at the pad to 0.8 m, climb at the pad to the drone's transit layer;
2. level at the layer to above the station's *hold point* H (``HOLD_OFFSET_M`` beside the
   station), down to the station's height at H: the relief lights from here;
3. (hand-over) once the drone it relieves has started out of the station by its *exit lane*
   (towards X, the point opposite H), in to the station S, light;
4. out to X, up to the layer at X, level to above the pad, down and land on the pad.

Transit layers start :data:`LAYER_CLEARANCE_M` above the highest station, so a drone in
transit is outside every lit drone's separation and downwash column whatever the timing, and
are :data:`LAYER_CLEARANCE_M` apart from each other. What timing alone decides (two drones
on one layer, columns at a pad or hold point crossing a layer) is checked on the sampled
tracks by :func:`first_conflict`, and :func:`deconflict` delays a takeoff until there is none.

The checks sample only where the tracks' straight pieces could meet (:func:`_near_pieces`):
a sample elsewhere cannot break the rule, so the answer is the one sampling everything gives
(docs/separation.md#checking-fast-without-changing-the-answer).
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.legs import moves
from planner.tello import (
    MOVE_SETTLE_S,
    TAKEOFF_DURATION_S,
    TAKEOFF_HEIGHT_M,
    land_duration_s,
)

__all__ = [
    "DEFAULT_RULE",
    "PLAN_RULE",
    "HOLD_OFFSET_M",
    "HOLD_OFFSET_MAX_M",
    "LAYER_CLEARANCE_M",
    "STAGGER_S",
    "Conflict",
    "ConflictKind",
    "HoldChoice",
    "Placement",
    "SeparationReport",
    "SeparationRule",
    "SortieGeometry",
    "SortieRequest",
    "Track",
    "Waypoint",
    "choose_hold",
    "conflict_kind",
    "deconflict",
    "first_conflict",
    "layer_heights",
    "place",
    "separation_report",
    "sortie_track",
    "time_to_hold_s",
    "swap_dark_s",
]

HOLD_OFFSET_M = 1.5  # hold and exit points beside the station (the issue's ≥ 1.5 m lateral)
# ... and as far out as this where it costs the station's users no darkness at a swap: room
# for two drones' drift (field realism: each 0.2-0.3 m off by the swap, docs/separation.md).
HOLD_OFFSET_MAX_M = 2.0
HOLD_OFFSET_STEP_M = 0.1
LAYER_CLEARANCE_M = 1.8  # > the planned 1.75 m downwash depth: clear of lit drones, each other
LAYER_CEILING_M = 7.6  # under the bridge's 8 m GF_MAX_VER_DIST (docs/separation.md)
STAGGER_S = 3.0  # takeoffs from neighbouring pads this far apart (DJI's swarm examples)
NEIGHBOUR_PAD_M = 1.5  # pads closer than this are neighbours for the stagger
SAMPLE_S = 0.2  # track sampling step for the checks


class ConflictKind(enum.Enum):
    """Which part of the rule two drones break."""

    SEPARATION = "separation"  # within horizontal_m and less than vertical_m apart in height
    DOWNWASH = "downwash"  # within downwash_radius_m and up to downwash_depth_m below


@dataclass(frozen=True)
class SeparationRule:
    """The separation between two airborne drones (docs/separation.md)."""

    horizontal_m: float = 1.0
    vertical_m: float = 1.0
    downwash_radius_m: float = 0.5
    downwash_depth_m: float = 1.5
    airborne_above_m: float = 0.05  # lower than this a drone stands on the ground


DEFAULT_RULE = SeparationRule()
# What paths are planned with: the rule plus 0.25 m for what a flown path adds (a hover holds
# to about ±0.1 m, a move errs by about 6 %, the checks sample every 0.2 s). Judged (the
# verdict, plan.json's own check) with DEFAULT_RULE.
PLAN_RULE = SeparationRule(
    horizontal_m=1.25, vertical_m=1.25, downwash_radius_m=0.75, downwash_depth_m=1.75
)


def conflict_kind(
    rule: SeparationRule, a: tuple[float, float, float], b: tuple[float, float, float]
) -> ConflictKind | None:
    """How two airborne drones at ``a`` and ``b`` (x, y, z metres) break the rule, if they do."""
    dh = math.hypot(a[0] - b[0], a[1] - b[1])
    dz = abs(a[2] - b[2])
    if dh < rule.downwash_radius_m and dz <= rule.downwash_depth_m:
        return ConflictKind.DOWNWASH
    if dh < rule.horizontal_m and dz < rule.vertical_m:
        return ConflictKind.SEPARATION
    return None


@dataclass(frozen=True)
class Waypoint:
    """Where a drone is at a time: run seconds, local metres (x east, y north, z up)."""

    t_s: float
    x_m: float
    y_m: float
    z_m: float


@dataclass(frozen=True)
class Track:
    """A drone's path in space and time: straight lines between waypoints; on the ground
    (not airborne) before the first and after the last."""

    name: str
    points: tuple[Waypoint, ...]

    @property
    def start_s(self) -> float:
        return self.points[0].t_s

    @property
    def end_s(self) -> float:
        return self.points[-1].t_s

    def shifted(self, dt_s: float) -> Track:
        pts = tuple(Waypoint(p.t_s + dt_s, p.x_m, p.y_m, p.z_m) for p in self.points)
        return Track(self.name, pts)

    # The arrays below are derived from ``points`` once (the checks sample a track thousands
    # of times while a plan is placed); cached_property writes the instance dict directly,
    # which a frozen dataclass allows, and they take no part in equality.

    @functools.cached_property
    def times_s(self) -> NDArray[np.float64]:
        return np.array([p.t_s for p in self.points], dtype=float)

    @functools.cached_property
    def coords_m(self) -> NDArray[np.float64]:
        """(3, N): x, y, z of every waypoint."""
        return np.array([[p.x_m, p.y_m, p.z_m] for p in self.points], dtype=float).reshape(-1, 3).T

    @functools.cached_property
    def segments(self) -> NDArray[np.float64]:
        """(N-1, 14): per straight piece t0, t1, x, y, z at t0, x, y, z at t1, then its box:
        x lo, x hi, y lo, y hi, z lo, z hi."""
        t, c = self.times_s, self.coords_m
        lo = np.minimum(c[:, :-1], c[:, 1:])
        hi = np.maximum(c[:, :-1], c[:, 1:])
        box = np.stack((lo, hi), axis=1).reshape(6, -1)  # x lo, x hi, y lo, ...
        return np.column_stack((t[:-1], t[1:], c[:, :-1].T, c[:, 1:].T, box.T))

    @functools.cached_property
    def bbox(self) -> tuple[float, float, float, float, float, float]:
        """x lo, x hi, y lo, y hi, z lo, z hi of the whole track."""
        c = self.coords_m
        lo, hi = c.min(axis=1), c.max(axis=1)
        return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]), float(lo[2]),
                float(hi[2]))  # fmt: skip

    def sample(self, times_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Positions (T, 3) at ``times_s``; NaN where the drone is not in the air."""
        t, c = self.times_s, self.coords_m
        out = np.column_stack((np.interp(times_s, t, c[0]), np.interp(times_s, t, c[1]),
                               np.interp(times_s, t, c[2])))  # fmt: skip
        out[(times_s < t[0]) | (times_s > t[-1])] = np.nan
        return out


@dataclass(frozen=True)
class Conflict:
    """The first moment two tracks break the rule."""

    a: str
    b: str
    t_s: float
    kind: ConflictKind
    horizontal_m: float
    vertical_m: float

    def describe(self) -> str:
        return (
            f"{self.a} and {self.b} at {self.t_s:.1f} s: {self.horizontal_m:.2f} m apart "
            f"horizontally, {self.vertical_m:.2f} m vertically ({self.kind.value})"
        )


def _violations(
    rule: SeparationRule, p: NDArray[np.float64], q: NDArray[np.float64]
) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
    dh = np.hypot(p[..., 0] - q[..., 0], p[..., 1] - q[..., 1])
    dz = np.abs(p[..., 2] - q[..., 2])
    air = (p[..., 2] > rule.airborne_above_m) & (q[..., 2] > rule.airborne_above_m)
    wash = air & (dh < rule.downwash_radius_m) & (dz <= rule.downwash_depth_m)
    sep = air & (dh < rule.horizontal_m) & (dz < rule.vertical_m)
    return wash, sep, dh, dz


def _apart(rule: SeparationRule, a: Track, b: Track) -> bool:
    """The two tracks' boxes are farther apart than the rule reaches: no check needed."""
    ax0, ax1, ay0, ay1, az0, az1 = a.bbox
    bx0, bx1, by0, by1, bz0, bz1 = b.bbox
    reach = max(rule.horizontal_m, rule.downwash_radius_m)
    gap_x = max(bx0 - ax1, ax0 - bx1, 0.0)
    gap_y = max(by0 - ay1, ay0 - by1, 0.0)
    gap_z = max(bz0 - az1, az0 - bz1, 0.0)
    return math.hypot(gap_x, gap_y) >= reach or gap_z > max(rule.vertical_m, rule.downwash_depth_m)


_EPS = 1e-6  # what float rounding in the sampling could add to a piece's box (m, s)


def _along(seg: NDArray[np.float64], t_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Positions (..., 3) on straight pieces ``seg`` (..., 8) at times ``t_s`` (...) inside
    them (clipped to the piece)."""
    dur = seg[..., 1] - seg[..., 0]
    frac = np.where(dur > 0, (t_s - seg[..., 0]) / np.where(dur > 0, dur, 1.0), 0.0)
    frac = np.minimum(np.maximum(frac, 0.0), 1.0)[..., None]
    return seg[..., 2:5] + frac * (seg[..., 5:8] - seg[..., 2:5])


def _near_pieces(
    rule: SeparationRule,
    sa: NDArray[np.float64],
    sb: NDArray[np.float64],
    slack_s: float | NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """For straight pieces ``sa`` (A, 14) and ``sb`` (B, 14) (:attr:`Track.segments`), ``sb``
    run up to ``slack_s`` (a number, or one per piece of ``sb``) early or late: the span of
    ``sa``'s time both may be flown at once (lo, hi: (A, B)) and whether the boxes of what
    each flies in that span are within the rule's reach (near: (A, B)). Every sample lies
    on a piece, so no sample outside a near pair's span can break the rule. The whole
    pieces' boxes are tried first; only pairs they leave are narrowed to the span."""
    reach = max(rule.horizontal_m, rule.downwash_radius_m) + _EPS
    depth = max(rule.vertical_m, rule.downwash_depth_m) + _EPS
    lo = np.maximum(sa[:, None, 0], sb[None, :, 0] - slack_s)
    hi = np.minimum(sa[:, None, 1], sb[None, :, 1] + slack_s)
    near = lo <= hi + 2 * _EPS
    ia, ib = np.nonzero(near)
    pa, pb = sa[ia], sb[ib]
    gx = np.maximum(np.maximum(pb[:, 8] - pa[:, 9], pa[:, 8] - pb[:, 9]), 0.0)
    gy = np.maximum(np.maximum(pb[:, 10] - pa[:, 11], pa[:, 10] - pb[:, 11]), 0.0)
    gz = np.maximum(np.maximum(pb[:, 12] - pa[:, 13], pa[:, 12] - pb[:, 13]), 0.0)
    boxed = (gx * gx + gy * gy < reach * reach) & (gz <= depth)
    near[ia[~boxed], ib[~boxed]] = False
    ia, ib, pa, pb = ia[boxed], ib[boxed], pa[boxed], pb[boxed]
    if len(ia):
        s_b = slack_s[ib] if isinstance(slack_s, np.ndarray) else slack_s
        t_lo, t_hi = lo[ia, ib], hi[ia, ib]
        a0, a1 = _along(pa, t_lo), _along(pa, t_hi)
        b0, b1 = _along(pb, t_lo - s_b), _along(pb, t_hi + s_b)
        gap = np.maximum(
            np.maximum(np.minimum(b0, b1) - np.maximum(a0, a1),
                       np.minimum(a0, a1) - np.maximum(b0, b1)), 0.0
        )  # fmt: skip
        fine = (np.hypot(gap[:, 0], gap[:, 1]) < reach) & (gap[:, 2] <= depth)
        near[ia[~fine], ib[~fine]] = False
    return lo - _EPS, hi + _EPS, near


def _pieces_by_box(
    rule: SeparationRule, track: Track, pieces: NDArray[np.float64], slack_s: NDArray[np.float64]
) -> NDArray[np.intp]:
    """Indices of ``pieces`` (:attr:`Track.segments` rows of other tracks, each run up to
    its ``slack_s`` early or late) flown while ``track`` is and within the rule's reach of
    its whole box: the only ones :func:`_near_pieces` could find near it."""
    if len(pieces) == 0:
        return np.empty(0, dtype=np.intp)
    reach = max(rule.horizontal_m, rule.downwash_radius_m) + _EPS
    depth = max(rule.vertical_m, rule.downwash_depth_m) + _EPS
    x0, x1, y0, y1, z0, z1 = track.bbox
    gx = np.maximum(np.maximum(pieces[:, 8] - x1, x0 - pieces[:, 9]), 0.0)
    gy = np.maximum(np.maximum(pieces[:, 10] - y1, y0 - pieces[:, 11]), 0.0)
    gz = np.maximum(np.maximum(pieces[:, 12] - z1, z0 - pieces[:, 13]), 0.0)
    when = (pieces[:, 0] - slack_s <= track.end_s + 2 * _EPS) & (
        pieces[:, 1] + slack_s >= track.start_s - 2 * _EPS
    )
    return np.flatnonzero(when & (gx * gx + gy * gy < reach * reach) & (gz <= depth))


def _near_windows(rule: SeparationRule, a: Track, b: Track, slack_s: float) -> NDArray[np.float64]:
    """(K, 2) spans of ``a``'s time in which a piece of ``a`` and one of ``b`` are near
    (:func:`_near_pieces`): the check samples only inside them (the same samples, so the
    same answer, as sampling everywhere). Empty: the tracks cannot conflict."""
    sa, sb = a.segments, b.segments
    if len(sa) == 0 or len(sb) == 0:
        return np.empty((0, 2))
    lo, hi, near = _near_pieces(rule, sa, sb, slack_s)
    return np.column_stack((lo[near], hi[near]))


def first_conflict(
    rule: SeparationRule, a: Track, b: Track, *, slack_s: float = 0.0, step_s: float = SAMPLE_S
) -> Conflict | None:
    """The first sampled moment ``a`` and ``b`` break the rule, with ``b`` allowed to run up
    to ``slack_s`` early or late (the flown timing is not the planned one)."""
    lo = max(a.start_s, b.start_s - slack_s)
    hi = min(a.end_s, b.end_s + slack_s)
    if hi < lo or _apart(rule, a, b):
        return None
    return _first_conflict_within(rule, a, b, slack_s, step_s, _near_windows(rule, a, b, slack_s))


def _first_conflict_within(
    rule: SeparationRule,
    a: Track,
    b: Track,
    slack_s: float,
    step_s: float,
    windows: NDArray[np.float64],
) -> Conflict | None:
    """:func:`first_conflict`, sampling only inside ``windows`` ((K, 2) spans of ``a``'s
    time that hold every moment the two may break the rule: :func:`_near_pieces`). The
    sample times are those of the whole overlap, so the answer is the same."""
    if len(windows) == 0:
        return None
    lo = max(a.start_s, b.start_s - slack_s)
    hi = min(a.end_s, b.end_s + slack_s)
    all_times = np.arange(lo, hi + step_s, step_s)
    keep = ((all_times[:, None] >= windows[:, 0]) & (all_times[:, None] <= windows[:, 1])).any(1)
    times = all_times[keep]
    if len(times) == 0:
        return None
    pa = a.sample(times)
    # Timing error in half-second steps: between them a drone moves at most 0.5 m at the
    # SDK's top speed, inside the planning margin's reach for a pass-by.
    shift_step = max(step_s, 0.5)
    shifts = (
        np.arange(-slack_s, slack_s + shift_step / 2, shift_step) if slack_s > 0 else np.zeros(1)
    )
    # Every shift at once: row i is b sampled at times + shifts[i].
    pb = b.sample((times[None, :] + shifts[:, None]).ravel()).reshape(len(shifts), len(times), 3)
    wash, sep, dh, dz = _violations(rule, pa[None, :, :], pb)
    bad = wash | sep
    hit = bad.any(axis=1)
    if not hit.any():
        return None
    first = np.where(hit, np.argmax(bad, axis=1), len(times))
    # The earliest moment; among shifts that break the rule then, the first in shift order.
    r = int(np.argmin(first))
    i = int(first[r])
    kind = ConflictKind.DOWNWASH if wash[r, i] else ConflictKind.SEPARATION
    return Conflict(a.name, b.name, float(times[i]), kind, float(dh[r, i]), float(dz[r, i]))


# --- sortie geometry ---------------------------------------------------------------------


@dataclass(frozen=True)
class SortieGeometry:
    """Where a sortie flies: pad, station, hold and exit points, transit layer (metres)."""

    pad: tuple[float, float]
    station: tuple[float, float]
    altitude_m: float
    hold: tuple[float, float]
    exit: tuple[float, float]
    layer_m: float

    def legs(self) -> tuple[tuple[str, tuple[float, float, float]], ...]:
        """The path as named points, in flying order (after ``takeoff`` at the pad)."""
        p, s, h, x, z, a = (
            self.pad,
            self.station,
            self.hold,
            self.exit,
            self.layer_m,
            self.altitude_m,
        )
        return (
            ("climb", (p[0], p[1], z)),
            ("transit", (h[0], h[1], z)),
            ("descend", (h[0], h[1], a)),
            ("move_in", (s[0], s[1], a)),
            ("exit", (x[0], x[1], a)),
            ("rise", (x[0], x[1], z)),
            ("return", (p[0], p[1], z)),
            ("lower", (p[0], p[1], TAKEOFF_HEIGHT_M)),
        )

    def leg_lengths_m(self) -> dict[str, float]:
        out: dict[str, float] = {}
        prev = (self.pad[0], self.pad[1], TAKEOFF_HEIGHT_M)
        for name, pt in self.legs():
            out[name] = math.dist(prev, pt)
            prev = pt
        return out

    @functools.cached_property
    def _durations_memo(self) -> dict[float, dict[str, float]]:
        # Per speed: the dispatcher asks for a duty's legs at every tick of its flight (its
        # catch-up, retimes, hand-over checks), and the answer is a function of the fields.
        # Not a field: equality, hashing and repr see the fields only.
        return {}

    def leg_durations_s(self, speed_mps: float) -> dict[str, float]:
        """How long each leg takes as a Tello flies it: its SDK moves (planner.legs, the
        bridge's and the flight text's translator) at ``speed_mps``, each hovering
        :data:`~planner.tello.MOVE_SETTLE_S` on its target before it answers; the last
        (``lower``, to the pad) is ``land`` from the layer, at the rate ``land`` descends.
        The energy (planner.timeline.flight_profile) and the timing of
        :func:`sortie_track` are both these (docs/separation.md). Worked out once per speed
        (each call gets its own copy)."""
        memo = self._durations_memo
        got = memo.get(speed_mps)
        if got is None:
            got = memo[speed_mps] = self._leg_durations_s(speed_mps)
        return dict(got)

    def _leg_durations_s(self, speed_mps: float) -> dict[str, float]:
        out: dict[str, float] = {}
        prev = (self.pad[0], self.pad[1], TAKEOFF_HEIGHT_M)
        for name, pt in self.legs():
            if name == "lower":
                out[name] = land_duration_s(self.layer_m)
                break
            east, north, up = (round(100.0 * (b - a)) for a, b in zip(prev, pt, strict=True))
            n = len(moves(north, -east, up, 100))
            out[name] = math.dist(prev, pt) / speed_mps + n * MOVE_SETTLE_S
            prev = pt
        return out


def time_to_hold_s(geom: SortieGeometry, speed_mps: float) -> float:
    """Takeoff → at the hold point, at the station's height (on the drone's layer), as a
    Tello flies it (:meth:`SortieGeometry.leg_durations_s`)."""
    legs = geom.leg_durations_s(speed_mps)
    return TAKEOFF_DURATION_S + legs["climb"] + legs["transit"] + legs["descend"]


def sortie_track(
    name: str,
    geom: SortieGeometry,
    speed_mps: float,
    takeoff_s: float,
    hold_s: float,
    light_s: float,
) -> Track:
    """The sortie's path in time: takeoff at ``takeoff_s``, ``hold_s`` at the hold point
    (lighting, waiting for the swap), ``light_s`` on station. Each leg is flown at speed and
    then settles on its point (:meth:`SortieGeometry.leg_durations_s`), and the drone lands
    from its layer straight down to the pad, as a Tello flies the mission."""
    px, py = geom.pad
    pts = [Waypoint(takeoff_s, px, py, 0.0)]
    t = takeoff_s + TAKEOFF_DURATION_S
    pts.append(Waypoint(t, px, py, TAKEOFF_HEIGHT_M))
    prev = (px, py, TAKEOFF_HEIGHT_M)
    took = geom.leg_durations_s(speed_mps)
    for leg, pt in geom.legs():
        if leg == "lower":
            t += took[leg]
            pts.append(Waypoint(t, px, py, 0.0))
            break
        fly_s = math.dist(prev, pt) / speed_mps
        pts.append(Waypoint(t + fly_s, *pt))
        t += took[leg]
        if t > pts[-1].t_s + 1e-9:
            pts.append(Waypoint(t, *pt))
        if leg == "descend" and hold_s > 0:
            t += hold_s
            pts.append(Waypoint(t, *pt))
        if leg == "move_in" and light_s > 0:
            t += light_s
            pts.append(Waypoint(t, *pt))
        prev = pt
    return Track(name, tuple(pts))


def track_as_seen(
    track: Track, now_s: float, here: tuple[float, float, float], *, near_m: float = 0.3
) -> Track:
    """``track`` re-timed from where its drone is seen at ``now_s``: where the drone lags
    its expected path (a leg whose commands were lost flies late), the rest of the path is
    expected from now, late by as much (a drone seen ahead keeps its path: the earlier
    expectation is the wider one). Where it is is the latest point of the path up to now
    within ``near_m`` of the nearest one (a path passes above its pad twice); nearest to a
    point the path reaches later, it is ahead."""
    t, c = track.times_s, track.coords_m
    if len(t) < 2 or now_s <= t[0]:
        return track
    p = np.asarray(here, dtype=float)
    a, b = c[:, :-1].T, c[:, 1:].T
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    f = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.where(den > 0, den, 1.0), 0.0, 1.0)
    at_s = t[:-1] + f * (t[1:] - t[:-1])
    dist = np.linalg.norm(a + f[:, None] * ab - p, axis=1)
    near = dist <= float(dist.min()) + near_m
    if at_s[int(np.argmin(dist))] > now_s or not (near & (at_s <= now_s)).any():
        return track  # seen where its path has it later: ahead of it
    seen_s = float(at_s[near & (at_s <= now_s)].max())
    lag_s = now_s - seen_s
    later = tuple(
        Waypoint(q.t_s + lag_s, q.x_m, q.y_m, q.z_m) for q in track.points if q.t_s > seen_s
    )
    if lag_s <= 0.0 or not later:  # on time, ahead, or landed
        return track
    return Track(track.name, (Waypoint(now_s, *here), *later))


def layer_heights(station_altitudes_m: Iterable[float]) -> tuple[float, ...]:
    """Transit layers: the first :data:`LAYER_CLEARANCE_M` above the highest station (and
    above a drone hovering at takeoff height on a pad), then every LAYER_CLEARANCE_M up to
    :data:`LAYER_CEILING_M` (at least one layer)."""
    top = max([TAKEOFF_HEIGHT_M, *station_altitudes_m])
    first = round(top + LAYER_CLEARANCE_M, 3)
    layers = [first]
    while layers[-1] + LAYER_CLEARANCE_M <= LAYER_CEILING_M + 1e-9:
        layers.append(round(layers[-1] + LAYER_CLEARANCE_M, 3))
    return tuple(layers)


# --- hold points ---------------------------------------------------------------------------


@dataclass(frozen=True)
class HoldChoice:
    """A station's hold point (where the relief waits, lit) and exit point (where the drone
    it relieves leaves to), and the longest any of its users is dark at a swap."""

    hold: tuple[float, float]
    exit: tuple[float, float]
    dark_s: float


def swap_dark_s(
    station: tuple[float, float],
    lit_radius_m: float,
    users: Sequence[tuple[float, float]],
    direction: tuple[float, float],
    offset_m: float,
    speed_mps: float,
) -> float:
    """The longest darkness of any user at a swap: the outgoing drone's disc leaves along
    −direction while the relief's comes in from ``offset_m`` along +direction, both at
    ``speed_mps`` and starting together. For a user at q from the station, with q⊥ its
    distance across the line and r' = √(r² − q⊥²): dark = max(0, (offset − 2r')/speed)."""
    ux, uy = direction
    worst = 0.0
    for x, y in users:
        qx, qy = x - station[0], y - station[1]
        across = abs(qx * uy - qy * ux)
        if across >= lit_radius_m:
            return math.inf
        r_eff = math.sqrt(lit_radius_m**2 - across**2)
        worst = max(worst, (offset_m - 2.0 * r_eff) / speed_mps)
    return max(0.0, worst)


def choose_hold(
    station: tuple[float, float],
    lit_radius_m: float,
    users: Sequence[tuple[float, float]],
    speed_mps: float,
    keep_clear: Sequence[tuple[float, float]] = (),
    *,
    clear_m: float = 1.0,
    toward: tuple[float, float] | None = None,
    offset_m: float = HOLD_OFFSET_M,
    max_offset_m: float | None = None,
    directions: int = 36,
) -> HoldChoice | None:
    """The hold/exit pair with the shortest swap darkness whose points both keep ``clear_m``
    from every point in ``keep_clear`` (other stations, their hold and exit points). In each
    direction the pair is put as far out as :data:`HOLD_OFFSET_STEP_M` steps allow up to
    ``max_offset_m`` (default ``offset_m``: that offset only) where that is clear and keeps
    its users no darker than ``offset_m`` would: the farther out, the more two drones' drift
    the hold and the exit point leave room for (docs/separation.md#the-hand-over). Ties go
    to the farther pair, then to the hold nearer ``toward`` (the pads). None if no
    direction is clear."""
    top = offset_m if max_offset_m is None else max(offset_m, max_offset_m)
    steps = int(round((top - offset_m) / HOLD_OFFSET_STEP_M))
    offsets = [round(offset_m + k * HOLD_OFFSET_STEP_M, 3) for k in range(steps, -1, -1)]
    best: tuple[float, float, float, HoldChoice] | None = None
    for k in range(directions):
        ang = 2.0 * math.pi * k / directions
        u = (math.cos(ang), math.sin(ang))
        base_dark = swap_dark_s(station, lit_radius_m, users, u, offset_m, speed_mps)
        if not math.isfinite(base_dark):
            continue
        for off in offsets:
            hold = (station[0] + off * u[0], station[1] + off * u[1])
            ext = (station[0] - off * u[0], station[1] - off * u[1])
            if any(math.dist(pt, c) < clear_m for pt in (hold, ext) for c in keep_clear):
                continue
            dark = swap_dark_s(station, lit_radius_m, users, u, off, speed_mps)
            if dark > base_dark + 1e-9:
                continue  # farther out darkens its users at a swap: not at this price
            near = math.dist(hold, toward) if toward is not None else 0.0
            key = (round(dark, 2), -off, near)
            if best is None or key < best[:3]:
                best = (key[0], key[1], key[2], HoldChoice(hold, ext, dark))
            break
    return None if best is None else best[3]


# --- deconfliction of a set of sorties ---------------------------------------------------------


@dataclass(frozen=True)
class SortieRequest:
    """One sortie to place in time and height: its geometry without a layer, when it wants
    to take off, how long it holds and lights, and how it may move in time."""

    name: str
    pad: tuple[float, float]
    geometry: SortieGeometry  # layer_m is a placeholder; deconflict chooses it
    takeoff_s: float
    hold_s: float
    light_s: float
    earlier_ok_s: float = 0.0  # may take off this much earlier (a relief holds longer)
    # A relief moves in at this time whatever layer it flies (a higher one reaches the hold
    # point later and holds less); None: it holds ``hold_s`` less any shift.
    move_in_s: float | None = None


@dataclass(frozen=True)
class Placement:
    """What :func:`deconflict` chose for one request."""

    name: str
    layer_m: float
    takeoff_s: float
    shift_s: float
    track: Track


def place(
    req: SortieRequest,
    placed: Sequence[Placement],
    layers_m: Sequence[float],
    speed_mps: float,
    rule: SeparationRule = DEFAULT_RULE,
    *,
    pads: Mapping[str, tuple[float, float]] | None = None,
    slack_s: float = 1.0,
    exact_with: frozenset[str] = frozenset(),
    max_shift_s: float = 120.0,
    max_later_s: float | None = None,
    not_before_s: float = -math.inf,
    fits: Callable[[SortieGeometry, float], bool] | None = None,
) -> Placement | None:
    """A layer and takeoff time for ``req`` whose track breaks the rule with none of
    ``placed`` (with ``slack_s`` of timing error either way; the tracks named in
    ``exact_with``, the drone it relieves, are judged without slack: their swap is
    choreographed) and that takes off :data:`STAGGER_S` from any takeoff on a neighbouring
    pad (``pads`` names each placed track's pad). Shifts tried: 0, then earlier (within
    ``earlier_ok_s``) and later (within ``max_later_s``) in STAGGER_S steps, never before
    ``not_before_s`` (the drone is not ready: it is still flying or recharging); if that is
    later than the request, shifts start from it. A relief (``req.move_in_s``) that would
    reach its hold point after its swap is taken only where ``max_later_s`` is None (a late
    relief, the last resort). With ``fits`` (the drone's battery, given
    the geometry on a layer and the hold), only candidates it allows. None if nothing fits
    within ``max_shift_s``."""
    base_shift = max(0.0, not_before_s - req.takeoff_s)
    later_cap = max_shift_s if max_later_s is None else min(max_shift_s, max_later_s)
    later_cap = max(later_cap, base_shift)
    shifts = [base_shift] if base_shift > 0 else [0.0]
    for k in range(1, int(max_shift_s / STAGGER_S) + 1):
        earlier = base_shift == 0 and k * STAGGER_S <= req.earlier_ok_s + 1e-9
        if earlier and req.takeoff_s - k * STAGGER_S >= not_before_s - 1e-9:
            shifts.append(-k * STAGGER_S)
        if base_shift + k * STAGGER_S <= later_cap + 1e-9:
            shifts.append(base_shift + k * STAGGER_S)
    pad_of = pads or {}
    neighbour_takeoffs = [
        pl.takeoff_s
        for pl in placed
        if pl.name in pad_of and math.dist(pad_of[pl.name], req.pad) < NEIGHBOUR_PAD_M - 1e-9
    ]
    # Every placed track's pieces in one array: a candidate is screened against all of them
    # at once, and only the tracks it may meet are sampled (first_conflict).
    slack_of = [0.0 if pl.name in exact_with else slack_s for pl in placed]
    per_track = [pl.track.segments for pl in placed]
    pieces = np.concatenate(per_track) if placed else np.empty((0, 14))
    owner = np.repeat(np.arange(len(placed)), [len(x) for x in per_track])
    piece_slack = np.asarray(slack_of, dtype=float)[owner]
    hot = list(range(len(placed)))[::-1]  # the latest placed first: likeliest in the way
    for shift in shifts:
        t0 = req.takeoff_s + shift
        if any(abs(t - t0) < STAGGER_S - 1e-9 for t in neighbour_takeoffs):
            continue
        hold = max(0.0, req.hold_s - shift)  # earlier = holds longer; later = holds less
        for layer in _layer_order(layers_m, placed, t0):
            g = SortieGeometry(
                req.geometry.pad, req.geometry.station, req.geometry.altitude_m,
                req.geometry.hold, req.geometry.exit, layer,
            )  # fmt: skip
            if req.move_in_s is not None:
                late_s = t0 + time_to_hold_s(g, speed_mps) - req.move_in_s
                if late_s > 1e-6 and max_later_s is not None:
                    continue  # at its hold point after the swap: only where nothing else is
                hold = max(0.0, -late_s)
            if fits is not None and not fits(g, hold):
                continue
            track = sortie_track(req.name, g, speed_mps, t0, hold, req.light_s)
            may_meet = np.zeros(len(placed), dtype=bool)
            idx = _pieces_by_box(rule, track, pieces, piece_slack)
            lo, hi, near = _near_pieces(rule, track.segments, pieces[idx], piece_slack[idx])
            ia, ib = np.nonzero(near)
            whose = owner[idx[ib]]
            may_meet[whose] = True
            clash = None
            for pos, k in enumerate(hot):
                if not may_meet[k]:
                    continue
                mine = whose == k
                spans = np.column_stack((lo[ia[mine], ib[mine]], hi[ia[mine], ib[mine]]))
                other = placed[k].track
                if _first_conflict_within(rule, track, other, slack_of[k], SAMPLE_S, spans):
                    clash = pos
                    break
            if clash is None:
                return Placement(req.name, layer, t0, shift, track)
            # The track in the way is the likeliest to be in the way of the next try too.
            hot.insert(0, hot.pop(clash))
    return None


def deconflict(
    requests: Sequence[SortieRequest],
    layers_m: Sequence[float],
    speed_mps: float,
    rule: SeparationRule = DEFAULT_RULE,
    *,
    slack_s: float = 1.0,
    max_shift_s: float = 120.0,
) -> list[Placement]:
    """Place each request in the order given (earlier takeoffs first) with :func:`place`
    against every one placed before it; a request nothing fits raises ValueError."""
    placed: list[Placement] = []
    pads: dict[str, tuple[float, float]] = {}
    for req in requests:
        pl = place(req, placed, layers_m, speed_mps, rule, pads=pads, slack_s=slack_s,
                   max_shift_s=max_shift_s)  # fmt: skip
        if pl is None:
            raise ValueError(f"{req.name}: no layer and takeoff within {max_shift_s:g} s is clear")
        placed.append(pl)
        pads[req.name] = req.pad
    return placed


def _layer_order(layers_m: Sequence[float], placed: Sequence[Placement], t0: float) -> list[float]:
    """The lowest layer first (the least climbing, the least energy); a higher one only
    where the lower ones conflict."""
    del placed, t0
    return sorted(layers_m)


# --- the check on flown (or planned) tracks ------------------------------------------------


@dataclass(frozen=True)
class SeparationReport:
    """The separation of a set of tracks over time (from the SITL's truth or a plan).

    ``min_close_horizontal_m`` is the issue's figure: the least horizontal distance between
    two airborne drones that were less than ``vertical_m`` apart in height (inf if never);
    ``series`` has, per sample time, the least 3-D distance between any two airborne drones
    (NaN with fewer than two in the air)."""

    min_close_horizontal_m: float
    min_distance_m: float
    violations: tuple[Conflict, ...]  # the first sample of every stretch of violation
    violation_s: float  # sampled time during which some pair broke the rule
    series: tuple[tuple[float, float], ...]

    @property
    def ok(self) -> bool:
        return not self.violations


def separation_report(
    rule: SeparationRule,
    tracks: Mapping[str, Sequence[tuple[float, float, float, float, bool]] | NDArray[np.float64]],
    step_s: float = 0.1,
) -> SeparationReport:
    """Judge flown tracks: ``tracks[name]`` is a time-ordered list of samples
    ``(t_s, x_m, y_m, z_m, airborne)`` (the SITL's trace), or an (N, 5) array of them.
    Samples are put on one time grid by holding each drone's last sample (a 10 Hz trace, a
    0.1 s grid)."""
    names = sorted(tracks)
    rows = {n: np.asarray(tracks[n], dtype=np.float64).reshape(-1, 5) for n in names}
    if not names:
        return SeparationReport(math.inf, math.inf, (), 0.0, ())
    t_lo = min(float(r[0, 0]) for r in rows.values() if len(r))
    t_hi = max(float(r[-1, 0]) for r in rows.values() if len(r))
    grid = np.arange(t_lo, t_hi + step_s / 2, step_s)
    pos = np.full((len(names), len(grid), 3), np.nan)
    for i, n in enumerate(names):
        r = rows[n]
        if not len(r):
            continue
        ts = r[:, 0]
        idx = np.searchsorted(ts, grid, side="right") - 1
        ok = idx >= 0
        arr = r[:, 1:4].copy()
        arr[r[:, 4] == 0, 2] = np.nan  # not airborne
        pos[i, ok] = arr[idx[ok]]
        pos[i, grid > ts[-1] + 1.0] = np.nan  # a trace that ended says nothing more
    pos[..., 2] = np.where(pos[..., 2] > rule.airborne_above_m, pos[..., 2], np.nan)
    min_close = math.inf
    min_dist = np.full(len(grid), np.inf)
    bad_any = np.zeros(len(grid), dtype=bool)
    violations: list[Conflict] = []
    airborne = ~np.isnan(pos[..., 2])
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            # Only the instants both are airborne (where every position is known) count.
            at = np.flatnonzero(airborne[i] & airborne[j])
            if not len(at):
                continue
            wash, sep, dh, dz = _violations(rule, pos[i, at], pos[j, at])
            min_dist[at] = np.minimum(min_dist[at], np.sqrt(dh**2 + dz**2))
            close = dz < rule.vertical_m
            if close.any():
                min_close = min(min_close, float(dh[close].min()))
            bad_at = wash | sep
            if not bad_at.any():
                continue
            bad = np.zeros(len(grid), dtype=bool)
            bad[at] = bad_at
            bad_any |= bad
            starts = np.flatnonzero(bad & ~np.concatenate(([False], bad[:-1])))
            for k in np.searchsorted(at, starts):
                kind = ConflictKind.DOWNWASH if wash[k] else ConflictKind.SEPARATION
                violations.append(
                    Conflict(names[i], names[j], float(grid[at[k]]), kind, float(dh[k]),
                             float(dz[k]))
                )  # fmt: skip
    # Python floats in bulk (tolist), rounded as before: one series point per 0.1 s of run.
    finite = np.where(np.isfinite(min_dist), min_dist, np.nan).tolist()
    series = tuple((round(t, 3), d) for t, d in zip(grid.tolist(), finite, strict=True))
    return SeparationReport(
        min_close_horizontal_m=min_close,
        min_distance_m=float(min_dist.min()) if len(min_dist) else math.inf,
        violations=tuple(sorted(violations, key=lambda c: c.t_s)),
        violation_s=float(bad_any.sum()) * step_s,
        series=series,
    )
