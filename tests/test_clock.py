"""The shared clock: simulated seconds advance `speed` times faster than wall seconds."""

from __future__ import annotations

import threading
import time

import pytest

from planner.clock import Clock, ScaledClock, WallClock

pytestmark = pytest.mark.core


def test_scaled_clock_runs_speed_times_faster() -> None:
    clock = ScaledClock(speed=50.0)
    wall0, sim0 = time.monotonic(), clock.now()
    clock.sleep(5.0)  # 0.1 s of wall time
    wall, sim = time.monotonic() - wall0, clock.now() - sim0
    assert sim >= 5.0
    assert sim == pytest.approx(wall * 50.0, rel=0.01)


def test_wall_timeout_converts_simulated_to_wall() -> None:
    assert ScaledClock(speed=20).wall_timeout(10.0) == pytest.approx(0.5)
    assert ScaledClock(speed=20).wall_timeout(None) is None


def test_wait_returns_event_flag() -> None:
    clock = ScaledClock(speed=100)
    event = threading.Event()
    assert clock.wait(event, 1.0) is False
    event.set()
    assert clock.wait(event, 1.0) is True


def test_clocks_satisfy_protocol_and_reject_bad_speed() -> None:
    assert isinstance(WallClock(), Clock)
    assert WallClock().speed == 1.0
    with pytest.raises(ValueError, match="speed"):
        ScaledClock(speed=0)
