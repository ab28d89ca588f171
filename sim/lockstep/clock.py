"""A clock that moves only when the lockstep scheduler jumps it (trio's MockClock autojump,
PX4's lockstep SITL): simulated seconds with no wall time in them at all.

Components on the lockstep path never wait; they say when they next need to run and the
scheduler (:mod:`sim.lockstep.loop`) advances this clock to the earliest such deadline. So a
run's outcome depends only on its inputs (scene, seeds, faults), never on how busy the CPU
is, and it runs as fast as the code does.

``speed`` is the *nominal* speed the stack is configured for: the cores that keep a floor in
wall seconds under an accelerated clock (telemetry rate caps, reply-timeout floors, the
bridge's link time ``now / speed``) behave exactly as under a :class:`~planner.clock.ScaledClock`
of that speed. It changes no wall time; pacing for a person watching is the scheduler's job.
"""

from __future__ import annotations

import math
import threading

__all__ = ["ClockError", "VirtualClock"]


class ClockError(RuntimeError):
    """Something on the lockstep path tried to block, or to move time backwards."""


class VirtualClock:
    """Simulated time that only :meth:`advance_to` moves (a :class:`~planner.clock.Clock`)."""

    def __init__(self, speed: float = 1.0, *, start_s: float = 0.0) -> None:
        if not speed > 0 or not math.isfinite(speed):
            raise ValueError(f"clock speed must be > 0, got {speed!r}")
        if not math.isfinite(start_s):
            raise ValueError(f"clock start must be finite, got {start_s!r}")
        self._speed = float(speed)
        self._now_s = float(start_s)
        self.start_s = float(start_s)

    @property
    def speed(self) -> float:
        return self._speed

    def now(self) -> float:
        return self._now_s

    def advance_to(self, t_s: float) -> None:
        """Jump to ``t_s`` (never backwards: a deadline already past leaves time where it is)."""
        if not math.isfinite(t_s):
            raise ClockError(f"cannot advance the virtual clock to {t_s!r}")
        if t_s > self._now_s:
            self._now_s = t_s

    def sleep(self, duration_s: float) -> None:
        raise ClockError(
            f"sleep({duration_s!r}) on the lockstep clock: a component must report a deadline "
            "instead of blocking"
        )

    def wall_timeout(self, duration_s: float | None) -> float | None:
        # Nothing on this path waits on the wall; a caller that asks gets "do not wait".
        return None if duration_s is None else 0.0

    def wait(self, event: threading.Event, timeout_s: float | None) -> bool:
        if event.is_set():
            return True
        raise ClockError("wait() on the lockstep clock: report a deadline instead of blocking")

    def __repr__(self) -> str:
        return f"VirtualClock(speed={self._speed:g}, now={self._now_s:.6f})"
