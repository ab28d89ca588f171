"""The shared clock: simulated seconds advance `speed` times faster than wall seconds."""

from __future__ import annotations

import threading
import time

import pytest

from planner.clock import SIM_MAX_STEP_S, Clock, ScaledClock, WallClock, sim_clock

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


class _Wall:
    """A wall clock the test moves by hand."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_a_capped_clock_counts_a_stall_as_one_step() -> None:
    wall = _Wall()
    clock = ScaledClock(25.0, max_step_s=1.0, monotonic=wall)
    wall.t += 0.02  # 0.5 simulated s: an ordinary gap between two readings
    assert clock.now() == pytest.approx(0.5)
    wall.t += 0.8  # 20 simulated s: the process stalled
    assert clock.now() == pytest.approx(1.5)
    assert clock.stalled_s == pytest.approx(19.0)
    wall.t += 0.04
    assert clock.now() == pytest.approx(2.5)  # runs on at speed after it
    plain = ScaledClock(25.0, monotonic=wall)
    wall.t += 0.8
    assert plain.now() == pytest.approx(20.0) and plain.stalled_s == 0.0


def test_sim_clock_waits_on_its_own_time() -> None:
    clock = sim_clock(50.0)
    assert repr(clock) == f"ScaledClock(speed=50, max_step_s={SIM_MAX_STEP_S:g})"
    t0 = clock.now()
    clock.sleep(2.0)
    assert clock.now() - t0 >= 2.0
    t0 = clock.now()
    assert clock.wait(threading.Event(), 2.0) is False
    assert clock.now() - t0 >= 2.0
    with pytest.raises(ValueError, match="max_step_s"):
        ScaledClock(10.0, max_step_s=0.0)
