"""The vehicle core (sans-I/O): fed state packets and SDK replies by hand, no sockets."""

from __future__ import annotations

import math

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.state import TelloState, parse_state
from bridge.tello_protocol import ErrorKind, Reply, ReplyKind
from bridge.vehicle import KEEPALIVE_S, SETTLE_WAIT_S, Mode, Phase, Vehicle
from planner.scenario import Origin

pytestmark = pytest.mark.core

HOME = Origin(39.9929, 116.3964, 45.0)
OK = Reply(ReplyKind.OK, "ok")


def state(t: float, h_cm: int = 0, bat: int = 90) -> TelloState:
    return parse_state(f"pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;h:{h_cm};bat:{bat};", t)


def answer_all(v: Vehicle, t: float, reply: Reply = OK) -> list[str]:
    texts = []
    for req in v.take_sdk():
        texts.append(req.text)
        v.on_reply(req.token, reply, t)
    return texts


def up(v: Vehicle, t: float = 0.0) -> None:
    v.on_state(state(t), t)
    v.tick(t, t)
    answer_all(v, t)


def take_off(v: Vehicle) -> Vehicle:
    """Link up, arm and take off, the state showing 1.2 m for 3 s with every reply ``ok``."""
    up(v)
    v.arm()
    v.takeoff(None)
    for t in (1.0, 2.0, 3.0):
        v.on_state(state(t, h_cm=120), t)
        v.tick(t, t)
        answer_all(v, t)
    return v


def _flying_to(north_m: float, alt_m: float) -> Vehicle:
    """Armed in Mission mode with a takeoff to ``alt_m`` and one waypoint ``north_m`` north."""
    from planner.geo import enu_to_geo
    from tests.bridge_helpers import item

    lat, lon, _ = enu_to_geo(HOME, 0.0, north_m, 0.0)
    v = Vehicle(1, HOME)
    up(v)
    _upload(v, [item(0, m.MAV_CMD_NAV_TAKEOFF, alt=alt_m),
                item(1, m.MAV_CMD_NAV_WAYPOINT, lat, lon, alt=alt_m)])  # fmt: skip
    v.arm()
    assert v.set_mode(Mode.MISSION) == m.MAV_RESULT_ACCEPTED
    return v


def test_arming_needs_the_tello_link_and_battery_above_reserve() -> None:
    v = Vehicle(1, HOME)
    v.tick(0.0, 0.0)
    assert v.arm() == m.MAV_RESULT_DENIED and "no Tello link" in v.statustexts[-1]
    up(v)
    assert v.link_ok and v.arm() == m.MAV_RESULT_ACCEPTED and v.armed
    v.disarm()
    v = Vehicle(1, HOME)  # a drone whose battery is at 8 % (a fall from 90 % would be held)
    v.on_state(state(0.5, bat=8), 0.5)
    v.tick(0.5, 0.5)
    answer_all(v, 0.5)
    assert v.arm() == m.MAV_RESULT_DENIED and "reserve" in v.statustexts[-1]


def test_takeoff_mode_climbs_then_holds_and_keeps_alive() -> None:
    v = Vehicle(1, HOME)
    up(v)
    assert v.takeoff(1.6) == m.MAV_RESULT_ACCEPTED and v.mode is Mode.TAKEOFF
    v.tick(1.0, 1.0)
    assert v.take_sdk() == []  # not armed yet: QGC arms after the takeoff ACK
    v.arm()
    v.tick(1.0, 1.0)
    (req,) = v.take_sdk()
    assert req.text == "takeoff" and v.phase is Phase.TAKING_OFF
    v.on_reply(req.token, OK, 7.0)
    v.on_state(state(7.0, h_cm=80), 7.0)
    v.tick(7.0, 7.0)
    assert answer_all(v, 9.0) == ["up 80"] and v.phase is Phase.AIRBORNE
    v.on_state(state(9.0, h_cm=160), 9.0)
    v.tick(9.0, 9.0)
    assert v.mode is Mode.HOLD and v.take_sdk() == []
    v.on_state(state(9.0 + KEEPALIVE_S, h_cm=160), 9.0 + KEEPALIVE_S)
    v.tick(9.0 + KEEPALIVE_S, 9.0 + KEEPALIVE_S)
    assert answer_all(v, 9.0 + KEEPALIVE_S) == ["battery?"]


def test_climb_after_takeoff_ignores_a_state_sample_taken_mid_takeoff() -> None:
    """The takeoff's ``ok`` can beat the next 10 Hz state packet: the newest sample is then
    from mid-climb (62 cm). Planning the climb from it would overshoot by 18 cm; the vehicle
    waits for a sample taken after the ``ok`` and, if none comes within SETTLE_WAIT_S, plans
    from the takeoff height the ``ok`` confirms."""
    v = Vehicle(1, HOME)
    up(v)
    v.takeoff(1.6)
    v.arm()
    v.tick(1.0, 1.0)
    (req,) = v.take_sdk()
    assert req.text == "takeoff"
    v.on_state(state(6.5, h_cm=62), 6.5)
    v.on_reply(req.token, OK, 7.0)
    v.tick(7.0, 7.0)
    due = v.next_deadline_s()
    assert v.take_sdk() == [] and due is not None and due <= 7.0 + SETTLE_WAIT_S
    v.tick(7.0 + SETTLE_WAIT_S, 7.0 + SETTLE_WAIT_S)
    assert answer_all(v, 9.0) == ["up 80"]


def test_a_leg_is_planned_from_the_height_measured_after_the_last_motion() -> None:
    """A real Tello misses a climb by up to 6 %: the next leg starts from the height the
    first state sample after the ``ok`` measures (here 1.72 m after a climb to 1.60 m), so
    the station is flown at its height, not 12 cm above it."""

    v = _flying_to(north_m=1.0, alt_m=1.6)
    v.tick(1.0, 1.0)
    assert answer_all(v, 7.0) == ["takeoff"]
    v.on_state(state(7.05, h_cm=80), 7.05)
    v.tick(7.05, 7.05)
    assert answer_all(v, 9.0) == ["up 80"]
    v.tick(9.0, 9.0)
    assert v.take_sdk() == []  # the `ok` beat the next sample: wait for it
    v.on_state(state(9.1, h_cm=172), 9.1)
    v.tick(9.1, 9.1)
    (leg,) = answer_all(v, 12.0)
    assert leg.startswith("go 100 0 -12 ")  # north 1 m, and down the 12 cm of overshoot


def test_battery_reserve_in_flight_returns_home_and_lands() -> None:
    v = Vehicle(1, HOME)
    v.on_state(state(0.0, bat=13), 0.0)  # near the reserve: the fall to 9 % is plausible
    v.tick(0.0, 0.0)
    answer_all(v, 0.0)
    v.arm()
    v.takeoff(None)
    t = 0.0
    for _ in range(4):
        t += 1.0
        v.on_state(state(t, h_cm=120, bat=13), t)
        v.tick(t, t)
        answer_all(v, t)
    assert v.phase is Phase.AIRBORNE
    v.on_state(state(t + 1, h_cm=120, bat=9), t + 1)
    v.tick(t + 1, t + 1)
    assert v.mode is Mode.RTL and any("reserve" in s for s in v.statustexts)
    sent = []
    for k in range(5):
        v.on_state(state(t + 2 + k, h_cm=150, bat=9), t + 2 + k)
        v.tick(t + 2 + k, t + 2 + k)
        sent += answer_all(v, t + 2 + k)
    assert sent[-1] == "land" and v.phase is Phase.LANDED and not v.armed


def test_gcs_heartbeat_loss_holds_then_returns() -> None:
    v = take_off(Vehicle(1, HOME, params={"COM_DL_LOSS_T": 2.0}))
    v.on_gcs_heartbeat(3.0)
    v.on_state(state(5.5, h_cm=120), 5.5)
    v.tick(5.5, 5.5)
    assert "GCS link lost: holding" in v.statustexts and v.mode is Mode.HOLD
    v.on_state(state(8.0, h_cm=120), 8.0)
    v.tick(8.0, 8.0)
    assert v.mode is Mode.RTL


def test_a_tello_that_lands_by_itself_is_shown_landed_and_disarmed() -> None:
    v = take_off(Vehicle(1, HOME))
    assert v.phase is Phase.AIRBORNE
    for t in (4.0, 5.5, 7.5):  # the state says h = 0 and nothing is in flight
        v.on_state(state(t, h_cm=0), t)
        v.tick(t, t)
    assert v.phase is Phase.LANDED and not v.armed
    assert "Tello landed by itself" in v.statustexts


def _upload(v: Vehicle, items) -> None:
    from tests.bridge_helpers import from_gcs

    v.handle(from_gcs(m.MAVLink_mission_count_message(1, 1, len(items), 0)), 0.0, 0.0)
    for it in items:
        v.handle(it, 0.0, 0.0)
    assert len(v.mission.items) == len(items)


def _mission_seconds(v: Vehicle, first_t: float, seconds: int) -> tuple[list[str], list[int]]:
    """``seconds`` simulated seconds of a mission from ``first_t``, the state showing 0.8 m and
    every reply ``ok``: the SDK texts sent and the mission items reached, in order."""
    sent: list[str] = []
    reached: list[int] = []
    for k in range(seconds):
        t = first_t + k
        v.on_state(state(t, h_cm=80), t)
        outs = v.tick(t, t)
        sent += answer_all(v, t)
        outs += v.advance(t)
        reached += [o.msg.seq for o in outs if o.msg.get_type() == "MISSION_ITEM_REACHED"]
    return sent, reached


def test_mission_runs_item_by_item_and_set_current_jumps() -> None:
    from planner.geo import enu_to_geo
    from tests.bridge_helpers import item

    lat, lon, _ = enu_to_geo(HOME, 0.0, 2.0, 0.0)
    v = Vehicle(1, HOME)
    up(v)
    _upload(v, [item(0, m.MAV_CMD_NAV_TAKEOFF, alt=0.8),
                item(1, m.MAV_CMD_NAV_LOITER_TIME, lat, lon, alt=0.8, p1=30.0),
                item(2, m.MAV_CMD_NAV_WAYPOINT, lat, lon, alt=1.3),
                item(3, m.MAV_CMD_NAV_LAND, frame=m.MAV_FRAME_MISSION)])  # fmt: skip
    v.arm()
    assert v.set_mode(Mode.MISSION) == m.MAV_RESULT_ACCEPTED
    # 4 simulated seconds: takeoff, the leg, then hovering (30 s)
    sent, reached = _mission_seconds(v, 1.0, 4)
    assert sent == ["takeoff", "go 200 0 0 50"] and reached == [0]
    # Hovering on item 1 (30 s): jump straight to item 3 (land).
    assert v.set_mission_current(3) == m.MAV_RESULT_ACCEPTED
    more_sent, more_reached = _mission_seconds(v, 5.0, 3)
    sent += more_sent
    reached += more_reached
    assert sent[-1] == "land" and reached[-1] == 3 and 2 not in reached
    assert v.phase is Phase.LANDED and not v.armed and v.mission_complete
    assert v.mode is Mode.HOLD  # a finished mission does not fly again on the next arm


def test_takeoff_answered_not_joystick_is_confirmed_by_the_state_stream() -> None:
    from bridge.tello_protocol import ErrorKind

    v = Vehicle(1, HOME)
    up(v)
    v.arm()
    v.takeoff(1.2)
    v.tick(1.0, 1.0)
    (req,) = v.take_sdk()
    busy = Reply(ReplyKind.ERROR, "error Not joystick", error=ErrorKind.NOT_JOYSTICK)
    v.on_reply(req.token, busy, 3.0)  # an earlier copy is climbing
    assert v.phase is Phase.TAKING_OFF
    v.on_state(parse_state("yaw:0;vgx:0;vgy:0;vgz:3;h:40;bat:90;", 4.0), 4.0)
    v.tick(4.0, 4.0)
    assert v.phase is Phase.TAKING_OFF and v.take_sdk() == []  # nothing sent meanwhile
    v.on_state(state(7.0, h_cm=80), 7.0)
    v.tick(7.0, 7.0)
    assert v.phase is Phase.AIRBORNE
    assert answer_all(v, 7.0) == ["up 40"]  # and the plan goes on


def test_a_refused_leg_is_never_counted_as_flown() -> None:
    """`error Not joystick` reaching the vehicle means the transport's re-sends were refused
    too: the leg did not run. The estimate keeps what the ground speed showed; the mission
    holds instead of planning the next leg from a position the drone never reached."""
    from bridge.tello_protocol import ErrorKind

    v = Vehicle(1, HOME)
    up(v)
    v.arm()
    v.takeoff(0.8)
    for t in (1.0, 2.0):
        v.on_state(state(t, h_cm=80), t)
        v.tick(t, t)
        answer_all(v, t)
    assert v.phase is Phase.AIRBORNE
    assert v.reposition((2.0, 0.0, None)) == m.MAV_RESULT_ACCEPTED
    v.tick(3.0, 3.0)
    (req,) = v.take_sdk()
    busy = Reply(ReplyKind.ERROR, "error Not joystick", error=ErrorKind.NOT_JOYSTICK)
    v.on_state(state(5.0, h_cm=80), 5.0)
    v.on_reply(req.token, busy, 5.0)
    v.on_state(state(7.0, h_cm=80), 7.0)
    v.tick(7.0, 7.0)
    assert abs(v.position_m[0]) < 0.05 and v.mode is Mode.HOLD
    assert v.take_sdk() == [] or all(r.text == "battery?" for r in v.take_sdk())


def test_a_leg_the_state_could_not_confirm_is_counted_and_said() -> None:
    """Plain firmware, a level move hidden in a state gap (docs/tello-link.md): flying it
    again could fly it twice, so it counts as flown, and the GCS is told."""
    from dataclasses import replace

    v = take_off(Vehicle(1, HOME))
    assert v.reposition((2.0, 0.0, None)) == m.MAV_RESULT_ACCEPTED
    v.tick(4.0, 4.0)
    (req,) = v.take_sdk()
    v.on_reply(req.token, replace(OK, inferred=True, unconfirmed=True), 9.0)
    assert abs(v.position_m[0] - 2.0) < 0.05
    assert any("cannot tell" in t and req.text in t for t in v.statustexts)


def test_a_leg_the_state_proves_never_ran_is_flown_again_not_skipped() -> None:
    """Every send of a leg lost, the state proving it (Reply.not_run): the same leg goes
    again, and only its own `ok` counts it flown."""
    v = take_off(Vehicle(1, HOME))
    assert v.reposition((2.0, 0.0, None)) == m.MAV_RESULT_ACCEPTED
    v.tick(4.0, 4.0)
    (req,) = v.take_sdk()
    lost = Reply(ReplyKind.ERROR, "no reply; state shows it never ran (5 sends)", not_run=True)
    v.on_state(state(9.0, h_cm=120), 9.0)
    v.on_reply(req.token, lost, 9.0)
    assert abs(v.position_m[0]) < 0.05
    v.tick(9.5, 9.5)
    (again,) = [r for r in v.take_sdk() if r.text != "battery?"]
    assert again.text == req.text and any("flying it again" in t for t in v.statustexts)
    v.on_reply(again.token, OK, 14.0)
    assert abs(v.position_m[0] - 2.0) < 0.05


def test_the_phase_table_moves_only_where_it_says() -> None:
    from bridge.modes import PHASE_TABLE, PhaseEvent, next_phase

    assert next_phase(Phase.LANDED, PhaseEvent.TAKEOFF_SENT) is Phase.TAKING_OFF
    assert next_phase(Phase.AIRBORNE, PhaseEvent.TAKEOFF_SENT) is Phase.AIRBORNE  # no re-takeoff
    assert next_phase(Phase.LANDING, PhaseEvent.LAND_FAILED) is Phase.AIRBORNE
    assert next_phase(Phase.AIRBORNE, PhaseEvent.LAND_FAILED) is Phase.AIRBORNE
    assert all(next_phase(p, PhaseEvent.DOWN) is Phase.LANDED for p in Phase)
    assert set(PHASE_TABLE.values()) == set(Phase)  # every phase is reachable


def test_qgc_and_mavsdk_mission_vocabulary_hover_yaw_altitude_and_skipped_payload() -> None:
    from tests.bridge_helpers import item

    v = Vehicle(1, HOME)
    up(v)
    from tests.bridge_helpers import from_gcs

    items = [item(0, m.MAV_CMD_NAV_TAKEOFF, alt=0.8),
             item(1, m.MAV_CMD_DO_MOUNT_CONTROL, frame=2),  # no gimbal: skipped
             item(2, m.MAV_CMD_CONDITION_YAW, frame=2, p1=90.0),
             item(3, m.MAV_CMD_DO_CHANGE_ALTITUDE, frame=2, p1=1.5, p2=3),
             item(4, m.MAV_CMD_NAV_DELAY, frame=2, p1=6.0),  # MAVSDK's loiter_time_s
             item(5, m.MAV_CMD_NAV_LAND, frame=m.MAV_FRAME_MISSION)]  # fmt: skip
    outs = v.handle(from_gcs(m.MAVLink_mission_count_message(1, 1, len(items), 0)), 0.0, 0.0)
    for it in items:
        outs += v.handle(it, 0.0, 0.0)
    texts = [o.msg.text for o in outs if o.msg.get_type() == "STATUSTEXT"]
    assert len(v.mission.items) == len(items), texts
    assert any("item 1: DO_MOUNT_CONTROL skipped" in t for t in texts)
    v.arm()
    assert v.set_mode(Mode.MISSION) == m.MAV_RESULT_ACCEPTED
    reached: list[int] = []
    sent: list[str] = []
    land_at = None
    t = 0.0
    h_cm = 80
    for _ in range(14):
        t += 1.0
        v.on_state(state(t, h_cm=h_cm), t)
        outs = v.tick(t, t)
        got = answer_all(v, t)
        if any(s.startswith("up ") for s in got):
            h_cm = 150
        if "land" in got and land_at is None:
            land_at = t
        sent += got
        outs += v.advance(t)
        reached += [o.msg.seq for o in outs if o.msg.get_type() == "MISSION_ITEM_REACHED"]
    moves = [s for s in sent if s.split()[0] in ("takeoff", "cw", "ccw", "up", "down", "land")]
    assert moves[:3] == ["takeoff", "cw 90", "up 70"] and moves[-1] == "land"
    assert reached[:5] == [0, 1, 2, 3, 4]
    # The delay held the drone in place for its 6 s before the landing.
    up_at = next(i for i, s in enumerate(sent) if s.startswith("up "))
    assert land_at is not None and land_at >= 6.0 + 3.0
    assert not any(s.split()[0] in ("go", "forward", "back", "left", "right") for s in sent[up_at:])


def test_what_cannot_be_flown_is_refused_item_by_item_with_the_reason() -> None:
    from bridge.mission import ItemError, MissionLimits, compile_item
    from bridge.mission_wire import item_from_message
    from tests.bridge_helpers import item

    limits = MissionLimits(HOME)
    cases = [
        (item(2, m.MAV_CMD_NAV_DELAY, frame=2, p1=-1.0), "item 2: NAV_DELAY needs seconds"),
        (item(3, m.MAV_CMD_CONDITION_YAW, frame=2, p1=30.0, p4=1.0), "relative unsupported"),
        (item(4, m.MAV_CMD_DO_CHANGE_ALTITUDE, frame=2, p1=20.0, p2=3), "item 4: 20.0 m outside"),
        (item(5, m.MAV_CMD_DO_JUMP, frame=2, p1=1.0, p2=-1.0), "item 5: DO_JUMP repeat -1"),
        (item(6, m.MAV_CMD_NAV_VTOL_TAKEOFF, frame=2), "item 6: NAV_VTOL_TAKEOFF unsupported"),
        (item(7, m.MAV_CMD_NAV_LOITER_TURNS, p1=2, p3=0.2), "item 7: radius 0.2 m, a curve needs"),
        (item(8, m.MAV_CMD_NAV_LOITER_TURNS, p1=0, p3=1.0), "item 8: 0 turns"),
    ]
    for msg, why in cases:
        with pytest.raises(ItemError, match=why):
            compile_item(item_from_message(msg), limits)


def test_distance_sensor_and_altitude_carry_the_tof_range() -> None:
    from bridge.state import parse_state
    from bridge.telemetry import TOF_MAX_CM, build

    v = Vehicle(1, HOME)
    up(v)
    v.on_state(
        parse_state("pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;tof:137;h:130;bat:90;", 2.0), 2.0
    )
    snap = v.snapshot(2.0)
    ds = build("DISTANCE_SENSOR", snap, 2.0)
    assert (ds.current_distance, ds.orientation) == (137, m.MAV_SENSOR_ROTATION_PITCH_270)
    alt = build("ALTITUDE", snap, 2.0)
    assert alt.bottom_clearance == pytest.approx(1.37)
    assert alt.altitude_amsl == pytest.approx(HOME.alt_m + snap.up_m)
    v.on_state(state(3.0, h_cm=130), 3.0)  # a state without tof: out of range, no clearance
    snap = v.snapshot(3.0)
    assert build("DISTANCE_SENSOR", snap, 3.0).current_distance == TOF_MAX_CM
    assert math.isnan(build("ALTITUDE", snap, 3.0).bottom_clearance)


def test_condition_yaw_command_and_reposition_yaw_turn_the_drone() -> None:
    from tests.bridge_helpers import from_gcs

    def command(cmd: int, *p: float) -> int:
        msg = from_gcs(m.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        (ack,) = [o.msg for o in v.handle(msg, 10.0, 10.0) if o.msg.get_type() == "COMMAND_ACK"]
        return int(ack.result)

    v = Vehicle(1, HOME)
    up(v)
    nan = float("nan")
    assert command(m.MAV_CMD_CONDITION_YAW, 90, 0, 0, 0, 0, 0, 0) == m.MAV_RESULT_DENIED  # landed
    v.takeoff(0.8)
    v.arm()
    v.tick(1.0, 1.0)
    answer_all(v, 7.0)
    v.on_state(state(7.0, h_cm=80), 7.0)
    v.tick(7.0, 7.0)
    answer_all(v, 8.0)
    assert v.phase is Phase.AIRBORNE
    assert command(m.MAV_CMD_CONDITION_YAW, 90, 0, 0, 1, 0, 0, 0) == m.MAV_RESULT_DENIED  # relative
    assert command(m.MAV_CMD_CONDITION_YAW, 90, 0, 0, 0, 0, 0, 0) == m.MAV_RESULT_ACCEPTED
    v.tick(10.0, 10.0)
    assert answer_all(v, 10.0) == ["cw 90"]
    v.on_state(parse_state("pitch:0;roll:0;yaw:90;vgx:0;vgy:0;vgz:0;h:80;bat:90;", 11.0), 11.0)
    # DO_REPOSITION "here" with a heading of 45 deg, in radians as PX4 reads it (MAVSDK
    # goto_location's yaw): turn back 45.
    yaw = math.radians(45)
    assert command(m.MAV_CMD_DO_REPOSITION, -1, 0, 0, yaw, nan, nan, nan) == m.MAV_RESULT_ACCEPTED
    v.tick(11.0, 11.0)
    assert answer_all(v, 11.0) == ["ccw 45"]


def test_do_jump_repeats_its_legs_the_given_number_of_times() -> None:
    from planner.geo import enu_to_geo
    from tests.bridge_helpers import item

    a = enu_to_geo(HOME, 0.0, 1.0, 0.0)[:2]
    b = enu_to_geo(HOME, 0.0, 0.0, 0.0)[:2]
    v = Vehicle(1, HOME)
    up(v)
    _upload(v, [item(0, m.MAV_CMD_NAV_TAKEOFF, alt=0.8),
                item(1, m.MAV_CMD_NAV_WAYPOINT, *a, alt=0.8),
                item(2, m.MAV_CMD_NAV_WAYPOINT, *b, alt=0.8),
                item(3, m.MAV_CMD_DO_JUMP, frame=2, p1=1.0, p2=2.0),  # back to 1, twice
                item(4, m.MAV_CMD_NAV_LAND, frame=m.MAV_FRAME_MISSION)])  # fmt: skip
    v.arm()
    assert v.set_mode(Mode.MISSION) == m.MAV_RESULT_ACCEPTED
    sent, reached = _mission_seconds(v, 1.0, 16)
    # Legs 1 and 2 flown three times (once, then two jumps back), then the landing.
    assert reached == [0, 1, 2, 1, 2, 1, 2, 4]
    assert sent[-1] == "land" and v.mission_complete


def test_sys_status_bits_are_what_a_tello_has() -> None:
    from bridge.telemetry import ON_BOARD, SENSORS

    assert not SENSORS & m.MAV_SYS_STATUS_SENSOR_3D_MAG  # the SDK exposes no magnetometer
    assert not SENSORS & m.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    v = Vehicle(1, HOME)
    t = 0.5
    v.on_state(parse_state("pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;tof:10;h:0;bat:90;"
                           "baro:147.94;", t), t)  # fmt: skip
    v.tick(t, t)
    answer_all(v, t)
    sys_status = v.message("SYS_STATUS", t)
    assert sys_status.onboard_control_sensors_present == SENSORS
    assert sys_status.onboard_control_sensors_health == SENSORS
    # A state without the barometer's reading: the barometer is not healthy.
    v.on_state(state(1.0), 1.0)
    v.tick(1.0, 1.0)
    health = v.message("SYS_STATUS", 1.0).onboard_control_sensors_health
    assert health == SENSORS & ~m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    # The Tello link lost: nothing on board is heard, and it is not fit to fly.
    v.tick(10.0, 10.0)
    health = v.message("SYS_STATUS", 10.0).onboard_control_sensors_health
    assert not health & (ON_BOARD | m.MAV_SYS_STATUS_PREARM_CHECK)
    assert health & m.MAV_SYS_STATUS_SENSOR_BATTERY and health & m.MAV_SYS_STATUS_GEOFENCE


def test_a_move_refused_for_no_vision_positioning_lands_the_drone() -> None:
    """``error No valid imu``: the Tello has no vision positioning (a dark floor) and drifts
    in attitude mode; every move would be refused, so the vehicle lands where it is."""

    v = _flying_to(north_m=2.0, alt_m=0.8)
    v.tick(1.0, 1.0)
    assert answer_all(v, 7.0) == ["takeoff"]
    v.on_state(state(7.1, h_cm=80), 7.1)
    v.tick(7.1, 7.1)
    (req,) = v.take_sdk()
    assert req.text.startswith("go 200 0 0 ")
    dark = Reply(ReplyKind.ERROR, "error No valid imu", error=ErrorKind.NO_VALID_IMU)
    v.on_reply(req.token, dark, 7.5)
    v.tick(7.6, 7.6)
    assert v.mode is Mode.LAND and "No vision positioning: landing here" in v.statustexts
    assert answer_all(v, 9.0) == ["land"] and v.phase is Phase.LANDED


def _pad_state(t: float, h_cm: int, pad: tuple[int, int, int]) -> TelloState:
    mid, x, y = pad
    return parse_state(
        f"mid:{mid};x:{x};y:{y};z:{h_cm};pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;h:{h_cm};bat:90;",
        t,
    )


def test_a_hover_over_a_known_pad_corrects_a_drift_the_pad_shows() -> None:
    """Loitering at 1.0 m over pad m2 (2 m north of home): a sample sees the pad 10 cm east of
    the drone's centre. Past HOLD_PAD_M the vehicle flies back by the pad (``go 0 0 100 s m2``:
    exact, no dead band), then not again before HOLD_EVERY_S. With no pad in view a known
    error (the measured height) is corrected by a plain move only past HOLD_Z_M."""
    from planner.geo import enu_to_geo
    from tests.bridge_helpers import item

    lat, lon, _ = enu_to_geo(HOME, 0.0, 2.0, 0.0)
    v = Vehicle(1, HOME, pads=((2, lat, lon),))
    up(v)
    assert "mon" in v.sdk.log  # pad detection on: the vehicle knows a pad
    _upload(v, [item(0, m.MAV_CMD_NAV_TAKEOFF, alt=1.0),
                item(1, m.MAV_CMD_NAV_LOITER_TIME, lat, lon, alt=1.0, p1=60.0)])  # fmt: skip
    v.arm()
    assert v.set_mode(Mode.MISSION) == m.MAV_RESULT_ACCEPTED
    v.tick(1.0, 1.0)
    assert answer_all(v, 7.0) == ["mon", "takeoff"]
    v.on_state(state(7.1, h_cm=80), 7.1)
    v.tick(7.1, 7.1)
    assert answer_all(v, 9.0) == ["up 20"]
    v.on_state(state(9.1, h_cm=100), 9.1)
    v.tick(9.1, 9.1)
    assert answer_all(v, 12.0)[0].startswith("go 200 0 0 ")

    def hover(t0: float, t1: float, east_cm: int | None, h_cm: int = 100) -> list[str]:
        """State samples each second (the pad ``east_cm`` east of the drone's centre, None:
        no pad in view); the motions asked for meanwhile, each answered (keep-alives aside)."""
        asked: list[str] = []
        t = t0
        while t <= t1:
            seen = (-1, -100, -100) if east_cm is None else (2, -east_cm, 0)
            v.on_state(_pad_state(t, h_cm, seen), t)
            v.tick(t, t)
            asked += [a for a in answer_all(v, t + 0.5) if a != "battery?"]
            t += 1.0
        return asked

    assert hover(12.1, 15.1, 3) == [] and v.hold_corrections == 0  # 3 cm: left be
    (fix,) = hover(16.1, 16.1, 10)  # the pad says: 10 cm west of the point
    assert fix.startswith("go 0 0 100 ") and fix.endswith(" m2") and v.hold_corrections == 1
    assert v.position_m[:2] == pytest.approx((0.0, 2.0))
    assert hover(17.1, 25.1, 25) == []  # drifted again at once: not before HOLD_EVERY_S
    (fix,) = hover(26.1, 26.1, 25)
    assert fix.endswith(" m2") and v.hold_corrections == 2
    # No pad in view now, the height measured 8 cm low: inside HOLD_Z_M, left be; 25 cm high,
    # past it: a plain `down` (the vertical alone, not a `go` out and back).
    assert hover(27.1, 37.1, None, h_cm=92) == []
    (fix,) = hover(38.1, 38.1, None, h_cm=125)
    assert fix == "down 25" and v.hold_corrections == 3


def test_a_landing_on_a_known_pad_searches_for_it_and_re_centres() -> None:
    """NAV_LAND on pad m2: down to 0.8 m; the pad not in view, the first search point; seen
    there, ``go 0 0 80 speed m2`` (flown by the pad) and land. A flight that never saw a pad
    of its map (not even its own after the takeoff) does not search: it lands where it is."""
    from planner.geo import enu_to_geo
    from tests.bridge_helpers import item

    lat, lon, _ = enu_to_geo(HOME, 0.0, 2.0, 0.0)
    pads = ((1, HOME.lat_deg, HOME.lon_deg), (2, lat, lon))
    for seen_at_takeoff in (True, False):
        v = Vehicle(1, HOME, pads=pads)
        up(v)
        _upload(v, [item(0, m.MAV_CMD_NAV_TAKEOFF, alt=0.8),
                    item(1, m.MAV_CMD_NAV_WAYPOINT, lat, lon, alt=2.0),
                    item(2, m.MAV_CMD_NAV_LAND, lat, lon)])  # fmt: skip
        v.arm()
        assert v.set_mode(Mode.MISSION) == m.MAV_RESULT_ACCEPTED
        v.tick(1.0, 1.0)
        assert answer_all(v, 7.0) == ["mon", "takeoff"]
        t, flown = 7.1, []
        below = [(1, 0, 0) if seen_at_takeoff else (-1, -100, -100)]  # what each sample sees
        while v.phase is not Phase.LANDED and t < 60.0:
            h_cm = round(v.position_m[2] * 100)
            v.on_state(_pad_state(t, h_cm, below[-1]), t)
            v.tick(t, t)
            asked = [a for a in answer_all(v, t + 0.5) if a != "battery?"]
            flown += asked
            if asked and asked[-1].startswith("go 0 -45 0 "):  # at the first search point
                below.append((2, -40, 0))  # there pad m2 is seen, 40 cm east of the drone
            elif asked:
                below.append((-1, -100, -100))
            t += 1.0
        assert v.phase is Phase.LANDED and flown[-1] == "land"
        if seen_at_takeoff:
            assert flown[-4].startswith("down 120")  # into the pad camera's window
            assert flown[-3].startswith("go 0 -45 0 ")  # the ring's first point: 0.45 m east
            assert flown[-2].startswith("go 0 0 80 ") and flown[-2].endswith(" m2")  # by the pad
            assert "Pad m2 not in view: searching" in v.statustexts
            assert v.position_m[:2] == pytest.approx((0.0, 2.0))
        else:
            assert flown[-2].startswith("down 120")
            assert "No pad m2 in view: landing here" in v.statustexts


def test_a_descent_that_ends_above_the_pad_cameras_window_comes_back_into_it() -> None:
    """A Tello's descent errs by up to 6 %: 4.4 m down to 1.0 m ended at 1.21 m in the field
    SITL, above the pad camera's 0.3-1.2 m window, and the ring search saw nothing and landed
    0.47 m off its pad. Measured above the window after its descent (here 1.25 m), it first
    comes down into it from the measured height, then finds the pad there and lands on it."""
    from planner.geo import enu_to_geo
    from tests.bridge_helpers import item

    lat, lon, _ = enu_to_geo(HOME, 0.0, 2.0, 0.0)
    v = Vehicle(1, HOME, pads=((1, HOME.lat_deg, HOME.lon_deg), (2, lat, lon)))
    up(v)
    _upload(v, [item(0, m.MAV_CMD_NAV_TAKEOFF, alt=0.8),
                item(1, m.MAV_CMD_NAV_WAYPOINT, lat, lon, alt=4.0),
                item(2, m.MAV_CMD_NAV_LAND, lat, lon)])  # fmt: skip
    v.arm()
    assert v.set_mode(Mode.MISSION) == m.MAV_RESULT_ACCEPTED
    v.tick(1.0, 1.0)
    assert answer_all(v, 7.0) == ["mon", "takeoff"]
    t, h_cm = 7.1, 80
    flown: list[str] = []
    while v.phase is not Phase.LANDED and t < 60.0:
        last = flown[-1] if flown else "takeoff"
        # The true height after each motion: the descent to 0.8 m ends short.
        h_cm = {"go 200 0 320 50": 400, "down 320": 125, "down 45": 80}.get(last, h_cm)
        below = {"takeoff": (1, 0, 0), "down 45": (2, 0, 0)}.get(last, (-1, -100, -100))
        v.on_state(_pad_state(t, h_cm, below), t)
        v.tick(t, t)
        flown += [a for a in answer_all(v, t + 0.5) if a != "battery?"]
        t += 1.0
    assert v.phase is Phase.LANDED
    assert flown[-4:-2] == ["down 320", "down 45"], flown
    assert flown[-2].startswith("go 0 0 80 ") and flown[-2].endswith(" m2") and flown[-1] == "land"


def test_pad_home_without_a_pad_map_re_centres_a_return_on_the_pad_seen() -> None:
    """PAD_HOME=1 and no pad map (a stand-alone bridge told only that a pad lies at home): a
    return comes down to 0.8 m, flies ``go 0 0 80 speed mN`` by whichever pad it sees, and
    lands; the estimate is home again. Seeing none, it lands where it is (no search)."""
    for seen in ((4, 12, -7), (-1, -100, -100)):
        v = Vehicle(1, HOME, params={"PAD_HOME": 1})
        up(v)
        v.arm()
        v.takeoff(1.5)
        t, sent, flew = 1.0, [], False
        while not (flew and v.phase is Phase.LANDED) and t < 40.0:
            h_cm = round(v.position_m[2] * 100) if flew else 0
            low = v.mode is Mode.RTL and v.phase is Phase.AIRBORNE and h_cm <= 110
            v.on_state(_pad_state(t, h_cm, seen if low else (-1, -100, -100)), t)
            v.tick(t, t)
            sent += [a for a in answer_all(v, t + 0.5) if a != "battery?"]
            flew = flew or v.phase is Phase.AIRBORNE
            if v.mode is Mode.HOLD and flew and h_cm >= 150:
                v.set_mode(int(Mode.RTL))
            t += 1.0
        assert sent[:2] == ["mon", "takeoff"] and sent[-1] == "land" and "down 70" in sent
        if seen[0] > 0:
            assert sent[-2].startswith("go 0 0 80 ") and sent[-2].endswith(" m4")
            assert v.position_m[:2] == (0.0, 0.0)
        else:
            assert sent[-2] == "down 70"  # no search: nothing says where a pad should be
            assert "No pad in view: landing here" in v.statustexts
