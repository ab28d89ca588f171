"""Telemetry builders and the stream schedule (pure)."""

from __future__ import annotations

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.telemetry import DEFAULT_RATES_HZ, Streams, charge_state, voltage_mv

pytestmark = pytest.mark.core


def count(streams: Streams, until_s: float, step_s: float = 0.01) -> dict[str, int]:
    out: dict[str, int] = {}
    t = 0.0
    while t < until_s:
        for name in streams.due(t):
            out[name] = out.get(name, 0) + 1
        t += step_s
    return out


def test_default_rates_and_set_interval() -> None:
    s = Streams()
    got = count(s, 10.0)
    for name, hz in DEFAULT_RATES_HZ.items():
        assert abs(got[name] - hz * 10) <= 1, name
    assert s.set_interval(m.MAVLINK_MSG_ID_ATTITUDE, 50_000)  # 20 Hz
    assert s.set_interval(m.MAVLINK_MSG_ID_HOME_POSITION, -1)  # off
    assert not s.set_interval(99999, 1e6)
    got = count(s, 10.0)
    assert abs(got["ATTITUDE"] - 200) <= 2 and "HOME_POSITION" not in got
    assert s.set_interval(m.MAVLINK_MSG_ID_HOME_POSITION, 0)  # back to default
    assert "HOME_POSITION" in count(s, 10.0)


def test_requested_rates_are_clamped_and_bounded_per_vehicle() -> None:
    from bridge.telemetry import HEARTBEAT_MAX_HZ, TOTAL_MAX_HZ

    s = Streams()
    assert s.set_interval(m.MAVLINK_MSG_ID_HEARTBEAT, 1)  # 1 µs once meant 11,000 a second
    assert s.rates_hz["HEARTBEAT"] == HEARTBEAT_MAX_HZ
    assert s.set_interval(m.MAVLINK_MSG_ID_ATTITUDE, 1)
    assert s.rates_hz["ATTITUDE"] == 50.0  # the per-stream floor of 20 ms
    for name in DEFAULT_RATES_HZ:  # one peer asks for everything as fast as possible
        assert s.set_interval(getattr(m, f"MAVLINK_MSG_ID_{name}"), 1)
    assert sum(s.rates_hz.values()) <= TOTAL_MAX_HZ + 1e-9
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
