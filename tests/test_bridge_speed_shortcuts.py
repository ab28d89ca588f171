"""Round 7's shortcuts on the bridge's and the transport's per-packet paths, each flown against
the long way it stands for (docs/simulation.md#cost, "The bridge and the transport, round 7").
"""

from __future__ import annotations

import math
import random
from types import MappingProxyType

import pytest

from bridge.sdk_requests import MOVING, SdkKind
from bridge.state import TelloState, _fields, parse_state
from bridge.telemetry import MESSAGE_IDS, Streams
from bridge.tello_protocol import _TRANSITIONS, MatcherState
from gcs.sitl.lockstep import LockstepStack

pytestmark = pytest.mark.core

_REST = (
    "mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:0;roll:0;yaw:12;vgx:0;vgy:0;vgz:0;templ:60;"
    "temph:62;tof:10;h:0;bat:87;baro:12.30;time:0;agx:0.00;agy:0.00;agz:-1000.00;\r\n"
)


def test_a_parsed_state_is_the_one_the_dataclass_makes() -> None:
    """parse_state builds its TelloState without the frozen dataclass's __init__: the same
    attributes, in the same order, equal, for new strings, repeats and odd ones."""
    memo: dict[str, tuple[str, object]] = {}
    texts = [_REST, _REST.replace("time:0", "time:7"), _REST.replace("bat:87", "bat:86"),
             "bat:40;newkey:abc;garbage;;h:12;mid:3;x:10;y:-5;z:80;", "vgy0;h:1;;:5; ;",
             "ok", "", "\x00bat:9;\x00"]  # fmt: skip
    for t, text in enumerate(texts * 2):
        got = parse_state(text.encode(), float(t), memo)  # type: ignore[arg-type]
        clean = text.replace("\x00", "").strip()
        long_way = TelloState(MappingProxyType(_fields(clean)), float(t))
        assert got == long_way
        assert list(got.__dict__.items()) == list(long_way.__dict__.items())
        assert type(got) is TelloState and got.at(t + 0.5).fields is got.fields


def test_the_streams_earliest_time_is_the_minimum_the_long_way_takes() -> None:
    """Streams.due finds its earliest next time in its loop: against a twin that drops the
    cached time before every call (so it always walks every stream) and against min()."""
    rng = random.Random(7)
    ids = sorted(MESSAGE_IDS)
    quick, twin = Streams(clock_speed=25.0, max_wall_hz=10.0), Streams(25.0, 10.0)
    t, sent = 0.0, 0
    for _ in range(4000):
        t += rng.choice((0.0, 0.01, 0.1, 0.37, 1.0, 2.5))
        if rng.random() < 0.03:
            msg_id = rng.choice(ids)
            interval = rng.choice((-1.0, 0.0, 50_000.0, 1e6, 5e6, 333_333.0))
            assert quick.set_interval(msg_id, interval) == twin.set_interval(msg_id, interval)
        twin._earliest = None
        names = quick.due(t)
        assert names == twin.due(t)
        sent += len(names)
        assert quick._earliest == min(quick._next.values(), default=None)
        assert quick.next_due_s() == twin.next_due_s()
    assert sent > 1000


def test_the_hot_enums_hash_by_identity_and_answer_as_a_scan_does() -> None:
    for state in MatcherState:
        assert hash(state) == object.__hash__(state)
        for event in ("submit", "reply", "state", "tick", "cancel", "nonsense"):
            scan = any(s is state and e == event for s, e in _TRANSITIONS)
            assert ((state, event) in _TRANSITIONS) == scan
    for kind in SdkKind:
        assert (kind in MOVING) == any(kind is k for k in MOVING)


def test_the_bridges_lockstep_deadline_reads_the_links_inbox_as_pending_would() -> None:
    """Bridge.next_deadline_s reads a lockstep link's arrived datagrams directly: at every
    round of a flown stack it answers what asking each link's `pending` answers, including
    the rounds a station frame waited for it; and TelloDrone.heard is state and framing."""
    with LockstepStack(2, speed=25.0, seed=1) as stack:
        link = stack.gcs_link()
        bridge = stack.bridge
        assert [q is link_.conn.endpoint.inbox for q, link_ in zip(bridge._link_inboxes,
                bridge.links, strict=True)] == [True]  # fmt: skip
        assert link._conn.inbox is None  # (its own `pending` also counts parsed frames)
        rounds = waiting = 0

        def long_way() -> float:
            if not bridge._replies.empty():
                return -math.inf
            if any(getattr(x.conn, "pending", False) for x in bridge.links):
                return -math.inf
            for i in bridge._state_waiters:
                v = bridge.vehicles[i]
                if v.is_new_state(bridge._drones[v.sysid].state):
                    return -math.inf
            return min(bridge._vehicle_due_s, default=math.inf)

        calls = stack.loop._calls
        index = stack.loop._components.index(bridge)
        asked, step = calls[index]

        def checked() -> float:
            nonlocal rounds, waiting
            rounds += 1
            waiting += any(x.conn.pending for x in bridge.links)
            got = asked()
            assert got == long_way()
            return got

        calls[index] = (checked, step)
        stack.loop.run_until(None, 20.0)
        for d in bridge._drones.values():
            assert d.heard() == (d.state, d.framing)
    assert rounds > 200 and waiting > 20, (rounds, waiting)
