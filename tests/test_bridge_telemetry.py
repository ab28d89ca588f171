"""Telemetry builders and the stream schedule (pure)."""

from __future__ import annotations

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.telemetry import DEFAULT_RATES_HZ, Streams, charge_state, voltage_mv

pytestmark = pytest.mark.core


def count(
    streams: Streams, until_s: float, step_s: float = 0.01, from_s: float = 0.0
) -> dict[str, int]:
    out: dict[str, int] = {}
    t = from_s
    while t < until_s:
        for name in streams.due(t):
            out[name] = out.get(name, 0) + 1
        t += step_s
    return out


def test_default_rates_and_set_interval() -> None:
    s = Streams()
    got = count(s, 10.0)
    for name, hz in DEFAULT_RATES_HZ.items():
        assert abs(got.get(name, 0) - hz * 10) <= 1, name  # a stream off by default: 0
    assert s.set_interval(m.MAVLINK_MSG_ID_ATTITUDE, 50_000)  # 20 Hz
    assert s.set_interval(m.MAVLINK_MSG_ID_HOME_POSITION, -1)  # off
    assert not s.set_interval(99999, 1e6)
    got = count(s, 20.0, from_s=10.0)
    assert abs(got["ATTITUDE"] - 200) <= 2 and "HOME_POSITION" not in got
    assert s.set_interval(m.MAVLINK_MSG_ID_HOME_POSITION, 0)  # back to default
    assert "HOME_POSITION" in count(s, 30.0, from_s=20.0)


def test_requested_rates_are_clamped_and_bounded_per_vehicle() -> None:
    from bridge.telemetry import HEARTBEAT_MAX_HZ, TOTAL_MAX_HZ

    s = Streams()
    assert s.set_interval(m.MAVLINK_MSG_ID_HEARTBEAT, 1)  # 1 µs once meant 11,000 a second
    assert s.rates_hz["HEARTBEAT"] == HEARTBEAT_MAX_HZ
    assert s.set_interval(m.MAVLINK_MSG_ID_ATTITUDE, 1)
    assert s.rates_hz["ATTITUDE"] == 50.0  # the per-stream floor of 20 ms
    for name in DEFAULT_RATES_HZ:  # one peer asks for everything as fast as possible
        assert s.set_interval(getattr(m, f"MAVLINK_MSG_ID_{name}"), 1)
    # The cap, plus the 0.1 Hz floor a stream asked for after the budget ran out keeps.
    assert sum(s.rates_hz.values()) <= TOTAL_MAX_HZ + 0.1 * len(s.rates_hz) + 1e-9
    got = count(s, 10.0)
    assert sum(got.values()) <= TOTAL_MAX_HZ * 10 + len(got)
    assert all(got.get(name, 0) >= 1 for name in DEFAULT_RATES_HZ)  # none starved to silence


def test_fast_clock_caps_wall_rate_but_not_the_heartbeat() -> None:
    s = Streams(clock_speed=20.0, max_wall_hz=10.0)  # 10 Hz wall = 0.5 Hz simulated
    got = count(s, 100.0, 0.05)  # 100 simulated seconds = 5 wall seconds
    assert abs(got["ATTITUDE"] - 50) <= 1  # capped: 10 Hz of wall time, not 200
    assert abs(got["HEARTBEAT"] - 100) <= 1  # 1 Hz simulated = 20 Hz wall, never capped


def test_battery_voltage_estimate_and_charge_state() -> None:
    assert (voltage_mv(0), voltage_mv(100), voltage_mv(50), voltage_mv(None)) == (
        3500, 4350, 3925, 65535,
    )  # fmt: skip
    assert charge_state(80, 10) == m.MAV_BATTERY_CHARGE_STATE_OK
    assert charge_state(18, 10) == m.MAV_BATTERY_CHARGE_STATE_LOW
    assert charge_state(9, 10) == m.MAV_BATTERY_CHARGE_STATE_CRITICAL
    assert charge_state(4, 10) == m.MAV_BATTERY_CHARGE_STATE_EMERGENCY


def test_attitude_quaternion_is_off_until_asked_and_matches_the_attitude() -> None:
    import math as _math

    from bridge.mavlink_dialect import mavlink as _m
    from bridge.telemetry import DEFAULT_RATES_HZ, MESSAGE_IDS, Streams, quaternion

    streams = Streams()
    assert "ATTITUDE_QUATERNION" not in streams.due(0.0)  # not streamed by default
    assert MESSAGE_IDS[_m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION] == "ATTITUDE_QUATERNION"
    assert streams.set_interval(_m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 100_000)  # 10 Hz
    assert "ATTITUDE_QUATERNION" in streams.due(1.0)
    assert DEFAULT_RATES_HZ["ATTITUDE_QUATERNION"] == 0.0
    # Facing east (yaw 90): a quarter turn about the down axis.
    w, x, y, z = quaternion(0.0, 0.0, 90.0)
    assert (w, x, y, z) == pytest.approx((_math.sqrt(0.5), 0.0, 0.0, _math.sqrt(0.5)))
    assert sum(c * c for c in quaternion(10.0, -5.0, 200.0)) == pytest.approx(1.0)


def _times(streams: Streams, name: str, from_s: float, until_s: float) -> list[float]:
    out, t = [], from_s
    while t < until_s:
        if name in streams.due(t):
            out.append(round(t, 6))
        t = round(t + 0.01, 6)
    return out


def test_a_stream_that_goes_on_keeps_its_phase_when_its_rate_is_set() -> None:
    """As PX4's streams: the next message a new interval after the last one, not at once. A
    station asking for the rate it already gets moves nothing; a stopped stream restarts at once."""
    s = Streams()
    assert _times(s, "SYS_STATUS", 0.0, 2.5) == [0.0, 1.0, 2.0]
    assert s.set_interval(m.MAVLINK_MSG_ID_SYS_STATUS, 1e6)  # the rate it has: no change
    assert _times(s, "SYS_STATUS", 2.5, 5.0) == [3.0, 4.0]
    assert s.set_interval(m.MAVLINK_MSG_ID_SYS_STATUS, 500_000)  # 2 Hz: 0.5 s after the last
    assert _times(s, "SYS_STATUS", 5.0, 6.2) == [5.0, 5.5, 6.0]
    assert s.set_interval(m.MAVLINK_MSG_ID_SYS_STATUS, -1)
    assert _times(s, "SYS_STATUS", 6.2, 7.0) == []
    assert s.set_interval(m.MAVLINK_MSG_ID_SYS_STATUS, 0)  # default again: at once
    assert _times(s, "SYS_STATUS", 7.05, 8.1) == [7.05, 8.05]
