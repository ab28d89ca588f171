"""The one clock of skylamp: wall time, or wall time run faster for the SITL.

Theory of operation
-------------------
Every component that reasons about time (the SITL's vehicle model and its state stream,
the Tello transport's timeouts and keep-alives, the flight-text runner's ``delay``/``sync``,
the MAVLink bridge's heartbeats and ``time_boot_ms``) takes a :class:`Clock` and never calls
``time.time()``/``time.sleep()`` itself. Protocol cores take a clock *value* (seconds, float)
as an argument; only the I/O edges hold a clock object.

``ScaledClock(speed=20)`` makes one wall second count as 20 simulated seconds. Sharing one
instance between the SITL, the runner and the bridge keeps them all on the same time line, so
a 5-minute lighting mission runs in 15 wall seconds with every timeout, watchdog and battery
drain scaled alike. ``speed=1`` is the real world.

The clock lives in ``planner/``, the bottom layer that ``sim``, ``bridge`` and ``gcs`` all stand
on, so the hardware path (``bridge``, the station) never imports the simulator to tell the time;
hardware flights use :class:`WallClock`, the SITL a :class:`ScaledClock` shared with them.

A stalled process stops the simulated world
-------------------------------------------
At 25x a process that does not run for 0.6 s (a full garbage collection of a large heap, a
core taken by another process, a thread holding the GIL) loses 15 simulated seconds at once:
every SITL drone in the air sees 15 s without a command and lands itself (the real Tello's
watchdog), though nothing but the host paused. When the SITL shares the process with the code
that flies it, the whole simulated world stopped with the process, so its clock should too:
``ScaledClock(speed, max_step_s=...)`` counts a jump between two readings longer than
``max_step_s`` simulated seconds as ``max_step_s`` (:func:`sim_clock` builds that clock for a
one-process SITL run). Its waits are measured on its own time (a wait that a stall cut short
goes on waiting), so a ``delay 5`` is 5 simulated seconds whatever the host did. A SITL in
another process, or hardware, keeps the plain clock: nothing stops the other side there.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "ScaledClock", "WallClock", "sim_clock"]

# A one-process SITL run counts at most this many simulated seconds between two readings of
# its clock: above any gap a running simulation leaves (its drones read the clock every 0.1
# simulated s), far below the 15 s Tello watchdog a stall would otherwise trip.
SIM_MAX_STEP_S = 1.0


@runtime_checkable
class Clock(Protocol):
    """Monotonic seconds plus the three ways to wait on them."""

    @property
    def speed(self) -> float:
        """Simulated seconds per wall second (1.0 for hardware)."""

    def now(self) -> float:
        """Monotonic time in (simulated) seconds."""

    def sleep(self, duration_s: float) -> None:
        """Block the calling thread for ``duration_s`` simulated seconds."""

    def wall_timeout(self, duration_s: float | None) -> float | None:
        """Convert a simulated duration to a wall-clock timeout for ``select``/``Event.wait``."""

    def wait(self, event: threading.Event, timeout_s: float | None) -> bool:
        """``event.wait`` with a timeout in simulated seconds; returns the event's flag."""


class ScaledClock:
    """Monotonic time that runs ``speed`` times faster than the wall.

    ``max_step_s`` (simulated seconds; None: no limit) caps how far the clock moves between
    two readings: a longer jump is a stall of this process, not time the simulation ran (the
    module's docstring)."""

    def __init__(
        self,
        speed: float = 1.0,
        *,
        start_s: float = 0.0,
        max_step_s: float | None = None,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if not speed > 0:
            raise ValueError(f"clock speed must be > 0, got {speed!r}")
        if max_step_s is not None and not max_step_s > 0:
            raise ValueError(f"clock max_step_s must be > 0, got {max_step_s!r}")
        self._speed = float(speed)
        self._monotonic = monotonic
        self._wall0 = monotonic()
        self._start_s = float(start_s)
        self._max_wall_step = None if max_step_s is None else max_step_s / self._speed
        self._lock = threading.Lock()
        self._last_wall = self._wall0
        self.stalled_s = 0.0  # simulated seconds not counted (stalls), for logs and tests

    @property
    def speed(self) -> float:
        return self._speed

    def now(self) -> float:
        if self._max_wall_step is None:
            return self._start_s + (self._monotonic() - self._wall0) * self._speed
        with self._lock:
            wall = self._monotonic()
            gap = wall - self._last_wall
            if gap > self._max_wall_step:
                # Shift the origin so the stall's excess never counts.
                self._wall0 += gap - self._max_wall_step
                self.stalled_s += (gap - self._max_wall_step) * self._speed
            self._last_wall = wall
            return self._start_s + (wall - self._wall0) * self._speed

    def sleep(self, duration_s: float) -> None:
        if duration_s <= 0:
            return
        if self._max_wall_step is None:
            time.sleep(duration_s / self._speed)
            return
        until = self.now() + duration_s
        while (left := until - self.now()) > 0:
            time.sleep(left / self._speed)

    def wall_timeout(self, duration_s: float | None) -> float | None:
        if duration_s is None:
            return None
        return max(0.0, duration_s / self._speed)

    def wait(self, event: threading.Event, timeout_s: float | None) -> bool:
        if self._max_wall_step is None or timeout_s is None:
            return event.wait(self.wall_timeout(timeout_s))
        until = self.now() + timeout_s
        while not event.wait(self.wall_timeout(until - self.now())):
            if self.now() >= until:
                return False
        return True

    def __repr__(self) -> str:
        cap = (
            ""
            if self._max_wall_step is None
            else f", max_step_s={self._max_wall_step * self._speed:g}"
        )
        return f"ScaledClock(speed={self._speed:g}{cap})"


class WallClock(ScaledClock):
    """Real time: what flies real drones."""

    def __init__(self) -> None:
        super().__init__(1.0)

    def __repr__(self) -> str:
        return "WallClock()"


def sim_clock(speed: float, *, start_s: float = 0.0) -> ScaledClock:
    """The clock of a run whose SITL shares this process: a stall stops the simulated world."""
    return ScaledClock(speed, start_s=start_s, max_step_s=SIM_MAX_STEP_S)
