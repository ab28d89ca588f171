"""Where a Tello is, as far as the bridge can tell: the position and heading estimate.

A Tello reports no position. The estimate combines three things
(docs/bridge.md#position-in-the-field):

* **Commanded moves.** A move answered ``ok`` flew its leg, give or take the Tello's error:
  up to ±6 % of the distance along it and ±2° off its direction
  (docs/tello-field.md#positioning), each taken as uniform.
* **The state's ground speed** (``vgx``/``vgy``, whole dm/s, world frame as the SITL sends
  it). While hovering, a non-zero ground speed is the attitude-mode drift of a drone without
  vision positioning and moves the estimate with it (its rounding, 0.5 dm/s a component, is
  what grows the uncertainty then); so does flight by ``rc``. A hover with vision positioning
  drifts by a few cm/min, under the speed's resolution: that drift only grows the
  uncertainty. While a level move flies, the speed summed over the samples says how far it
  went if its ``ok`` never comes; an answered move keeps its commanded length, since fusing
  the summed speed with it was measured to make the estimate worse (the whole-dm/s
  components carry up to ±7 % of a 1 m/s speed, more than the move's own error).
* **Mission pad fixes.** A state sample that sees a pad whose place is known (``pads``: the
  number and east/north from home) puts the drone at the pad plus the sample's ``x``/``y``
  (cm, the pad's frame: x east, y north in this SITL) while it hovers: the error starts again
  from the fix's.

Height is the state's ``h`` when the sample is newer than the last completed motion (a reply
beats the next 10 Hz sample, so an older one was taken mid-motion), else the commanded one.
Heading for legs is the sum of the commanded turns, replaced by the state's ``yaw`` when a
sample taken after the last turn settled differs by more than :data:`YAW_ADOPT_DEG` (drift).
Sans-I/O: fed samples and times, it reads no clock.

Uncertainty (:meth:`Estimate.h_acc_m`, GPS_RAW_INT ``h_acc``/``eph``): the root of the
horizontal error variance. It starts from the placement of a drone set on its pad by hand,
adds each move's along- and across-track variance, and grows linearly with the time of the
current hover (a drift is one constant velocity per hover, so its error is proportional to
the time, not to its root).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from bridge.state import TelloState
from bridge.translate import Leg
from planner.position_error import HEADING_ERROR_DEG, HOVER_DRIFT_M_S, MOVE_ERROR_FRAC, PLACED_M

__all__ = ["YAW_ADOPT_DEG", "Estimate", "PadFix"]

YAW_ADOPT_DEG = 3.0  # the state's yaw replaces the tracked one when they differ by more
# The Tello's error model, shared with the planner's position margin (planner.position_error).
DRIFT_M_S = HOVER_DRIFT_M_S
VG_STEP_M_S = 0.1  # the state's ground speed is whole dm/s
PAD_FIX_M = 0.02  # a pad fix: whole centimetres and the pad's own placement
TURN_SETTLE_S = 0.5  # a yaw sample this soon after a turn may still be turning
_UNIFORM = 1.0 / math.sqrt(3.0)  # sigma of a uniform error on [-1, 1]
_VG_RATE_M_S = VG_STEP_M_S / 2 * math.sqrt(2.0) * _UNIFORM  # both components' rounding


@dataclass(frozen=True)
class PadFix:
    """Where a pad sample put the drone: east, north from home, which pad, when."""

    mid: int
    at_m: tuple[float, float]
    moved_m: float  # how far the fix moved the estimate
    at_s: float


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
    # Mission pads whose place is known: number -> east, north from home (metres).
    pads: Mapping[int, tuple[float, float]] = field(default_factory=dict)
    var_m2: float = PLACED_M**2  # horizontal error variance, drift of this hover aside
    hover_from_s: float | None = None  # this hover's start (None: on the ground or moving)
    drift_rate_m_s: float = DRIFT_M_S  # how fast this hover's unseen drift can grow
    last_fix: PadFix | None = None
    fixes: int = 0  # pad fixes taken this flight (none: no pad the map names was ever seen)
    # Flying by ``rc`` (sticks, offboard velocity): no leg says where it goes, so the state
    # stream's ground velocity (vgx east, vgy north, dm/s: the SITL's convention,
    # docs/sitl.md) is integrated, and its yaw is the heading.
    free: bool = False
    _progress: _Progress | None = None
    _hover_last_s: float | None = None
    _free_s: float | None = None

    def start_flight(self, at_s: float) -> None:
        """A takeoff from the pad: the error so far is the placement's."""
        self.var_m2 = PLACED_M**2 if self.last_fix is None else self.var_m2
        self.fixes = 0
        self.hover_from_s = at_s
        self.drift_rate_m_s = DRIFT_M_S
        self._hover_last_s = None

    def reanchor(self, at_m: tuple[float, float], at_s: float) -> None:
        """A mission pad put the drone exactly at ``at_m``: the error starts again."""
        self.commanded[0], self.commanded[1] = at_m
        self.commanded_at_s = at_s
        self._progress = None
        self.var_m2 = PAD_FIX_M**2
        if self.hover_from_s is not None:
            self.hover_from_s = at_s

    def h_acc_m(self, now_s: float) -> float:
        """One sigma of the horizontal error (metres), growing with moves and hover time."""
        return math.sqrt(self.var_m2 + self._drift_m(now_s) ** 2)

    def _drift_m(self, now_s: float) -> float:
        if self.hover_from_s is None:
            return 0.0
        return self.drift_rate_m_s * max(0.0, now_s - self.hover_from_s)

    def _end_hover(self, at_s: float) -> None:
        self.var_m2 += self._drift_m(at_s) ** 2
        self.hover_from_s = None
        self._hover_last_s = None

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

    def on_sample(
        self, state: TelloState, prev: TelloState | None, turning: bool, busy: bool = False
    ) -> PadFix | None:
        """A new state sample: drift-correct the heading, advance a level leg in flight,
        follow a visible hover drift, take a pad fix. ``busy``: a command is in flight (a
        turn or a vertical move: no hover to follow). Returns the fix taken, if any."""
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
        t = state.received_at_s
        if self.free:
            self._free_sample(state)
            return None
        self._free_s = None
        if prog is not None:
            if vel is not None:
                if prog.last_s is not None and prev is not None:
                    dt = max(0.0, t - prog.last_s)
                    prog.travelled_m += math.hypot(vel[0], vel[1]) / 10 * dt
                prog.last_s = t
            return None
        if busy or self.hover_from_s is None or t < self.commanded_at_s:
            return None
        if vel is not None and self._hover_last_s is not None and (vel[0] or vel[1]):
            # Attitude mode: the drift shows in the ground speed; the speed's rounding is
            # what the estimate cannot see of it.
            dt = max(0.0, t - self._hover_last_s)
            self.commanded[0] += vel[0] / 10 * dt
            self.commanded[1] += vel[1] / 10 * dt
            if self.drift_rate_m_s < _VG_RATE_M_S:
                self.var_m2 += self._drift_m(t) ** 2
                self.hover_from_s = t
                self.drift_rate_m_s = _VG_RATE_M_S
        self._hover_last_s = t
        return self._pad_fix(state, t)

    def _free_sample(self, state: TelloState) -> None:
        vel, t = state.velocity, state.received_at_s
        if state.yaw_deg is not None:
            self.yaw_deg = state.yaw_deg
        if self._free_s is None:
            # The speed's rounding (0.5 dm/s a component) is what the sum cannot see: a
            # bias that lasts, so the error grows with the time, as a drift's does.
            self.var_m2 += self._drift_m(t) ** 2
            self.hover_from_s = t
            self.drift_rate_m_s = _VG_RATE_M_S
        elif vel is not None:
            dt = max(0.0, t - self._free_s)
            self.commanded[0] += vel[0] / 10 * dt
            self.commanded[1] += vel[1] / 10 * dt
            self.commanded_at_s = t
        self._free_s = t

    def _pad_fix(self, state: TelloState, t: float) -> PadFix | None:
        mid, rel = state.pad_id, state.pad_position_cm
        if mid is None or rel is None or mid not in self.pads:
            return None
        px, py = self.pads[mid]
        at = (px + rel[0] / 100, py + rel[1] / 100)
        moved = math.hypot(at[0] - self.commanded[0], at[1] - self.commanded[1])
        self.reanchor(at, t)
        self.drift_rate_m_s = DRIFT_M_S
        self.last_fix = PadFix(mid, at, moved, t)
        self.fixes += 1
        return self.last_fix

    def leg_started(self, leg: Leg, state: TelloState | None, landed: bool, at_s: float) -> None:
        if any(leg.delta_m[:2]):
            e, n, _ = self.position_m(state, landed)
            self._progress = _Progress((e, n), (leg.delta_m[0], leg.delta_m[1]))
        if self.hover_from_s is not None:
            self._end_hover(at_s)

    def leg_done(self, leg: Leg, sim_s: float) -> None:
        """The drone answered ``ok``: the leg was flown, within the Tello's error. (The
        stream's ground speed is not fused here: measured, it made the estimate worse,
        docs/bridge.md#position-in-the-field.)"""
        self._progress = None
        de, dn = leg.delta_m[0], leg.delta_m[1]
        dist = math.hypot(de, dn)
        if dist > 0:
            along = MOVE_ERROR_FRAC * _UNIFORM * dist
            across = dist * math.radians(HEADING_ERROR_DEG) * _UNIFORM
            self.var_m2 += along**2 + across**2
        for axis, delta in enumerate(leg.delta_m):
            self.commanded[axis] += delta
        self.commanded_at_s = sim_s
        if leg.yaw_delta_deg:
            self.yaw_deg = (self.yaw_deg + leg.yaw_delta_deg + 180) % 360 - 180
            self.turned_s = sim_s
        self.hover_from_s = sim_s
        self.drift_rate_m_s = DRIFT_M_S
        self._hover_last_s = None

    def leg_ended_unconfirmed(
        self, state: TelloState | None, landed: bool, at_s: float | None = None
    ) -> None:
        """A leg ended without an ``ok``: keep the ground speed's account of how far it went."""
        e, n, _ = self.position_m(state, landed)
        prog = self._progress
        if prog is not None:
            dist = math.hypot(*prog.delta)
            self.var_m2 += (MOVE_ERROR_FRAC * dist) ** 2
        self.commanded[0], self.commanded[1] = e, n
        self._progress = None
        if at_s is not None and not landed:
            self.hover_from_s = at_s

    def set_height(self, up_m: float, at_s: float | None = None) -> None:
        """A takeoff, landing or confirmed climb put the drone at ``up_m``."""
        self.commanded[2] = up_m
        if at_s is not None:
            self.commanded_at_s = at_s
        if up_m <= 0.0:
            self.hover_from_s = None
            self._hover_last_s = None
