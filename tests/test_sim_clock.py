"""The SITL model at any clock value: it always advances, never raises, never faults.

A long regression run, an endurance test or a ``skylamp sim`` left running for an afternoon
puts the clock far from 0, where a fixed tolerance is below one float step. These drive the
sans-I/O :class:`sim.tello.SimTello` from start times up to 10^7 s: first the reproductions
of issue 18 (a drone landing just above the auto-land level; a landed drone idling down to
0 %), then a property test over random command sequences, battery levels, faults and tick
spacings. ``SKYLAMP_HYPOTHESIS_EXAMPLES=N`` runs N cases instead of the CI's bounded count.
"""

from __future__ import annotations

import math
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.field import FieldConfig, MissionPad
from sim.tello import CRITICAL_BATTERY_PCT, Phase, SendKind, SimTello

pytestmark = pytest.mark.core

PEER = ("127.0.0.1", 40000)
STARTS_S = (0.0, 1000.0, 1e5, 1e6, 1e7, 1e7 - 0.05)
EXAMPLES = int(os.environ.get("SKYLAMP_HYPOTHESIS_EXAMPLES", "150"))


def _hovering(start_s: float, **kwargs: object) -> tuple[SimTello, float]:
    m = SimTello("0TQDGTESTSERIA", now_s=start_s, **kwargs)  # type: ignore[arg-type]
    m.feed("command", start_s, PEER)
    m.feed("takeoff", start_s, PEER)
    t = start_s
    while m.phase is not Phase.HOVERING:
        t = m.next_event_s()
        m.tick(t)
    return m, t


def _set_battery(m: SimTello, pct: float) -> None:
    m.energy_used_j = (m.start_battery_pct - pct) / 100.0 * m.capacity_j


def _run(m: SimTello, t: float, until_s: float) -> float:
    """Tick at every event the model announces, as the server does; each must move time on."""
    while True:
        nxt = m.next_event_s()
        if nxt > until_s:
            return t
        assert nxt > t or (nxt == t and m.now_s <= t), "an event that does not move time on"
        t = max(t, nxt)
        m.tick(t)
        assert m.fault is None, m.fault
        assert m.next_event_s() > t


@pytest.mark.parametrize("start_s", STARTS_S)
def test_landing_just_above_the_auto_land_level_at_any_clock(start_s: float) -> None:
    # Issue 18's reproduction: levels from 1e-12 % to 0.4 % above the critical level.
    for i in range(30):
        above = 10.0 ** (-12 + i * 0.33)
        m, t = _hovering(start_s)
        _set_battery(m, CRITICAL_BATTERY_PCT + above)
        out = m.feed("land", t, PEER)
        # So close to the level that the crossing is due at once: it is landing by itself.
        assert [s.text for s in out] in ([], ["error Auto Land"])
        t = _run(m, t, t + 30.0)
        assert m.phase is Phase.LANDED and m.fault is None
        assert [r.reply for r in m.record.received("land")] in (["ok"], ["error Auto Land"])


@pytest.mark.parametrize("start_s", STARTS_S)
def test_battery_crossings_are_taken_at_any_clock(start_s: float) -> None:
    m, t = _hovering(start_s)
    _set_battery(m, CRITICAL_BATTERY_PCT + 1e-11)  # hover: crosses within picoseconds
    m.feed("rc 0 0 0 10", t, PEER)
    t = _run(m, t, t + 10.0)
    assert m.auto_land_reason == "battery" and m.phase is Phase.LANDED
    assert m.battery_pct <= CRITICAL_BATTERY_PCT + 1e-9
    # A landed drone idles down to 0 % and stays there, still answering.
    _set_battery(m, 1e-10)
    t = _run(m, t, t + 5.0)
    assert m.battery_pct == 0.0
    assert m.feed("battery?", t, PEER)[0].text == "0"


@pytest.mark.parametrize("start_s", STARTS_S)
def test_state_grid_never_stalls_at_any_clock(start_s: float) -> None:
    m = SimTello("0TQDGTESTSERIA", now_s=start_s, state_phase_s=0.0731)
    m.feed("command", start_s, PEER)
    t, states = start_s, 0
    while t < start_s + 20.0:
        t = m.next_event_s()
        states += sum(s.kind is SendKind.STATE for s in m.tick(t))
    assert states == pytest.approx(200, abs=2)


def test_a_model_error_faults_the_drone_alone_and_it_goes_silent() -> None:
    m, t = _hovering(5e6, crash_at_s=5e6 + 20.0)
    assert m.feed("battery?", t, PEER)[0].text == "99"
    assert m.tick(5e6 + 20.0) == [] and m.fault is not None
    assert "injected model fault" in m.fault and m.record.fault == m.fault
    assert m.record.fault_s == 5e6 + 20.0
    samples = len(m.trace)
    assert m.feed("battery?", 5e6 + 21.0, PEER) == []
    assert m.tick(5e6 + 30.0) == [] and len(m.trace) == samples  # the trace ends
    assert m.record[-1].kind == "faulted" and not m.record[-1].delivered
    assert math.isinf(m.next_event_s()) and math.isinf(m.next_state_s)


# ------------------------------------------------------------------ property test
_WORDS = [
    "command",
    "takeoff",
    "land",
    "stop",
    "emergency",
    "battery?",
    "speed?",
    "time?",
    "motoron",
    "motoroff",
    "streamon",
    "mon",
    "reboot",
    "throwfly",
    "keepalive",
    "nonsense",
]
_PHRASES = ["ap skylamp secret12", "flip l", "EXT led 255 255 255", "EXT led 0 0 0",
            "rc 0 0 0 0", "go 100 0 50 60 m1", "jump 50 0 100 50 0 m1 m2", "",
            "go 0 0 100 50 m-2", "mdirection 2", "moff", "up 500"]  # fmt: skip
_COMMANDS = st.one_of(
    st.sampled_from(_WORDS + _PHRASES),
    st.builds(
        lambda w, d: f"{w} {d}",
        st.sampled_from(["forward", "back", "left", "right", "up", "down"]),
        st.integers(20, 500),
    ),
    st.builds(lambda w, d: f"{w} {d}", st.sampled_from(["cw", "ccw"]), st.integers(1, 360)),
    st.builds(lambda v: f"speed {v}", st.integers(10, 100)),
    st.builds(
        lambda a, b, c, d: f"rc {a} {b} {c} {d}",
        *(st.integers(-100, 100) for _ in range(4)),
    ),
    st.builds(
        lambda x, y, z, s: f"go {x} {y} {z} {s}",
        st.integers(-500, 500),
        st.integers(-500, 500),
        st.integers(-500, 500),
        st.integers(10, 100),
    ),
    st.just("curve 50 50 0 100 0 0 30"),
)
# Gaps between datagrams, from below a float step at 1e7 s to longer than a battery.
_GAPS = st.one_of(
    st.sampled_from([0.0, 1e-15, 1e-12, 1e-9, 1e-6, 0.05, 0.1, 0.5, 6.0, 15.0, 60.0, 1200.0]),
    st.floats(0.0, 30.0),
)
_STEPS = st.lists(
    st.tuples(
        _GAPS,
        st.one_of(_COMMANDS, st.floats(0.0, 100.0).map(lambda p: p)),  # a float: drain to p %
        st.sampled_from(["events", "coarse", "jump"]),  # how the gap is ticked through
    ),
    max_size=40,
)
_STARTS = st.one_of(st.sampled_from([0.0, 1e3, 1e5, 1e6, 1e7]), st.floats(0.0, 1e7))
_BATTERIES = st.one_of(
    st.floats(0.0, 100.0),
    st.floats(0.0, 1e-6).map(lambda d: CRITICAL_BATTERY_PCT + d),
    st.floats(0.0, 1e-6).map(lambda d: CRITICAL_BATTERY_PCT - d),
)


@settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,  # CI is deterministic; run locally with more examples to search
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    start_s=_STARTS,
    battery=_BATTERIES,
    imu_error=st.one_of(st.none(), st.integers(1, 5)),
    field=st.one_of(
        st.none(),
        st.builds(
            FieldConfig,
            seed=st.integers(0, 3),
            floor_lux=st.one_of(st.none(), st.floats(0.0, 2000.0)),
            pads=st.just((MissionPad(1, 0.0, 0.0), MissionPad(2, 1.0, 0.0))),
        ),
    ),
    power_factor=st.floats(0.5, 2.0),
    steps=_STEPS,
)
def test_the_model_always_advances_and_never_faults(
    start_s: float,
    battery: float,
    imu_error: int | None,
    field: FieldConfig | None,
    power_factor: float,
    steps: list[tuple[float, str | float, str]],
) -> None:
    m = SimTello(
        "0TQDGTESTSERIA",
        now_s=start_s,
        battery_pct=battery,
        power_factor=power_factor,
        imu_error_on_motion=imu_error,
        field=field,
    )
    t = start_s
    m.feed("command", t, PEER)
    for gap, action, ticking in steps:
        end = t + gap
        if ticking == "events":  # the server's way, over the first 30 s of the gap
            t = _run(m, t, min(end, t + 30.0))
        elif ticking == "coarse":
            step = max(1.0, gap / 50)
            while t + step < end:
                t += step
                m.tick(t)
        t = end
        m.tick(t)
        assert m.next_event_s() > t
        if isinstance(action, float):
            _set_battery(m, min(action, m.battery_pct))
        else:
            m.feed(action, t, PEER)
        assert m.fault is None, m.fault
        assert m.now_s == t
        assert 0.0 <= m.battery_pct <= 100.0
        assert m.height_m >= 0.0 and all(map(math.isfinite, m.pose))
    # Whatever happened, an hour later the drone has settled: the battery or the watchdog
    # has brought it down, or it overheated on the ground (ticked once a minute: the model
    # integrates between ticks).
    for _ in range(60):
        t += 60.0
        m.tick(t)
    assert m.fault is None and m.now_s == t
    assert not m.flying
