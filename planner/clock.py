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
"""

from __future__ import annotations

import threading
import time
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "ScaledClock", "WallClock"]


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
    """Monotonic time that runs ``speed`` times faster than the wall."""

    def __init__(self, speed: float = 1.0, *, start_s: float = 0.0) -> None:
        if not speed > 0:
            raise ValueError(f"clock speed must be > 0, got {speed!r}")
        self._speed = float(speed)
        self._wall0 = time.monotonic()
        self._start_s = float(start_s)

    @property
    def speed(self) -> float:
        return self._speed

    def now(self) -> float:
        return self._start_s + (time.monotonic() - self._wall0) * self._speed

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            time.sleep(duration_s / self._speed)

    def wall_timeout(self, duration_s: float | None) -> float | None:
        if duration_s is None:
            return None
        return max(0.0, duration_s / self._speed)

    def wait(self, event: threading.Event, timeout_s: float | None) -> bool:
        return event.wait(self.wall_timeout(timeout_s))

    def __repr__(self) -> str:
        return f"ScaledClock(speed={self._speed:g})"


class WallClock(ScaledClock):
    """Real time: what flies real drones."""

    def __init__(self) -> None:
        super().__init__(1.0)

    def __repr__(self) -> str:
        return "WallClock()"
