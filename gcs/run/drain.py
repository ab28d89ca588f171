"""A drone's drain factor from its whole-percent battery readings, with its uncertainty (pure).

Model (docs/energy.md#live-drain-estimate): the charge is ``b(t) = b0 − k·m(t)``, where
``m(t)`` is the model's forecast drop (percent) for the sortie's phases flown by time ``t``
and ``k`` the drone's drain factor (its power over its capacity, against the model's). The
drone reports ``round(b)``: a reading tells the charge only to ±0.5 %, so fitting a line
through the readings themselves chases the quantisation (a 20 s window of a 0.13 %/s drain
spans 2–3 steps: its slope is off by tens of percent). What is precise is *when* the reading
steps down: the charge crossed ``r − 0.5`` somewhere between the last sample that read ``r``
and the first that read less. Each step is one equation ``r − 0.5 = b0 − k·m_c``, with
``m_c`` known to within the model drop across that interval (uniform: variance Δm²/12), so a
gap in the stream just widens its step's interval. A drop of several percent inside one
interval gives one equation per percent, spread across it.

The fit is weighted least squares in ``(b0, k)`` with two priors: the first reading
(``b0 − k·m`` at its time is its level ±0.5, variance 1/12) and ``k ~ N(1, σ_k²)`` from the
fleet's calibrated spread (``planner.confidence.drain_sigma``). Before any step the estimate
is the prior; it moves only as far as the steps justify, and its ``sigma`` says how far to
trust it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

__all__ = ["DrainEstimate", "Reading", "estimate_drain", "steps"]

_MODEL_VAR_PCT2 = 0.02  # what the model misses besides k (sensor, phase timing): a floor


@dataclass(frozen=True)
class Reading:
    """A run of equal battery readings: the level and the first and last time it was read."""

    pct: int
    first_s: float
    last_s: float


@dataclass(frozen=True)
class DrainEstimate:
    """The drain factor's posterior mean and standard deviation, and the steps behind it."""

    k: float
    sigma: float
    b0_pct: float
    steps: int

    def upper(self, z: float) -> float:
        """The factor not exceeded at the one-sided quantile ``z`` (1.645: 95 %)."""
        return self.k + z * self.sigma

    def charge_pct(self, m_pct: float) -> float:
        """The fitted charge when the model has forecast a drop of ``m_pct``."""
        return self.b0_pct - self.k * m_pct


def steps(readings: Sequence[Reading]) -> list[tuple[float, float, float]]:
    """The crossings ``(level crossed, earliest time, latest time)`` between runs of readings;
    a rise (a reading that goes up) starts over from the new level."""
    out: list[tuple[float, float, float]] = []
    for a, b in zip(readings, readings[1:], strict=False):
        drop = a.pct - b.pct
        for j in range(drop):
            out.append((a.pct - j - 0.5, a.last_s, b.first_s))
    return out


def estimate_drain(
    readings: Sequence[Reading],
    model_drop_pct: Callable[[float], float],
    prior_sigma: float,
) -> DrainEstimate:
    """Fit ``k`` (and ``b0``) to the readings since launch; ``model_drop_pct(t)`` is the
    model's forecast drop by time ``t`` (same clock as the readings)."""
    if not readings:
        return DrainEstimate(1.0, prior_sigma, math.nan, 0)
    first = readings[0]
    crossings = steps(readings)
    # Normal equations of rows [1, −m]·(b0, k) = y with weights w.
    prior_var = max(prior_sigma, 1e-4) ** 2
    m0 = model_drop_pct(first.first_s)
    k = 1.0
    b0 = float(first.pct)
    for _ in range(3):  # the weights depend on k: a few rounds settle it
        # The first reading: b0 − k·m0 = its level ± 0.5 (variance 1/12).
        s00, s01, s11 = 12.0, -12.0 * m0, 12.0 * m0 * m0
        r0, r1 = 12.0 * first.pct, -12.0 * m0 * first.pct
        s11 += 1.0 / prior_var  # prior on k: 1 ± σ_k
        r1 += 1.0 / prior_var
        # Spread several crossings in one interval evenly across it.
        groups: dict[tuple[float, float], list[float]] = {}
        for level, t_a, t_b in crossings:
            groups.setdefault((t_a, t_b), []).append(level)
        for (t_a, t_b), levels in groups.items():
            m_a, m_b = model_drop_pct(t_a), model_drop_pct(t_b)
            n = len(levels)
            for i, level in enumerate(levels):
                lo = m_a + (m_b - m_a) * i / n
                hi = m_a + (m_b - m_a) * (i + 1) / n
                m = 0.5 * (lo + hi)
                var = (k * (hi - lo)) ** 2 / 12.0 + _MODEL_VAR_PCT2
                w = 1.0 / var
                # row (1, −m), target level
                s00 += w
                s01 -= w * m
                s11 += w * m * m
                r0 += w * level
                r1 -= w * m * level
        det = s00 * s11 - s01 * s01
        b0 = (s11 * r0 - s01 * r1) / det
        k = (s00 * r1 - s01 * r0) / det
    sigma = math.sqrt(s00 / det)
    return DrainEstimate(k, sigma, b0, len(crossings))
