"""Shrink a failing schedule to the fewest faults that still break the same invariant.

Greedy delta debugging over the drawn faults: first the empty schedule (a scene that fails
with no faults at all is a scene bug, not a fault's), then each fault in turn is left out and
the seed run again; a fault whose removal keeps the failure stays out. Passes repeat until a
whole pass removes nothing or the run budget is spent. Every candidate keeps the seed, so the
faults that stay keep their numbers and the SITL's generators their seeds
(:mod:`gcs.fuzz.schedule`); on the deterministic path each run is exact, so the result is a
replayable minimal schedule.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the engine calls this module; at run time it only hands results in
    from gcs.fuzz.engine import FuzzScene, SeedResult

Runner = Callable[["FuzzScene", int, str, Sequence[int]], "SeedResult"]

__all__ = ["shrink"]


def shrink(
    scene: FuzzScene, failed: SeedResult, profile: str, *, run: Runner, budget: int = 40
) -> SeedResult:
    """``failed`` with :attr:`SeedResult.shrunk` set to the smallest failing run found
    (``run`` flies one candidate: the engine passes :func:`gcs.fuzz.engine.run_seed`)."""
    first = failed.first
    if first is None:
        return failed
    target = first.invariant

    def still_fails(kept: list[int]) -> SeedResult | None:
        r = run(scene, failed.seed, profile, kept)
        return r if any(v.invariant == target for v in r.violations) else None

    runs = 0
    best: SeedResult | None = None
    current = list(range(len(failed.schedule.faults)))
    if current:
        runs += 1
        best = still_fails([])
        if best is not None:
            current = []
    changed = bool(current)
    while changed and runs < budget:
        changed = False
        for idx in list(current):
            if runs >= budget or len(current) <= 1:
                break
            candidate = [i for i in current if i != idx]
            runs += 1
            r = still_fails(candidate)
            if r is not None:
                current, best, changed = candidate, r, True
    return dataclasses.replace(failed, shrunk=best, shrink_runs=runs)
