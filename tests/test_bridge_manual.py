"""Joystick and offboard flight (sans-I/O): MANUAL_CONTROL and SET_POSITION_TARGET_LOCAL_NED
into ``rc``/legs, the stream-loss failsafes and the entry conditions, fed by hand."""

from __future__ import annotations

import math

import pytest

from bridge.manual import RC_MAX_HZ, RC_REPEAT_S, Rc, RcThrottle, shaped, sticks_rc
from bridge.mavlink_dialect import mavlink as m
from bridge.offboard import SetpointKind, decode_setpoint, position_enu, velocity_body
from bridge.state import parse_state
from bridge.tello_protocol import Reply, ReplyKind
from bridge.vehicle import Mode, Phase, Vehicle
from tests.bridge_helpers import from_gcs
from tests.test_bridge_vehicle import HOME, answer_all, state, up

pytestmark = pytest.mark.core

NAN = float("nan")
# MAVSDK's masks (observed): velocity NED + yaw angle; body velocity + yaw rate; position + yaw.
VEL_YAW = 0b0000_1001_1100_0111
VEL_YAW_RATE = 0b0000_0101_1100_0111
POS_YAW = 0b0000_1001_1111_1000


def setpoint(mask: int, frame: int = m.MAV_FRAME_LOCAL_NED, x: float = 0.0, y: float = 0.0,
             z: float = 0.0, vx: float = 0.0, vy: float = 0.0, vz: float = 0.0,
             yaw: float = 0.0, yaw_rate: float = 0.0) -> m.MAVLink_message:  # fmt: skip
    return from_gcs(m.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, frame, mask, x, y, z, vx, vy, vz, 0, 0, 0, yaw, yaw_rate))  # fmt: skip


def sticks(x: int = 0, y: int = 0, z: int = 500, r: int = 0) -> m.MAVLink_message:
    return from_gcs(m.MAVLink_manual_control_message(1, x, y, z, r, 0))


def test_sticks_map_to_rc_with_a_dead_band_and_throttle_centred() -> None:
    assert sticks_rc(0, 0, 500, 0) == Rc()
    assert sticks_rc(1000, 0, 500, 0) == Rc(forward=100)
    assert sticks_rc(-1000, 1000, 0, -1000) == Rc(right=100, forward=-100, up=-100, yaw=-100)
    assert sticks_rc(0, 0, 1000, 1000) == Rc(up=100, yaw=100)
    assert sticks_rc(90, -90, 545, 0) == Rc()  # inside the 10 % dead-band: still
    assert sticks_rc(550, 0, 500, 0) == Rc(forward=50)  # rescaled past the band
    assert sticks_rc(32767, 32767, 32767, 32767) == Rc()  # unused axes read as centred
    assert sticks_rc(5000, 0, 500, 0) == Rc(forward=100)  # clipped, not wrapped
    assert shaped(NAN) == 0.0 and shaped(-0.55) == pytest.approx(-0.5)
    assert Rc(1, -2, 3, -4).text == "rc 1 -2 3 -4"


def test_rc_throttle_coalesces_changes_and_repeats_the_current_command() -> None:
    t = RcThrottle()
    a, b, c = Rc(forward=10), Rc(forward=20), Rc(forward=30)
    assert t.due(a, 0.0) == a
    assert t.due(b, 0.001) == b  # a burst of two passes (a late stick, then one on time)
    assert t.due(c, 0.002) is None  # the bucket is empty: held, the latest wish kept
    at = t.next_due_s(c)
    assert 0.035 < at < 0.045 and t.due(c, at) == c
    assert t.due(c, at + RC_REPEAT_S / 2) is None
    assert t.due(c, at + RC_REPEAT_S) == c  # the repeat: rc has no reply
    # A 100 Hz stream of changes for a second goes out at RC_MAX_HZ (plus the burst).
    t, sent = RcThrottle(), 0
    for k in range(100):
        sent += t.due(Rc(forward=k % 50), k / 100) is not None
    assert sent <= RC_MAX_HZ + 2


def test_setpoints_are_decoded_by_type_mask_and_frame() -> None:
    v = decode_setpoint(setpoint(VEL_YAW, vx=0.5, vy=-0.2, vz=-0.1, yaw=math.pi / 2))
    assert not isinstance(v, str) and v.kind is SetpointKind.VELOCITY
    assert v.yaw_deg == pytest.approx(90) and v.yaw_rate_deg_s is None and not v.ignored
    forward, right, up_mps = velocity_body(v, 90.0)  # facing east: north is to the left
    assert (forward, right, up_mps) == pytest.approx((-0.2, -0.5, 0.1))
    b = decode_setpoint(setpoint(VEL_YAW_RATE, m.MAV_FRAME_BODY_NED, vx=0.3, yaw_rate=0.5))
    assert not isinstance(b, str) and b.body and b.yaw_rate_deg_s == pytest.approx(28.65, 0.01)
    assert velocity_body(b, 123.0) == pytest.approx((0.3, 0.0, 0.0))
    p = decode_setpoint(setpoint(POS_YAW, x=2.0, y=1.0, z=-1.5, yaw=0.0))
    assert not isinstance(p, str) and p.kind is SetpointKind.POSITION
    assert position_enu(p, (9.0, 9.0, 9.0), 45.0) == pytest.approx((1.0, 2.0, 1.5))
    off = decode_setpoint(setpoint(POS_YAW | 1024, m.MAV_FRAME_BODY_OFFSET_NED, x=1.0))
    assert not isinstance(off, str) and off.yaw_deg is None
    assert position_enu(off, (1.0, 1.0, 1.0), 90.0) == pytest.approx((2.0, 1.0, 1.0))
    # Position and velocity: the position is flown, the feed-forward said to be ignored.
    both = decode_setpoint(setpoint(0b0000_1001_1100_0000, x=1.0, z=-1.0, vx=0.5))
    assert not isinstance(both, str) and both.kind is SetpointKind.POSITION
    assert any("feed-forward" in why for why in both.ignored)
    refused = {
        "acceleration": decode_setpoint(setpoint(0b0000_1100_0011_1111)),
        "partial": decode_setpoint(setpoint(0b0000_1101_1111_1011, z=-1.0)),
        "frame 3": decode_setpoint(setpoint(VEL_YAW, m.MAV_FRAME_GLOBAL_RELATIVE_ALT)),
        "vx is not a number": decode_setpoint(setpoint(VEL_YAW, vx=NAN)),
        "no position or velocity": decode_setpoint(setpoint(0b0000_1101_1111_1111)),
    }
    for why, got in refused.items():
        assert isinstance(got, str) and why in got, (why, got)


def airborne(t: float = 0.0) -> Vehicle:
    v = Vehicle(1, HOME)
    up(v, t)
    v.takeoff(0.8)
    v.arm()
    v.tick(t + 1, t + 1)
    answer_all(v, t + 7)
    v.on_state(state(t + 7, h_cm=80), t + 7)
    v.tick(t + 7, t + 7)
    answer_all(v, t + 8)
    assert v.phase is Phase.AIRBORNE and v.mode is Mode.HOLD
    return v


def tick(v: Vehicle, t: float) -> None:
    """A tick with a fresh state sample of a drone hovering at 0.8 m."""
    v.on_state(state(t, h_cm=80), t)
    v.tick(t, t)


def set_mode(v: Vehicle, mode: Mode, t: float) -> None:
    v.handle(from_gcs(m.MAVLink_set_mode_message(1, 1, int(mode))), t, t)


def test_position_mode_flies_the_sticks_and_holds_when_they_stop() -> None:
    v = airborne()
    set_mode(v, Mode.POSCTL, 10.0)  # no joystick yet: refused, as PX4 refuses it
    assert v.mode is Mode.HOLD and "Position refused: no manual control" in v.statustexts[-1]
    v.handle(sticks(), 10.0, 10.0)
    set_mode(v, Mode.POSCTL, 10.0)
    assert v.mode is Mode.POSCTL
    v.handle(sticks(x=1000, y=-550), 10.02, 10.02)
    assert answer_all(v, 10.02) == ["rc -50 100 0 0"]
    v.handle(sticks(x=1000, y=0), 10.021, 10.021)  # a burst of two passes
    v.handle(sticks(x=1000, y=1000), 10.022, 10.022)  # the third is held (25 Hz)
    assert answer_all(v, 10.022) == ["rc 0 100 0 0"]
    tick(v, 10.07)
    assert answer_all(v, 10.07) == ["rc 100 100 0 0"]
    # The stream stops: after COM_RC_LOSS_T (0.5 wall s) the vehicle holds and says so.
    tick(v, 10.5)
    assert v.mode is Mode.POSCTL
    tick(v, 10.6)
    assert v.mode is Mode.HOLD and "Manual control lost: holding" in v.statustexts
    assert answer_all(v, 10.6) == ["rc 0 0 0 0", "stop"]


def test_rc_flight_keeps_the_watchdog_fed_and_the_estimate_moving() -> None:
    v = airborne()
    v.handle(sticks(), 10.0, 10.0)
    set_mode(v, Mode.POSCTL, 10.0)
    sent: list[float] = []
    t = 10.0
    while t < 40.0:  # 30 s of a steady half-forward stick at 10 Hz; the state: north at 0.5 m/s
        v.handle(sticks(x=500 + 50), t, t)
        sample = "pitch:0;roll:0;yaw:0;vgx:0;vgy:5;vgz:0;h:80;bat:90;"
        v.on_state(parse_state(sample, t), t)
        v.tick(t, t)
        sent += [t for _ in answer_all(v, t)]
        t = round(t + 0.1, 3)
    gaps = [b - a for a, b in zip(sent, sent[1:], strict=False)]
    assert sent and max(gaps) <= RC_REPEAT_S + 0.1  # far inside the Tello's 15 s
    assert v.position_m[1] == pytest.approx(15.0, abs=0.2)  # 30 s x 0.5 m/s north


def test_offboard_needs_arming_and_a_stream_then_flies_velocity_and_position() -> None:
    v = airborne()
    set_mode(v, Mode.OFFBOARD, 10.0)
    assert v.mode is Mode.HOLD and v.statustexts[-1] == "Offboard refused: no setpoint stream"
    v.handle(setpoint(0b0000_1100_0011_1111), 10.0, 10.0)  # acceleration only: no stream
    assert "cannot be flown" in v.statustexts[-1]
    set_mode(v, Mode.OFFBOARD, 10.0)
    assert v.mode is Mode.HOLD
    v.handle(setpoint(VEL_YAW, vx=0.5, yaw=0.0), 10.0, 10.0)
    set_mode(v, Mode.OFFBOARD, 10.0)
    assert v.mode is Mode.OFFBOARD
    tick(v, 10.0)
    assert answer_all(v, 10.0) == ["rc 0 50 0 0"]
    # A position setpoint: rc stops first (rc 0 0 0 0, stop), then legs to the point.
    v.handle(setpoint(POS_YAW, x=2.0, y=0.0, z=-1.5, yaw=math.pi / 2), 10.5, 10.5)
    tick(v, 10.5)
    assert answer_all(v, 10.5) == ["rc 0 0 0 0", "stop"]
    tick(v, 10.6)
    legs = answer_all(v, 10.6)
    assert legs[0].startswith("go ") and legs[0].endswith(" 70 50")
    # The same target again (the stream goes on) plans nothing more: the turn, then nothing.
    v.handle(setpoint(POS_YAW, x=2.0, y=0.0, z=-1.5, yaw=math.pi / 2), 11.0, 11.0)
    tick(v, 11.0)
    assert answer_all(v, 11.0) == ["cw 90"]
    v.handle(setpoint(POS_YAW, x=2.0, y=0.0, z=-1.5, yaw=math.pi / 2), 11.5, 11.5)
    tick(v, 11.5)
    assert answer_all(v, 11.5) == []
    tick(v, 12.6)  # COM_OF_LOSS_T (1 s) without a setpoint
    assert v.mode is Mode.HOLD and "Offboard setpoints lost: holding" in v.statustexts


def test_leaving_rc_flight_stops_the_drone_before_anything_else_moves_it() -> None:
    v = airborne()
    v.handle(sticks(), 10.0, 10.0)
    set_mode(v, Mode.POSCTL, 10.0)
    v.handle(sticks(x=1000), 10.1, 10.1)
    assert answer_all(v, 10.1) == ["rc 0 100 0 0"]
    land = from_gcs(m.MAVLink_command_long_message(1, 1, m.MAV_CMD_NAV_LAND, 0, *[0.0] * 7))
    v.handle(land, 10.2, 10.2)
    assert v.mode is Mode.LAND
    tick(v, 10.2)
    reqs = v.take_sdk()
    assert [r.text for r in reqs] == ["rc 0 0 0 0", "stop"]  # land waits for the stop's ok
    for r in reqs:
        v.on_reply(r.token, Reply(ReplyKind.OK, "ok"), 10.3)
    tick(v, 10.3)
    assert answer_all(v, 10.3) == ["land"]


def test_a_move_in_flight_finishes_before_sticks_fly_and_offboard_respects_the_fence() -> None:
    v = airborne()
    v.reposition((0.0, 2.0, None))  # a leg in flight when Position is entered
    tick(v, 9.0)
    (leg,) = v.take_sdk()
    v.handle(sticks(x=1000), 9.5, 9.5)
    set_mode(v, Mode.POSCTL, 9.5)
    tick(v, 9.6)
    assert v.mode is Mode.POSCTL and v.take_sdk() == []  # the leg is still flying
    v.on_reply(leg.token, Reply(ReplyKind.OK, "ok"), 10.0)
    v.handle(sticks(x=1000), 10.0, 10.0)
    assert answer_all(v, 10.0) == ["rc 0 100 0 0"]
    # Offboard: a position beyond GF_MAX_HOR_DIST (30 m) is refused with the reason.
    v.handle(setpoint(POS_YAW, x=40.0, z=-1.0), 10.1, 10.1)
    set_mode(v, Mode.OFFBOARD, 10.1)
    tick(v, 10.1)
    assert v.mode is Mode.OFFBOARD
    assert any(t.startswith("Offboard position refused: 40.0 m from home") for t in v.statustexts)
    assert answer_all(v, 10.1) == ["rc 0 0 0 0", "stop"]  # the sticks' rc ends; no leg
    v.handle(from_gcs(m.MAVLink_set_attitude_target_message(0, 1, 1, 0, [1, 0, 0, 0],
                                                            0, 0, 0, 0.5)), 10.2, 10.2)  # fmt: skip
    assert "SET_ATTITUDE_TARGET not flown" in v.statustexts[-1]
