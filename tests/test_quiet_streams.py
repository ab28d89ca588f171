"""The station stops the streams it never reads (``GcsLink(quiet_unread=True)``, the lockstep
path's station): after its SET_MESSAGE_INTERVAL requests the vehicles send none of
``UNREAD_STREAMS`` and every stream the station reads goes on. A station without the flag
still receives them all, so the test fails if the requests are not sent or not obeyed."""

from __future__ import annotations

import collections
from typing import Any

import pytest

from gcs.link.telemetry import UNREAD_STREAMS
from gcs.sitl.lockstep import LockstepStack

pytestmark = pytest.mark.core

READ = ("HEARTBEAT", "SYS_STATUS", "BATTERY_STATUS", "GLOBAL_POSITION_INT",
        "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE", "MISSION_CURRENT")  # fmt: skip


def _heard(quiet: bool) -> tuple[collections.Counter[str], collections.Counter[str]]:
    """Message types the station heard in the first 5 simulated s and in the 30 s after."""
    first: collections.Counter[str] = collections.Counter()
    later: collections.Counter[str] = collections.Counter()
    with LockstepStack(2, speed=25.0, seed=1) as stack:
        link = stack.gcs_link(quiet_unread=quiet)
        t0 = stack.clock.now()

        def count(msg: Any, now_s: float) -> None:
            (first if now_s < t0 + 5.0 else later)[msg.get_type()] += 1

        link.add_listener(count)
        stack.loop.run_until(None, 35.0)
    return first, later


def test_the_station_stops_the_streams_it_never_reads_and_keeps_the_rest() -> None:
    _, quiet = _heard(True)
    _, loud = _heard(False)
    for name in UNREAD_STREAMS:
        assert loud[name] > 0, f"{name}: the vehicles stream it by default"
        assert quiet[name] == 0, f"{name}: still streamed after the station stopped it"
    for name in READ:
        assert quiet[name] >= 20, f"{name}: {quiet[name]} in 30 s"  # 2 vehicles, ≥ 0.8 Hz each
        assert quiet[name] == loud[name], name
