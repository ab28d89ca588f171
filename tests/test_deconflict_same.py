"""The screened deconfliction (planner.deconflict) gives exactly what sampling every pair of
tracks over their whole overlap gives (tests/deconflict_reference.py, the round-2 code):
the same first conflict for any two sortie tracks, the same placements for a set."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner import deconflict as dc
from planner.scenario import pad_grid
from tests import deconflict_reference as ref

pytestmark = pytest.mark.core

_xy = st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0))


def _track(name: str, pad: tuple[float, float], station: tuple[float, float], layer_m: float,
           t0_s: float, hold_s: float, light_s: float) -> dc.Track:  # fmt: skip
    hold = (station[0] + 1.5, station[1])
    ext = (station[0] - 1.5, station[1])
    g = dc.SortieGeometry(pad, station, 0.8, hold, ext, layer_m)
    return dc.sortie_track(name, g, 1.0, t0_s, hold_s, light_s)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    pads=st.tuples(_xy, _xy),
    stations=st.tuples(_xy, _xy),
    layers=st.tuples(st.sampled_from([2.6, 4.4]), st.sampled_from([2.6, 4.4])),
    t0=st.floats(-20.0, 20.0),
    holds=st.tuples(st.floats(0.0, 10.0), st.floats(0.0, 10.0)),
    lights=st.tuples(st.floats(0.0, 30.0), st.floats(0.0, 30.0)),
    slack=st.sampled_from([0.0, 1.0, 3.0]),
    rule=st.sampled_from([dc.DEFAULT_RULE, dc.PLAN_RULE]),
)
def test_first_conflict_is_the_full_sampling_s(
    pads: tuple[tuple[float, float], tuple[float, float]],
    stations: tuple[tuple[float, float], tuple[float, float]],
    layers: tuple[float, float],
    t0: float,
    holds: tuple[float, float],
    lights: tuple[float, float],
    slack: float,
    rule: dc.SeparationRule,
) -> None:
    a = _track("a", pads[0], stations[0], layers[0], 0.0, holds[0], lights[0])
    b = _track("b", pads[1], stations[1], layers[1], t0, holds[1], lights[1])
    assert dc.first_conflict(rule, a, b, slack_s=slack) == ref.first_conflict(
        rule, a, b, slack_s=slack
    )


def test_a_clash_and_a_miss_are_both_in_the_sample() -> None:
    # The property test above means something only if it meets both answers.
    same = _track("a", (0.0, 0.0), (3.0, 3.0), 2.6, 0.0, 0.0, 20.0)
    far = _track("b", (30.0, 0.0), (33.0, 3.0), 2.6, 0.0, 0.0, 20.0)
    assert dc.first_conflict(dc.PLAN_RULE, same, same.shifted(0.5), slack_s=1.0) is not None
    assert dc.first_conflict(dc.PLAN_RULE, same, far, slack_s=1.0) is None


@pytest.mark.parametrize(("n", "hold_s", "earlier_s"), [(16, 0.0, 0.0), (9, 20.0, 9.0)])
def test_deconflict_places_a_crowd_as_the_full_sampling_does(
    n: int, hold_s: float, earlier_s: float
) -> None:
    # bench/planner.py's worst case, small: every drone wants to take off at once.
    side = math.ceil(math.sqrt(n))
    pads = pad_grid((0.0, -2.0), n)
    reqs = []
    for k in range(n):
        st_xy = (3.0 * (k % side) - 1.5 * side, 3.0 + 3.0 * (k // side))
        h = dc.choose_hold(st_xy, 0.46, [st_xy], 1.0)
        assert h is not None
        g = dc.SortieGeometry(pads[k], st_xy, 0.8, h.hold, h.exit, 0.0)
        reqs.append(dc.SortieRequest(f"d{k}", pads[k], g, 0.0, hold_s, 40.0, earlier_s))
    layers = dc.layer_heights([0.8])
    got = dc.deconflict(reqs, layers, 1.0, dc.PLAN_RULE, max_shift_s=600.0)
    want = ref.deconflict(reqs, layers, 1.0, dc.PLAN_RULE, max_shift_s=600.0)
    assert got == want
    assert max(p.shift_s for p in got) > 0  # the crowd did have to be moved
