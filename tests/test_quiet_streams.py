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
