"""How far a hovering Tello may be from its planned point: the placement's position margin.

A Tello reports no position. The station flies it by dead reckoning, so where it hovers is
where its moves and its hover took it (docs/tello-field.md#positioning):

* **placement**: the drone set on its pad by hand, about :data:`PLACED_M`;
* **moves**: each misses by up to ±6 % of its length along its direction
  (:data:`MOVE_ERROR_FRAC`, djitellopy #200) and ±2° across it (:data:`HEADING_ERROR_DEG`,
  unsourced), each uniform: neither shows in the state (the ground speed is whole dm/s and
  comes from the same vision positioning that errs);
* **hover drift**: a constant drift of :data:`HOVER_DRIFT_M_S` (5 cm/min, unsourced) in one
  direction per hover, under the state's 1 dm/s resolution, so the station cannot see it.

What matters to a user at a lit disc's edge is the error's component towards that user. The
moves' along-track error is the larger one (6 % against tan 2° = 3.5 %), and one straight
leg is the worst split of a route (k legs of L/k each add up to a k-th of its variance), so
the component's standard deviation is bounded by ``sqrt(PLACED²/2 + (0.06·L)²/3)``. The
drift grows linearly with the hover and is taken whole, as if it pointed at the user. The
margin is ``z·σ + drift·T`` with ``z`` = :data:`MARGIN_Z` (2: one-sided 97.7 %, the issue's
"users lit ≥ 97 %" of what is asked). The model's derivation and its figures are in
docs/models.md#position-margin. A station over a mission pad the scene declares, low enough
for the pad camera, is held by the pad instead: its margin is :data:`PAD_HELD_M`. Pure
functions, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "HEADING_ERROR_DEG",
    "HOVER_DRIFT_M_S",
    "MARGIN_Z",
    "MOVE_ERROR_FRAC",
    "PAD_HELD_M",
    "PAD_SEEN_MAX_H_M",
    "PAD_UNDER_M",
    "PLACED_M",
    "PositionError",
]

MOVE_ERROR_FRAC = 0.06  # a move's distance error (djitellopy #200: `forward 90` is 85-95 cm)
HEADING_ERROR_DEG = 2.0  # a move's direction error (unsourced; the SITL's value)
HOVER_DRIFT_M_S = 0.05 / 60.0  # hover drift with vision positioning, 5 cm/min (unsourced)
PLACED_M = 0.05  # a drone set on its pad by hand
MARGIN_Z = 2.0  # one-sided 97.7 %: the "users lit >= 97 % of asked"
# Over a mission pad the bridge holds the hover by the pad
# (docs/bridge.md#position-in-the-field): a pad-guided correction from 5 cm off, each fix
# good to 2 cm. The pad camera sees a pad from 0.3 to 1.2 m up (Mission Pad user guide),
# 0.2 m off the hover point leaving room for the drift between corrections inside its
# smallest footprint (0.4 m at 0.3 m).
PAD_HELD_M = 0.1
PAD_SEEN_MAX_H_M = 1.2
PAD_UNDER_M = 0.2
_UNIFORM_SIGMA = 1.0 / math.sqrt(3.0)  # sigma of a uniform error on [-1, 1]


@dataclass(frozen=True)
class PositionError:
    """The documented error model of a Tello flown by dead reckoning (defaults: the values
    above, the SITL's field realism, docs/sitl.md#field-realism)."""

    move_error_frac: float = MOVE_ERROR_FRAC
    heading_error_deg: float = HEADING_ERROR_DEG
    hover_drift_m_s: float = HOVER_DRIFT_M_S
    placed_m: float = PLACED_M
    z: float = MARGIN_Z

    def sigma_m(self, route_m: float) -> float:
        """Standard deviation of the error's component in any one direction after flying
        ``route_m`` metres of horizontal legs from the pad (bounded by the along-track one,
        the whole route taken as one leg)."""
        along = max(self.move_error_frac, math.tan(math.radians(self.heading_error_deg)))
        return math.sqrt(self.placed_m**2 / 2 + (along * _UNIFORM_SIGMA * max(0.0, route_m)) ** 2)

    def margin_m(self, route_m: float, hover_s: float) -> float:
        """How far inside its lit disc a station keeps its farthest user: ``z`` sigmas of the
        route's error plus the drift of a ``hover_s`` hover, pointing at the user."""
        return self.z * self.sigma_m(route_m) + self.hover_drift_m_s * max(0.0, hover_s)
