"""The sans-I/O command/reply matcher, driven with clock values: no sockets, no sleeps."""

from __future__ import annotations

from typing import Any

import pytest

from bridge.state import TelloState, parse_state
from bridge.tello_protocol import (
    Completed,
    Dropped,
    ErrorKind,
    MatcherConfig,
    MatcherState,
    ReplyKind,
    Send,
    TelloMatcher,
    classify_reply,
    normalise_reply,
)

pytestmark = pytest.mark.core


def sends(outs: list) -> list[Send]:
    return [o for o in outs if isinstance(o, Send)]


def moves(outs: list) -> list[Send]:
    """Sends other than the ``rc 0 0 0 0`` that feeds the watchdog while a reply is awaited."""
    return [o for o in sends(outs) if o.text != "rc 0 0 0 0"]


def done(outs: list) -> list[Completed]:
    return [o for o in outs if isinstance(o, Completed)]


def dropped(outs: list) -> list[Dropped]:
    return [o for o in outs if isinstance(o, Dropped)]


def state(t: float, *, h: int = 80, yaw: int = 0, vgx: int = 0, vgy: int = 0, vgz: int = 0,
          bat: int = 90, time: int = 10) -> TelloState:  # fmt: skip
    text = (
        f"mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:0;roll:0;yaw:{yaw};vgx:{vgx};vgy:{vgy};"
        f"vgz:{vgz};templ:50;temph:52;tof:{h + 10};h:{h};bat:{bat};baro:50.00;time:{time};"
        "agx:0.00;agy:0.00;agz:-1000.00;\r\n"
    )
    return parse_state(text, t)


def deadline_of(m: TelloMatcher) -> float:
    """The in-flight command's reply deadline (there is one)."""
    deadline = m.reply_deadline_s
    assert deadline is not None
    return deadline


def stream(m: TelloMatcher, t0: float, t1: float, **kw: Any) -> list:
    """Feed 10 Hz state samples over [t0, t1); ``kw`` may hold callables of t."""
    outs: list = []
    n = round((t1 - t0) * 10)
    for i in range(n):
        t = t0 + i * 0.1
        args = {k: (v(t) if callable(v) else v) for k, v in kw.items()}
        outs += m.receive_state(state(t, **args))
        outs += m.tick(t)
    return outs


def test_reply_normalisation_and_error_kinds() -> None:
    assert normalise_reply(b"ok\r\n") == "ok"
    assert normalise_reply(b"OK,drone will reboot in 3s\x00") == "OK,drone will reboot in 3s"
    assert classify_reply("OK")[0] is ReplyKind.OK
    assert classify_reply("led ok")[0] is ReplyKind.OK
    assert classify_reply("OK,drone will reboot in 3s")[0] is ReplyKind.OK
    assert classify_reply("63") == (ReplyKind.VALUE, None, 63)
    assert classify_reply("12s") == (ReplyKind.VALUE, None, 12)
    assert classify_reply("100.0") == (ReplyKind.VALUE, None, 100.0)
    assert classify_reply("0TQDF6GBMB5SMF") == (ReplyKind.VALUE, None, "0TQDF6GBMB5SMF")
    cases = {
        "out of range": ErrorKind.OUT_OF_RANGE,
        "error Not joystick": ErrorKind.NOT_JOYSTICK,
        "error No valid imu": ErrorKind.NO_VALID_IMU,
        "error Motor stop": ErrorKind.MOTOR_STOP,
        "error Auto Land": ErrorKind.AUTO_LAND,
        "error No valid marker": ErrorKind.NO_VALID_MARKER,
        "unknown command: hover": ErrorKind.UNKNOWN_COMMAND,
        "unknow command: led": ErrorKind.UNKNOWN_COMMAND,
        "ERROR": ErrorKind.GENERIC,
    }
    for text, kind in cases.items():
        assert classify_reply(text) == (ReplyKind.ERROR, kind, None), text


def test_one_command_in_flight_and_the_queue_moves_on_its_reply() -> None:
    m = TelloMatcher()
    out = m.submit("command", 0.0, "a") + m.submit("battery?", 0.0, "b")
    assert [s.text for s in sends(out)] == ["command"]
    assert m.state is MatcherState.AWAITING
    out = m.receive_reply(b"ok\r\n", 0.05)
    assert [(c.token, c.reply.kind) for c in done(out)] == [("a", ReplyKind.OK)]
    assert [s.text for s in sends(out)] == ["battery?"]
    out = m.receive_reply(b"87", 0.1)
    (c,) = done(out)
    assert c.token == "b" and c.reply.value == 87 and c.reply.ok
    assert m.state is MatcherState.IDLE and not m.busy


def test_stale_reply_with_nothing_in_flight_is_dropped() -> None:
    m = TelloMatcher()
    out = m.receive_reply(b"ok", 1.0)
    assert dropped(out) and not done(out)


def test_late_ok_does_not_answer_the_next_read() -> None:
    m = TelloMatcher()
    m.submit("battery?", 0.0, "b")
    out = m.receive_reply(b"ok", 0.05)  # the late answer of some earlier command
    assert dropped(out) and not done(out)
    (c,) = done(m.receive_reply(b"80", 0.06))
    assert c.reply.value == 80


def test_late_number_does_not_answer_the_serial_read() -> None:
    m = TelloMatcher()
    m.submit("sn?", 0.0, "s")
    assert dropped(m.receive_reply(b"87", 0.01))
    (c,) = done(m.receive_reply(b"0TQDF6GBMB5SMF", 0.02))
    assert c.reply.value == "0TQDF6GBMB5SMF"


def test_duplicate_ok_does_not_answer_the_next_motion() -> None:
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("forward 100", 0.0, "f1")
    m.submit("forward 100", 0.0, "f2")
    out = m.receive_reply(b"ok", 2.0)  # f1 done; f2 waits for the drone to be still a while
    assert [c.token for c in done(out)] == ["f1"] and not sends(out)
    out = m.receive_reply(b"ok", 2.001)  # the same reply, doubled on the way back
    assert dropped(out) and not done(out)
    out = stream(m, 2.0, 3.5)
    (sent,) = sends(out)  # still for the gate's 1 s: f2 goes out
    assert m.in_flight == "forward 100"
    out = m.receive_reply(b"ok", 5.5)
    (c,) = done(out)
    assert c.token == "f2" and c.reply.kind is ReplyKind.OK


def test_a_motion_waits_until_the_drone_was_still_longer_than_the_largest_reply_delay() -> None:
    """Plain firmware: a late `ok` of the last motion must arrive while nothing is in flight."""
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("battery?", 0.0, "b")
    m.receive_reply(b"87", 2.5)  # a read answered 2.5 s after it was sent
    assert m.max_reply_delay_s == pytest.approx(2.5)
    m.submit("up 50", 2.5, "u1")
    m.submit("up 50", 2.5, "u2")
    assert m.in_flight == "up 50"  # the first motion is not held: nothing ran before it
    stream(m, 0.1, 1.0)
    out = m.receive_reply(b"ok", 3.5)
    assert [c.token for c in done(out)] == ["u1"] and not sends(out)
    out = stream(m, 3.5, 6.3, h=130)  # still, but not yet 2.5 + 0.2 s since 3.5
    assert not sends(out)
    assert sends(stream(m, 6.3, 6.6, h=130))


def test_idempotent_command_is_resent_on_timeout_then_times_out() -> None:
    cfg = MatcherConfig(short_timeout_s=1.0, max_attempts=3)
    m = TelloMatcher(cfg)
    assert sends(m.submit("battery?", 0.0, "b"))[0].attempt == 1
    assert m.next_deadline_s() == pytest.approx(1.0)
    assert not m.tick(0.99)
    (s2,) = sends(m.tick(1.0))
    assert (s2.text, s2.attempt) == ("battery?", 2)
    (s3,) = sends(m.tick(2.0))
    assert s3.attempt == 3
    (c,) = done(m.tick(3.0))
    assert c.reply.kind is ReplyKind.TIMEOUT and c.reply.attempts == 3


def test_idempotent_retry_answered_by_the_second_send() -> None:
    m = TelloMatcher(MatcherConfig(short_timeout_s=1.0))
    m.submit("land", 0.0, "l")
    assert deadline_of(m) == pytest.approx(20.0)  # land has its own, longer timeout
    m.tick(20.0)  # re-sent
    (c,) = done(m.receive_reply(b"ok", 21.0))
    assert c.reply.kind is ReplyKind.OK and c.reply.attempts == 2


def test_takeoff_waits_at_least_20_s_and_moves_by_length_over_speed() -> None:
    m = TelloMatcher()
    m.submit("takeoff", 0.0)
    assert deadline_of(m) >= 20.0
    m2 = TelloMatcher()
    m2.submit("speed 50", 0.0)
    m2.receive_reply(b"ok", 0.01)
    m2.submit("forward 500", 1.0)
    short = TelloMatcher()
    short.submit("forward 500", 1.0)
    # 500 cm at 50 cm/s takes twice as long as at the default 100 cm/s.
    assert deadline_of(m2) - 1.0 > deadline_of(short) - 1.0 + 5.0
    read = TelloMatcher()
    read.submit("battery?", 0.0)
    assert deadline_of(read) < 5.0


def test_motion_not_resent_when_the_state_shows_it_ran() -> None:
    """The ok is lost, but the state stream shows the drone flew: done, never sent twice."""
    m = TelloMatcher()
    m.receive_state(state(0.0))
    out = m.submit("forward 100", 0.0, "f")
    deadline = deadline_of(m)
    # It flies 1 m north at 1 m/s (10 dm/s) for 1 s, then hovers; the `ok` never arrives.
    out = stream(m, 0.1, deadline + 5.0, vgy=lambda t: 10 if t < 1.1 else 0)
    assert [s.text for s in sends(out)] == []
    (c,) = done(out)
    assert c.reply.kind is ReplyKind.OK and c.reply.inferred and c.reply.attempts == 1
    # Moving, then still for a while: over — it does not wait for the full timeout.
    assert c.reply.replied_at_s is not None and c.reply.replied_at_s < 1.1 + 3.0 < deadline


def test_rotation_inferred_from_yaw() -> None:
    m = TelloMatcher()
    m.receive_state(state(0.0, yaw=0))
    m.submit("cw 90", 0.0, "r")
    deadline = deadline_of(m)
    out = stream(m, 0.1, deadline + 5.0, yaw=lambda t: min(90, round(90 * t)))
    (c,) = done(out)
    assert c.reply.inferred and not sends(out)


def test_motion_resent_early_when_the_stream_shows_it_never_started() -> None:
    """The command itself was lost: the drone hovers still, so it is sent again at once."""
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("up 50", 0.0, "u")
    out = stream(m, 0.1, 1.6)
    (s,) = sends(out)
    assert (s.text, s.attempt) == ("up 50", 2)
    # The second copy arrives: the drone climbs, answers; nothing more is sent.
    out = stream(m, 1.6, 3.0, h=lambda t: 80 + round(100 * (t - 1.6)), vgz=5)
    assert not sends(out)
    (c,) = done(m.receive_reply(b"ok", 3.1))
    assert c.reply.kind is ReplyKind.OK and c.reply.attempts == 2 and not c.reply.inferred


def test_not_joystick_to_a_resent_motion_means_the_first_copy_is_running() -> None:
    """A stale stream made the matcher re-send a takeoff the drone was already flying: the
    drone refuses the copy with `error Not joystick`. That proves the first copy runs, so the
    refusal is not the takeoff's answer, the first copy's `ok` is, and no third copy goes."""
    m = TelloMatcher()
    m.receive_state(state(0.0, h=0, time=0))
    m.submit("takeoff", 0.0, "t")
    out = stream(m, 0.1, 1.6, h=0, time=0)  # stale-looking stream: no climb, no motor time
    (s,) = sends(out)
    assert (s.text, s.attempt) == ("takeoff", 2)
    out = m.receive_reply(b"error Not joystick", 1.7)
    assert not done(out) and dropped(out)
    out = stream(m, 1.7, 5.9, h=0, time=0)
    assert not sends(out) and not done(out)
    (c,) = done(m.receive_reply(b"ok", 6.0))
    assert c.reply.kind is ReplyKind.OK


def test_not_joystick_is_sent_again_once_the_drone_is_still_never_assumed_done() -> None:
    """`error Not joystick` to a first send: something else runs (a takeoff still climbing).
    The refusal proves this command never ran; it goes out again once the drone is still."""
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("up 80", 0.0, "u")
    out = m.receive_reply(b"error Not joystick", 0.05)
    assert dropped(out) and not done(out)
    out = stream(m, 0.1, 3.0, h=lambda t: 40 + int(10 * t), vgz=3)  # still climbing: wait
    assert not sends(out) and not done(out)
    out = stream(m, 3.0, 3.9, h=80)  # still for less than a second: wait
    assert not sends(out)
    out = stream(m, 3.9, 4.5, h=80)
    (again,) = sends(out)
    assert again.text == "up 80" and again.attempt == 2
    (c,) = done(m.receive_reply(b"ok", 6.0))
    assert c.reply.kind is ReplyKind.OK and c.reply.attempts == 2


def test_hover_jitter_is_not_taken_for_a_move() -> None:
    """A real hovering Tello flickers by a few cm, a degree, 1 dm/s: still "never started"."""
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("forward 100", 0.0, "f")
    jitter = {
        "h": lambda t: 80 + (3 if int(t * 10) % 2 else -2),
        "yaw": lambda t: int(t * 10) % 2,
        "vgx": lambda t: int(t * 10) % 3 - 1,
    }
    out = stream(m, 0.1, 1.6, **jitter)
    (s,) = sends(out)
    assert (s.text, s.attempt) == ("forward 100", 2)


def test_slow_go_is_seen_moving_and_not_resent() -> None:
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("go 100 0 0 10", 0.0, "g")  # 10 cm/s: the stream shows vgy 1 dm/s
    out = stream(m, 0.1, 9.0, vgy=1)
    assert not sends(out) and not done(out)
    (c,) = done(m.receive_reply(b"ok", 11.0))
    assert c.reply.attempts == 1


def test_motion_resent_at_timeout_when_the_state_shows_it_never_ran() -> None:
    m = TelloMatcher(MatcherConfig(early_check_s=1e9))  # only the timeout's verdict decides
    m.receive_state(state(0.0))
    m.submit("up 50", 0.0, "u")
    deadline = deadline_of(m)
    out = stream(m, 0.1, deadline + 5.0)
    (s,) = moves(out)
    assert (s.text, s.attempt) == ("up 50", 2)
    assert not done(out) and m.state is MatcherState.AWAITING


def test_motion_not_resent_when_gaps_in_the_stream_could_hide_it() -> None:
    """State every 0.8 s: a short move could have run unseen. Assumed done, never re-sent."""
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("right 20", 0.0, "r")
    deadline = deadline_of(m)
    out: list = []
    t = 0.8
    while t < deadline + 5.0:
        out += m.receive_state(state(t)) + m.tick(t)
        t += 0.8
    assert not moves(out)
    (c,) = done(out)
    assert c.reply.kind is ReplyKind.OK and c.reply.inferred and "cannot tell" in c.reply.text


def test_motion_without_fresh_state_is_a_timeout_not_a_resend() -> None:
    """A drone that stopped talking altogether (no state, no answer to the gap's height
    reads): nothing to judge by, so never re-sent."""
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("forward 100", 0.0, "f")
    deadline = deadline_of(m)
    out = m.tick(deadline)
    assert m.state is MatcherState.VERIFYING
    t = deadline + 10.0
    while not done(out) and t < deadline + 20.0:
        out += m.tick(t)
        t += 0.5
    (c,) = done(out)
    assert c.reply.kind is ReplyKind.TIMEOUT
    assert [s.text for s in moves(out)] == ["height?"] * 3  # read, unanswered, never re-sent


def test_reply_arriving_while_verifying_is_the_motions_own() -> None:
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("forward 100", 0.0, "f")
    deadline = deadline_of(m)
    m.tick(deadline)
    assert m.state is MatcherState.VERIFYING
    (c,) = done(m.receive_reply(b"ok", deadline + 0.1))
    assert c.reply.kind is ReplyKind.OK and not c.reply.inferred


def test_error_reply_is_typed_and_not_retried() -> None:
    m = TelloMatcher()
    m.submit("forward 100", 0.0, "f")
    (c,) = done(m.receive_reply(b"error No valid imu", 0.02))
    assert c.reply.kind is ReplyKind.ERROR and c.reply.error is ErrorKind.NO_VALID_IMU
    assert m.state is MatcherState.IDLE


def test_rc_and_emergency_are_fire_and_forget_beside_the_command_in_flight() -> None:
    m = TelloMatcher()
    m.submit("forward 100", 0.0, "f")
    out = m.submit("emergency", 0.5, "e")
    assert [s.text for s in sends(out)] == ["emergency"]
    (c,) = done(out)
    assert c.reply.kind is ReplyKind.NO_REPLY
    assert m.in_flight == "forward 100"


def test_refused_grammar_completes_as_the_drones_error_without_sending() -> None:
    m = TelloMatcher()
    out = m.submit("forward 1000", 0.0, "f")
    (c,) = done(out)
    assert not sends(out) and c.reply.error is ErrorKind.OUT_OF_RANGE


def test_keepalive_before_the_auto_land_samples_the_battery() -> None:
    cfg = MatcherConfig(keepalive_interval_s=10.0, short_timeout_s=2.0)
    m = TelloMatcher(cfg)
    m.submit("takeoff", 0.0, "t")
    m.receive_reply(b"ok", 6.0)
    assert not m.tick(10.0)  # no keep-alive while it is off
    m.keepalive = True
    assert m.next_deadline_s() == pytest.approx(16.0)  # 10 s after the last activity
    assert not m.tick(15.9)
    (s,) = sends(m.tick(16.0))
    assert s.text == "battery?" and s.keepalive
    (c,) = done(m.receive_reply(b"71", 16.05))
    assert c.token is None and m.battery_pct == 71
    assert m.next_deadline_s() == pytest.approx(26.05)
    # A lost keep-alive is re-sent well before the 15 s watchdog.
    m.tick(26.05)
    (again,) = sends(m.tick(26.05 + 1.0))
    assert again.attempt == 2 and 26.05 + 1.0 - 16.05 < 15.0


def test_user_command_resets_the_keepalive_timer() -> None:
    m = TelloMatcher(MatcherConfig(keepalive_interval_s=10.0))
    m.keepalive = True
    m.submit("cw 90", 0.0, "r")
    m.receive_reply(b"ok", 2.0)
    assert m.next_deadline_s() == pytest.approx(12.0)


def test_preempt_cancels_in_flight_and_queued_then_sends() -> None:
    m = TelloMatcher()
    m.submit("forward 500", 0.0, "f")
    m.submit("back 500", 0.0, "b")
    out = m.preempt("land", 1.0, "l")
    kinds = {c.token: c.reply.kind for c in done(out)}
    assert kinds == {"f": ReplyKind.CANCELLED, "b": ReplyKind.CANCELLED}
    assert [s.text for s in sends(out)] == ["land"]
    assert m.in_flight == "land"


def test_state_feeds_battery() -> None:
    m = TelloMatcher()
    m.receive_state(state(0.0, bat=42))
    assert m.battery_pct == 42


# --- the flight phase machine (bridge.phase), shared by the runner and the bridge ----------


def test_phase_follows_a_lighting_sortie() -> None:
    from bridge.phase import Phase, PhaseEvent, PhaseTracker, event_for_command
    from planner.tello import parse_command

    t = PhaseTracker()
    seen = [t.phase]
    for text in ("takeoff",):
        event = event_for_command(parse_command(text))
        assert event is not None
        t.apply(event, 0.0)
    seen.append(t.phase)
    t.apply(PhaseEvent.AIRBORNE, 6.0)
    for text in ("go 300 100 0 100", "EXT led 255 255 255", "up 20", "EXT led 0 0 0",
                 "go -300 -100 0 100", "land"):  # fmt: skip
        event = event_for_command(parse_command(text))
        assert event is not None
        t.apply(event, 10.0)
        seen.append(t.phase)
    t.apply(PhaseEvent.LANDED, 30.0)
    seen.append(t.phase)
    assert seen == [
        Phase.IDLE, Phase.TAKING_OFF, Phase.EN_ROUTE, Phase.LIGHTING, Phase.LIGHTING,
        Phase.RETURNING, Phase.RETURNING, Phase.RETURNING, Phase.LANDED,
    ]  # fmt: skip
    assert t.since_s == 30.0
    assert event_for_command(parse_command("battery?")) is None


def test_phase_table_rejects_what_it_does_not_list() -> None:
    from bridge.phase import Phase, PhaseError, PhaseEvent, next_phase

    assert next_phase(Phase.LIGHTING, PhaseEvent.LOST) is Phase.LOST
    assert next_phase(Phase.LOST, PhaseEvent.MOVE) is Phase.LOST  # lost is absorbing...
    assert next_phase(Phase.LOST, PhaseEvent.LANDED) is Phase.LANDED  # ...but for touch-down
    with pytest.raises(PhaseError, match="'idle' does not expect event 'airborne'"):
        next_phase(Phase.IDLE, PhaseEvent.AIRBORNE)


# --- plain firmware: each motion verified on its own axis (link fuzz seeds, issue 10) -------


def test_a_heading_change_is_no_evidence_that_a_climb_ran() -> None:
    """Seed 855: the baseline was a lone sample taken mid-turn; the turn's end (a heading
    change) once made a lost `up 46` look flown and stopped."""
    m = TelloMatcher()
    m.receive_state(state(0.0, yaw=143))
    m.submit("up 46", 0.0, "u")  # lost: the drone only finishes its turn
    out = stream(m, 0.5, 3.0, yaw=166)
    (again,) = moves(out)
    assert again.text == "up 46" and again.attempt == 2 and not done(out)


def test_a_landing_after_a_descent_hidden_in_a_state_gap_is_not_taken_for_that_descent() -> None:
    """Seed 502: `down 22` ran in a state gap; the lost `land` sent on its `ok` must not take
    the descent for its own (the baseline is a sample from after the last motion ended)."""
    m = TelloMatcher()
    m.receive_state(state(0.0, h=121))
    m.submit("down 22", 0.0, "d")
    (c,) = done(m.receive_reply(b"ok", 3.0))
    assert c.token == "d"
    m.submit("land", 3.0, "l")  # held until the stream shows it still (gated), then lost
    out = stream(m, 3.3, 9.0, h=99)
    sent = [(s.text, s.attempt) for s in moves(out)]
    assert sent[:2] == [("land", 1), ("land", 2)] and {t for t, _ in sent} == {"land"}
    assert not done(out)  # never taken as landed: the state shows no descent of its own


def test_a_motion_waits_for_a_flowing_stream_and_two_agreeing_samples() -> None:
    """One sample proves no stillness (a turn shows no speed), and none is sent into a gap."""
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("cw 90", 0.0, "c")
    m.receive_state(state(0.5, yaw=45))
    (c,) = done(m.receive_reply(b"ok", 1.5))
    assert c.token == "c"
    m.submit("up 30", 1.5, "u")
    assert not moves([*m.tick(2.0), *m.tick(3.0)])  # the stream is silent: held
    assert not moves(m.receive_state(state(4.0, yaw=90)) + m.tick(4.05))  # one sample
    out = stream(m, 4.1, 5.5, yaw=90)
    (sent,) = moves(out)
    assert sent.text == "up 30"


def test_a_level_move_seen_still_after_its_onset_never_ran() -> None:
    """A still sample between the onset (0.35 s) and the move's physical minimum proves it
    never started, however long the gaps around it."""
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("speed 100", 0.0, "s")
    m.receive_reply(b"ok", 0.05)
    m.submit("forward 100", 0.1, "f")  # 0.9 s at least; lost
    m.receive_state(state(0.6))
    out = stream(m, 2.0, 3.0)
    (again,) = moves(out)
    assert again.text == "forward 100" and again.attempt == 2 and not done(out)


def test_verification_rides_out_a_state_gap_longer_than_its_timeout() -> None:
    m = TelloMatcher()
    m.receive_state(state(0.0))
    m.submit("forward 100", 0.0, "f")  # 10 cm/s: 9 s at least; lost
    stream(m, 0.1, 1.0)
    deadline = deadline_of(m)
    out = [*m.tick(deadline), *m.tick(deadline + 4.5)]  # no state since 0.9 s
    assert m.state is MatcherState.VERIFYING and not done(out)
    out = stream(m, deadline + 6.0, deadline + 7.0)
    (again,) = moves(out)
    assert again.text == "forward 100" and again.attempt == 2 and not done(out)


def test_a_motion_every_send_of_which_was_lost_is_an_error_that_may_fly_again() -> None:
    m = TelloMatcher(MatcherConfig(max_motion_attempts=2))
    m.receive_state(state(0.0))
    m.submit("up 50", 0.0, "u")
    out = stream(m, 0.1, deadline_of(m) + 1.0)
    out += stream(m, deadline_of(m), deadline_of(m) + 2.0)
    (c,) = done(out)
    assert c.reply.kind is ReplyKind.ERROR and c.reply.not_run and c.reply.attempts == 2
    assert [s.attempt for s in moves(out)] == [2]


def test_an_idempotent_command_goes_on_while_the_state_shows_the_drone_alive() -> None:
    cfg = MatcherConfig(short_timeout_s=1.0)
    m = TelloMatcher(cfg)
    m.submit("EXT led 255 0 0", 0.0, "a")
    out = [*m.tick(1.0), *m.tick(2.0), *m.tick(3.0), *m.tick(4.0), *m.tick(5.0)]
    (c,) = done(out)  # no state: five sends, then a timeout
    assert c.reply.kind is ReplyKind.TIMEOUT and c.reply.attempts == 5
    m = TelloMatcher(cfg)
    m.submit("EXT led 255 0 0", 0.0, "b")
    out = stream(m, 0.0, 14.0)  # hovering, every send lost
    assert [s.attempt for s in moves(out) if s.text.startswith("EXT")] == list(range(2, 15))
    assert not done(out)


def test_rc_feeds_the_watchdog_of_a_flying_drone_while_a_lamp_command_waits() -> None:
    """The caller keeps no keep-alive watch; the lamp command's sends are all lost."""
    m = TelloMatcher(MatcherConfig(short_timeout_s=2.5))
    m.receive_state(state(0.0))
    m.submit("battery?", 0.0, "b")
    m.receive_reply(b"90", 0.05)  # the drone was last heard here
    m.submit("EXT led 255 0 0", 0.1, "l")
    early = stream(m, 0.2, 7.0)
    late = stream(m, 7.1, 10.0)
    assert not [s for s in sends(early) if s.text == "rc 0 0 0 0"]
    rc = [s for s in sends(late) if s.text == "rc 0 0 0 0"]
    assert rc and all(s.keepalive for s in rc)  # due 7 s after the drone was last heard


def _fast(m: TelloMatcher) -> None:
    m.receive_state(state(0.0))
    m.submit("speed 100", 0.0, "s")
    m.receive_reply(b"ok", 0.05)


def test_a_level_move_whose_start_the_state_cannot_show_gets_one_travel_copy() -> None:
    """State silent after the send: one more copy while the first would still fly. If the
    first runs the drone refuses the copy, and the first's `ok` completes the move."""
    m = TelloMatcher()
    _fast(m)
    m.submit("forward 150", 0.1, "f")  # 1.35 s at least: a copy at 0.65 s, before 0.81 s
    assert m.next_deadline_s() == pytest.approx(0.65)
    (copy,) = moves(m.tick(0.65))
    assert (copy.text, copy.attempt) == ("forward 150", 2)
    out = m.receive_reply(b"error Not joystick", 0.7)  # the first runs
    assert dropped(out) and not done(out)
    (c,) = done(m.receive_reply(b"ok", 2.1))
    assert c.token == "f" and c.reply.ok and not c.reply.inferred


def test_no_travel_copy_when_the_state_shows_the_start_or_for_a_short_move() -> None:
    m = TelloMatcher()
    _fast(m)
    m.submit("forward 150", 0.1, "f")
    out = stream(m, 0.2, 1.2, vgx=10)  # it shows moving
    assert not moves(out)
    m = TelloMatcher()
    _fast(m)
    m.submit("forward 40", 0.1, "g")  # 0.36 s at least: no time for a copy
    assert not moves([*m.tick(0.65), *m.tick(0.9)])


def test_a_bare_ok_answers_no_lamp_command_and_no_landing_in_the_air() -> None:
    m = TelloMatcher()
    m.submit("EXT led 255 0 0", 0.0, "l")
    assert dropped(m.receive_reply(b"ok", 0.5))  # a motion's owed `ok`
    (c,) = done(m.receive_reply(b"led ok", 0.6))
    assert c.token == "l"
    m = TelloMatcher()
    m.receive_state(state(0.0, h=260))
    m.submit("land", 0.0, "d")
    m.receive_state(state(1.3, h=240))
    assert dropped(m.receive_reply(b"ok", 1.4))  # the drone is 2.4 m up: not this landing's
    m.receive_state(state(6.0, h=0))
    (c,) = done(m.receive_reply(b"ok", 6.1))
    assert c.token == "d" and c.reply.ok


def test_a_repeated_state_taken_at_once_leaves_the_matcher_as_receive_state_would() -> None:
    """``take_repeat`` (the transport's path for a drone at rest repeating its string) must
    leave the matcher, its outputs and its deadline exactly as ``receive_state`` leaves a twin;
    it takes only idle repeats whose stillness is settled (a second still sample sets
    ``since``: not taken) and nothing while a command is in flight or held by the gate."""
    cfg = MatcherConfig(keepalive_interval_s=3.0)
    quick, full = TelloMatcher(cfg, keepalive=True), TelloMatcher(cfg, keepalive=True)
    taken = refused_idle = 0
    last_text, last = "", None
    outs: list = []
    for i in range(400):
        t = 0.1 * i
        h = 0 if t < 8.0 else (80 if t < 20.0 else 0)  # on the pad, hovering, on the pad
        if 8.0 <= t < 9.0:
            h = int(10 * (t - 8.0)) * 8  # climbing: a new string each packet
        yaw = 30 if 25.0 <= t < 25.05 else 0  # one lone odd sample, then the old one again
        text = (f"mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:0;roll:0;yaw:{yaw};vgx:0;vgy:0;vgz:0;"
                f"templ:50;temph:52;tof:{h + 10};h:{h};bat:{90 - i // 100};baro:50.00;time:10;"
                "agx:0.00;agy:0.00;agz:-1000.00;")  # fmt: skip
        if text == last_text and last is not None:
            sample = last.at(t)  # as the transport stamps a repeat
        else:
            sample = last = parse_state(text, t)
            last_text = text
        before = quick.last_state
        idle_repeat = (before is not None and sample.fields is before.fields
                       and quick._inflight is None and not quick._queue)  # fmt: skip
        if quick.take_repeat(sample):
            got: list = []
            taken += 1
        else:
            got = quick.receive_state(sample)
            refused_idle += idle_repeat
        assert got == full.receive_state(sample), t
        answer = b"ok" if i in (53, 170) else b"87" if full.in_flight == "battery?" else None
        for m in (quick, full):
            if i in (50, 150):
                outs.append(m.submit("command" if i == 50 else "cw 90", t, i))
            if answer is not None:
                outs.append(m.receive_reply(answer, t + 0.05))
        due = full.next_deadline_s()
        assert quick.next_deadline_s() == due, t
        if due is not None and due <= t + 0.1:
            outs.append(quick.tick(t + 0.1))
            assert outs[-1] == full.tick(t + 0.1), t
        assert vars(quick) == vars(full), t
    assert taken > 200 and refused_idle >= 2, (taken, refused_idle)  # not the unsettled ones
    assert sum(s.keepalive for o in outs for s in sends(o)) >= 8  # idle stretches in between
