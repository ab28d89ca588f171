"""Where a Tello is, as far as the bridge can tell: the position and heading estimate.

A Tello reports no position. Horizontal position is the sum of the commanded moves answered
``ok``; while a move flies, the state stream's ground speed (``vgx``/``vgy``, dm/s) advances
the estimate along the leg. Height is the state's ``h`` when the sample is newer than the last
completed motion (a reply beats the next 10 Hz sample, so an older one was taken mid-motion),
else the commanded one. Heading for legs is the sum of the commanded turns, replaced by the
state's ``yaw`` when a sample taken after the last turn settled differs by more than
:data:`YAW_ADOPT_DEG` (drift). Sans-I/O: fed samples and times, it reads no clock.

Uncertainty (:meth:`Estimate.h_acc_m`, GPS_RAW_INT ``h_acc``/``eph``): nothing re-anchors
the estimate in flight, so its horizontal error grows with every move (a Tello misses by up
to about 6 % of the distance, docs/tello-field.md#positioning) and with the hover drift over
the time in the air; it starts from the placement error of a drone set on its pad by hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from bridge.state import TelloState
from bridge.translate import Leg

__all__ = ["YAW_ADOPT_DEG", "Estimate"]  # h_acc_m: the bound GPS_RAW_INT reports

YAW_ADOPT_DEG = 3.0  # the state's yaw replaces the tracked one when they differ by more
MOVE_ERROR_FRAC = 0.06  # a move's distance error (djitellopy #200: `forward 90` is 85-95 cm)
DRIFT_M_S = 0.05 / 60.0  # hover drift with vision positioning, 5 cm/min (unsourced)
PLACED_M = 0.05  # a drone set on its pad by hand
TURN_SETTLE_S = 0.5  # a yaw sample this soon after a turn may still be turning


@dataclass
class _Progress:
    """A level leg in flight: where it started, where it goes, how far the stream says."""

    start: tuple[float, float]
    delta: tuple[float, float]
    travelled_m: float = 0.0
    last_s: float | None = None


@dataclass
class Estimate:
    """East, north, up from home (metres) and heading (degrees clockwise from north)."""

    commanded: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # When a completed motion last set ``commanded``: older state samples are mid-motion.
    commanded_at_s: float = -math.inf
    yaw_deg: float = 0.0
    turned_s: float = -math.inf
    path_m: float = 0.0  # horizontal distance flown since the takeoff
    flight_from_s: float | None = None  # the takeoff's time (None: not flown yet)
    # Flying by ``rc`` (sticks, offboard velocity): no leg says where it goes, so the state
    # stream's ground velocity (vgx east, vgy north, dm/s: the SITL's convention,
    # docs/sitl.md) is integrated, and its yaw is the heading.
    free: bool = False
    _progress: _Progress | None = None
    _free_s: float | None = None

    def start_flight(self, at_s: float) -> None:
        """A takeoff from the pad: the error so far is the placement's."""
        self.path_m = 0.0
        self.flight_from_s = at_s

    def reanchor(self, at_m: tuple[float, float], at_s: float) -> None:
        """A mission pad put the drone exactly at ``at_m``: the error starts again."""
        self.commanded[0], self.commanded[1] = at_m
        self.commanded_at_s = at_s
        self._progress = None
        self.path_m = 0.0
        if self.flight_from_s is not None:
            self.flight_from_s = at_s

    def h_acc_m(self, now_s: float) -> float:
        """1-sigma-ish bound of the horizontal error (metres), growing with moves and time."""
        airborne_s = 0.0 if self.flight_from_s is None else max(0.0, now_s - self.flight_from_s)
        return PLACED_M + MOVE_ERROR_FRAC * self.path_m + DRIFT_M_S * airborne_s

    def up_m(self, state: TelloState | None, landed: bool) -> float:
        if landed:
            return 0.0
        if (
            state is not None
            and state.height_cm is not None
            and state.received_at_s >= self.commanded_at_s
        ):
            return state.height_cm / 100
        return self.commanded[2]

    def position_m(self, state: TelloState | None, landed: bool) -> tuple[float, float, float]:
        e, n = self.commanded[0], self.commanded[1]
        prog = self._progress
        if prog is not None:
            dist = math.hypot(*prog.delta)
            f = min(1.0, prog.travelled_m / dist) if dist > 0 else 0.0
            e, n = prog.start[0] + f * prog.delta[0], prog.start[1] + f * prog.delta[1]
        return e, n, self.up_m(state, landed)

    def on_sample(self, state: TelloState, prev: TelloState | None, turning: bool) -> None:
        """A new state sample: drift-correct the heading, advance a level leg in flight."""
        yaw = state.yaw_deg
        # Drift correction only from a sample taken after the last turn had settled: the
        # tracked heading (what the commanded turns add up to) is what legs are rotated by.
        settled = not turning and state.received_at_s > self.turned_s + TURN_SETTLE_S
        if (
            yaw is not None
            and settled
            and abs((yaw - self.yaw_deg + 180.0) % 360.0 - 180.0) > YAW_ADOPT_DEG
        ):
            self.yaw_deg = yaw
        prog = self._progress
        vel = state.velocity
        if self.free:
            self._free_sample(state)
        else:
            self._free_s = None
        if prog is not None and vel is not None:
            if prog.last_s is not None and prev is not None:
                dt = max(0.0, state.received_at_s - prog.last_s)
                prog.travelled_m += math.hypot(vel[0], vel[1]) / 10 * dt
            prog.last_s = state.received_at_s

    def _free_sample(self, state: TelloState) -> None:
        vel, t = state.velocity, state.received_at_s
        if state.yaw_deg is not None:
            self.yaw_deg = state.yaw_deg
        if vel is not None and self._free_s is not None:
            dt = max(0.0, t - self._free_s)
            de, dn = vel[0] / 10 * dt, vel[1] / 10 * dt
            self.commanded[0] += de
            self.commanded[1] += dn
            self.path_m += math.hypot(de, dn)
            self.commanded_at_s = t
        self._free_s = t

    def leg_started(self, leg: Leg, state: TelloState | None, landed: bool) -> None:
        if any(leg.delta_m[:2]):
            e, n, _ = self.position_m(state, landed)
            self._progress = _Progress((e, n), (leg.delta_m[0], leg.delta_m[1]))

    def leg_done(self, leg: Leg, sim_s: float) -> None:
        """The drone answered ``ok``: the leg was flown in full."""
        self._progress = None
        self.path_m += math.hypot(leg.delta_m[0], leg.delta_m[1])
        for axis, delta in enumerate(leg.delta_m):
            self.commanded[axis] += delta
        self.commanded_at_s = sim_s
        if leg.yaw_delta_deg:
            self.yaw_deg = (self.yaw_deg + leg.yaw_delta_deg + 180) % 360 - 180
            self.turned_s = sim_s

    def leg_ended_unconfirmed(self, state: TelloState | None, landed: bool) -> None:
        """A leg ended without an ``ok``: keep the ground speed's account of how far it went."""
        e, n, _ = self.position_m(state, landed)
        self.commanded[0], self.commanded[1] = e, n
        self._progress = None

    def set_height(self, up_m: float, at_s: float | None = None) -> None:
        """A takeoff, landing or confirmed climb put the drone at ``up_m``."""
        self.commanded[2] = up_m
        if at_s is not None:
            self.commanded_at_s = at_s
