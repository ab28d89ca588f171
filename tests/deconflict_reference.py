"""The round-2 deconfliction, sampling every pair of tracks over their whole overlap: the
reference :mod:`planner.deconflict` must agree with exactly (its screening only skips
samples that cannot break the rule). Used by tests/test_deconflict_speed.py and
bench/planner.py --only deconflict (its baseline)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from planner.deconflict import (
    NEIGHBOUR_PAD_M,
    SAMPLE_S,
    STAGGER_S,
    Conflict,
    ConflictKind,
    Placement,
    SeparationRule,
    SortieGeometry,
    SortieRequest,
    Track,
    sortie_track,
)


def _sample(track: Track, times_s: NDArray[np.float64]) -> NDArray[np.float64]:
    t = np.array([p.t_s for p in track.points])
    out = np.full((len(times_s), 3), np.nan)
    inside = (times_s >= t[0]) & (times_s <= t[-1])
    for k, coord in enumerate(("x_m", "y_m", "z_m")):
        vals = np.array([getattr(p, coord) for p in track.points])
        out[inside, k] = np.interp(times_s[inside], t, vals)
    return out


def first_conflict(
    rule: SeparationRule, a: Track, b: Track, *, slack_s: float = 0.0, step_s: float = SAMPLE_S
) -> Conflict | None:
    lo = max(a.start_s, b.start_s - slack_s)
    hi = min(a.end_s, b.end_s + slack_s)
    if hi < lo:
        return None
    times = np.arange(lo, hi + step_s, step_s)
    pa = _sample(a, times)
    shift_step = max(step_s, 0.5)
    shifts = (
        np.arange(-slack_s, slack_s + shift_step / 2, shift_step) if slack_s > 0 else np.zeros(1)
    )
    best: Conflict | None = None
    for sh in shifts:
        pb = _sample(b, times + sh)
        dh = np.hypot(pa[:, 0] - pb[:, 0], pa[:, 1] - pb[:, 1])
        dz = np.abs(pa[:, 2] - pb[:, 2])
        air = (pa[:, 2] > rule.airborne_above_m) & (pb[:, 2] > rule.airborne_above_m)
        wash = air & (dh < rule.downwash_radius_m) & (dz <= rule.downwash_depth_m)
        sep = air & (dh < rule.horizontal_m) & (dz < rule.vertical_m)
        bad = wash | sep
        if bad.any():
            i = int(np.argmax(bad))
            kind = ConflictKind.DOWNWASH if wash[i] else ConflictKind.SEPARATION
            c = Conflict(a.name, b.name, float(times[i]), kind, float(dh[i]), float(dz[i]))
            if best is None or c.t_s < best.t_s:
                best = c
    return best


def deconflict(
    requests: Sequence[SortieRequest],
    layers_m: Sequence[float],
    speed_mps: float,
    rule: SeparationRule,
    *,
    slack_s: float = 1.0,
    max_shift_s: float = 120.0,
) -> list[Placement]:
    """Each request in order: the first shift (0, then ∓STAGGER_S steps) and lowest layer
    whose track conflicts with no placed one, every pair sampled in full."""
    placed: list[Placement] = []
    pads: dict[str, tuple[float, float]] = {}
    for req in requests:
        shifts = [0.0]
        for k in range(1, int(max_shift_s / STAGGER_S) + 1):
            if k * STAGGER_S <= req.earlier_ok_s + 1e-9:
                shifts.append(-k * STAGGER_S)
            shifts.append(k * STAGGER_S)
        found = None
        for shift in shifts:
            t0 = req.takeoff_s + shift
            if any(
                math.dist(pads[pl.name], req.pad) < NEIGHBOUR_PAD_M - 1e-9
                and abs(pl.takeoff_s - t0) < STAGGER_S - 1e-9
                for pl in placed
            ):
                continue
            hold = max(0.0, req.hold_s - shift)
            for layer in sorted(layers_m):
                g = req.geometry
                geom = SortieGeometry(g.pad, g.station, g.altitude_m, g.hold, g.exit, layer)
                track = sortie_track(req.name, geom, speed_mps, t0, hold, req.light_s)
                if all(first_conflict(rule, track, pl.track, slack_s=slack_s) is None
                       for pl in placed):  # fmt: skip
                    found = Placement(req.name, layer, t0, shift, track)
                    break
            if found is not None:
                break
        if found is None:
            raise ValueError(f"{req.name}: no layer and takeoff within {max_shift_s:g} s is clear")
        placed.append(found)
        pads[req.name] = req.pad
    return placed
