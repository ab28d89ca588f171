"""Planner benchmark: one station (exact MEC, the paper's SA, a straightforward SA baseline) and
several stations (count vs proven lower bound). Run: ``python bench/planner.py [--quick]``.

Every figure comes from this one run on this machine; nothing is copied from elsewhere.

* Single station: users uniform in a 50 m square. "exact" is ``planner.mec`` (median of
  repeats); "SA" is ``planner.anneal`` with the paper's schedule (917 levels × 100 proposals);
  "baseline" is the textbook loop — f over *all* users with numpy on every proposal — with
  the same schedule and the same random stream, so it visits the same points (the "same walk"
  column checks that). Above ``BASELINE_FULL_MAX_N`` users the baseline runs only the first
  ``BASELINE_SAMPLE_LEVELS`` levels and its time is scaled to the full schedule (marked "~").
* Light in lux: the same clustered scenes planned end to end (``planner.plan.build_plan``)
  under the lux model (EN 1838 targets per level, a 1,100 cd lamp with a 30° beam) and the
  paper's height bands: time, stations and drones needed by each.
* Several stations: clustered sparse scenes (groups of people a few metres across, each group
  at one brightness level, groups tens of metres apart), Tello levels of ``docs/models.md#levels``,
  α = 30°.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TypeVar

import numpy as np
from rich.console import Console
from rich.table import Table

# This file is named planner.py: drop its own folder from the path, or ``import planner`` would
# find this script instead of the package.
sys.path[0] = str(Path(__file__).resolve().parents[1])

from planner.anneal import anneal, step_sigma_m, temperature_levels  # noqa: E402
from planner.build import build_plan  # noqa: E402
from planner.cover import CoverUser, cover  # noqa: E402
from planner.mec import minimum_enclosing_circle  # noqa: E402
from planner.scenario import LightModel, Model, Scenario, User  # noqa: E402

BASELINE_FULL_MAX_N = 10_000
BASELINE_SAMPLE_LEVELS = 20
LEVELS_M = {1: (0.8, 1.6), 2: (1.6, 2.8), 3: (2.8, 4.0)}
TAN_ALPHA = math.tan(math.radians(30.0))


def anneal_baseline(
    points: np.ndarray,
    *,
    seed: int = 0,
    t0: float = 100.0,
    t_end: float = 0.01,
    cooling: float = 0.99,
    inner_loops: int = 100,
    max_levels: int | None = None,
) -> tuple[float, int]:
    """The paper's SA written plainly: numpy over all points per proposal. (best f m, levels)."""
    rng = np.random.default_rng(seed)
    sigma = step_sigma_m(points)
    c = points.mean(axis=0)

    def f(centre: np.ndarray) -> float:
        return float(np.sqrt(((points - centre) ** 2).sum(axis=1)).max())

    f_cur = f(c)
    best = f_cur
    levels = temperature_levels(t0, t_end, cooling)[:max_levels]
    for t in levels:
        steps = rng.normal(size=(inner_loops, 2)) * sigma
        u = rng.random(inner_loops)
        for k in range(inner_loops):
            cand = c + steps[k]
            f_new = f(cand)
            delta = f_new - f_cur
            if delta <= 0 or u[k] < math.exp(-delta / t):
                c, f_cur = cand, f_new
                best = min(best, f_cur)
    return best, len(levels)


T = TypeVar("T")


def _timed(fn: Callable[[], T], repeats: int = 1) -> tuple[float, T]:
    """(median wall time in s, last result)."""
    times: list[float] = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def single_station(sizes: list[int], console: Console) -> None:
    table = Table(title="One station: exact MEC vs the paper's SA (917 levels × 100)")
    for col in ["n", "exact", "SA", "SA gap", "baseline SA", "speed-up", "same walk"]:
        table.add_column(col, justify="right")
    full_levels = len(temperature_levels(100.0, 0.01, 0.99))
    for n in sizes:
        pts = np.random.default_rng(n).uniform(0.0, 50.0, size=(n, 2))
        minimum_enclosing_circle(pts)  # warm caches (imports, Qhull)
        t_exact, circle = _timed(partial(minimum_enclosing_circle, pts), repeats=7)
        t_sa, res = _timed(partial(anneal, pts, seed=1))
        gap = (res.radius_m - circle.radius_m) / circle.radius_m * 100.0
        sampled = n > BASELINE_FULL_MAX_N
        limit = BASELINE_SAMPLE_LEVELS if sampled else None
        t_base, (base_best, ran) = _timed(partial(anneal_baseline, pts, seed=1, max_levels=limit))
        t_base_full = t_base * full_levels / ran
        same = (
            "n/a (sampled)"
            if sampled
            else ("yes" if math.isclose(base_best, res.trace[-1][2], rel_tol=1e-9) else "NO")
        )
        mark = "~" if sampled else ""
        table.add_row(
            f"{n:,}",
            f"{t_exact * 1e3:.2f} ms",
            f"{t_sa * 1e3:.0f} ms",
            f"{gap:.4f} %",
            f"{mark}{t_base_full:.2f} s",
            f"{mark}{t_base_full / t_sa:.0f}×",
            same,
        )
    console.print(table)
    console.print(
        "targets: exact at n = 10,000 < 50 ms; SA ≥ 20× the baseline at n = 2,000 with gap"
        f" < 0.05 %.  ~ = baseline timed on its first {BASELINE_SAMPLE_LEVELS} levels, scaled."
    )


def clustered_scene(
    n: int, *, per_group: int, spread_m: float, seed: int = 0, pitch_m: float = 25.0
) -> list[CoverUser]:
    """``n`` users in groups of ~``per_group`` (Gaussian, σ = ``spread_m``), one level per group."""
    rng = np.random.default_rng(seed)
    k = max(1, n // per_group)
    side_m = math.sqrt(k) * pitch_m
    centres = rng.uniform(0.0, side_m, size=(k, 2))
    group = rng.integers(0, k, size=n)
    level = rng.integers(1, 4, size=k)[group]
    xy = centres[group] + rng.normal(0.0, spread_m, size=(n, 2))
    return [
        CoverUser(float(x), float(y), *LEVELS_M[int(lv)])
        for (x, y), lv in zip(xy, level, strict=True)
    ]


def uniform_crowd(n: int, side_m: float, *, seed: int = 0) -> list[CoverUser]:
    """``n`` users uniform in a ``side_m`` square, random levels: one dense component."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, side_m, size=(n, 2))
    level = rng.integers(1, 4, size=n)
    return [
        CoverUser(float(x), float(y), *LEVELS_M[int(lv)])
        for (x, y), lv in zip(xy, level, strict=True)
    ]


def several_stations(sizes: list[int], console: Console) -> None:
    table = Table(title="Several stations: stations found vs proven lower bound (α = 30°)")
    for col in ["users", "scene", "stations", "lower bound", "gap", "optimal", "method", "time"]:
        table.add_column(col, justify="right")
    scenes: list[tuple[int, str, list[CoverUser]]] = []
    for n in sizes:
        per, spread = (12, 1.5) if n <= 200 else (40, 2.5)
        users = clustered_scene(n, per_group=per, spread_m=spread, seed=n)
        scenes.append((n, f"groups of ~{per}, σ {spread} m", users))
    # Stress rows, no target: one dense crowd is a single hard component.
    for n, side in [(1_000, 30.0), (2_000, 45.0)]:
        scenes.append((n, f"uniform crowd, {side:.0f} m square", uniform_crowd(n, side, seed=n)))
    for n, label, users in scenes:
        t, c = _timed(partial(cover, users, TAN_ALPHA))
        gap = (len(c.groups) - c.lower_bound) / c.lower_bound * 100.0
        table.add_row(
            f"{n:,}",
            label,
            str(len(c.groups)),
            str(c.lower_bound),
            f"{gap:.1f} %",
            "yes" if c.optimal else "no",
            c.method,
            f"{t:.2f} s",
        )
    console.print(table)
    console.print(
        "targets: ≤ 200 users proven optimal in < 2 s; 10,000 users within 10 % of the lower"
        " bound in < 5 s (clustered rows). Crowd rows: the bound there is a packing bound or"
        " HiGHS's dual bound, and is loose."
    )


def lux_planning(sizes: list[int], console: Console) -> None:
    table = Table(title="Light in lux vs the paper's height bands (whole plan, exact solver)")
    for col in ["users", "model", "stations", "lower bound", "UAVs", "least lux margin", "time"]:
        table.add_column(col, justify="right")
    for n in sizes:
        per, spread = (12, 1.5) if n <= 200 else (40, 2.5)
        # Groups 10 m apart (not 25), the base in the middle: every station within a
        # battery's reach of it, so relief and drones can be counted too.
        cover_users = clustered_scene(n, per_group=per, spread_m=spread, seed=n, pitch_m=10.0)
        cx = sum(u.x_m for u in cover_users) / n
        cy = sum(u.y_m for u in cover_users) / n
        levels = {v: k for k, v in LEVELS_M.items()}
        users = tuple(
            User(f"u{i}", u.x_m, u.y_m, levels[(u.h_lo_m, u.h_hi_m)], 120.0)
            for i, u in enumerate(cover_users)
        )
        for light in (LightModel.LUX, LightModel.PAPER):
            scene = Scenario(f"bench-{n}", users, base=(cx, cy), model=Model(light=light))
            t, plan = _timed(partial(build_plan, scene, solver="exact"))
            margin = min(plan.illuminance_lx(u.id) / scene.model.target_lx(u) for u in scene.users)
            table.add_row(
                f"{n:,}",
                light.value,
                str(len(plan.stations)),
                str(plan.stations_lower_bound),
                str(plan.uavs_required),
                f"{margin:.2f}×",
                f"{t:.2f} s",
            )
    console.print(table)
    console.print(
        "lux: the level's height band becomes [0.8 m, min(6 m, √(I·cos³α / E))]; a station may"
        " hover higher (wider disc) wherever its users' lux targets allow (docs/lighting.md)."
    )


def deconfliction(drones: list[int], console: Console, *, baseline: bool = False) -> None:
    """Deconfliction time: N drones from the default pad grid to N stations on a 3 m grid,
    all wanting to take off at once (the worst case: every takeoff is a candidate clash).
    With ``baseline``, the round-2 code that samples every pair in full
    (tests/deconflict_reference.py) runs on the same requests, and the placements are
    compared."""
    import math

    from planner.deconflict import (
        PLAN_RULE,
        SortieGeometry,
        SortieRequest,
        choose_hold,
        deconflict,
        layer_heights,
    )
    from planner.scenario import pad_grid

    table = Table(title="deconfliction (planner.deconflict), one run")
    # CPU seconds beside the wall: on a shared machine the wall time says more of the load.
    cols = ["drones", "time s", "CPU s", "max takeoff shift s", "layers used"]
    cols += ["full-sampling time s", "CPU s", "same placements"] if baseline else []
    for col in cols:
        table.add_column(col, justify="right")
    for n in drones:
        side = math.ceil(math.sqrt(n))
        pads = pad_grid((0.0, -2.0), n)
        reqs = []
        for k in range(n):
            st = (3.0 * (k % side) - 1.5 * side, 3.0 + 3.0 * (k // side))
            h = choose_hold(st, 0.46, [st], 1.0)
            assert h is not None
            g = SortieGeometry(pads[k], st, 0.8, h.hold, h.exit, 0.0)
            reqs.append(SortieRequest(f"d{k}", pads[k], g, 0.0, 0.0, 60.0))
        t0, c0 = time.perf_counter(), time.process_time()
        placed = deconflict(reqs, layer_heights([0.8]), 1.0, PLAN_RULE, max_shift_s=3600.0)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        row = [str(n), f"{dt:.2f}", f"{dc:.2f}", f"{max(p.shift_s for p in placed):.0f}",
               str(len({p.layer_m for p in placed}))]  # fmt: skip
        if baseline:
            from tests import deconflict_reference

            t0, c0 = time.perf_counter(), time.process_time()
            ref = deconflict_reference.deconflict(
                reqs, layer_heights([0.8]), 1.0, PLAN_RULE, max_shift_s=3600.0
            )
            row += [f"{time.perf_counter() - t0:.2f}", f"{time.process_time() - c0:.2f}",
                    "yes" if ref == placed else "NO"]  # fmt: skip
        table.add_row(*row)
    console.print(table)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the n = 100,000 row")
    parser.add_argument(
        "--baseline",
        action="store_true",
        help="deconflict: also time the round-2 full sampling and compare placements",
    )
    parser.add_argument(
        "--only", choices=("single", "several", "lux", "deconflict"), help="one section only"
    )
    args = parser.parse_args()
    console = Console(width=120)
    sizes = [100, 1_000, 2_000, 10_000] + ([] if args.quick else [100_000])
    if args.only in (None, "single"):
        single_station(sizes, console)
    if args.only in (None, "several"):
        several_stations([50, 200, 1_000, 10_000], console)
    if args.only in (None, "lux"):
        lux_planning([200, 10_000], console)
    if args.only in (None, "deconflict"):
        deconfliction([10, 50, 200], console, baseline=args.baseline)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
