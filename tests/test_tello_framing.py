"""The matcher's "Re" framing, sans-I/O: the probe, framed sends, replies matched by index."""

from __future__ import annotations

import pytest

from bridge.state import TelloState, parse_state
from bridge.tello_protocol import (
    Completed,
    Dropped,
    Framing,
    MatcherConfig,
    ReplyKind,
    Send,
    TelloMatcher,
    minimum_duration_s,
)
from planner.tello import parse_command
from planner.tello_frame import COPIES, frame

pytestmark = pytest.mark.core


def _state(t: float, h: int = 80, vgz: int = 0, vgx: int = 0) -> TelloState:
    text = (
        f"pitch:0;roll:0;yaw:0;vgx:{vgx};vgy:0;vgz:{vgz};templ:50;temph:52;tof:{h + 10};h:{h};"
        "bat:90;baro:50.00;time:10;agx:0.00;agy:0.00;agz:-1000.00;"
    )
    return parse_state(text, t)


def _sends(outs: list) -> list[Send]:
    return [o for o in outs if isinstance(o, Send)]


def _index(s: Send) -> int:
    """The frame index a framed send carries."""
    assert s.frame_index is not None
    return s.frame_index


def _done(outs: list) -> list[Completed]:
    return [o for o in outs if isinstance(o, Completed)]


def _framed_matcher() -> tuple[TelloMatcher, int]:
    """A matcher that entered SDK mode and probed a drone that speaks the framing."""
    m = TelloMatcher(MatcherConfig(probe_framing=True))
    assert m.framing is Framing.UNKNOWN
    m.submit("command", 0.0, "c")
    out = m.receive_reply(b"ok", 0.05)
    assert [c.token for c in _done(out)] == ["c"]
    (probe,) = _sends(out)
    assert probe.text == "sdk?" and probe.frame_index is not None and probe.copies == COPIES
    assert m.framing is Framing.PROBING
    out = m.receive_reply(frame(_index(probe), 0, "30").encode(), 0.1)
    assert m.framing is Framing.FRAMED and not _done(out)  # the probe has no caller
    return m, probe.frame_index


def test_probe_finds_a_framed_drone_and_every_command_then_goes_framed() -> None:
    m, probe_index = _framed_matcher()
    (s,) = _sends(m.submit("up 50", 1.0, "u"))
    assert s.frame_index is not None and s.frame_index != probe_index and s.copies == COPIES
    # The other copies' answers, a late reply to the probe: none answers `up 50`.
    out = m.receive_reply(frame(probe_index, 2, "30").encode(), 1.1)
    assert isinstance(out[0], Dropped) and not _done(out)
    # An unframed `ok` (a stale plain reply) cannot answer a framed command either.
    assert not _done(m.receive_reply(b"ok", 1.8))
    (c,) = _done(m.receive_reply(frame(_index(s), 0, "ok").encode(), 2.0))
    assert c.token == "u" and c.reply.kind is ReplyKind.OK  # no plausibility wait needed
    out = m.receive_reply(frame(_index(s), 1, "ok").encode(), 2.01)  # its own copy
    assert isinstance(out[0], Dropped)


def test_a_lost_framed_reply_is_fetched_by_resending_the_same_index() -> None:
    m, _ = _framed_matcher()
    (s,) = _sends(m.submit("forward 200", 1.0, "f"))
    deadline = m.next_deadline_s()
    assert deadline is not None and deadline > 1.0 + 2.0  # not before it could have flown
    (again,) = _sends(m.tick(deadline))
    assert again.frame_index == s.frame_index and again.attempt == 2
    (c,) = _done(m.receive_reply(frame(_index(s), 1, "ok").encode(), deadline + 0.05))
    assert c.reply.kind is ReplyKind.OK and c.reply.attempts == 2


def test_a_late_framed_reply_never_completes_the_next_command() -> None:
    m, _ = _framed_matcher()
    (s1,) = _sends(m.submit("cw 90", 1.0, "a"))
    (c,) = _done(m.receive_reply(frame(_index(s1), 0, "ok").encode(), 2.6))
    (s2,) = _sends(m.submit("up 20", 2.6, "b"))
    # A doubled copy of the first `ok` arrives 3 s late, well after `up 20` could have ended.
    out = m.receive_reply(frame(_index(s1), 0, "ok").encode(), 5.6)
    assert not _done(out) and m.in_flight == "up 20"


def test_framed_not_joystick_goes_again_with_a_new_index_once_still() -> None:
    m, _ = _framed_matcher()
    (s,) = _sends(m.submit("up 50", 1.0, "u"))
    out = m.receive_reply(frame(_index(s), 0, "error Not joystick").encode(), 1.05)
    assert not _done(out)
    out = []
    for i in range(25):
        out += m.receive_state(_state(1.1 + i * 0.1))
        out += m.tick(1.1 + i * 0.1)
    again, *early = _sends(out)
    assert again.frame_index is not None and again.frame_index != s.frame_index
    # The test's drone never moves: the new index's copies go again, never a third index.
    assert all(e.frame_index == again.frame_index for e in early)
    (c,) = _done(m.receive_reply(frame(_index(again), 0, "ok").encode(), 4.0))
    assert c.reply.ok and c.reply.attempts == 2 + len(early)


def test_plain_firmware_is_found_by_its_refusal_or_its_silence() -> None:
    m = TelloMatcher(MatcherConfig(probe_framing=True))
    m.submit("command", 0.0, "c")
    m.receive_reply(b"ok", 0.05)
    out = m.receive_reply(b"unknown command: Re\x01\x01\x01\x02 sdk?", 0.1)
    assert m.framing is Framing.PLAIN and not _done(out)
    (s,) = _sends(m.submit("battery?", 0.2, "b"))
    assert s.frame_index is None and s.copies == 1
    silent = TelloMatcher(MatcherConfig(probe_framing=True, short_timeout_s=1.0))
    silent.submit("command", 0.0, "c")
    silent.receive_reply(b"ok", 0.05)
    t = 0.05
    for _ in range(10):
        due = silent.next_deadline_s()
        if due is None:
            break
        t = due
        silent.tick(t)
    assert silent.framing is Framing.PLAIN and t < 10.0


def test_physical_minimum_of_a_reply() -> None:
    assert minimum_duration_s(parse_command("takeoff")) >= 3.0
    assert minimum_duration_s(parse_command("forward 100"), 50.0) == 0.9 * 2.0
    assert minimum_duration_s(parse_command("go 60 -258 0 100")) > 2.3
    # An `ok` to `forward 300` 2 s after the send (2.7 s is the floor at 100 cm/s) is stale.
    m = TelloMatcher()
    m.submit("forward 300", 0.0, "f")
    assert not _done(m.receive_reply(b"ok", 2.0))
    (c,) = _done(m.receive_reply(b"ok", 3.5))
    assert c.token == "f"


def test_a_framed_command_goes_again_the_moment_the_link_is_back() -> None:
    # A keep-alive sent just as the link went down; its re-sends fall in the outage. The
    # first state packet after the silence sends it again at once: the next re-send could
    # come after the drone's 15 s watchdog (three-stations seed 101: 15.0 s, link back 0.7 s
    # before).
    m, _ = _framed_matcher()
    m.receive_state(_state(1.0))
    (s,) = _sends(m.submit("battery?", 1.05, "k"))
    t = 1.05
    while (due := m.next_deadline_s()) is not None and due < 6.0:  # nothing heard
        t = due
        assert _sends(m.tick(t))
    assert t > 3.0
    back = t + 0.4  # the link is back before the next re-send is due
    nxt = m.next_deadline_s()
    assert nxt is not None and nxt > back
    (again,) = _sends(m.receive_state(_state(back)))
    assert again.text == "battery?" and again.frame_index == s.frame_index
    assert not _sends(m.receive_state(_state(back + 0.1)))  # the stream flows: once
    (c,) = _done(m.receive_reply(frame(_index(s), 0, "90").encode(), back + 0.15))
    assert c.token == "k"


def _fed(m: TelloMatcher, t0: float, t1: float, vgx: int = 0) -> list[tuple[float, Send]]:
    """State samples every 0.1 s from ``t0`` to ``t1`` (the drone still, or flying at
    ``vgx`` dm/s), the clock ticked with each: what was sent, and when."""
    sent: list[tuple[float, Send]] = []
    for i in range(round((t1 - t0) / 0.1) + 1):
        t = round(t0 + 0.1 * i, 3)
        sent += [(t, s) for s in _sends(m.receive_state(_state(t, vgx=vgx)) + m.tick(t))]
    return sent


def test_a_framed_motion_the_state_shows_not_started_goes_again_at_once() -> None:
    # Three-stations seed 877: a relief's move-in `go` lost all four copies; the same index
    # went again only 4.3 s later (its duration plus `framed_resend_s`) while its incumbent's
    # exit flew, and the users were dark 3.3 s. A still drone 0.5 s after the send never got
    # a copy (a Tello starts moving about 0.3 s after a command): the copies go again then.
    m, _ = _framed_matcher()
    m.receive_state(_state(1.0))
    (s,) = _sends(m.submit("go 154 128 0 100", 1.05, "g"))
    (t, again), *more = _fed(m, 1.1, 1.6)
    assert 1.55 <= t <= 1.6 and not more
    assert again.frame_index == s.frame_index and again.attempt == 2  # same index: safe
    assert again.copies == COPIES
    # This copy flies: no more re-sends while it does, and its own `ok` completes it.
    assert not _fed(m, 1.7, 4.5, vgx=10)
    (c,) = _done(m.receive_reply(frame(_index(s), 1, "ok").encode(), 4.6))
    assert c.token == "g" and c.reply.kind is ReplyKind.OK and c.reply.attempts == 2


def test_a_framed_motion_seen_flying_or_still_for_long_is_not_sent_again_early() -> None:
    m, _ = _framed_matcher()
    m.receive_state(_state(1.0))
    (s,) = _sends(m.submit("forward 200", 1.05, "f"))
    assert not _fed(m, 1.1, 3.5, vgx=10)  # under way: only its reply is awaited
    # A drone that stays still gets at most `framed_start_resends` early ones, each an onset
    # after the one before; then the ordinary re-send, a duration after the last.
    still = TelloMatcher(MatcherConfig(probe_framing=True))
    still.framing, still.last_state = Framing.FRAMED, _state(1.0)
    (s,) = _sends(still.submit("forward 200", 1.05, "f"))
    sent = _fed(still, 1.1, 4.0)
    cap = MatcherConfig().framed_start_resends
    assert len(sent) == cap and all(x.frame_index == s.frame_index for _, x in sent)
    times = [t for t, _ in sent]
    assert all(
        b - a >= MatcherConfig().framed_start_s
        for a, b in zip([1.05, *times[:-1]], times, strict=True)
    )
    assert still.next_deadline_s() == pytest.approx(times[-1] + 3.0 + 1.0)


def test_a_plain_drone_still_after_a_move_gets_no_early_copy_from_the_state() -> None:
    # Never a move twice: without an index only the plain rules (an early check that proves
    # the move never started, at `early_check_s`) may send a move again.
    m = TelloMatcher(MatcherConfig(probe_framing=False))
    m.receive_state(_state(1.0))
    m.receive_state(_state(1.05))
    (s,) = _sends(m.submit("up 50", 1.1, "u"))
    assert s.frame_index is None
    assert MatcherConfig().early_check_s >= 1.5
    assert not _fed(m, 1.2, 2.5)  # (at 1.1 + 1.5 s the early check may prove it never ran)


def test_a_framed_read_whose_answers_were_lost_goes_again_soon_for_the_motion_behind_it() -> None:
    # Three-stations seeds 125 and 436: a relief's move-in queued behind its own keep-alive
    # (or lamp) whose four answers were all lost waited the 2 s short timeout. A read is
    # answered at once (28-60 ms on hardware): after framed_answer_s the copies go again.
    m, _ = _framed_matcher()
    m.receive_state(_state(1.0))
    (k,) = _sends(m.submit("battery?", 1.05, "k"))
    assert not _sends(m.submit("go 154 128 0 100", 1.1, "g"))  # queued behind it
    due = m.next_deadline_s()
    assert due is not None and due < 1.05 + 1.0
    assert due == pytest.approx(1.05 + MatcherConfig().framed_answer_s)
    (again,) = _sends(m.tick(due))
    assert again.text == "battery?" and again.frame_index == k.frame_index
    out = m.receive_reply(frame(_index(k), 0, "90").encode(), due + 0.05)
    assert [c.token for c in _done(out)] == ["k"]
    (g,) = _sends(out)  # the move-in goes with the answer
    assert g.text == "go 154 128 0 100"
