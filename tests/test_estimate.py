"""The bridge's position estimate (sans-I/O): fed state samples and leg outcomes by hand."""

from __future__ import annotations

import math

import pytest

from bridge.estimate import DRIFT_M_S, PAD_FIX_M, Estimate
from bridge.state import parse_state
from bridge.translate import Leg
from planner.position_error import PLACED_M

pytestmark = pytest.mark.core


def _sample(t: float, vg: tuple[int, int] = (0, 0), pad: tuple[int, int, int] | None = None):
    mid, x, y = pad if pad is not None else (-1, -100, -100)
    return parse_state(
        f"mid:{mid};x:{x};y:{y};z:100;pitch:0;roll:0;yaw:0;"
        f"vgx:{vg[0]};vgy:{vg[1]};vgz:0;h:100;bat:80;",
        t,
    )


def _flown(est: Estimate, leg: Leg, at_s: float) -> None:
    est.leg_started(leg, None, False, at_s)
    est.leg_done(leg, at_s + 3.0)


def test_a_known_pad_below_fixes_the_position_and_its_uncertainty() -> None:
    """Pad m3 lies 2 m east of home; a hover sample sees it 12 cm west and 5 cm north of the
    drone's centre: the estimate jumps there and its uncertainty restarts at the fix's."""
    est = Estimate(pads={3: (2.0, 0.0)})
    est.start_flight(0.0)
    _flown(est, Leg("go 0 -180 0 100", (1.8, 0.0, 0.0)), 1.0)
    before = est.h_acc_m(4.0)
    assert before > PLACED_M  # a 1.8 m move adds its error
    fix = est.on_sample(_sample(4.2, pad=(3, 12, 5)), None, turning=False)
    assert fix is not None and fix.mid == 3
    assert est.position_m(None, False)[:2] == pytest.approx((2.12, 0.05))
    assert fix.moved_m == pytest.approx(math.hypot(0.32, 0.05))
    assert est.h_acc_m(4.2) == pytest.approx(PAD_FIX_M)
    # An unknown pad, or one seen mid-motion, fixes nothing.
    assert est.on_sample(_sample(4.3, pad=(5, 0, 0)), None, turning=False) is None
    assert est.on_sample(_sample(4.4, pad=(3, 0, 0)), None, turning=False, busy=True) is None
    assert est.position_m(None, False)[:2] == pytest.approx((2.12, 0.05))


def test_hover_drift_grows_the_uncertainty_linearly_and_attitude_drift_moves_the_estimate() -> None:
    """With vision positioning a hover's drift is under the speed's resolution: only the
    uncertainty grows, in proportion to the hover's time. Without it the drift shows in
    vgx/vgy (dm/s) and the estimate follows it, less sure (the speed's rounding)."""
    est = Estimate()
    est.start_flight(0.0)
    assert est.h_acc_m(60.0) == pytest.approx(math.hypot(PLACED_M, DRIFT_M_S * 60.0))
    assert est.h_acc_m(120.0) == pytest.approx(math.hypot(PLACED_M, DRIFT_M_S * 120.0))
    est.on_sample(_sample(120.0), None, turning=False)
    for k in range(1, 51):  # 5 s drifting 0.1 m/s east in attitude mode
        est.on_sample(_sample(120.0 + k / 10, vg=(1, 0)), None, turning=False)
    e, n, _ = est.position_m(None, False)
    assert (e, n) == pytest.approx((0.5, 0.0))
    assert est.h_acc_m(130.0) > est.h_acc_m(125.0) > math.hypot(PLACED_M, DRIFT_M_S * 125.0)


def test_the_drift_figure_pairs_the_estimate_from_the_pad_with_the_truth() -> None:
    """figures/estimate_vs_truth.png's data: vehicle 2's estimate (from its pad at x 1.25)
    against its SITL trace (scene frame): no error while they agree, the drift after."""
    from gcs.run.rundir import TrackSample
    from gcs.views.estimate_figure import drift_series

    truth = {"vehicle2": [TrackSample(0.0, 1.25, 0.0, 0.0, 90.0, False, False),
                          TrackSample(1.0, 1.25, 1.0, 1.0, 90.0, True, True),
                          TrackSample(2.0, 1.35, 1.0, 1.0, 90.0, True, True)]}  # fmt: skip
    estimates = {2: [(0.0, 0.0, 0.0, 0.0, 90.0), (1.0, 0.0, 1.0, 1.0, 90.0),
                     (2.0, 0.0, 1.0, 1.0, 90.0)]}  # fmt: skip
    (s,) = drift_series(estimates, truth)
    assert s.name == "drone2" and s.times_s == (1.0, 2.0)  # on the ground: not counted
    assert s.error_m == pytest.approx((0.0, 0.1)) and s.lamp_spans_s == ((1.0, 2.0),)
