"""The station asks for the streams it reads and stops the others (``GcsLink(set_rates=True)``,
every path's station): after its SET_MESSAGE_INTERVAL requests the vehicles send none of
``UNREAD_STREAMS`` and every stream the station reads goes on, at the same instants (a rate
already served keeps its phase). A station without the flag still receives them all, so the
test fails if the requests are not sent or not obeyed. What only a dashboard shows
(``DASHBOARD_STREAMS_HZ``) comes when a view asks for it, and moves nothing else."""

from __future__ import annotations

import collections
from typing import Any

import pytest

from gcs.link.telemetry import DASHBOARD_STREAMS_HZ, STREAM_RATES_HZ, UNREAD_STREAMS
from gcs.sitl.lockstep import LockstepStack

pytestmark = pytest.mark.core

READ = ("HEARTBEAT", *STREAM_RATES_HZ)
SHOWN = tuple(DASHBOARD_STREAMS_HZ)


Heard = tuple[collections.Counter[str], list[tuple[float, str, int]], list[float | None]]


def _heard(set_rates: bool, shown_at_s: float | None = None) -> Heard:
    """Message types the station heard in the 30 s after the first 5 simulated s, when each
    of those it reads arrived (time, type, sysid), and the battery the cache holds at the end;
    ``shown_at_s``: a dashboard asks for what it shows that many seconds in."""
    later: collections.Counter[str] = collections.Counter()
    times: list[tuple[float, str, int]] = []
    with LockstepStack(2, speed=25.0, seed=1) as stack:
        link = stack.gcs_link(set_rates=set_rates)
        link.idle_after_s = None  # these vehicles stand idle: their own rates all along
        t0 = stack.clock.now()
        if shown_at_s is not None:
            stack.every(shown_at_s, lambda: link.ask_streams(DASHBOARD_STREAMS_HZ))

        def count(msg: Any, now_s: float) -> None:
            if now_s >= t0 + 5.0:
                later[msg.get_type()] += 1
                if msg.get_type() in READ:
                    times.append((round(now_s - t0, 6), msg.get_type(), msg.get_srcSystem()))

        link.add_listener(count)
        stack.loop.run_until(None, 35.0)
        battery = [v.battery_pct for _, v in sorted(link.telemetry.vehicles.items())]
    return later, times, battery


def test_the_station_stops_the_streams_it_never_reads_and_keeps_the_rest() -> None:
    quiet, quiet_times, quiet_battery = _heard(True)
    loud, loud_times, loud_battery = _heard(False)
    for name in UNREAD_STREAMS:
        assert loud[name] > 0, f"{name}: the vehicles stream it by default"
        assert quiet[name] == 0, f"{name}: still streamed after the station stopped it"
    for name in READ:
        assert quiet[name] >= 20, f"{name}: {quiet[name]} in 30 s"  # 2 vehicles, ≥ 0.8 Hz each
        assert quiet[name] == loud[name], name
    for name in SHOWN:
        assert loud[name] > 0 and quiet[name] == 0, f"{name}: streamed with no dashboard shown"
    # The rates asked for are those served at this clock's speed: not one instant moved.
    assert quiet_times == loud_times
    # The battery the station reads is the same with the other streams stopped.
    assert quiet_battery == loud_battery and all(b is not None for b in quiet_battery)


def test_a_dashboard_gets_what_it_shows_and_moves_nothing_the_station_reads() -> None:
    quiet, quiet_times, _ = _heard(True)
    # Asked 2 s in (after the vehicles were first heard and asked for the rest), as a live
    # view's first frame does: each is asked once, at its next message.
    shown, shown_times, _ = _heard(True, shown_at_s=2.0)
    for name in SHOWN:
        assert shown[name] >= 20, f"{name}: {shown[name]} in 30 s with a dashboard shown"
    assert shown_times == quiet_times


def test_an_idle_vehicle_streams_slowly_until_the_station_needs_it() -> None:
    """Two vehicles standing disarmed on the ground: after IDLE_AFTER_S each streams what the
    station reads at IDLE_RATE_HZ; a transaction with one (a parameter, as the run's start
    sets) brings its streams back at once, and only its own."""
    from gcs.link.telemetry import IDLE_AFTER_S, IDLE_RATE_HZ

    heard: list[tuple[float, int]] = []
    with LockstepStack(2, speed=25.0, seed=1) as stack:
        link = stack.gcs_link()
        t0 = stack.clock.now()

        def count(msg: Any, now_s: float) -> None:
            if msg.get_type() in STREAM_RATES_HZ:
                heard.append((now_s - t0, msg.get_srcSystem()))

        link.add_listener(count)
        stack.loop.run_until(None, 40.0)
        asked = link.set_param(1, "BAT_RESERVE_PCT", 20.0)
        stack.loop.run_until(lambda: asked.done(), 5.0)
        assert asked.result() is not None  # the vehicle echoed it
        woke_s = stack.clock.now() - t0
        stack.loop.run_until(None, 8.0)

    def rate_hz(sysid: int, a_s: float, b_s: float) -> float:
        n = sum(1 for t, s in heard if s == sysid and a_s <= t < b_s)
        return n / len(STREAM_RATES_HZ) / (b_s - a_s)

    start = IDLE_AFTER_S + 10.0  # the last full-rate messages are out
    for sysid in (1, 2):
        assert rate_hz(sysid, 0.0, IDLE_AFTER_S) >= 0.7, sysid  # first heard: full rates
        assert rate_hz(sysid, start, 40.0) <= IDLE_RATE_HZ + 0.05, sysid
    assert rate_hz(1, woke_s + 1.0, woke_s + 8.0) >= 0.7  # its parameter woke it
    assert rate_hz(2, woke_s + 1.0, woke_s + 8.0) <= IDLE_RATE_HZ + 0.1
