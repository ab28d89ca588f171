"""Round 7's shortcuts on the bridge's and the transport's per-packet paths, each flown against
the long way it stands for (docs/simulation.md#cost, "The bridge and the transport, round 7").
"""

from __future__ import annotations

import math
import random
from collections import deque
from types import MappingProxyType

import pytest

from bridge.sdk_requests import MOVING, SdkKind
from bridge.state import (
    _GLUABLE_KEYS,
    _GLUED,
    StateValue,
    TelloState,
    _fields,
    _num,
    _value,
    _window_jumps,
    implausible_jumps,
    parse_state,
)
from bridge.telemetry import MESSAGE_IDS, Streams
from bridge.tello_protocol import (
    _TRANSITIONS,
    MOTION_ONSET_S,
    MatcherConfig,
    MatcherState,
    Output,
    ProtocolError,
    TelloMatcher,
    _Evidence,
    _speeds_cm_s,
    _transition,
)
from gcs.sitl.lockstep import LockstepStack

pytestmark = pytest.mark.core

_REST = (
    "mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:0;roll:0;yaw:12;vgx:0;vgy:0;vgz:0;templ:60;"
    "temph:62;tof:10;h:0;bat:87;baro:12.30;time:0;agx:0.00;agy:0.00;agz:-1000.00;\r\n"
)


_ODD = ["bat:40;newkey:abc;garbage;;h:12;mid:3;x:10;y:-5;z:80;", "vgy0;h:1;;:5; ;bat : 9; time:3",
        "ok", "", " ; ;", "a:1;a:2;b:3;a:4", "vgx12;vgx:3", "mid:2;x:1;y:2", "mid:0;x:1;y:2;z:-3",
        "mid:-2;x:1;y:2;z:3", "mid:a;x:1;y:2;z:3", "mid:4;x:1.5;y:b;z:3"]  # fmt: skip


def _fields_long_way(text: str, memo: dict[str, tuple[str, StateValue]] | None) -> dict:
    """bridge.state._fields as it was before round 7: one loop, pair by pair."""
    out: dict[str, StateValue] = {}
    for pair in text.split(";"):
        if memo is not None:
            hit = memo.get(pair)
            if hit is not None:
                out[hit[0]] = hit[1]
                continue
        sent = pair
        pair = pair.strip()
        if not pair:
            continue
        key, sep, raw = pair.partition(":")
        key = key.strip()
        if not sep:
            glued = _GLUED.match(pair.replace(" ", ""))
            if glued and glued.group(1) in _GLUABLE_KEYS:
                out[glued.group(1)] = _value(glued.group(2))
            continue
        if key:
            value = out[key] = _value(raw)
            if memo is not None:
                memo[sent] = (key, value)
    return out


def test_the_fields_and_the_memo_are_what_the_pair_by_pair_loop_made() -> None:
    texts = [_REST.strip(), *(_REST.strip().replace("time:0", f"time:{k}") for k in range(5)),
             *_ODD]  # fmt: skip
    quick: dict[str, tuple[str, StateValue]] = {}
    slow: dict[str, tuple[str, StateValue]] = {}
    for text in texts * 2:
        got = _fields(text, quick)
        want = _fields_long_way(text, slow)
        assert list(got.items()) == list(want.items())
        assert list(_fields(text).items()) == list(_fields_long_way(text, None).items())
        assert quick == slow


def test_a_pad_position_is_the_one_the_long_way_reads() -> None:
    for text in [_REST, *_ODD]:
        s = parse_state(text)
        pad = s.get("mid")
        want = None
        if isinstance(pad, int) and pad >= 0:
            xyz = [_num(s.fields, k) for k in ("x", "y", "z")]
            want = None if any(c is None for c in xyz) else tuple(xyz)
        assert s.pad_position_cm == want
        assert s.pad_id == (pad if isinstance(pad, int) else None)


class _Odd(TelloMatcher):
    @_transition("nonsense")
    def odd(self) -> list[Output]:
        return []

    @_transition("reply")
    def astray(self) -> list[Output]:
        self.state = MatcherState.VERIFYING  # IDLE takes a reply only to stay IDLE
        return []


def test_the_transition_checks_raise_as_check_and_checked_do() -> None:
    m = _Odd()
    with pytest.raises(ProtocolError, match="matcher in state idle cannot take 'nonsense'"):
        m.odd()
    with pytest.raises(ProtocolError, match="went idle -> verifying on 'reply', which"):
        m.astray()
    m = _Odd()
    out = m.receive_reply(b"ok", 1.0)  # a stale reply, allowed: its outputs pass through
    assert m.state is MatcherState.IDLE and isinstance(out, list)


def test_a_parsed_state_is_the_one_the_dataclass_makes() -> None:
    """parse_state builds its TelloState without the frozen dataclass's __init__: the same
    attributes, in the same order, equal, for new strings, repeats and odd ones."""
    memo: dict[str, tuple[str, object]] = {}
    texts = [_REST, _REST.replace("time:0", "time:7"), _REST.replace("bat:87", "bat:86"),
             *_ODD, "\x00bat:9;\x00"]  # fmt: skip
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


def test_the_gates_window_jumps_are_what_each_packets_comparison_gives() -> None:
    """StateGate.feed reads the new packet's values once for its whole window: against
    implausible_jumps of each packet in turn, the first text of each field kept."""
    rng = random.Random(3)
    for _ in range(400):
        history: deque[TelloState] = deque()
        t = 0.0
        for _ in range(rng.randrange(0, 8)):
            t += rng.choice((0.05, 0.1, 0.5, 1.0))
            history.append(parse_state(_random_judged(rng), t))
        new = parse_state(_random_judged(rng), t + rng.choice((-1.0, -0.1, 0.0, 0.1, 2.0)))
        want: dict[str, str] = {}
        for before in history:
            for text in implausible_jumps(before, new):
                want.setdefault(text.split(" ", 1)[0], text)
        assert list(_window_jumps(history, new).items()) == list(want.items())


def _random_judged(rng: random.Random) -> str:
    pairs = []
    if rng.random() < 0.9:
        pairs.append(f"bat:{rng.choice((95, 93, 90, 89, 88, 86, 60, 40, 5))}")
    if rng.random() < 0.9:
        pairs.append(f"h:{rng.choice((0, 10, 60, 100, 160, 400, 900))}")
    return ";".join(pairs) + ";"


def _flown(listen: bool) -> tuple[object, list[str], list[tuple[str, float, int]]]:
    heard: list[str] = []
    with LockstepStack(2, speed=25.0, seed=1) as stack:
        stack.gcs_link()
        tp = stack.transport
        assert tp is not None
        if listen:
            tp.add_listener(lambda ev: heard.append(f"{ev.kind} {ev.text}"))
        stack.loop.run_until(None, 20.0)
        drones = [(d._matcher.state.value, d._matcher.last_activity_s, len(d.dropped))
                  for d in tp.drones]  # fmt: skip
        return repr(stack.evidence()), heard, drones


def test_with_no_listener_the_transport_makes_no_events_and_changes_nothing_else() -> None:
    """_deliver makes a TransportEvent only for a listener: flown with one and without one,
    the SITL's records and traces and each matcher are the same, and the listener heard
    every send and reply."""
    quiet, none_heard, quiet_drones = _flown(listen=False)
    told, heard, told_drones = _flown(listen=True)
    assert quiet == told and quiet_drones == told_drones and not none_heard
    assert sum(h.startswith("send ") for h in heard) >= 4
    assert sum(h.startswith("reply ") for h in heard) >= 2


def _evidence_add_long_way(ev: _Evidence, s: TelloState, config: MatcherConfig) -> None:
    """bridge.tello_protocol._Evidence.add as it was before: max()/min() calls, fields read
    where they are used, the speeds computed here."""
    t = s.received_at_s
    if t < ev.sent_s:
        return
    if ev.baseline is None:
        ev.baseline = s
    prev = ev._prev or ev.baseline
    before = ev.last_s if ev.last_s else ev.sent_s
    ev.max_gap_s = max(ev.max_gap_s, t - before)
    ev.samples += 1
    ev.first_s = t if ev.first_s is None else ev.first_s
    ev.last_s = t
    ground, speed = _speeds_cm_s(s, config)
    ev.max_speed_cm_s = max(ev.max_speed_cm_s, speed)
    ev.max_ground_cm_s = max(ev.max_ground_cm_s, ground)
    if prev is not None and s.velocity is not None:
        ev.path_cm += ground * min(max(0.0, t - prev.received_at_s), 0.5)
    if ev.onset_from_s + MOTION_ONSET_S <= t < ev.sent_s + ev.min_travel_s:
        ev.still_in_onset_window |= ground <= ev.moving_cm_s
    if prev is not None and s.yaw_deg is not None and prev.yaw_deg is not None:
        d = (s.yaw_deg - prev.yaw_deg + 180.0) % 360.0 - 180.0
        ev.turned_deg += abs(d)
        ev.turn_signed_deg += d
        ev.max_cw_deg = max(ev.max_cw_deg, ev.turn_signed_deg)
        ev.max_ccw_deg = max(ev.max_ccw_deg, -ev.turn_signed_deg)
    if s.height_cm is not None:
        ev.min_height_cm = min(ev.min_height_cm, s.height_cm)
    base = ev.baseline
    if base is not None:
        if s.height_cm is not None and base.height_cm is not None:
            dh = s.height_cm - base.height_cm
            ev.max_dh_cm = max(ev.max_dh_cm, abs(dh))
            ev.max_up_cm = max(ev.max_up_cm, dh)
            ev.max_down_cm = max(ev.max_down_cm, -dh)
        if s.motor_time_s is not None and base.motor_time_s is not None:
            ev.motor_dt_s = max(ev.motor_dt_s, s.motor_time_s - base.motor_time_s)
        p0, p1 = base.pad_position_cm, s.pad_position_cm
        if p0 is not None and p1 is not None:
            ev.pad_moved_cm = max(ev.pad_moved_cm, math.dist(p0, p1))
    assert ev.still is not None
    ev.still.add(t, speed, s.height_cm or 0.0, s.yaw_deg or 0.0)
    ev._prev = s


def _evidence_seen(ev: _Evidence) -> dict:
    seen = dict(vars(ev))
    seen["still"] = vars(ev.still)
    # (Signed zeros tell a tie's winner: max() keeps the first, as the compares must.)
    return {k: (v, math.copysign(1.0, v)) if isinstance(v, float) else v for k, v in seen.items()}


def _random_sample(rng: random.Random, t: float) -> TelloState:
    pairs = []
    for key, values in (("vgx", (0, 0, 1, -1, 3)), ("vgy", (0, 2, -2)), ("vgz", (0, 0, 1)),
                        ("h", (0, 0, 10, 20, 20, 30)), ("yaw", (0, 0, 90, 179, -179, -90)),
                        ("time", (0, 0, 1, 2)), ("mid", (-1, 1, 1)), ("x", (0, 10)),
                        ("y", (0, -5)), ("z", (80, 80, 90))):  # fmt: skip
        if rng.random() < 0.9:  # a missing field now and then
            pairs.append(f"{key}:{rng.choice(values)}")
    return parse_state(";".join(pairs) + ";", t)


@pytest.mark.parametrize("seed", range(6))
def test_the_evidence_takes_a_sample_as_the_max_calls_did(seed: int) -> None:
    rng = random.Random(seed)
    cfg = MatcherConfig()
    baseline = None if seed % 2 else _random_sample(rng, 0.5)
    kw = {"sent_s": 1.0, "moving_cm_s": 5.0, "min_travel_s": 2.0, "onset_from_s": 0.8}
    quick, given, slow = (_Evidence(baseline, **kw) for _ in range(3))  # type: ignore[arg-type]
    t = 0.9
    for _ in range(60):  # ties, repeats, out of order, before the send
        t += rng.choice((0.0, 0.05, 0.1, 0.1, 0.7, -0.2))
        s = _random_sample(rng, t)
        quick.add(s, cfg)
        given.add(s, cfg, _speeds_cm_s(s, cfg))
        _evidence_add_long_way(slow, s, cfg)
        assert _evidence_seen(quick) == _evidence_seen(slow) == _evidence_seen(given)
