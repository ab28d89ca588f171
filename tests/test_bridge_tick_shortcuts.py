"""The shortcuts of a vehicle's tick give what the long way gives (sans-I/O, no sockets).

A landed vehicle's tick skips ``_sync_limits`` while no parameter was set since its last
landed sync (``ParamTable.version``); the SDK queue answers ``main_busy`` / ``moving`` /
``turning`` for an empty queue without looking. Each check here recomputes the long way
beside the short one.
"""

from __future__ import annotations

import dataclasses

import pytest

from bridge.failsafes import TelloLinkWatch
from bridge.mavlink_dialect import mavlink as m
from bridge.mission import MissionLimits
from bridge.sdk_requests import MOVING, Pending, SdkBook, SdkKind
from bridge.state import parse_state
from bridge.tello_protocol import Reply, ReplyKind
from bridge.translate import Leg
from bridge.vehicle import Phase, Vehicle
from planner.scenario import Origin
from tests.bridge_helpers import from_gcs

pytestmark = pytest.mark.core

HOME = Origin(39.9929, 116.3964, 45.0)
OK = Reply(ReplyKind.OK, "ok")


def _long_way(v: Vehicle) -> MissionLimits:
    """The limits a full sync gives now (the shortcut forgotten), leaving ``v`` as it was."""
    kept = dataclasses.replace(v.mission.limits)
    seen = v._limits_version
    v._limits_version = None
    v._sync_limits()
    full = dataclasses.replace(v.mission.limits)
    v.mission.limits.__dict__.update(kept.__dict__)
    v._limits_version = seen
    return full


def _set(v: Vehicle, name: str, value: float, t: float) -> None:
    """As a station sets it (PARAM_SET, REAL32)."""
    msg = m.MAVLink_param_set_message(1, 1, name.encode(), value, 9)
    v.handle(from_gcs(msg), t, t)


def test_a_landed_vehicles_limits_follow_every_parameter_set_as_a_full_sync_does() -> None:
    v = Vehicle(1, HOME, clock_speed=1.0)
    t = 0.0
    for k in range(40):
        t = k * 0.5
        v.on_state(parse_state("pitch:0;roll:0;yaw:0;h:0;bat:90;", t), t)
        v.tick(t, t)
        for req in v.take_sdk():
            v.on_reply(req.token, OK, t)
        assert v.phase is Phase.LANDED
        if k == 10:
            _set(v, "GF_MAX_HOR_DIST", 12.0, t)
        if k == 20:  # (set on the table itself: only the next tick's sync sees them)
            assert v.table.set("GF_MAX_VER_DIST", 5.0)
            assert v.table.set("RTL_TYPE", 3.0)
        if k == 30:
            assert v.table.set("MIS_SKIP_HOME", 0.0)
        v.tick(t, t)
        assert v.mission.limits == _long_way(v), k
    lim = v.mission.limits
    assert (lim.fence_radius_m, lim.fence_height_m) == (12.0, 5.0)
    assert lim.rally_first and not lim.skip_home_item
    assert v.table.version >= 4


def test_limits_set_in_flight_are_the_full_syncs_again_once_landed() -> None:
    v = Vehicle(1, HOME, clock_speed=1.0)
    v.tick(0.0, 0.0)
    assert v._limits_version == v.table.version  # synced landed: the next landed tick skips
    v.phase = Phase.AIRBORNE  # (as a takeoff leaves it: the position is a limit now)
    v.tick(0.5, 0.5)
    assert v._limits_version is None
    assert v.mission.limits.flying_at_m is not None
    v.phase = Phase.LANDED
    v.tick(1.0, 1.0)
    assert v.mission.limits.flying_at_m is None
    assert v.mission.limits == _long_way(v)


def _long_ways(q: SdkBook) -> tuple[bool, bool, bool]:
    pending = list(q._pending.values())
    return (
        any(p.main for p in pending),
        any(p.kind in MOVING for p in pending),
        any(p.leg is not None and bool(p.leg.yaw_delta_deg) for p in pending),
    )


def test_the_sdk_queues_answers_are_the_long_ways_empty_or_not() -> None:
    q = SdkBook()
    asks = [
        Pending(SdkKind.COMMAND, "command", main=False),
        Pending(SdkKind.KEEPALIVE, "battery?"),
        Pending(SdkKind.LEG, "cw 90", leg=Leg("cw 90", yaw_delta_deg=90.0)),
        Pending(SdkKind.LEG, "forward 50", leg=Leg("forward 50", (0.5, 0.0, 0.0))),
    ]
    assert (q.main_busy, q.moving, q.turning) == (False, False, False) == _long_ways(q)
    for p in asks:  # filled one by one, then emptied one by one
        q.ask(p)
        assert (q.main_busy, q.moving, q.turning) == _long_ways(q)
    assert (q.main_busy, q.moving, q.turning) == (True, True, True)
    for req in q.take():
        assert q.answer(req.token) is not None
        assert (q.main_busy, q.moving, q.turning) == _long_ways(q)
    assert (q.main_busy, q.moving, q.turning) == (False, False, False)


def _heat_drive(long_way: bool) -> list[tuple[float, str]]:
    """A landed vehicle on a 10 Hz stream, ticked every 0.25 s, whose Tello warms past the
    motoron threshold (70 C) at 5 s, each packet repeated for 0.5 s (as a drone at rest sends
    them); ``long_way`` forgets the packet read cool before every tick."""
    v = Vehicle(1, HOME, clock_speed=1.0)
    sent: list[tuple[float, str]] = []
    packets: dict[int, object] = {}
    for k in range(60):
        t = k * 0.25
        slot = int(t / 0.5)
        if slot not in packets:
            temph = 60 + slot if slot < 12 else 75
            packets[slot] = parse_state(f"pitch:0;roll:0;yaw:0;h:0;bat:90;temph:{temph};", t)
        v.on_state(packets[slot], t)  # type: ignore[arg-type]
        if long_way:
            v._cool_state = None
        v.tick(t, t)
        for req in v.take_sdk():
            sent.append((t, req.text))
            v.on_reply(req.token, OK, t)
    return sent


def test_the_heat_watch_skips_a_packet_it_read_cool_and_says_what_the_long_way_says() -> None:
    short, long = _heat_drive(False), _heat_drive(True)
    assert short == long
    assert [text for _, text in short].count("motoron") == 1
    assert next(t for t, text in short if text == "motoron") == 5.0


def test_a_link_up_and_said_so_is_what_the_watch_says_nothing_about() -> None:
    """The tick returns from the link check when the link is up and the watch said so: the
    watch's own answer there is nothing (overdue or not), and a retry needs the link down."""
    watch = TelloLinkWatch(said_ok=True)
    for overdue in (False, True):
        assert watch.update(True, overdue=overdue) is None
        assert watch.said_ok is True
    v = Vehicle(1, HOME, clock_speed=1.0)
    texts: list[str] = []
    sdk: list[str] = []
    for k in range(80):  # up, silent 3 s .. 8 s (lost, retried, back), up again
        t = k * 0.25
        if not 3.0 <= t < 8.0:
            v.on_state(parse_state("pitch:0;roll:0;yaw:0;h:0;bat:90;", t), t)
        v.tick(t, t)
        for req in v.take_sdk():
            sdk.append(req.text)
            v.on_reply(req.token, OK, t)
        texts = list(v.statustexts)
    assert texts == ["Tello link lost", "Tello link regained"] and v.link_ok
    assert sdk == ["command", "command"]  # the boot's and the retry while lost
