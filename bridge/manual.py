"""Sticks and velocity setpoints as Tello ``rc a b c d`` (sans-I/O, pure functions and small
watchers fed times).

A Tello flies by hand through one SDK command, ``rc a b c d`` (a right, b forward, c up, d yaw
clockwise, each -100..100, never answered). It holds the last values until the next ``rc``,
``stop`` or motion, so a lost ``rc 0 0 0 0`` leaves it flying: :class:`RcThrottle` repeats the
current command every :data:`RC_REPEAT_S` (which also feeds the 15 s watchdog) and sends
changes at most :data:`RC_MAX_HZ` on average (a token bucket of :data:`RC_BURST`, so a
jittery 20 Hz stream passes at once), keeping only the latest wish when held.

``MANUAL_CONTROL`` (QGC's joystick and virtual joystick, MAVSDK's manual_control): x forward,
y right, r yaw clockwise in -1000..1000, z throttle 0..1000 with 500 centred (PX4's reading in
Position and Altitude modes: the throttle stick asks for a climb rate, centred holds height).
32767 marks an axis the sender does not use (read as centred). Each axis goes through a
dead-band (:data:`STICK_DEADBAND`, the fraction of travel around centre that is zero, as PX4's
``MPC_HOLD_DZ``) and is rescaled so full stick is still full ``rc``. The mapping is linear:
full stick is ``rc`` ±100, the Tello's own full rate. How fast that is on a real Tello the SDK
does not say; the SITL takes ±100 as ±1 m/s and ±90 °/s (:data:`RC_FULL_MPS`,
:data:`RC_FULL_YAW_DEG_S`), and velocity setpoints are scaled by the same figures
(``docs/mavlink-vehicle.md#manual-and-offboard-flight``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planner.tello import RC_MAX

__all__ = [
    "RC_FULL_MPS",
    "RC_FULL_YAW_DEG_S",
    "RC_BURST",
    "RC_MAX_HZ",
    "RC_REPEAT_S",
    "STICK_DEADBAND",
    "Rc",
    "RcThrottle",
    "StreamWatch",
    "heading_rate_deg_s",
    "shaped",
    "sticks_rc",
    "velocity_rc",
]

STICK_MAX = 1000
THROTTLE_CENTRE = 500
UNUSED_AXIS = 32767  # INT16_MAX: the axis is not sent (MANUAL_CONTROL)
STICK_DEADBAND = 0.1  # PX4's MPC_HOLD_DZ default
RC_FULL_MPS = 1.0  # rc ±100 in m/s (the SITL's scale; the SDK gives none)
RC_FULL_YAW_DEG_S = 90.0
RC_MAX_HZ = 25.0  # QGC's highest joystick rate: faster input is coalesced
RC_BURST = 2.0  # changes that may go back to back (a late stick, then the next on time)
RC_REPEAT_S = 0.5  # the current rc again: a lost datagram is corrected within this
YAW_GAIN_PER_S = 1.0  # heading error (deg) -> yaw rate (deg/s) for a yaw-angle setpoint
YAW_HOLD_DEG = 2.0  # nearer than this to the wanted heading: no yaw rate


@dataclass(frozen=True)
class Rc:
    """One ``rc`` command: right, forward, up, yaw clockwise, each -100..100."""

    right: int = 0
    forward: int = 0
    up: int = 0
    yaw: int = 0

    @property
    def text(self) -> str:
        return f"rc {self.right} {self.forward} {self.up} {self.yaw}"

    @property
    def still(self) -> bool:
        return not (self.right or self.forward or self.up or self.yaw)


def _rc(fraction: float) -> int:
    return max(-RC_MAX, min(RC_MAX, round(fraction * RC_MAX)))


def shaped(stick: float, deadband: float = STICK_DEADBAND) -> float:
    """A stick in -1..1 through the dead-band, rescaled so full travel stays 1."""
    if not math.isfinite(stick):
        return 0.0
    s = max(-1.0, min(1.0, stick))
    if abs(s) <= deadband:
        return 0.0
    return math.copysign((abs(s) - deadband) / (1.0 - deadband), s)


def _axis(raw: int, centre: int = 0, half: int = STICK_MAX) -> float:
    return 0.0 if raw == UNUSED_AXIS else (raw - centre) / half


def sticks_rc(x: int, y: int, z: int, r: int, deadband: float = STICK_DEADBAND) -> Rc:
    """MANUAL_CONTROL axes (PX4 ranges) → ``rc``; the throttle ``z`` centred at 500 is 0."""
    climb = _axis(z, THROTTLE_CENTRE, STICK_MAX - THROTTLE_CENTRE)
    return Rc(
        right=_rc(shaped(_axis(y), deadband)),
        forward=_rc(shaped(_axis(x), deadband)),
        up=_rc(shaped(climb, deadband)),
        yaw=_rc(shaped(_axis(r), deadband)),
    )


def velocity_rc(forward_mps: float, right_mps: float, up_mps: float, yaw_deg_s: float) -> Rc:
    """A body-frame velocity and yaw rate → ``rc`` at the :data:`RC_FULL_MPS` scale (clipped
    to ±100: a faster wish flies at the Tello's full rate)."""
    return Rc(
        right=_rc(right_mps / RC_FULL_MPS),
        forward=_rc(forward_mps / RC_FULL_MPS),
        up=_rc(up_mps / RC_FULL_MPS),
        yaw=_rc(yaw_deg_s / RC_FULL_YAW_DEG_S),
    )


def heading_rate_deg_s(heading_deg: float, wanted_deg: float) -> float:
    """The yaw rate that turns toward ``wanted_deg`` (proportional, the short way round)."""
    err = (wanted_deg - heading_deg + 180.0) % 360.0 - 180.0
    if abs(err) < YAW_HOLD_DEG:
        return 0.0
    return max(-RC_FULL_YAW_DEG_S, min(RC_FULL_YAW_DEG_S, YAW_GAIN_PER_S * err))


@dataclass
class RcThrottle:
    """When the wished ``rc`` may go out: a change while the token bucket (RC_MAX_HZ, at most
    RC_BURST tokens) holds a token, the same command again every RC_REPEAT_S (``rc`` has no
    reply; the repeat is its only retry)."""

    sent: Rc | None = None
    sent_s: float = -math.inf
    tokens: float = RC_BURST
    tokens_s: float = -math.inf  # when ``tokens`` was counted

    def _tokens(self, now_s: float) -> float:
        if self.tokens_s == -math.inf:
            return RC_BURST
        return min(RC_BURST, self.tokens + (now_s - self.tokens_s) * RC_MAX_HZ)

    def due(self, want: Rc, now_s: float) -> Rc | None:
        """The command to send now, or None (and remember it as sent)."""
        if now_s < self.next_due_s(want):
            return None
        self.tokens, self.tokens_s = max(0.0, self._tokens(now_s) - 1.0), now_s
        self.sent, self.sent_s = want, now_s
        return want

    def next_due_s(self, want: Rc) -> float:
        if want == self.sent:
            return self.sent_s + RC_REPEAT_S
        if self.tokens_s == -math.inf or self.tokens >= 1.0:
            return self.tokens_s
        return self.tokens_s + (1.0 - self.tokens) / RC_MAX_HZ

    def reset(self) -> None:
        self.sent, self.sent_s = None, -math.inf


@dataclass
class StreamWatch:
    """Whether a stream (sticks, setpoints) is alive: a message within ``timeout_s``."""

    last_s: float | None = None

    def feed(self, now_s: float) -> None:
        self.last_s = now_s

    def fresh(self, now_s: float, timeout_s: float) -> bool:
        return self.last_s is not None and now_s - self.last_s <= timeout_s
