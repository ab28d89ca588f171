"""The live drain estimate (gcs/run/drain.py): calibrated on seeded synthetic readings, steady on
noise, honest about gaps. Pure and fast."""

from __future__ import annotations

import random

import pytest

from gcs.run.drain import Reading, estimate_drain, steps

pytestmark = pytest.mark.core

RATE_PCT_S = 0.13  # the model's hover drain, % per second (19.5 W of 15,048 J)
SIGMA = 0.0424  # the SITL's spread: σ 0.03 of capacity and of power


def _readings(
    k: float, b0: float, until_s: float, dt_s: float, gap: tuple[float, float] | None = None
) -> list[Reading]:
    """What the station hears: round(charge) every dt_s, nothing inside ``gap``."""
    out: list[Reading] = []
    n = 0
    while n * dt_s <= until_s:
        t = n * dt_s
        n += 1
        if gap is not None and gap[0] <= t < gap[1]:
            continue
        pct = round(b0 - k * RATE_PCT_S * t)
        if out and out[-1].pct == pct:
            out[-1] = Reading(pct, out[-1].first_s, t)
        else:
            out.append(Reading(pct, t, t))
    return out


def _model(t_s: float) -> float:
    return RATE_PCT_S * t_s


def test_steps_are_the_crossings_between_runs_and_a_gap_widens_them() -> None:
    rs = [Reading(45, 0.0, 7.0), Reading(44, 7.5, 14.0), Reading(42, 30.0, 31.0)]
    assert steps(rs) == [(44.5, 7.0, 7.5), (43.5, 14.0, 30.0), (42.5, 14.0, 30.0)]


def test_before_any_step_the_estimate_is_the_prior() -> None:
    est = estimate_drain([Reading(45, 0.0, 3.0)], _model, SIGMA)
    assert est.k == pytest.approx(1.0) and est.sigma == pytest.approx(SIGMA, rel=0.05)
    assert est.steps == 0


@pytest.mark.parametrize("until_s", [30.0, 60.0, 120.0])
def test_the_bound_holds_at_its_confidence_over_seeded_drones(until_s: float) -> None:
    """200 drones of the SITL's spread, readings every 0.25 s with a 4 s gap: the true factor
    exceeds the fit's 95 % upper bound for at most 5 % of them (plus sampling slack), and the
    estimate tightens as steps come in."""
    rng = random.Random(16)
    over = 0
    sigmas = []
    for _ in range(200):
        k = 1.0 + SIGMA * max(-3.0, min(3.0, rng.gauss(0.0, 1.0)))
        rs = _readings(k, 45.0 + rng.uniform(-0.49, 0.49), until_s, 0.25, gap=(5.0, 9.0))
        est = estimate_drain(rs, _model, SIGMA)
        over += k > est.upper(1.645)
        sigmas.append(est.sigma)
    assert over <= 0.05 * 200 + 6
    assert max(sigmas) < SIGMA
    if until_s >= 60.0:
        assert sum(sigmas) / len(sigmas) < 0.5 * SIGMA


def test_a_drone_far_outside_the_spread_is_found_once_the_steps_show_it() -> None:
    rs = _readings(1.4, 45.2, 90.0, 0.5)
    est = estimate_drain(rs, _model, SIGMA)
    assert est.k == pytest.approx(1.4, abs=0.03)
    assert est.upper(1.645) > 1.35


def test_twenty_seconds_of_readings_do_not_move_the_factor_far() -> None:
    """The old slope of three whole-percent steps read 1.06-1.14 for a 1.00 drone; the fit
    stays within the prior's reach."""
    worst = 0.0
    for off in (-0.45, -0.2, 0.0, 0.2, 0.45):
        est = estimate_drain(_readings(1.0, 45.0 + off, 20.0, 0.25), _model, SIGMA)
        worst = max(worst, abs(est.k - 1.0))
    assert worst < 0.05
