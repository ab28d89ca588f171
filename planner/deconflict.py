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
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.tello import LAND_DURATION_S, TAKEOFF_DURATION_S, TAKEOFF_HEIGHT_M

__all__ = [
    "DEFAULT_RULE",
    "PLAN_RULE",
    "HOLD_OFFSET_M",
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
    "swap_dark_s",
]

HOLD_OFFSET_M = 1.5  # hold and exit points beside the station (the issue's ≥ 1.5 m lateral)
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

    def sample(self, times_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Positions (T, 3) at ``times_s``; NaN where the drone is not in the air."""
        t = np.array([p.t_s for p in self.points])
        out = np.full((len(times_s), 3), np.nan)
        inside = (times_s >= t[0]) & (times_s <= t[-1])
        for k, coord in enumerate(("x_m", "y_m", "z_m")):
            vals = np.array([getattr(p, coord) for p in self.points])
            out[inside, k] = np.interp(times_s[inside], t, vals)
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


def _bbox(t: Track) -> tuple[float, float, float, float, float, float]:
    xs = [p.x_m for p in t.points]
    ys = [p.y_m for p in t.points]
    zs = [p.z_m for p in t.points]
    return min(xs), max(xs), min(ys), max(ys), min(zs), max(zs)


def _apart(rule: SeparationRule, a: Track, b: Track) -> bool:
    """The two tracks' boxes are farther apart than the rule reaches: no check needed."""
    ax0, ax1, ay0, ay1, az0, az1 = _bbox(a)
    bx0, bx1, by0, by1, bz0, bz1 = _bbox(b)
    reach = max(rule.horizontal_m, rule.downwash_radius_m)
    gap_x = max(bx0 - ax1, ax0 - bx1, 0.0)
    gap_y = max(by0 - ay1, ay0 - by1, 0.0)
    gap_z = max(bz0 - az1, az0 - bz1, 0.0)
    return math.hypot(gap_x, gap_y) >= reach or gap_z > max(rule.vertical_m, rule.downwash_depth_m)


def first_conflict(
    rule: SeparationRule, a: Track, b: Track, *, slack_s: float = 0.0, step_s: float = SAMPLE_S
) -> Conflict | None:
    """The first sampled moment ``a`` and ``b`` break the rule, with ``b`` allowed to run up
    to ``slack_s`` early or late (the flown timing is not the planned one)."""
    lo = max(a.start_s, b.start_s - slack_s)
    hi = min(a.end_s, b.end_s + slack_s)
    if hi < lo or _apart(rule, a, b):
        return None
    times = np.arange(lo, hi + step_s, step_s)
    pa = a.sample(times)
    # Timing error in half-second steps: between them a drone moves at most 0.5 m at the
    # SDK's top speed, inside the planning margin's reach for a pass-by.
    shift_step = max(step_s, 0.5)
    shifts = (
        np.arange(-slack_s, slack_s + shift_step / 2, shift_step) if slack_s > 0 else np.zeros(1)
    )
    best: Conflict | None = None
    for sh in shifts:
        pb = b.sample(times + sh)
        wash, sep, dh, dz = _violations(rule, pa, pb)
        bad = wash | sep
        if bad.any():
            i = int(np.argmax(bad))
            kind = ConflictKind.DOWNWASH if wash[i] else ConflictKind.SEPARATION
            c = Conflict(a.name, b.name, float(times[i]), kind, float(dh[i]), float(dz[i]))
            if best is None or c.t_s < best.t_s:
                best = c
    return best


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


def sortie_track(
    name: str,
    geom: SortieGeometry,
    speed_mps: float,
    takeoff_s: float,
    hold_s: float,
    light_s: float,
) -> Track:
    """The sortie's path in time: takeoff at ``takeoff_s``, ``hold_s`` at the hold point
    (lighting, waiting for the swap), ``light_s`` on station."""
    px, py = geom.pad
    pts = [Waypoint(takeoff_s, px, py, 0.0)]
    t = takeoff_s + TAKEOFF_DURATION_S
    pts.append(Waypoint(t, px, py, TAKEOFF_HEIGHT_M))
    prev = (px, py, TAKEOFF_HEIGHT_M)
    for leg, pt in geom.legs():
        t += math.dist(prev, pt) / speed_mps
        pts.append(Waypoint(t, *pt))
        if leg == "descend" and hold_s > 0:
            t += hold_s
            pts.append(Waypoint(t, *pt))
        if leg == "move_in" and light_s > 0:
            t += light_s
            pts.append(Waypoint(t, *pt))
        prev = pt
    t += LAND_DURATION_S
    pts.append(Waypoint(t, px, py, 0.0))
    return Track(name, tuple(pts))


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
    directions: int = 36,
) -> HoldChoice | None:
    """The hold/exit pair with the shortest swap darkness whose points both keep ``clear_m``
    from every point in ``keep_clear`` (other stations, their hold and exit points); ties
    go to the hold nearer ``toward`` (the pads). None if no direction is clear."""
    best: tuple[float, float, HoldChoice] | None = None
    for k in range(directions):
        ang = 2.0 * math.pi * k / directions
        u = (math.cos(ang), math.sin(ang))
        hold = (station[0] + offset_m * u[0], station[1] + offset_m * u[1])
        ext = (station[0] - offset_m * u[0], station[1] - offset_m * u[1])
        if any(math.dist(pt, c) < clear_m for pt in (hold, ext) for c in keep_clear):
            continue
        dark = swap_dark_s(station, lit_radius_m, users, u, offset_m, speed_mps)
        if not math.isfinite(dark):
            continue
        near = math.dist(hold, toward) if toward is not None else 0.0
        key = (round(dark, 2), near)
        if best is None or key < best[:2]:
            best = (key[0], key[1], HoldChoice(hold, ext, dark))
    return None if best is None else best[2]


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
) -> Placement | None:
    """A layer and takeoff time for ``req`` whose track breaks the rule with none of
    ``placed`` (with ``slack_s`` of timing error either way; the tracks named in
    ``exact_with``, the drone it relieves, are judged without slack: their swap is
    choreographed) and that takes off :data:`STAGGER_S` from any takeoff on a neighbouring
    pad (``pads`` names each placed track's pad). Shifts tried: 0, then earlier (within
    ``earlier_ok_s``) and later (within ``max_later_s``) in STAGGER_S steps, never before
    ``not_before_s`` (the drone is not ready: it is still flying or recharging); if that is
    later than the request, shifts start from it. None if nothing fits within
    ``max_shift_s``."""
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
    hot = list(reversed(placed))  # the latest placed first: the likeliest neighbours in time
    for shift in shifts:
        t0 = req.takeoff_s + shift
        if any(
            math.dist(pad_of[pl.name], req.pad) < NEIGHBOUR_PAD_M - 1e-9
            and abs(pl.takeoff_s - t0) < STAGGER_S - 1e-9
            for pl in placed
            if pl.name in pad_of
        ):
            continue
        hold = max(0.0, req.hold_s - shift)  # earlier = holds longer; later = holds less
        for layer in _layer_order(layers_m, placed, t0):
            g = SortieGeometry(
                req.geometry.pad, req.geometry.station, req.geometry.altitude_m,
                req.geometry.hold, req.geometry.exit, layer,
            )  # fmt: skip
            track = sortie_track(req.name, g, speed_mps, t0, hold, req.light_s)
            clash = None
            for k, pl in enumerate(hot):
                if pl.track.end_s + slack_s < track.start_s:
                    continue
                if pl.track.start_s - slack_s > track.end_s:
                    continue
                s_k = 0.0 if pl.name in exact_with else slack_s
                if first_conflict(rule, track, pl.track, slack_s=s_k) is not None:
                    clash = k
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
    tracks: Mapping[str, Sequence[tuple[float, float, float, float, bool]]],
    step_s: float = 0.1,
) -> SeparationReport:
    """Judge flown tracks: ``tracks[name]`` is a time-ordered list of samples
    ``(t_s, x_m, y_m, z_m, airborne)`` (the SITL's trace). Samples are put on one time grid
    by holding each drone's last sample (a 10 Hz trace, a 0.1 s grid)."""
    names = sorted(tracks)
    series_t: list[float] = []
    if not names:
        return SeparationReport(math.inf, math.inf, (), 0.0, ())
    t_lo = min(s[0][0] for s in tracks.values() if s)
    t_hi = max(s[-1][0] for s in tracks.values() if s)
    grid = np.arange(t_lo, t_hi + step_s / 2, step_s)
    pos = np.full((len(names), len(grid), 3), np.nan)
    for i, n in enumerate(names):
        s = tracks[n]
        if not s:
            continue
        ts = np.array([r[0] for r in s])
        idx = np.searchsorted(ts, grid, side="right") - 1
        ok = idx >= 0
        arr = np.array([(r[1], r[2], r[3] if r[4] else np.nan) for r in s], dtype=float)
        pos[i, ok] = arr[idx[ok]]
        pos[i, grid > ts[-1] + 1.0] = np.nan  # a trace that ended says nothing more
    pos[..., 2] = np.where(pos[..., 2] > rule.airborne_above_m, pos[..., 2], np.nan)
    min_close = math.inf
    min_dist = np.full(len(grid), np.inf)
    bad_any = np.zeros(len(grid), dtype=bool)
    violations: list[Conflict] = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            p, q = pos[i], pos[j]
            both = ~np.isnan(p[:, 2]) & ~np.isnan(q[:, 2])
            if not both.any():
                continue
            wash, sep, dh, dz = _violations(rule, np.nan_to_num(p), np.nan_to_num(q))
            wash &= both
            sep &= both
            d3 = np.where(both, np.sqrt(dh**2 + dz**2), np.inf)
            min_dist = np.minimum(min_dist, d3)
            close = both & (dz < rule.vertical_m)
            if close.any():
                min_close = min(min_close, float(dh[close].min()))
            bad = wash | sep
            bad_any |= bad
            starts = np.flatnonzero(bad & ~np.concatenate(([False], bad[:-1])))
            for k in starts:
                kind = ConflictKind.DOWNWASH if wash[k] else ConflictKind.SEPARATION
                violations.append(
                    Conflict(names[i], names[j], float(grid[k]), kind, float(dh[k]), float(dz[k]))
                )
    series_t = list(grid)
    series = tuple(
        (round(float(t), 3), float(d) if math.isfinite(d) else math.nan)
        for t, d in zip(series_t, min_dist, strict=True)
    )
    return SeparationReport(
        min_close_horizontal_m=min_close,
        min_distance_m=float(min_dist.min()) if len(min_dist) else math.inf,
        violations=tuple(sorted(violations, key=lambda c: c.t_s)),
        violation_s=float(bad_any.sum()) * step_s,
        series=series,
    )
