"""The height witness (plain firmware, docs/tello-link.md#the-height-witness): a level `go`
given a 20 cm climb, so the height after a state gap tells whether it flew; and the height
read (`height?`) when the gap outlasts verification. Leg shaping, the vehicle that plans it, the
matcher that judges it, and the link and whole-stack fuzz seeds it fixes (judged from the
SITL's record). Deterministic: clock values, lockstep, no sockets."""

from __future__ import annotations

from typing import Any

import pytest

from bridge.state import TelloState, parse_state
from bridge.tello_protocol import Completed, ReplyKind, Send, TelloMatcher
from bridge.vehicle import Vehicle
from planner.legs import WITNESS_CM, moves
from planner.scenario import Origin
from planner.tello import parse_command
from tests.link_fuzz import run_link

pytestmark = pytest.mark.core

HOME = Origin(39.9929, 116.3964, 45.0)


def _z(text: str) -> int:
    return int(text.split()[3])


# --- leg shaping (planner.legs) ------------------------------------------------------------


def test_every_level_go_climbs_its_witness_and_the_leg_still_ends_where_asked() -> None:
    assert [m.text for m in moves(300, 0, 0, 100)] == ["go 300 0 0 100"]  # framed: unchanged
    for x, y, z in ((300, 0, 0), (1200, -300, 0), (10, 5, 0), (300, 0, -15), (300, 0, 15)):
        plain = moves(x, y, z, 100)
        for up in (WITNESS_CM, -WITNESS_CM):
            flown = moves(x, y, z, 100, witness_cm=up)
            gos = [m for m in flown if m.text.startswith("go ")]
            assert len(gos) == len(plain)  # no extra command
            assert all(abs(m.body_cm[2]) >= WITNESS_CM for m in gos), flown
            for m in flown:
                parse_command(m.text)  # the SDK takes it
            horizontal = [m.body_cm[:2] for m in gos]
            assert horizontal == [m.body_cm[:2] for m in plain]
            offset = sum(m.body_cm[2] for m in flown) - z
            assert offset == 0 or (offset * up > 0 and abs(offset) >= WITNESS_CM)  # its side
            restored = moves(x, y, z, 100, witness_cm=up, restore=True)
            assert sum(m.body_cm[2] for m in restored) == z
    # A long leg alternates away and back: never more than one witness off its height.
    assert [_z(m.text) for m in moves(1200, 0, 0, 100, witness_cm=WITNESS_CM)] == [20, -20, 20]
    # A leg already climbing 20 cm or more is its own witness.
    assert [m.text for m in moves(300, 0, 30, 100, witness_cm=WITNESS_CM)] == ["go 300 0 30 100"]


# --- the vehicle plans it on plain firmware only ------------------------------------------


def _state(t: float, h_cm: int) -> TelloState:
    return parse_state(f"pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;h:{h_cm};bat:90;", t)


def _airborne(v: Vehicle, witness_cm: int) -> Vehicle:
    from tests.test_bridge_vehicle import take_off

    v.height_witness_cm = witness_cm
    return take_off(v)


def _leg_to(v: Vehicle, east_m: float, t: float, h_cm: int) -> str:
    from bridge.mavlink_dialect import mavlink as m

    assert v.reposition((east_m, 0.0, None)) == m.MAV_RESULT_ACCEPTED
    v.on_state(_state(t, h_cm), t)
    v.tick(t, t)
    (req,) = [r for r in v.take_sdk() if r.text != "battery?"]
    from tests.test_bridge_vehicle import OK

    v.on_reply(req.token, OK, t + 4.0)
    return req.text


def test_a_plain_firmware_vehicle_gives_each_level_leg_a_height_witness() -> None:
    framed = _airborne(Vehicle(1, HOME), 0)
    assert _leg_to(framed, 2.0, 4.0, 120) == "go 0 -200 0 50"
    plain = _airborne(Vehicle(1, HOME), WITNESS_CM)
    assert _leg_to(plain, 2.0, 4.0, 120) == "go 0 -200 20 50"
    # The next leg, planned from the measured height, takes the 20 cm back: its own witness.
    assert _leg_to(plain, 4.0, 9.0, 140) == "go 0 -200 -20 50"


def test_a_return_takes_the_witness_back_on_its_way_home_and_lands_without_a_correction() -> None:
    """RTL at the height flown (RTL_RETURN_ALT 0), not at the witness's 20 cm above it: the
    leg home is the witness's way back down, and nothing more is flown before the landing."""
    from bridge.vehicle import Mode
    from tests.test_bridge_vehicle import answer_all

    v = _airborne(Vehicle(1, HOME, params={"RTL_RETURN_ALT": 0.0}), WITNESS_CM)
    assert _leg_to(v, 2.0, 4.0, 120) == "go 0 -200 20 50"
    v.on_state(_state(8.5, 140), 8.5)  # the witness's 20 cm, measured
    v.set_mode(Mode.RTL)
    flown: list[str] = []
    for t in (9.0, 14.0, 19.0):
        v.on_state(_state(t, 140 if not flown else 120), t)
        v.tick(t, t)
        flown += [x for x in answer_all(v, t + 3.0) if x != "battery?"]
    assert flown == ["go 0 200 -20 50", "land"]


def test_the_witness_goes_down_rather_than_through_the_fence_ceiling() -> None:
    v = _airborne(Vehicle(1, HOME, params={"GF_MAX_VER_DIST": 1.3}), WITNESS_CM)
    assert _leg_to(v, 2.0, 4.0, 120) == "go 0 -200 -20 50"


# --- the matcher judges it by the height ---------------------------------------------------


def _sample(t: float, h: int, vgy: int = 0) -> TelloState:
    return parse_state(
        f"pitch:0;roll:0;yaw:0;vgx:0;vgy:{vgy};vgz:0;templ:50;temph:52;tof:{h + 10};h:{h};"
        "bat:90;baro:50.00;time:10;",
        t,
    )


def _lost_in_a_gap(text: str, ran: bool) -> list[Any]:
    """``text`` sent at 0 s, its `ok` (or the command) lost, the state silent 0.05-4.5 s,
    the drone at 120 cm before; after the gap 10 Hz samples, at 140 cm if it flew; until it
    completes or is sent again."""
    m = TelloMatcher()
    for t in (-0.2, -0.1, 0.0):
        m.receive_state(_sample(t, 120))
    out: list[Any] = list(m.submit(text, 0.0, "leg"))
    t = 0.05
    while t < 4.5:
        out += m.tick(t)
        t += 0.05
    h = 120 + (_z(text) if ran else 0)
    t = 4.5
    in_gap = len(out)

    def settled() -> bool:  # completed, or sent again once the state is back
        gos = [o for o in out[in_gap:] if isinstance(o, Send) and o.text.startswith("go ")]
        return bool(gos) or any(isinstance(o, Completed) for o in out)

    while t < 20.0 and not settled():
        out += m.receive_state(_sample(t, h)) + m.tick(t)
        t += 0.1
    return out


def test_a_witnessed_level_move_hidden_in_a_state_gap_is_told_by_the_height() -> None:
    # Without the witness the stream cannot tell: assumed done, flagged, never flown again.
    raw = _lost_in_a_gap("go 0 -200 0 50", ran=False)
    (c,) = [o for o in raw if isinstance(o, Completed)]
    assert c.reply.ok and c.reply.unconfirmed
    assert [o.attempt for o in raw if isinstance(o, Send) and o.text.startswith("go ")] == [1, 2]
    # With it, never ran: the height after the gap proves it, and it is sent again.
    lost = _lost_in_a_gap("go 0 -200 20 50", ran=False)
    again = [o for o in lost if isinstance(o, Send) and o.text.startswith("go ")]
    assert [s.attempt for s in again] == [1, 2]  # no travel copy: a climb needs none
    # ... and ran: done by the height, not a guess.
    flew = _lost_in_a_gap("go 0 -200 20 50", ran=True)
    (c,) = [o for o in flew if isinstance(o, Completed)]
    assert c.reply.kind is ReplyKind.OK and c.reply.inferred and not c.reply.unconfirmed
    assert len([o for o in flew if isinstance(o, Send) and o.text.startswith("go ")]) == 1


def _verified_in_a_long_gap(read_reply: str | None) -> tuple[TelloMatcher, list[Any], float]:
    """``go 0 -200 20 50`` sent at 0 s at 120 cm, its `ok` lost, no state after: ticks until
    the matcher reads the height (``height?``), answered ``read_reply`` 50 ms later."""
    m = TelloMatcher()
    for t in (-0.2, -0.1, 0.0):
        m.receive_state(_sample(t, 120))
    out: list[Any] = list(m.submit("go 0 -200 20 50", 0.0, "leg"))
    t = 0.0
    while not any(isinstance(o, Send) and o.text == "height?" for o in out):
        t += 0.1
        out += m.tick(t)
        assert t < 30.0
    if read_reply is not None:
        out += m.receive_reply(read_reply.encode(), t + 0.05)
    return m, out, t + 0.05


def _ticks(m: TelloMatcher, t0: float, t1: float) -> list[Any]:
    out: list[Any] = []
    t = t0
    while t < t1:
        out += m.tick(t)
        t += 0.1
    return out


def test_a_climb_verified_in_a_long_state_gap_is_told_by_reading_the_height() -> None:
    """No state for longer than verification waits (12 s): the matcher asks `height?`; the
    answer (the drone heard us) shows the witness never climbed, so it is sent again; a
    climbed one is done; with no answer at all it is given up, never re-sent."""
    m, out, t = _verified_in_a_long_gap("12dm")  # as before the send
    after = _ticks(m, t, t + 1.0)
    again = [o for o in after if isinstance(o, Send) and o.text.startswith("go ")]
    assert [s.attempt for s in again] == [2] and not any(isinstance(o, Completed) for o in after)
    # A late answer to the read sent before the re-send does not judge the re-sent copy.
    t += 0.6
    late = m.receive_reply(b"12dm", t) + _ticks(m, t, t + 4.0)
    assert not [o for o in late if isinstance(o, Send) and o.text.startswith("go ")]

    m, out, t = _verified_in_a_long_gap("14dm")  # 20 cm up: it flew
    (c,) = [o for o in _ticks(m, t, t + 1.0) if isinstance(o, Completed)]
    assert c.reply.kind is ReplyKind.OK and c.reply.inferred and not c.reply.unconfirmed

    m, out, t = _verified_in_a_long_gap(None)
    rest = _ticks(m, t, t + 20.0)
    (c,) = [o for o in rest if isinstance(o, Completed)]
    assert c.reply.kind is ReplyKind.TIMEOUT
    assert not [o for o in rest if isinstance(o, Send) and o.text.startswith("go ")]


def test_a_gap_reads_late_answer_answers_no_other_read() -> None:
    m = TelloMatcher()
    m.receive_state(_sample(0.0, 120))
    m.submit("battery?", 0.0, "b")
    assert not [o for o in m.receive_reply(b"8dm", 0.1) if isinstance(o, Completed)]
    (c,) = [o for o in m.receive_reply(b"87", 0.2) if isinstance(o, Completed)]
    assert c.reply.value == 87


def test_a_late_ok_in_a_state_gap_does_not_land_a_drone_still_descending() -> None:
    """Harsh plain seed 70: `land` sent at 2.9 m into a state gap; an `ok` 2 s later (the last
    motion's, late) was taken for it and the run ended with the drone in the air. A landing
    from 2.9 m takes at least 2.9 s (1 m/s at most): that `ok` is not its own."""
    m = TelloMatcher()
    for t in (-0.2, -0.1, 0.0):
        m.receive_state(_sample(t, 290))
    m.submit("land", 0.0, "land")
    early = m.receive_reply(b"ok", 2.0)
    assert not [o for o in early if isinstance(o, Completed)]
    (c,) = [o for o in m.receive_reply(b"ok", 6.5) if isinstance(o, Completed)]
    assert c.token == "land" and c.reply.ok


def test_a_motion_held_by_the_gate_in_a_state_gap_keeps_the_drone_alive() -> None:
    """Harsh plain seed 137: the witness's `down 20` queued on a station, the stream in a gap,
    the gate holding it 16 s (the largest reply delay seen near its 10 s cap, plus 6 s with no
    state); the caller's keep-alives queue behind it, so nothing reached the drone for 15 s
    and it landed itself. A held motion on a flying drone now sends the keep-alive itself."""
    m = TelloMatcher()
    m.receive_state(_sample(-2.1, 120))
    m.submit("up 30", -2.0, "u")
    for t in (-0.2, -0.1, 0.0):
        m.receive_state(_sample(t, 150))
    (c,) = [o for o in m.receive_reply(b"ok", 0.05) if isinstance(o, Completed)]
    m.max_reply_delay_s = 9.8  # learned on this link
    m.submit("down 20", 0.5, "d")  # the state is silent from now on
    sent: list[tuple[float, str]] = []
    t = 0.5
    while t < 20.0 and not any(x == "down 20" for _, x in sent):
        for o in m.tick(t):
            if isinstance(o, Send):
                sent.append((t, o.text))
                if o.text == "battery?":
                    m.receive_reply(b"87", t + 0.05)
        t = max(t + 0.05, min(m.next_deadline_s() or t + 0.05, t + 1.0))
    alive = [at for at, x in sent if x == "battery?"]
    assert alive and alive[0] < 15.0, sent  # fed before the watchdog
    assert sent[-1][1] == "down 20"  # and the held motion still goes


def test_a_landing_waits_like_a_motion_so_the_last_motions_late_ok_finds_nothing() -> None:
    """Harsh plain seed 129: the leg home's `ok`, doubled and late, came while `land` (sent at
    once, a landing was not gated) was in flight, and landed a drone still 2 m up. Now a
    landing waits for the stillness gate too: the late `ok` comes with nothing in flight."""
    m = TelloMatcher()
    for t in (-0.2, -0.1, 0.0):
        m.receive_state(_sample(t, 220))
    m.submit("up 30", 0.0, "u")
    for t in (1.0, 1.1, 1.2):
        m.receive_state(_sample(t, 250))
    m.receive_reply(b"ok", 1.3)
    out = m.submit("land", 1.3, "land")
    assert not [o for o in out if isinstance(o, Send)]  # held: the drone just stopped
    late = m.receive_reply(b"ok", 1.8)  # the up's doubled `ok`
    assert not [o for o in late if isinstance(o, Completed)]
    out = []
    t = 1.3
    while not [o for o in out if isinstance(o, Send)]:
        t += 0.1
        out += m.receive_state(_sample(t, 250)) + m.tick(t)
    assert [o.text for o in out if isinstance(o, Send)] == ["land"]


def test_a_lamps_led_ok_answers_no_motion() -> None:
    """Harsh plain seed 51: a doubled `led ok` came 1.5 s into `go -74 -130 20 100`, whose
    datagram was lost in a state gap, and was taken for its `ok`."""
    m = TelloMatcher()
    m.receive_state(_sample(0.0, 120))
    m.submit("go -74 -130 20 100", 0.0, "go")
    assert not [o for o in m.receive_reply(b"led ok", 1.6) if isinstance(o, Completed)]
    (c,) = [o for o in m.receive_reply(b"ok", 2.0) if isinstance(o, Completed)]
    assert c.token == "go"


# --- link fuzz: the seeds that could not be told -------------------------------------------

# Seeds of the first 100 where a level move a state gap hid was flagged unconfirmed and never
# flown (the round-3 residual): flown as the bridge flies them, witnessed, each flies once.
CANNOT_TELL_SEEDS = (2, 22, 27, 44)


def test_link_fuzz_seeds_a_state_gap_hid_fly_every_motion_once_with_the_witness() -> None:
    raw = [run_link(seed, "plain", raw=True) for seed in CANNOT_TELL_SEEDS]
    assert all(r.skipped and set(r.skipped) <= r.unconfirmed for r in raw)  # the old case
    runs = [run_link(seed, "plain") for seed in CANNOT_TELL_SEEDS]
    assert [r.line() for r in runs if r.doubles or r.skipped or r.unconfirmed] == []


# --- whole stack -------------------------------------------------------------------------


def test_harsh_seed_55_on_plain_firmware_flies_the_hidden_move_and_lights_the_users(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Round 3's seed 55: `go -96 -114 0 100` and its travel copy lost, a state gap over
    both: counted as flown, the users lit from 1.5 m away. Witnessed, the height after the
    gap shows it never ran, and it flies (judged by the SITL's truth: the verdict)."""
    from pathlib import Path

    from gcs.fuzz.engine import load_scene, run_seed, with_firmware

    sent: list[str] = []
    submit = TelloMatcher.submit

    def record(self: TelloMatcher, text: str, now_s: float, token: object = None) -> list[Any]:
        sent.append(text)
        return submit(self, text, now_s, token)

    monkeypatch.setattr(TelloMatcher, "submit", record)
    scene = with_firmware(load_scene(Path(__file__).parent / "fuzz" / "one-station.json"), "plain")
    r = run_seed(scene, 55, "harsh")
    assert r.passed, [v.line() for v in r.violations]
    gos = [t for t in sent if t.startswith("go ") and len(t.split()) == 5]
    assert gos and all(abs(_z(t)) >= WITNESS_CM for t in gos), gos


def test_harsh_seed_137_the_witness_restore_held_in_a_state_gap_does_not_land_the_drone() -> None:
    """The lit hold's `down 20` (the witness back to the lamp's height) queued as the stream
    went quiet: the gate held it 16 s, the vehicle's keep-alives queued behind it, and the
    drone landed itself on station (users lit 18 of 40 s). Held motions now keep it alive."""
    from pathlib import Path

    from gcs.fuzz.engine import load_scene, run_seed, with_firmware

    scene = with_firmware(load_scene(Path(__file__).parent / "fuzz" / "one-station.json"), "plain")
    r = run_seed(scene, 137, "harsh")
    assert r.passed, [v.line() for v in r.violations]
