"""Planning at a stated confidence: the drain factor a plan must survive (docs/energy.md).

Each drone's battery capacity and power draw differ from the model's by a factor drawn about
1 with a standard deviation σ (the SITL's calibration: ``sim.swarm.SwarmConfig.spread``,
0.03; a scenario's ``fleet.spread_sigma``). The battery *percentage* then drains at
``k = power / capacity`` times the model's rate; for small σ, ``k`` is about normal with mean 1
and standard deviation ``σ·√2`` (two independent factors).

A plan is made at the drain factor that, with probability ``confidence``, no drone of its
``n`` sorties exceeds: the per-drone quantile ``confidence^(1/n)`` of that normal. A drone
within it needs no help from the dispatcher to keep its station lit; the dispatcher's live
estimate (``gcs/run/drain.py``) handles the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

__all__ = [
    "LEAVE_MARGIN_PCT",
    "DEFAULT_CONFIDENCE",
    "DEFAULT_SPREAD_SIGMA",
    "DrainQuantile",
    "drain_quantile",
    "drain_sigma",
]

DEFAULT_CONFIDENCE = 0.95
DEFAULT_SPREAD_SIGMA = 0.03  # the SITL's per-drone σ of capacity and of power (sim/swarm.py)
# The run's dispatcher sends a drone home this far above its landing floor (the whole-percent
# reading hides up to one step, docs/energy.md#sortie-legs); the plan lands its sorties there
# too, so a drone on plan is never sent home early.
LEAVE_MARGIN_PCT = 1.0


def drain_sigma(spread_sigma: float) -> float:
    """Standard deviation of one drone's drain factor ``power/capacity`` (first order)."""
    return math.sqrt(2.0) * max(0.0, spread_sigma)


@dataclass(frozen=True)
class DrainQuantile:
    """The drain factor a plan is made at, and how it was chosen."""

    confidence: float
    spread_sigma: float
    sorties: int
    per_drone_p: float
    z: float
    factor: float


def drain_quantile(confidence: float, spread_sigma: float, sorties: int) -> DrainQuantile:
    """The drain factor that none of ``sorties`` drones exceeds with probability
    ``confidence``."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    n = max(1, sorties)
    p = confidence ** (1.0 / n)
    z = NormalDist().inv_cdf(p)
    return DrainQuantile(confidence, spread_sigma, n, p, z, 1.0 + z * drain_sigma(spread_sigma))
