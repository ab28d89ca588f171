"""Does a plan hold in the air? Fly one scene over many seeds of the SITL's battery spread on
the lockstep harness and judge each from the SITL's truth (docs/energy.md#does-the-plan-hold).

A scene the planner refuses at the confidence gives its refusal line and flies nothing. A
scene it accepts is flown once per seed with exactly ``fleet.size`` SITL drones (no spare the
fleet does not have), and each seed is judged by :mod:`gcs.sitl.verdict` from the SITL's record:
a user is *dark beyond tolerance* when its longest gap exceeds the tolerance or it got less
than its time. The claim under test: at most ``1 − confidence`` of the seeds have such a user.
"""

from __future__ import annotations

import multiprocessing
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from planner.plan import Plan

__all__ = ["HoldReport", "SeedOutcome", "fly_seed", "hold_report"]


@dataclass(frozen=True)
class SeedOutcome:
    seed: int
    users_dark: int  # users dark beyond tolerance (the SITL's truth)
    dark_user_s: float  # their missing light, summed over users (seconds)
    longest_gap_s: float
    passed: bool  # every verdict check


@dataclass(frozen=True)
class HoldReport:
    scene: str
    confidence: float
    refused: str | None  # the refusal line, or None when the planner accepts the scene
    margin_s: float | None
    outcomes: tuple[SeedOutcome, ...] = ()

    @property
    def dark_seeds(self) -> list[SeedOutcome]:
        return [o for o in self.outcomes if o.users_dark]

    @property
    def dark_fraction(self) -> float:
        return len(self.dark_seeds) / len(self.outcomes) if self.outcomes else 0.0

    @property
    def mean_dark_s(self) -> float:
        """Mean missing light (user-seconds) over the seeds that had a dark user."""
        dark = self.dark_seeds
        return sum(o.dark_user_s for o in dark) / len(dark) if dark else 0.0


def fly_seed(
    scene: str, seed: int, confidence: float = 0.95, plan: Plan | None = None
) -> SeedOutcome:
    """One lockstep flight of ``scene`` with SITL seed ``seed``: of ``plan`` when given (the
    scene planned at ``confidence``), else of the scene planned here."""
    from gcs.run.pipeline import RunOptions, fly_scenario
    from planner.build import build_plan
    from planner.scenario import load_scenario

    if plan is None:
        plan = build_plan(load_scenario(scene), solver="exact", confidence=confidence)
    size = plan.scenario.fleet.size
    with tempfile.TemporaryDirectory(prefix="skylamp-holds-") as tmp:
        report = fly_scenario(
            scene,
            RunOptions(
                runs_dir=tmp,
                sim_seed=seed,
                figures=False,
                solver="exact",
                plan=plan,
                sim_drones=size,
                confidence=confidence,
            ),
        )
    verdict = report.verdict
    assert verdict is not None  # an embedded run is always judged
    dark = [u for u in verdict.users if not u.lit]
    return SeedOutcome(
        seed,
        len(dark),
        sum(max(0.0, u.asked_s - u.delivered_s) for u in dark),
        max((u.longest_gap_s for u in verdict.users), default=0.0),
        verdict.passed,
    )


def _fly(args: tuple[str, int, float, Plan]) -> SeedOutcome:
    return fly_seed(*args)


def hold_report(
    scene: str | Path, seeds: range, confidence: float = 0.95, jobs: int | None = None
) -> HoldReport:
    """Plan ``scene`` at ``confidence``; refused, the line; accepted, every seed flown."""
    from gcs.run.pipeline import check_servable
    from planner.build import build_plan
    from planner.errors import SkylampError
    from planner.scenario import load_scenario

    path = str(scene)
    plan = build_plan(load_scenario(path), solver="exact", confidence=confidence)
    try:
        check_servable(plan)
    except SkylampError as exc:
        return HoldReport(path, confidence, str(exc), plan.margin_s)
    # Every seed flies the plan made here (planned once, not once per seed in each worker).
    work = [(path, s, confidence, plan) for s in seeds]
    n = jobs or min(2, os.cpu_count() or 1)
    if n <= 1:
        outcomes = [_fly(w) for w in work]
    else:
        # Spawned, not forked: a caller may have threads (a pytest-xdist worker, a realtime
        # run's edges), and a child forked from a threaded process can inherit a lock or a
        # library's state mid-change from a thread that does not exist in it.
        with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:
            outcomes = list(pool.map(_fly, work))
    return HoldReport(path, confidence, None, plan.margin_s, tuple(outcomes))
