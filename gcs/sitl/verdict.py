"""Judge a run by what the simulated drones really did, not by what the station believes.

The evidence is the SITL's own record (:mod:`sim.record`): each drone's pose trace (10 Hz in
simulated time: position, height, battery, flying, lamp) and the log of every command datagram
it received and executed. From it, and from the scenario alone (the plan is not evidence):

* **lit**: a user is lit at an instant when some drone is flying with its lamp on (when the
  mission uses the lamp), at a height inside the user's level range, and the user lies inside
  that drone's lit disc ``r = h·tan α``, both within 0.1 m (how well a Tello holds a hover,
  the missions' acceptance radius). Each user must be lit for its full ``duration_s`` from
  the first moment it is lit, with no dark gap longer than ``gap_tolerance_s``.
  Under the lux model (a user with a ``target_lx``), a user is lit when the light of every
  flying drone with its lamp on, summed at the user (:mod:`planner.illuminance`, each drone
  taken 0.1 m nearer its nadir), reaches its target.
* **reserve**: no drone's battery fell below the reserve while it flew.
* **landed at base**: at the end every drone is on the ground within ``base_tolerance_m`` of
  its takeoff point; under field realism (``landing``, :class:`LandingModel`) within 0.3 m
  where a mission pad lies under its takeoff point, and elsewhere within what dead reckoning
  honestly gets by the SITL's own error model: three standard deviations of the summed
  per-move errors of the motions it ran plus the hover drift over its time in the air
  (docs/sitl.md#field-realism), never less than ``base_tolerance_m``.
* **separation** (:func:`separation`, docs/separation.md): at no sampled moment are two
  airborne drones within 1.0 m horizontally unless 1.0 m apart vertically, nor one in the
  other's downwash column (0.5 m across, 1.5 m deep); **no collision**: the SITL recorded no
  two drones within 0.3 m (``contacts``, :mod:`sim.bodies`); **swap darkness**: around each
  hand-over (``swaps``) no user of the station dark longer than ``gap_tolerance_s``.
* **no move twice**: no motion ran twice because a lost reply was answered by a blind re-send.
  The SITL sees datagrams, not intent, so the sender's retransmissions are what tells a repeat
  from a second identical move: a *retransmitted* motion datagram (the same text arriving again
  while the first copy's reply never reached the sender) must not have been executed again.
  Without that knowledge the check looks at the record alone: two identical motions back to
  back where the first one's reply was dropped count as a double execution.
  **By physics** (when the run says what each drone was asked to fly, ``motion_budgets``): the
  executed motions' path — horizontal metres, vertical metres and degrees turned, summed over
  every motion the SITL ran, from its own poses before and after each — must not exceed the
  path the drone's missions need (:func:`route_motion` of each mission's waypoints) by more
  than :data:`MOTION_TOLERANCE`. A leg flown twice, whether re-sent with the same text or
  re-planned from a stale position with a different one, adds its length; a move cut short or
  a mission aborted only ever flies less. Flying less than needed is not this check's business
  (the light and landed-at-base checks see what it costs). A mission-pad-guided move
  (``go x y z speed mN``) is left out of the sum: it flies to a point in the pad's frame, so
  running it twice moves nothing the second time, and its length is the drift it cancels
  (bounded by the pad camera's footprint), not a leg of the plan. Under field realism the
  level motion a drone flies low (at most :data:`PAD_SEARCH_TOP_M`) within
  :data:`PAD_SEARCH_ZONE_M` of a mission pad is left out too: that is the landing's search
  for its pad and its flight over the pad it found (``bridge.tasks.Recentre``), re-anchoring
  on the floor's marks, not a leg of the plan; a leg re-flown there still counts by its
  height, and a re-sent datagram by the record-only rule.

Pure functions over plain data: the run hands in the traces and records; tests can build them.
"""

from __future__ import annotations

import itertools
import math
import operator
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planner.deconflict import DEFAULT_RULE, SeparationReport, SeparationRule, separation_report
from planner.illuminance import Lamp, Source, illuminance_lx

__all__ = [
    "MOTION_TOLERANCE",
    "Check",
    "Swap",
    "separation",
    "DroneEvidence",
    "LandingModel",
    "MotionTolerance",
    "MotionTotals",
    "UserNeed",
    "UserResult",
    "Verdict",
    "executed_motion",
    "judge",
    "motion_excess",
    "route_motion",
    "lit_intervals",
    "lux_intervals",
    "merge_intervals",
]

Interval = tuple[float, float]


@dataclass(frozen=True)
class UserNeed:
    """One user as the scenario asks: where (local metres, base frame), which heights light
    it (its level's range) and for how long."""

    id: str
    x_m: float
    y_m: float
    h_lo_m: float
    h_hi_m: float
    duration_s: float
    target_lx: float | None = None  # the lux model: lit when the summed light reaches it


@dataclass(frozen=True)
class DroneEvidence:
    """What one SITL drone did: its pose trace and its command record (``sim.record`` types or
    anything with the same fields)."""

    name: str
    trace: Sequence[Any]  # TraceSample: time_s, x_m, y_m, height_m, yaw_deg, battery_pct, ...
    record: Sequence[Any] = ()  # CommandRecord: text, executed, kind, index, delivered, ...
    replies: Sequence[Any] = ()  # ReplyRecord: command_index, dropped
    # Where the trace's origin lies in the scene frame (the scenario's base: the SITL puts each
    # drone's takeoff point at its own (0, 0)).
    scene_offset_m: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str


@dataclass(frozen=True)
class UserResult:
    id: str
    asked_s: float
    delivered_s: float
    first_lit_s: float | None
    longest_gap_s: float
    lit: bool = False  # for its full duration within the gap tolerance
    # Light delivered while lit (lux model): the least and the median, lux.
    lux_min: float | None = None
    lux_median: float | None = None


@dataclass(frozen=True)
class Verdict:
    """The outcome: every check, per-user light, per-drone battery extremes."""

    checks: tuple[Check, ...]
    users: tuple[UserResult, ...]
    min_battery_pct: Mapping[str, float]
    end_battery_pct: Mapping[str, float]
    double_moves: tuple[str, ...] = field(default=())
    # Bodies (docs/separation.md): the separation from the SITL's truth, collisions, swaps.
    separation: Mapping[str, Any] = field(default_factory=dict)
    swaps: tuple[Mapping[str, Any], ...] = ()
    # Each flown drone's landing: metres from its takeoff point (truth) and what it may be.
    landings: Mapping[str, Mapping[str, float]] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(c.ok for c in self.checks)

    @property
    def light_asked_s(self) -> float:
        return sum(u.asked_s for u in self.users)

    @property
    def light_delivered_s(self) -> float:
        return sum(u.delivered_s for u in self.users)

    @property
    def users_lit(self) -> int:
        return sum(1 for u in self.users if u.lit)

    def failures(self) -> list[str]:
        return [f"{c.name}: {c.detail}" for c in self.checks if not c.ok]

    def as_dict(self) -> dict[str, Any]:
        return {
            "passed": self.passed,
            "checks": [{"name": c.name, "ok": c.ok, "detail": c.detail} for c in self.checks],
            "light_asked_s": round(self.light_asked_s, 2),
            "light_delivered_s": round(self.light_delivered_s, 2),
            "users_lit": self.users_lit,
            "users": [
                {
                    "id": u.id,
                    "asked_s": u.asked_s,
                    "delivered_s": round(u.delivered_s, 2),
                    "first_lit_s": None if u.first_lit_s is None else round(u.first_lit_s, 2),
                    "longest_gap_s": round(u.longest_gap_s, 2),
                    "lux_min": None if u.lux_min is None else round(u.lux_min, 3),
                    "lux_median": None if u.lux_median is None else round(u.lux_median, 3),
                }
                for u in self.users
            ],
            "min_battery_pct": dict(self.min_battery_pct),
            "end_battery_pct": dict(self.end_battery_pct),
            "double_moves": list(self.double_moves),
            "separation": dict(self.separation),
            "swaps": [dict(s) for s in self.swaps],
            "landings": {k: dict(v) for k, v in self.landings.items()},
        }


@dataclass(frozen=True)
class Swap:
    """A hand-over to judge: at ``t_s`` (SITL time) a relief moved in to ``station``, whose
    users are ``users``."""

    station: str
    duty: str
    t_s: float
    users: tuple[str, ...]


_SAMPLE_FIELDS = ("time_s", "x_m", "y_m", "height_m", "yaw_deg", "battery_pct", "flying",
                  "lamp_on")  # fmt: skip
_T, _X, _Y, _H, _BATTERY, _FLYING, _LAMP = 0, 1, 2, 3, 5, 6, 7
_SEPARATION_COLUMNS = [_T, _X, _Y, _H, _FLYING]
_AS_FIELDS = operator.attrgetter(*_SAMPLE_FIELDS)


def _samples_array(trace: Sequence[Any]) -> np.ndarray:
    """A trace as one (N, 8) float array, the samples' fields in ``_SAMPLE_FIELDS`` order
    (a flag as 1.0 or 0.0). The SITL's samples (``sim.record.TraceSample``) are tuples in
    that order and go straight in; anything else with those fields goes through them. A
    run's 13 traces hold some 40,000 samples: every check reads this array, not the
    samples' attributes."""
    n = len(trace)
    fields = getattr(type(trace[0]), "_fields", None) if n else None
    rows = trace if fields == _SAMPLE_FIELDS else map(_AS_FIELDS, trace)
    return np.fromiter(itertools.chain.from_iterable(rows), dtype=np.float64,
                       count=8 * n).reshape(n, 8)  # fmt: skip


def separation(
    drones: Sequence[DroneEvidence],
    *,
    start_s: float = -math.inf,
    rule: SeparationRule = DEFAULT_RULE,
) -> SeparationReport:
    """The separation rule judged on the SITL's truth (every drone's trace, in the scene
    frame): :func:`planner.deconflict.separation_report`. An invariant for any run."""
    return _separation(drones, [_samples_array(d.trace) for d in drones], start_s, rule)


def _separation(
    drones: Sequence[DroneEvidence],
    arrays: Sequence[np.ndarray],
    start_s: float,
    rule: SeparationRule = DEFAULT_RULE,
) -> SeparationReport:
    tracks = {}
    for d, samples in zip(drones, arrays, strict=True):
        rows = samples[:, _SEPARATION_COLUMNS]
        rows = rows[rows[:, 0] >= start_s]
        rows[:, 1] += d.scene_offset_m[0]
        rows[:, 2] += d.scene_offset_m[1]
        tracks[d.name] = rows
    return separation_report(rule, {k: v for k, v in tracks.items() if len(v)})


def _since(
    trace: Sequence[Any], samples: np.ndarray, start_s: float
) -> tuple[Sequence[Any], np.ndarray]:
    """The samples of ``trace`` at or after ``start_s`` (in order), and their rows of its
    array ``samples``."""
    keep = np.flatnonzero(samples[:, _T] >= start_s)
    if len(keep) == len(trace):
        return trace, samples
    if not len(keep):
        return [], samples[:0]
    lo, hi = int(keep[0]), int(keep[-1]) + 1
    if hi - lo == len(keep):  # one stretch (the SITL's times only grow)
        return trace[lo:hi], samples[lo:hi]
    return [trace[int(i)] for i in keep], samples[keep]


# --- intervals ------------------------------------------------------------------------------


def merge_intervals(intervals: Iterable[Interval]) -> list[Interval]:
    """Union of closed intervals, sorted."""
    out: list[Interval] = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1]:
            if b > out[-1][1]:
                out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def _samples_to_intervals(
    times: Sequence[float], flags: Sequence[bool], period_s: float
) -> list[Interval]:
    """Turn per-sample truth into intervals.

    Two consecutive lit samples light the whole span between them, however far apart: under
    an accelerated clock a busy CPU can delay the SITL's 10 Hz samples, and nothing changes
    in such a hole (the drone acts on commands only when its thread runs, so it cannot leave
    its station and come back unseen). A lit sample followed by an unlit one holds for one
    sample period at most: darkness is what an unlit sample shows.
    """
    return _lit_to_intervals(times, [i for i, f in enumerate(flags) if f], period_s)


def _lit_to_intervals(
    times: Sequence[float], lit: Sequence[int], period_s: float
) -> list[Interval]:
    """:func:`_samples_to_intervals` given the (ascending) indices of the lit samples only."""
    out: list[Interval] = []
    n = len(times)
    lit_set = set(lit)
    for i in lit:
        t = times[i]
        if i + 1 < n:
            nxt = times[i + 1]
            end = nxt if i + 1 in lit_set else min(nxt, t + period_s)
        else:
            end = t
        out.append((t, max(end, t)))
    return merge_intervals(out)


def _lit_runs(times: np.ndarray, lit: np.ndarray, period_s: float) -> list[Interval]:
    """:func:`_lit_to_intervals` of strictly increasing ``times`` with ``lit`` as an array,
    one interval per run of consecutive lit samples: each run is what merging its samples'
    intervals gives (each lit sample's reaches the next sample's time, where the next one's
    starts), and runs never touch (a run's last interval ends by the next sample's time,
    before the next run's first). The same floats, without a tuple per sample."""
    if not len(lit):
        return []
    cut = np.flatnonzero(np.diff(lit) != 1)
    first = np.concatenate((lit[:1], lit[cut + 1]))
    last = np.concatenate((lit[cut], lit[-1:]))
    t_last = times[last]
    after = last + 1
    has_next = after < len(times)
    nxt = times[np.minimum(after, len(times) - 1)]
    end = np.where(has_next, np.minimum(nxt, t_last + period_s), t_last)
    end = np.maximum(end, t_last)
    return list(zip(times[first].tolist(), end.tolist(), strict=True))


class _LampSamples:
    """One trace's samples that could light anyone (flying, lamp on if required), as arrays
    in the scene frame, so each user is judged with a few array operations. ``samples``:
    the trace as :func:`_samples_array` has it (built here if not given)."""

    def __init__(
        self,
        trace: Sequence[Any],
        require_lamp: bool,
        offset_xy_m: tuple[float, float],
        samples: np.ndarray | None = None,
    ) -> None:
        if samples is None:
            samples = _samples_array(trace)
        self.trace = trace
        self.t_s = samples[:, _T]
        # The run-at-a-time intervals need the sample times in strict order (the SITL's are).
        self.increasing = bool(np.all(self.t_s[1:] > self.t_s[:-1]))
        could = samples[:, _FLYING] != 0.0
        if require_lamp:
            could &= samples[:, _LAMP] != 0.0
        self.index = np.flatnonzero(could)
        self.x_m = samples[self.index, _X] + offset_xy_m[0]
        self.y_m = samples[self.index, _Y] + offset_xy_m[1]
        self.h_m = samples[self.index, _H]
        self.offset_xy_m = offset_xy_m

    @property
    def times(self) -> list[float]:
        return [s.time_s for s in self.trace]

    def intervals(
        self, user: UserNeed, tan_alpha: float, position_m: float, height_m: float,
        period_s: float,
    ) -> list[Interval]:  # fmt: skip
        """When this drone lit ``user`` (:func:`_lit_to_intervals` of :meth:`lit`)."""
        if self.increasing:
            lit = self._lit(user, tan_alpha, position_m, height_m)
            return _lit_runs(self.t_s, lit, period_s)
        return _lit_to_intervals(self.times, self.lit(user, tan_alpha, position_m, height_m),
                                 period_s)  # fmt: skip

    def lit(
        self, user: UserNeed, tan_alpha: float, position_m: float, height_m: float
    ) -> list[int]:
        """Indices (into the trace) of the samples that light ``user``."""
        return [int(i) for i in self._lit(user, tan_alpha, position_m, height_m)]

    def _lit(
        self, user: UserNeed, tan_alpha: float, position_m: float, height_m: float
    ) -> np.ndarray:
        if not len(self.index):
            return self.index
        h = self.h_m
        reach = h * tan_alpha + position_m
        dist = np.hypot(self.x_m - user.x_m, self.y_m - user.y_m)
        ok = (user.h_lo_m - height_m <= h) & (h <= user.h_hi_m + height_m) & (dist <= reach)
        # numpy's hypot may differ from math.hypot in the last bit: samples that close to
        # the disc's edge are decided as the per-sample rule decides them.
        ox, oy = self.offset_xy_m
        for k in np.flatnonzero(np.abs(dist - reach) <= 1e-9 * np.maximum(1.0, reach)):
            s = self.trace[int(self.index[k])]
            ok[k] = bool(
                user.h_lo_m - height_m <= s.height_m <= user.h_hi_m + height_m
                and math.hypot(s.x_m + ox - user.x_m, s.y_m + oy - user.y_m)
                <= s.height_m * tan_alpha + position_m
            )
        return self.index[ok]


def lit_intervals(
    trace: Sequence[Any],
    user: UserNeed,
    *,
    tan_alpha: float,
    require_lamp: bool,
    offset_xy_m: tuple[float, float] = (0.0, 0.0),
    position_tolerance_m: float = 0.1,
    height_tolerance_m: float = 0.1,
    period_s: float = 0.1,
) -> list[Interval]:
    """When this drone (trace) lit ``user``: flying, lamp on if required, height in the
    user's range, the user inside the lit disc. ``offset_xy_m`` maps trace coordinates to the
    scene frame (the drone's takeoff point in the scene)."""
    lamp = _LampSamples(trace, require_lamp, offset_xy_m)
    return _lamp_intervals(lamp, user, tan_alpha, position_tolerance_m, height_tolerance_m,
                           period_s)  # fmt: skip


def _lamp_intervals(
    lamp: _LampSamples,
    user: UserNeed,
    tan_alpha: float,
    position_m: float = 0.1,
    height_m: float = 0.1,
    period_s: float = 0.1,
) -> list[Interval]:
    return lamp.intervals(user, tan_alpha, position_m, height_m, period_s)


def lux_intervals(
    drones: Sequence[DroneEvidence],
    user: UserNeed,
    lamp: Lamp,
    *,
    require_lamp: bool,
    start_s: float = -math.inf,
    position_tolerance_m: float = 0.1,
    period_s: float = 0.1,
) -> tuple[list[Interval], list[float]]:
    """When the drones' summed light at ``user`` reached its target, and the lux it got then.

    Each drone's last sample holds until its next one (at most ``1.5·period_s`` before it
    counts as dark), so drones sampled at different instants add up on one time line.
    """
    assert user.target_lx is not None
    times = sorted({s.time_s for d in drones for s in d.trace if s.time_s >= start_s})
    if not times:
        return [], []
    grid = np.asarray(times, dtype=np.float64)
    total = np.zeros_like(grid)
    for d in drones:
        samples = [s for s in d.trace if s.time_s >= start_s]
        if not samples:
            continue
        ox, oy = d.scene_offset_m
        own = np.asarray([s.time_s for s in samples], dtype=np.float64)
        lux = np.zeros(len(samples), dtype=np.float64)
        for k, s in enumerate(samples):
            if not s.flying or (require_lamp and not s.lamp_on):
                continue
            dx, dy = user.x_m - (s.x_m + ox), user.y_m - (s.y_m + oy)
            r = math.hypot(dx, dy)
            near = max(0.0, r - position_tolerance_m) / r if r > 0 else 0.0
            lux[k] = illuminance_lx(
                lamp, (Source(user.x_m - dx * near, user.y_m - dy * near, s.height_m),),
                user.x_m, user.y_m,
            )  # fmt: skip
        idx = np.searchsorted(own, grid, side="right") - 1
        held = (idx >= 0) & (grid - own[np.clip(idx, 0, None)] <= 1.5 * period_s)
        total += np.where(held, lux[np.clip(idx, 0, None)], 0.0)
    flags = [bool(v >= user.target_lx * (1.0 - 1e-9)) for v in total]
    lit_lux = [float(v) for v, f in zip(total, flags, strict=True) if f]
    return _samples_to_intervals(times, flags, period_s), lit_lux


def _coverage(intervals: list[Interval], start: float, end: float) -> tuple[float, float]:
    """(covered seconds, longest gap) of [start, end] by sorted disjoint ``intervals``."""
    covered = 0.0
    longest = 0.0
    cursor = start
    for a, b in intervals:
        if b <= cursor:
            continue
        if a >= end:
            break
        a = max(a, cursor)
        longest = max(longest, a - cursor)
        b = min(b, end)
        covered += b - a
        cursor = b
    longest = max(longest, end - cursor)
    return covered, longest


# --- duplicates -----------------------------------------------------------------------------


def double_moves(drone: DroneEvidence, retransmissions: Sequence[str] | None = None) -> list[str]:
    """Motions that ran twice because a datagram was re-sent after a lost reply.

    ``retransmissions``: texts the sender knows it re-sent (same text, same move). When given,
    each is matched to the executed copies it produced; otherwise the record-only rule of the
    module docstring applies.
    """
    dropped_reply = {r.command_index for r in drone.replies if getattr(r, "dropped", False)} - {
        r.command_index for r in drone.replies if not getattr(r, "dropped", False)
    }
    delivered = [c for c in drone.record if getattr(c, "delivered", True)]
    out: list[str] = []
    for prev, cur in zip(delivered, delivered[1:], strict=False):
        if not (prev.executed and cur.executed and prev.text == cur.text):
            continue
        if cur.kind not in ("motion", "MOTION"):
            continue
        if retransmissions is not None:
            if cur.text in retransmissions:
                out.append(f"{drone.name}: {cur.text!r} at {cur.time_s:.1f}s")
        elif prev.reply is None or prev.index in dropped_reply:
            out.append(f"{drone.name}: {cur.text!r} at {cur.time_s:.1f}s")
    return out


# --- doubles by physics --------------------------------------------------------------------


@dataclass(frozen=True)
class MotionTotals:
    """A path's size, axis by axis: horizontal metres, vertical metres, degrees turned (all
    summed as absolute values, so going and coming back both count), and its reach: the
    farthest it gets horizontally from where it starts (an outbound leg flown twice and never
    flown back has the plan's length but twice its reach)."""

    horizontal_m: float = 0.0
    vertical_m: float = 0.0
    rotation_deg: float = 0.0
    reach_m: float = 0.0

    def __add__(self, other: MotionTotals) -> MotionTotals:
        return MotionTotals(
            self.horizontal_m + other.horizontal_m,
            self.vertical_m + other.vertical_m,
            self.rotation_deg + other.rotation_deg,
            max(self.reach_m, other.reach_m),
        )


@dataclass(frozen=True)
class MotionTolerance:
    """How much more than the plan a drone may fly before it counts as a double: a fixed
    slack per axis plus a fraction of what the plan needs (SDK centimetre rounding, the
    20 cm dead band of ``go``, a takeoff's own height)."""

    horizontal_m: float = 0.3
    vertical_m: float = 0.2
    rotation_deg: float = 10.0
    fraction: float = 0.03


MOTION_TOLERANCE = MotionTolerance()
TOUCHDOWN_M = 0.05  # a landing drone this close to the ground has landed


# The pad search (bridge.tasks.Recentre): flown at PAD_SEEK_ALT_M (0.8 m), the pad camera's
# window ending at 1.2 m; its ring lies ~0.45 m around where the estimate puts the pad, which
# dead reckoning puts up to ~0.9 m off: all of it within 1.5 m of the pad.
PAD_SEARCH_TOP_M = 1.3
PAD_SEARCH_ZONE_M = 1.5


@dataclass(frozen=True)
class LandingModel:
    """How far from its takeoff point a drone of the field SITL honestly lands
    (docs/sitl.md#field-realism). Over a mission pad the landing re-centres on the pad
    (``go 0 0 h speed mN`` flies without move error), so ``pad_tolerance_m``. Without one
    the drone lands where its dead reckoning says the pad is: each executed motion errs
    uniformly by ±``move_error_frac`` along and ±``heading_error_deg`` across (variance
    d²·(f² + θ²)/3), the errors of successive moves add up independently, and a hover drifts
    ``hover_drift_m_s`` in one direction (taken as one direction over the whole flight, the
    worst case: a lit hover is most of it). The bound is ``sigmas`` standard deviations of
    the moves' sum plus that drift; the sum of a few uniform errors has bounded tails, so
    three are beyond every draw but the rarest."""

    move_error_frac: float = 0.06
    heading_error_deg: float = 2.0
    hover_drift_m_s: float = 0.05 / 60.0
    sigmas: float = 3.0
    pad_tolerance_m: float = 0.3
    # The mission pads on the floor, in the traces' frame (metres from the base).
    pads_m: tuple[tuple[float, float], ...] = ()
    pad_match_m: float = 0.3  # a takeoff point this close to a pad stands on it

    def pad_under(self, xy_m: tuple[float, float]) -> bool:
        return any(math.dist(xy_m, p) <= self.pad_match_m for p in self.pads_m)

    def in_search(self, before: Sequence[float], after: Sequence[float]) -> bool:
        """A motion flown low near a mission pad, both ends (x, y, height)."""
        if max(before[2], after[2]) > PAD_SEARCH_TOP_M:
            return False
        return any(
            math.dist(before[:2], p) <= PAD_SEARCH_ZONE_M
            and math.dist(after[:2], p) <= PAD_SEARCH_ZONE_M
            for p in self.pads_m
        )

    def tolerance_m(self, drone: DroneEvidence, floor_m: float) -> float:
        """How far from its takeoff point ``drone`` may end up."""
        if not drone.trace:
            return floor_m
        first = drone.trace[0]
        if self.pad_under((first.x_m, first.y_m)):
            return self.pad_tolerance_m
        per_m2 = (self.move_error_frac**2 + math.radians(self.heading_error_deg) ** 2) / 3.0
        var = 0.0
        for c in drone.record:
            before, after = getattr(c, "pose_before", None), getattr(c, "pose_after", None)
            if not getattr(c, "executed", False) or before is None or after is None:
                continue
            if _pad_guided(getattr(c, "text", "")):
                continue
            var += math.hypot(after[0] - before[0], after[1] - before[1]) ** 2 * per_m2
        flying_s = sum(
            b.time_s - a.time_s for a, b in zip(drone.trace, drone.trace[1:], strict=False)
            if a.flying
        )  # fmt: skip
        return max(floor_m, self.sigmas * math.sqrt(var) + self.hover_drift_m_s * flying_s)


def _turn_deg(a: float, b: float) -> float:
    return abs((b - a + 180.0) % 360.0 - 180.0)


def _pad_guided(text: str) -> bool:
    """``go x y z speed mN`` (or ``m-1``/``m-2``): a move to a point in a mission pad's frame."""
    words = text.split()
    return len(words) == 6 and words[0] == "go" and words[5].startswith("m")


def executed_motion(drone: DroneEvidence, landing: LandingModel | None = None) -> MotionTotals:
    """What the drone's executed motions really moved it, from the SITL's poses before and
    after each one (a motion still running at the end counts up to the last trace sample);
    ``landing``: without the level part of a pad search (:meth:`LandingModel.in_search`)."""
    total = MotionTotals()
    last = drone.trace[-1] if drone.trace else None
    start: tuple[float, float] | None = None
    for c in drone.record:
        if not getattr(c, "executed", False) or _pad_guided(getattr(c, "text", "")):
            continue
        before = getattr(c, "pose_before", None)
        after = getattr(c, "pose_after", None)
        if after is None and last is not None:
            after = (last.x_m, last.y_m, last.height_m, last.yaw_deg)
        if before is None or after is None:
            continue
        bx, by, bh, byaw = before[:4]
        ax, ay, ah, ayaw = after[:4]
        if start is None:
            start = (bx, by)
        reach = math.hypot(ax - start[0], ay - start[1])
        level = math.hypot(ax - bx, ay - by)
        if landing is not None and landing.in_search(before, after):
            level = 0.0
        total += MotionTotals(level, abs(ah - bh), _turn_deg(byaw, ayaw), reach)
    return total


def _leg_motion(horizontal_m: float, up_m: float, witness_cm: int = 0) -> MotionTotals:
    """What one leg costs as the SDK flies it (planner.legs): a leg inside the 20 cm dead
    band is flown out past it and back (a 14 cm climb is ``up 34`` + ``down 20``); on plain
    firmware (``witness_cm``) each level ``go`` climbs its height witness, and the offset it
    leaves is flown back by a later leg (docs/tello-link.md#the-height-witness)."""
    from planner.legs import moves
    from planner.tello import SdkSyntaxError

    plain = MotionTotals(horizontal_m, abs(up_m))
    try:
        flown = moves(round(horizontal_m * 100), 0, round(up_m * 100), 100,
                      witness_cm=witness_cm, restore=bool(witness_cm))  # fmt: skip
    except SdkSyntaxError:  # a leg no SDK command flies: its plain length is the budget
        return plain
    h = sum(math.hypot(m.body_cm[0], m.body_cm[1]) for m in flown) / 100
    v = sum(abs(m.body_cm[2]) for m in flown) / 100
    return MotionTotals(max(horizontal_m, h), max(abs(up_m), v))


def route_motion(
    points: Sequence[tuple[float, float, float]],
    headings_deg: Sequence[float] = (),
    witness_cm: int = 0,
) -> MotionTotals:
    """The path a route of ``(x_m, y_m, height_m)`` points needs, flown leg by leg, plus the
    turns between successive ``headings_deg``; ``witness_cm``: flown by plain firmware."""
    total = MotionTotals()
    for (x0, y0, h0), (x1, y1, h1) in zip(points, points[1:], strict=False):
        total += _leg_motion(math.hypot(x1 - x0, y1 - y0), h1 - h0, witness_cm)
    if points:
        x0, y0, _ = points[0]
        total += MotionTotals(reach_m=max(math.hypot(x - x0, y - y0) for x, y, _ in points))
    turns = sum(_turn_deg(a, b) for a, b in zip(headings_deg, headings_deg[1:], strict=False))
    return total + MotionTotals(rotation_deg=turns)


def motion_excess(
    executed: MotionTotals, needed: MotionTotals, tolerance: MotionTolerance = MOTION_TOLERANCE
) -> list[str]:
    """Each axis on which ``executed`` exceeds ``needed`` beyond ``tolerance``, worded."""
    out = []
    for axis, words, slack in (
        ("horizontal_m", "{did:.2f} m horizontally flown, plan needs {need:.2f}",
         tolerance.horizontal_m),
        ("vertical_m", "{did:.2f} m vertically flown, plan needs {need:.2f}", tolerance.vertical_m),
        ("rotation_deg", "{did:.2f} ° turned, plan needs {need:.2f}", tolerance.rotation_deg),
        ("reach_m", "{did:.2f} m from its start reached, plan goes {need:.2f}",
         tolerance.horizontal_m),
    ):  # fmt: skip
        did, need = getattr(executed, axis), getattr(needed, axis)
        if did > need * (1.0 + tolerance.fraction) + slack:
            out.append(words.format(did=did, need=need))
    return out


# --- the verdict ----------------------------------------------------------------------------


def judge(
    users: Sequence[UserNeed],
    drones: Sequence[DroneEvidence],
    *,
    tan_alpha: float,
    reserve_pct: float,
    require_lamp: bool = True,
    gap_tolerance_s: float = 2.0,
    base_tolerance_m: float = 0.5,
    start_s: float = -math.inf,
    retransmissions: Mapping[str, Sequence[str]] | None = None,
    motion_budgets: Mapping[str, MotionTotals] | None = None,
    motion_tolerance: MotionTolerance = MOTION_TOLERANCE,
    lamp: Lamp | None = None,
    contacts: Sequence[Any] = (),
    swaps: Sequence[Swap] = (),
    swap_window_s: tuple[float, float] = (5.0, 10.0),
    landing: LandingModel | None = None,
) -> Verdict:
    """Every check of the module docstring over the drones' evidence (times ≥ ``start_s``).

    ``lamp`` (the lux model) judges users with a ``target_lx`` by their summed light;
    ``landing`` (field realism) sets each drone's landing tolerance and knows its pad
    search."""
    checks: list[Check] = []
    results: list[UserResult] = []
    lit_by_user: dict[str, list[Interval]] = {}
    # Each drone's trace from start_s (its samples and their array), and the samples that
    # could light anyone, once.
    arrays = [_samples_array(d.trace) for d in drones]
    kept = [_since(d.trace, a, start_s) for d, a in zip(drones, arrays, strict=True)]
    lamps: list[_LampSamples] = []
    for user in users:
        spans: list[Interval] = []
        lit_lux: list[float] = []
        if lamp is not None and user.target_lx is not None:
            spans, lit_lux = lux_intervals(
                drones, user, lamp, require_lamp=require_lamp, start_s=start_s
            )
        else:
            if not lamps:
                lamps = [_LampSamples(t, require_lamp, d.scene_offset_m, a)
                         for d, (t, a) in zip(drones, kept, strict=True)]  # fmt: skip
            for lamp_samples in lamps:
                spans += _lamp_intervals(lamp_samples, user, tan_alpha)
        merged = merge_intervals(spans)
        lit_by_user[user.id] = merged
        if not merged:
            results.append(UserResult(user.id, user.duration_s, 0.0, None, user.duration_s))
            continue
        first = merged[0][0]
        covered, gap = _coverage(merged, first, first + user.duration_s)
        lit = gap <= gap_tolerance_s and covered >= user.duration_s - gap_tolerance_s
        lux_min = min(lit_lux) if lit_lux else None
        lux_median = float(np.median(lit_lux)) if lit_lux else None
        results.append(
            UserResult(user.id, user.duration_s, covered, first, gap, lit, lux_min, lux_median)
        )
    dark = [r for r in results if r.first_lit_s is None]
    short = [r for r in results if r.first_lit_s is not None and not r.lit]
    if dark or short:
        parts = [f"{r.id} never lit" for r in dark[:3]]
        parts += [
            f"{r.id} lit {r.delivered_s:.0f}/{r.asked_s:.0f}s, gap {r.longest_gap_s:.1f}s"
            for r in short[:3]
        ]
        more = len(dark) + len(short) - len(parts)
        detail = "; ".join(parts) + (f"; +{more} more" if more > 0 else "")
        checks.append(Check("users lit", False, detail))
    else:
        checks.append(
            Check("users lit", True, f"{len(results)} users, no gap > {gap_tolerance_s:g}s")
        )

    min_batt: dict[str, float] = {}
    end_batt: dict[str, float] = {}
    low: list[str] = []
    not_home: list[str] = []
    landings: dict[str, dict[str, float]] = {}
    for d, (trace, samples) in zip(drones, kept, strict=True):
        if not trace:
            continue
        flying = np.flatnonzero(samples[:, _FLYING] != 0.0)
        lowest = None
        if len(flying):
            # The lowest flying sample's own value (the first of equal ones, as min() has it).
            lowest = trace[int(flying[np.argmin(samples[flying, _BATTERY])])].battery_pct
        min_batt[d.name] = lowest if lowest is not None else trace[-1].battery_pct
        end_batt[d.name] = trace[-1].battery_pct
        if lowest is not None and lowest < reserve_pct:
            low.append(f"{d.name} at {lowest:.0f}%")
        first, last = d.trace[0], trace[-1]
        dist = math.hypot(last.x_m - first.x_m, last.y_m - first.y_m)
        # The run ends when the station hears the drone is down, which a Tello reports from
        # its centimetre height: the last sample may catch the final centimetres of a landing.
        aloft = last.flying and last.height_m > TOUCHDOWN_M
        tol = base_tolerance_m if landing is None else landing.tolerance_m(d, base_tolerance_m)
        if len(flying):
            landings[d.name] = {"off_m": round(dist, 3), "allowed_m": round(tol, 3)}
        if aloft or dist > tol:
            where = "still flying" if aloft else f"{dist:.2f} m from base (allowed {tol:.2f})"
            not_home.append(f"{d.name} {where}")
    checks.append(
        Check(
            "battery reserve",
            not low,
            ", ".join(low) if low else f"every drone stayed ≥ {reserve_pct:g}%",
        )
    )
    checks.append(
        Check(
            "landed at base",
            not not_home,
            ", ".join(not_home)
            if not_home
            else f"all within {base_tolerance_m:g} m"
            if landing is None
            else "all within their tolerance (field: 0.3 m over a pad, else by the error model)",
        )
    )
    doubles: list[str] = []
    for d in drones:
        rt = None if retransmissions is None else retransmissions.get(d.name, ())
        doubles += double_moves(d, rt)
        if motion_budgets is not None:
            need = motion_budgets.get(d.name, MotionTotals())
            doubles += [
                f"{d.name}: {why}"
                for why in motion_excess(executed_motion(d, landing), need, motion_tolerance)
            ]
    checks.append(
        Check(
            "no move twice",
            not doubles,
            ", ".join(doubles[:3]) if doubles else "every motion ran once",
        )
    )
    sep = _separation(drones, arrays, start_s)
    close = sep.min_close_horizontal_m
    sep_detail = (
        f"min {close:.2f} m horizontally between airborne drones < 1 m apart vertically"
        if math.isfinite(close)
        else "no two airborne drones ever < 1 m apart vertically"
    )
    if sep.ok:
        checks.append(Check("separation", True, sep_detail))
    else:
        named = "; ".join(c.describe() for c in sep.violations[:2])
        checks.append(Check("separation", False, f"{len(sep.violations)} breaches: {named}"))
    hits = [c for c in contacts if getattr(c, "kind", "") == "collision"]
    washes = [c for c in contacts if getattr(c, "kind", "") == "downwash"]
    checks.append(
        Check(
            "no collision",
            not hits,
            ", ".join(f"{c.a} and {c.b} at {c.t_s:.1f} s" for c in hits[:3]) or "none",
        )
    )
    swap_rows: list[dict[str, Any]] = []
    for sw in swaps:
        lo, hi = sw.t_s - swap_window_s[0], sw.t_s + swap_window_s[1]
        swap_dark = 0.0
        for uid in sw.users:
            spans = [
                (max(a, lo), min(b, hi)) for a, b in lit_by_user.get(uid, []) if b > lo and a < hi
            ]
            if spans:
                _, gap_s = _coverage(spans, spans[0][0], spans[-1][1])
                swap_dark = max(swap_dark, gap_s)
        swap_rows.append({"station": sw.station, "duty": sw.duty, "t_s": round(sw.t_s, 2),
                          "max_user_dark_s": round(swap_dark, 2)})  # fmt: skip
    bad_swaps = [r for r in swap_rows if r["max_user_dark_s"] > gap_tolerance_s]
    checks.append(
        Check(
            "swap darkness",
            not bad_swaps,
            ", ".join(f"{r['duty']} {r['max_user_dark_s']:.1f}s" for r in bad_swaps[:3])
            or (
                f"{len(swap_rows)} swaps, worst {max(r['max_user_dark_s'] for r in swap_rows):.2f}s"
                if swap_rows
                else "no swaps"
            ),
        )
    )
    summary = {
        "min_close_horizontal_m": round(close, 3) if math.isfinite(close) else None,
        "min_distance_m": round(sep.min_distance_m, 3)
        if math.isfinite(sep.min_distance_m)
        else None,
        "violations": len(sep.violations),
        "violation_s": round(sep.violation_s, 2),
        "collisions": len(hits),
        "downwash_contacts": len(washes),
    }
    return Verdict(
        tuple(checks), tuple(results), min_batt, end_batt, tuple(doubles), summary,
        tuple(swap_rows), landings,
    )  # fmt: skip
