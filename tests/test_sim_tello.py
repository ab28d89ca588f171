"""The SITL vehicle and its SDK, driven sans-I/O: exact simulated times, no sockets."""

from __future__ import annotations

import math
import random

import pytest

from planner.energy import TELLO_TT
from sim.tello import CRITICAL_BATTERY_PCT, Phase, Send, SendKind, SimTello

pytestmark = pytest.mark.core

PEER = ("127.0.0.1", 40000)


def replies(sends: list[Send]) -> list[str]:
    return [s.text for s in sends if s.kind is SendKind.REPLY]


class Pilot:
    """Feeds one SimTello and ticks it like the server does (at every event it announces)."""

    def __init__(self, **kwargs: object) -> None:
        self.t = 0.0
        self.drone = SimTello("0TQDGTESTSERIA", now_s=0.0, **kwargs)  # type: ignore[arg-type]
        self.log: list[Send] = []

    def send(self, text: str) -> list[str]:
        out = self.drone.feed(text, self.t, PEER)
        self.log += out
        return replies(out)

    def run_until(self, t_end: float) -> list[Send]:
        out: list[Send] = []
        while True:
            nxt = self.drone.next_event_s()
            if nxt > t_end:
                break
            self.t = max(self.t, nxt)
            out += self.drone.tick(self.t)
        self.t = t_end
        out += self.drone.tick(t_end)
        self.log += out
        return out

    def wait_reply(self, limit_s: float = 60.0) -> tuple[str, float]:
        """Run until the next reply; return it and the simulated time it took."""
        t0 = self.t
        while self.t < t0 + limit_s:
            nxt = min(self.drone.next_event_s(), t0 + limit_s)
            self.t = max(self.t, nxt)
            out = self.drone.tick(self.t)
            self.log += out
            got = replies(out)
            if got:
                return got[0], self.t - t0
        raise AssertionError("no reply")

    def ask(self, text: str) -> tuple[str, float]:
        got = self.send(text)
        if got:
            return got[0], 0.0
        return self.wait_reply()

    def airborne(self) -> None:
        assert self.ask("command") == ("ok", 0.0)
        assert self.ask("takeoff")[0] == "ok"


def a_second_into(text: str) -> Pilot:
    """A default Tello in the air, 1 s after it was sent ``text`` (its answer not looked at)."""
    p = Pilot()
    p.airborne()
    p.send(text)
    p.run_until(p.t + 1.0)
    return p


def test_nothing_is_obeyed_before_command() -> None:
    p = Pilot()
    assert p.send("takeoff") == []
    assert p.send("battery?") == []
    assert not p.drone.flying
    states = [s for s in p.run_until(2.0) if s.kind is SendKind.STATE]
    assert states == []  # no state stream before SDK mode either
    assert p.send("command") == ["ok"]
    assert p.drone.record[0].kind == "ignored" and p.drone.record[0].reply is None
    states = [s for s in p.run_until(3.0) if s.kind is SendKind.STATE]
    assert [round(s.time_s, 6) for s in states] == [round(2.0 + k / 10, 6) for k in range(11)]
    assert {s.to for s in states} == {("127.0.0.1", 8890)}


@pytest.mark.parametrize(
    ("text", "reply"),
    [
        ("forward 19", "out of range"),
        ("forward 501", "out of range"),
        ("back 19", "out of range"),
        ("up 501", "out of range"),
        ("cw 0", "out of range"),
        ("ccw 361", "out of range"),
        ("go 20 -20 20 50", "out of range"),
        ("go 501 0 0 50", "out of range"),
        ("go 100 0 0 9", "out of range"),
        ("go 100 0 0 101", "out of range"),
        ("curve 100 100 0 200 0 0 61", "out of range"),
        ("speed 9", "out of range"),
        ("speed 101", "out of range"),
        ("rc 0 0 0 101", "out of range"),
        ("port 1024 11111", "out of range"),
        ("forward", "error"),
        ("forward ten", "error"),
        ("takeoff now", "error"),
        ("hover 10", "unknown command: hover 10"),
        ("Re0101 takeoff", "unknown command: Re0101 takeoff"),
        ("sn?", "0TQDGTESTSERIA"),
        ("battery?", "100"),
        ("speed?", "100.0"),
        ("time?", "0s"),
        ("height?", "0dm"),
        ("tof?", "100mm"),
        ("sdk?", "30"),
        ("hardware?", "RMTT"),
        ("wifi?", "90"),
        ("attitude?", "pitch:0;roll:0;yaw:0;"),
        ("acceleration?", "agx:0.00;agy:0.00;agz:-1000.00;"),
        ("temp?", "40~43C"),
        ("baro?", "50.00"),
        ("speed 10", "ok"),
        ("speed 100", "ok"),
        ("ap skylamp secret", "OK,drone will reboot in 3s"),
        ("wifi skylamp secret", "OK,drone will reboot in 3s"),
        ("port 8890 11111", "ok"),
        ("streamon", "ok"),
        ("mon", "ok"),
        ("mdirection 3", "error"),
        ("setbitrate 5", "ok"),
        ("EXT led 255 255 255", "led ok"),
        ("EXT led 0 0 256", "unknow command: led"),
        ("EXT led br 1.0 255 0 0", "led ok"),
        ("EXT led bl 5 255 0 0 0 0 255", "led ok"),
        ("EXT mled g 0000rrrr", "matrix ok"),
        ("EXT mled", "unknow command: mled"),
        ("EXT tof?", "tof 8192"),
        ("forward 20", "error Motor stop"),  # landed
        ("land", "error Motor stop"),
        ("command", "ok"),
    ],
)
def test_reply_strings_on_the_ground(text: str, reply: str) -> None:
    p = Pilot()
    p.send("command")
    assert p.send(text) == [reply]


def test_plain_tello_has_no_expansion_board() -> None:
    p = Pilot(hardware="TELLO")
    p.send("command")
    assert p.send("hardware?") == ["TELLO"]
    assert p.send("sdk?") == ["20"]
    assert p.send("EXT led 1 2 3") == ["unknown command: EXT led 1 2 3"]


@pytest.mark.parametrize(
    ("text", "duration_s"),
    [
        ("forward 20", 0.2 + 0.5),
        ("back 500", 5.0 + 0.5),
        ("left 100", 1.0 + 0.5),
        ("up 20", 0.2 + 0.5),
        ("cw 1", 1 / 90 + 0.5),
        ("ccw 360", 4.0 + 0.5),
        ("cw 90", 1.0 + 0.5),
        ("go 21 0 0 10", 2.1 + 0.5),
        ("go -300 400 0 100", 5.0 + 0.5),
        ("go 0 0 -21 10", 2.1 + 0.5),
        ("curve 100 100 0 200 0 0 60", math.pi * 1.0 / 0.6 + 0.5),
        ("flip f", 1.5),
    ],
)
def test_accepted_moves_answer_ok_when_they_end(text: str, duration_s: float) -> None:
    p = Pilot()
    p.airborne()
    reply, took = p.ask(text)
    assert reply == "ok"
    assert took == pytest.approx(duration_s, abs=1e-6)
    rec = p.drone.record[-1]
    assert rec.executed and rec.completed and rec.reply == "ok"


def test_takeoff_and_land_take_the_measured_times() -> None:
    p = Pilot()
    p.send("command")
    reply, took = p.ask("takeoff")
    assert (reply, took) == ("ok", pytest.approx(6.0))
    assert p.drone.height_m == pytest.approx(0.8)
    assert p.drone.phase is Phase.HOVERING
    assert p.ask("takeoff")[0] == "error"  # already flying
    reply, took = p.ask("land")
    assert (reply, took) == ("ok", pytest.approx(4.0))
    assert not p.drone.flying and p.drone.height_m == 0.0


def test_moves_follow_the_frames() -> None:
    p = Pilot()
    p.airborne()
    p.ask("forward 100")  # north
    assert (p.drone.x_m, p.drone.y_m) == pytest.approx((0.0, 1.0))
    p.ask("cw 90")  # now facing east
    assert p.drone.yaw_deg == pytest.approx(90.0)
    p.ask("forward 50")
    p.ask("left 50")  # left of east is north
    assert (p.drone.x_m, p.drone.y_m) == pytest.approx((0.5, 1.5))
    p.ask("go 100 0 50 50")  # x forward, z up
    assert (p.drone.x_m, p.drone.y_m, p.drone.height_m) == pytest.approx((1.5, 1.5, 1.3))
    p.ask("ccw 270")
    assert p.drone.yaw_deg == pytest.approx(180.0)
    p.ask("ccw 90")
    assert p.drone.yaw_deg == pytest.approx(90.0)
    p.ask("down 500")  # stops above the floor rather than crashing
    assert p.drone.height_m == pytest.approx(0.2)


def test_a_move_during_a_move_is_not_joystick_and_changes_nothing() -> None:
    p = Pilot()
    p.airborne()
    assert p.send("forward 200") == []
    p.run_until(p.t + 1.0)
    assert p.send("cw 90") == ["error Not joystick"]
    assert p.send("takeoff") == ["error Not joystick"]
    assert p.send("speed?") == ["100.0"]  # reads still answered
    assert p.send("EXT led 255 0 0") == ["led ok"]  # the ESP32 answers itself
    reply, _ = p.wait_reply()
    assert reply == "ok"
    assert p.drone.yaw_deg == 0.0 and p.drone.y_m == pytest.approx(2.0)
    assert [c.text for c in p.drone.record.motions()] == ["takeoff", "forward 200"]


def test_stop_hovers_where_it_is_and_the_move_never_answers() -> None:
    p = a_second_into("forward 400")
    assert p.send("stop") == ["ok"]
    assert p.drone.y_m == pytest.approx(1.0)
    assert p.drone.phase is Phase.HOVERING
    later = p.run_until(p.t + 5.0)
    assert replies(later) == []
    assert p.drone.y_m == pytest.approx(1.0)
    move = p.drone.record.motions("forward 400")[0]
    assert move.executed and not move.completed and move.reply is None


def test_land_interrupts_a_move_with_auto_land_then_lands() -> None:
    p = a_second_into("up 300")
    got = p.send("land")
    assert got == ["error Auto Land"]  # the move's answer
    reply, took = p.wait_reply()
    assert reply == "ok"
    assert took == pytest.approx(max(4.0, 2.0 + 1.8 / 0.5))
    assert not p.drone.flying


def test_a_second_land_while_landing_is_answered_at_touchdown() -> None:
    p = a_second_into("land")
    assert p.send("land") == []
    assert p.send("forward 50") == ["error Not joystick"]
    out = p.run_until(p.t + 5.0)
    assert replies(out) == ["ok", "ok"]


def test_emergency_stops_the_motors_without_a_reply() -> None:
    p = a_second_into("forward 300")
    assert p.send("emergency") == []
    assert not p.drone.flying and p.drone.height_m == 0.0
    assert replies(p.run_until(p.t + 5.0)) == []
    assert p.send("forward 50") == ["error Motor stop"]


def test_rc_gets_no_reply_and_flies_body_velocities() -> None:
    p = Pilot()
    p.airborne()
    assert p.send("rc 0 50 0 0") == []  # forward at 0.5 m/s
    p.run_until(p.t + 2.0)
    assert p.drone.y_m == pytest.approx(1.0)
    assert p.send("rc 0 0 0 90") == []  # yaw 81 °/s
    p.run_until(p.t + 1.0)
    assert p.drone.yaw_deg == pytest.approx(81.0)
    assert p.send("rc 0 0 0 0") == []
    p.run_until(p.t + 1.0)
    assert p.drone.yaw_deg == pytest.approx(81.0)
    # A full circle under rc integrates in closed form: back where it started.
    p.send("rc 0 50 0 50")
    p.run_until(p.t + 8.0)  # 45 °/s × 8 s = 360°
    assert (p.drone.x_m, p.drone.y_m) == pytest.approx((0.0, 1.0), abs=1e-9)


def test_auto_land_after_15_s_without_a_command_and_not_before() -> None:
    p = Pilot()
    p.airborne()  # takeoff ends at t = 6; the watchdog counts from then
    p.run_until(6.0 + 14.9)
    assert p.drone.phase is Phase.HOVERING
    p.send("battery?")  # any datagram resets it
    p.run_until(20.9 + 14.9)
    assert p.drone.phase is Phase.HOVERING
    p.run_until(20.9 + 15.01)
    assert p.drone.phase is Phase.AUTO_LANDING
    assert p.drone.auto_land_reason == "watchdog"
    assert p.send("forward 50") == ["error Auto Land"]
    assert p.send("land") == ["error Auto Land"]
    p.run_until(p.t + 5.0)
    assert not p.drone.flying


def test_a_long_move_is_not_cut_by_the_watchdog() -> None:
    p = Pilot()
    p.airborne()
    p.send("speed 10")
    reply, took = p.ask("forward 200")  # 20 s in the air without a datagram
    assert (reply, took) == ("ok", pytest.approx(20.5))
    p.run_until(p.t + 14.9)
    assert p.drone.phase is Phase.HOVERING


def test_weak_battery_refuses_takeoff_and_lands_itself_at_the_critical_level() -> None:
    p = Pilot(battery_pct=CRITICAL_BATTERY_PCT - 0.6)
    p.send("command")
    assert p.ask("takeoff")[0] == "error"
    q = Pilot(battery_pct=CRITICAL_BATTERY_PCT + 1.0)
    q.airborne()
    q.send("rc 0 0 0 10")  # keeps the watchdog away; drains at hover power
    hover_s = 0.01 * TELLO_TT.battery_j / TELLO_TT.hover_w  # 1 % of the battery in hover
    q.run_until(q.t + hover_s + 6.0)
    assert not q.drone.flying and q.drone.auto_land_reason == "battery"
    assert CRITICAL_BATTERY_PCT - 1.0 < q.drone.battery_pct < CRITICAL_BATTERY_PCT
    assert q.send("takeoff") == ["error"]


def test_battery_drains_by_the_energy_model() -> None:
    p = Pilot(capacity_j=10_000.0, power_factor=1.1)
    p.airborne()
    p.send("rc 0 0 0 0")
    used0 = p.drone.energy_used_j
    p.send("speed 50")
    p.ask("forward 100")  # 2 s at 0.5 m/s, then 0.5 s settle
    expected = 1.1 * (2.0 * TELLO_TT.power_w(0.5) + 0.5 * TELLO_TT.hover_w)
    assert p.drone.energy_used_j - used0 == pytest.approx(expected)
    assert p.drone.battery_pct == pytest.approx(100.0 - 100.0 * p.drone.energy_used_j / 10_000.0)


def test_lamp_switches_with_ext_led_and_costs_its_power() -> None:
    p = Pilot()
    p.send("command")
    assert p.send("EXT led 0 0 255") == ["led ok"]
    assert p.drone.lamp_on and p.drone.lamp_rgb == (0, 0, 255)
    p.run_until(1.0)
    assert p.drone.trace[-1].lamp_on
    assert p.send("EXT led 0 0 0") == ["led ok"]
    assert not p.drone.lamp_on


def test_imu_fault_refuses_the_kth_motion_only() -> None:
    p = Pilot(imu_error_on_motion=2)
    p.airborne()
    assert p.ask("forward 50")[0] == "error No valid imu"
    assert p.drone.y_m == 0.0
    assert p.ask("forward 50")[0] == "ok"
    assert [c.text for c in p.drone.record.motions()] == ["takeoff", "forward 50"]


def test_ap_reboots_after_three_seconds() -> None:
    p = Pilot()
    p.send("command")
    assert p.send("ap net pass") == ["OK,drone will reboot in 3s"]
    p.run_until(p.t + 2.9)
    assert p.drone.sdk_mode
    p.run_until(p.t + 0.2)
    assert not p.drone.sdk_mode
    assert p.send("battery?") == []  # rebooted: `command` first again
    assert p.send("command") == ["ok"]


def test_mission_pad_forms_fail_without_pads() -> None:
    p = Pilot()
    p.airborne()
    assert p.send("go 100 0 0 50 m1") == ["error No valid marker"]
    assert p.send("jump 100 0 50 50 0 m1 m2") == ["error No valid marker"]
    assert p.send("curve 100 100 0 200 0 0 60 m2") == ["error No valid marker"]


def test_curve_outside_its_radius_is_an_error() -> None:
    p = Pilot()
    p.airborne()
    assert p.send("curve 20 20 0 40 0 0 30") == ["error"]  # radius 0.2 m


def test_state_fields_follow_the_model() -> None:
    from sim.state import parse_state

    p = Pilot()
    p.airborne()
    p.send("cw 135")
    p.run_until(p.t + 0.6)
    text = p.drone.state_text()
    assert text.endswith(";\r\n")
    s = parse_state(text)
    assert s["yaw"] == 54 and s["h"] == 80 and s["tof"] == 80
    assert s["mid"] == -1 and s["mpry"] == (0, 0, 0)
    assert s["time"] == int(p.t)  # motors have run since the takeoff started
    assert p.wait_reply()[0] == "ok"
    assert p.ask("cw 1")[0] == "ok"
    p.send("speed 50")
    p.send("forward 100")  # facing 136°: south-east
    p.run_until(p.t + 1.0)
    s = parse_state(p.drone.state_text())
    assert s["vgx"] == round(5 * math.sin(math.radians(136)))
    assert s["vgy"] == round(5 * math.cos(math.radians(136)))
    assert s["vgz"] == 0
    p.send("stop")
    p.send("up 50")
    p.run_until(p.t + 0.5)
    assert parse_state(p.drone.state_text())["vgz"] == 5


def test_final_state_does_not_depend_on_how_often_it_is_ticked() -> None:
    script = [(0.0, "command"), (0.5, "takeoff"), (7.0, "forward 120"), (9.0, "rc 10 20 0 30"),
              (12.3, "rc 0 0 0 0"), (13.0, "EXT led 255 255 255"), (13.1, "cw 200"),
              (17.0, "up 40"), (30.0, "battery?")]  # fmt: skip
    end_s = 40.0

    def fly(tick_times: list[float]) -> tuple[float, ...]:
        d = SimTello("X" * 14, now_s=0.0)
        events = sorted([(t, 0, c) for t, c in script] + [(t, 1, "") for t in tick_times])
        for t, is_tick, text in events:
            if is_tick:
                d.tick(t)
            else:
                d.feed(text, t, PEER)
        d.tick(end_s)
        return (d.x_m, d.y_m, d.height_m, d.yaw_deg, d.energy_used_j, d.motor_time_s)

    coarse = fly([k * 0.1 for k in range(int(end_s * 10))])
    rng = random.Random(3)
    fine = fly(sorted(rng.uniform(0, end_s) for _ in range(5000)))
    assert coarse == pytest.approx(fine, rel=1e-9, abs=1e-9)


def test_curve_flies_the_arc_through_its_middle_point() -> None:
    from sim.state import parse_state

    p = Pilot()
    p.airborne()
    t0 = p.t
    assert p.send("curve 100 100 0 200 0 0 60") == []  # a half circle of radius 1 m
    travel_s = math.pi / 0.6
    p.run_until(t0 + travel_s / 2)
    # Facing north: (forward 1, left 1) is 1 m north, 1 m west — the top of the half circle.
    assert (p.drone.x_m, p.drone.y_m) == pytest.approx((-1.0, 1.0), abs=1e-6)
    s = parse_state(p.drone.state_text())
    assert (s["vgx"], s["vgy"]) == (0, 6)  # tangent there: due north at 0.6 m/s
    p.run_until(t0 + travel_s * 0.75)
    assert math.hypot(p.drone.x_m - 0.0, p.drone.y_m - 1.0) == pytest.approx(1.0, abs=1e-6)
    reply, _ = p.wait_reply()
    assert reply == "ok"
    assert (p.drone.x_m, p.drone.y_m, p.drone.height_m) == pytest.approx((0.0, 2.0, 0.8))
