"""The bridge against the SITL on loopback, driven by a plain pymavlink ground station.

One SITL swarm (speed 20), one Tello transport, one bridge and one GCS per module. Vehicle 1
flies missions, vehicle 2 takes commands, vehicle 3's Tello stops answering at t = 30 s
(simulated) to show the link-loss state, vehicle 4 (on a half-empty battery) shows the
failsafes, vehicle 5 flies a planner-made mission, vehicle 6's second motion fails, vehicle 7
flies inside a geofence and returns to a rally point, vehicle 8 flies LOITER_TURNS, vehicle 9
takes a replay of QGC's connect and plan. Tests use disjoint vehicles so their order does not
matter.
"""

from __future__ import annotations

import math
from typing import Any

import pytest

from bridge import param_codec, protocol_version
from bridge.mavlink_dialect import mavlink as m
from bridge.params import PARAMS
from bridge.server import Bridge
from bridge.telemetry import CAPABILITIES
from planner.clock import sim_clock
from planner.geo import enu_to_geo
from planner.scenario import Origin
from sim.faults import FaultPlan
from tests import rig as sitl_rig
from tests.bridge_helpers import Gcs, raw_item
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback

HOME = Origin(39.9929, 116.3964, 45.0)
NAN = float("nan")


def geo(east: float, north: float) -> tuple[float, float]:
    lat, lon, _ = enu_to_geo(HOME, east, north, 0.0)
    return lat, lon


def _pad(drone: Any) -> tuple[float, float]:
    """Where the drone stood at the start: the SITL puts each on its own launch pad."""
    first = drone.trace[0]
    return first.x_m, first.y_m


def _pose(drone: Any) -> Any:
    """The drone's pose from its own pad (the bridge flies from there as home)."""
    px, py = _pad(drone)
    pose = drone.model.pose
    return pose._replace(x_m=pose.x_m - px, y_m=pose.y_m - py)


def _trace(drone: Any) -> list[Any]:
    px, py = _pad(drone)
    return [s._replace(x_m=s.x_m - px, y_m=s.y_m - py) for s in drone.trace]


@pytest.fixture(scope="module")
def rig(module_loopback: LoopbackBlock):
    clock = sim_clock(20.0)
    faults = (None, None, FaultPlan(link_loss_at_s=30.0), FaultPlan(battery_pct=50.0), None,
              FaultPlan(imu_error_on_motion=2), None, None, None)  # fmt: skip
    with (
        Gcs() as gcs,
        sitl_rig.sitl(clock, module_loopback.ip(11), n=9, faults=faults) as (tp, swarm),
        sitl_rig.bridge_over(clock, tp, swarm, [gcs.url_for_bridge]) as bridge,
    ):
        for sysid in range(1, 10):
            gcs.wait("HEARTBEAT", sysid=sysid)
        assert bridge.wait_for(lambda b: all(v.link_ok for v in b.vehicles), 10)
        yield gcs, swarm, bridge
        assert bridge.errors == 0, bridge.last_error


def test_px4_quadrotor_identity_and_autopilot_version(rig) -> None:
    gcs, _, _ = rig
    hb = gcs.wait("HEARTBEAT", sysid=1)
    assert (hb.type, hb.autopilot, hb.get_srcComponent()) == (2, 12, 1)
    assert hb.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    ack = gcs.command(1, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == m.MAV_RESULT_ACCEPTED and ack.target_system == 255
    av = gcs.wait("AUTOPILOT_VERSION", sysid=1)
    assert av.capabilities == CAPABILITIES and av.uid != 0
    assert gcs.command(1, m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == 0
    # PROTOCOL_VERSION (300) is in no pymavlink dialect this GCS has: it arrives as
    # UNKNOWN_300 and is decoded with the bridge's generated one-message dialect.
    decoder = protocol_version.dialect().MAVLink(None)
    for request in ((m.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1),
                    (m.MAV_CMD_REQUEST_MESSAGE, protocol_version.PROTOCOL_VERSION_ID)):  # fmt: skip
        assert gcs.command(1, *request).result == m.MAV_RESULT_ACCEPTED
        raw = gcs.wait("UNKNOWN_300")
        (pv,) = decoder.parse_buffer(bytearray(raw.get_msgbuf()))
        assert pv.get_srcSystem() == 1 and (pv.version, pv.min_version, pv.max_version) == (
            200, 200, 200)  # fmt: skip
    ack = gcs.command(1, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
    origin = gcs.wait("GPS_GLOBAL_ORIGIN", sysid=1)
    assert ack.result == 0 and origin.latitude == round(HOME.lat_deg * 1e7)
    ack = gcs.command(1, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)
    q = gcs.wait("ATTITUDE_QUATERNION", sysid=1)  # not streamed until asked for
    assert ack.result == 0 and abs(q.q1**2 + q.q2**2 + q.q3**2 + q.q4**2 - 1) < 1e-6
    assert gcs.command(1, m.MAV_CMD_REQUEST_MESSAGE, 435).result == m.MAV_RESULT_UNSUPPORTED
    assert gcs.command(1, 31999).result == m.MAV_RESULT_UNSUPPORTED
    ack = gcs.command(1, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_HOME_POSITION)
    home = gcs.wait("HOME_POSITION", sysid=1)
    assert ack.result == 0 and home.latitude == round(HOME.lat_deg * 1e7)
    gpi = gcs.wait("GLOBAL_POSITION_INT", sysid=1)
    assert gpi.lat != 0 and gpi.lon != 0
    st = gcs.wait("SYS_STATUS", sysid=1)
    assert st.onboard_control_sensors_health & m.MAV_SYS_STATUS_GEOFENCE
    assert st.onboard_control_sensors_health & m.MAV_SYS_STATUS_PREARM_CHECK
    assert gcs.wait("GPS_RAW_INT", sysid=1).fix_type == 3
    bat = gcs.wait("BATTERY_STATUS", sysid=1)
    assert 0 < bat.battery_remaining <= 100 and 3500 <= bat.voltages[0] <= 4350


def test_set_message_interval_stops_and_restores_a_stream(rig) -> None:
    gcs, _, _ = rig
    hp = m.MAVLINK_MSG_ID_HOME_POSITION
    assert gcs.command(3, m.MAV_CMD_SET_MESSAGE_INTERVAL, hp, -1).result == 0
    with pytest.raises(AssertionError):
        gcs.wait("HOME_POSITION", sysid=3, timeout_s=1.5)
    assert gcs.command(3, m.MAV_CMD_SET_MESSAGE_INTERVAL, hp, 0).result == 0
    gcs.wait("HOME_POSITION", sysid=3, timeout_s=3)
    assert gcs.command(3, m.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e6).result == 3


def test_parameters_list_read_set(rig) -> None:
    gcs, _, bridge = rig
    gcs.drain()
    gcs.mav.param_request_list_send(2, 0)
    seen: dict[int, Any] = {}
    while len(seen) < len(PARAMS):
        pv = gcs.wait("PARAM_VALUE", sysid=2)
        seen[pv.param_index] = pv
    assert {pv.param_count for pv in seen.values()} == {len(PARAMS)}
    assert seen[0].param_id == "SYSID_THISMAV" and param_codec.decode(seen[0].param_value, 6) == 2
    gcs.mav.param_set_send(2, 1, b"MPC_XY_CRUISE", 0.8, m.MAV_PARAM_TYPE_REAL32)
    pv = gcs.wait("PARAM_VALUE", lambda p: p.param_id == "MPC_XY_CRUISE", 2)
    assert pv.param_value == pytest.approx(0.8)
    with bridge.lock:
        assert bridge.vehicle(2).speed_mps() == pytest.approx(0.8)
    gcs.mav.param_request_read_send(2, 1, b"MIS_TAKEOFF_ALT", -1)
    pv = gcs.wait("PARAM_VALUE", lambda p: p.param_id == "MIS_TAKEOFF_ALT", 2)
    assert pv.param_value == pytest.approx(1.2)
    # An INT32 set bytewise (as PX4 clients do) takes; a C-cast one is refused with a reason.
    _set(gcs, 2, "BAT_RESERVE_PCT", 15)
    with bridge.lock:
        assert bridge.vehicle(2).table["BAT_RESERVE_PCT"] == 15
    gcs.mav.param_set_send(2, 1, b"BAT_RESERVE_PCT", 20.0, m.MAV_PARAM_TYPE_INT32)
    # The reason is 58 characters: two MAVLink 2 chunks sharing an id.
    first = gcs.wait("STATUSTEXT", lambda t: t.text.startswith("param refused"), 2)
    second = gcs.wait("STATUSTEXT", lambda t: t.id == first.id and t.chunk_seq == 1, 2)
    assert first.id != 0 and first.chunk_seq == 0
    assert first.text + second.text == "param refused: BAT_RESERVE_PCT=1101004800 is outside 0..90"
    with bridge.lock:
        assert bridge.vehicle(2).table["BAT_RESERVE_PCT"] == 15
    _set(gcs, 2, "BAT_RESERVE_PCT", 10)


def test_mission_protocol_edge_cases_over_the_wire(rig) -> None:
    gcs, _, _ = rig
    assert gcs.upload(3, []).type == m.MAV_MISSION_ACCEPTED  # count 0 = clear
    for mtype in (1, 2):
        gcs.mav.mission_request_list_send(3, 1, mtype)
        c = gcs.wait("MISSION_COUNT", lambda c, t=mtype: c.mission_type == t, 3)
        assert c.count == 0
    bad = [raw_item(0, m.MAV_CMD_NAV_TAKEOFF), raw_item(1, m.MAV_CMD_NAV_VTOL_TAKEOFF, frame=2)]
    assert gcs.upload(3, bad).type == m.MAV_MISSION_UNSUPPORTED
    text = gcs.wait("STATUSTEXT", lambda s: "VTOL_TAKEOFF" in s.text, 3)
    assert "item 1" in text.text
    far = [raw_item(0, m.MAV_CMD_NAV_WAYPOINT, *geo(40.0, 0.0), alt=2.0)]
    assert gcs.upload(3, far).type == m.MAV_MISSION_DENIED
    # Out of order, then a dropped item: the vehicle re-requests what it is missing.
    good = [raw_item(0, m.MAV_CMD_NAV_TAKEOFF, alt=1.0),
            raw_item(1, m.MAV_CMD_NAV_WAYPOINT, *geo(1.0, 1.0), alt=1.0)]  # fmt: skip
    gcs.mav.mission_count_send(3, 1, 2, 0)
    assert gcs.wait("MISSION_REQUEST_INT", sysid=3).seq == 0
    it = good[1]
    gcs.mav.mission_item_int_send(3, 1, 1, it.frame, it.command, 0, 1, 0, 0, 0, NAN,
                                  it.x, it.y, it.z, 0)  # fmt: skip
    assert gcs.wait("MISSION_REQUEST_INT", sysid=3).seq == 0  # out of order: re-request 0
    it = good[0]
    gcs.mav.mission_item_int_send(3, 1, 0, it.frame, it.command, 1, 1, 0, 0, 0, NAN,
                                  0, 0, it.z, 0)  # fmt: skip
    assert gcs.wait("MISSION_REQUEST_INT", sysid=3).seq == 1
    # "Drop" item 1: say nothing; the vehicle asks again.
    assert gcs.wait("MISSION_REQUEST_INT", sysid=3).seq == 1
    it = good[1]
    gcs.mav.mission_item_int_send(3, 1, 1, it.frame, it.command, 0, 1, 0, 0, 0, NAN,
                                  it.x, it.y, it.z, 0)  # fmt: skip
    assert gcs.wait("MISSION_ACK", sysid=3).type == m.MAV_MISSION_ACCEPTED
    assert [i.command for i in gcs.download(3)] == [22, 16]


def test_mission_flies_on_the_sitl_and_lands_at_home(rig) -> None:
    gcs, swarm, bridge = rig
    drone = swarm.drones[0]
    items = [
        raw_item(0, m.MAV_CMD_NAV_TAKEOFF, alt=1.5),
        raw_item(1, m.MAV_CMD_DO_SET_RELAY, frame=2, p1=0, p2=1),
        raw_item(2, m.MAV_CMD_NAV_WAYPOINT, *geo(1.0, 0.0), alt=1.5, p4=90.0),  # face east
        raw_item(3, m.MAV_CMD_NAV_LOITER_TIME, *geo(2.0, 3.0), alt=1.5, p1=40.0),
        raw_item(4, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=2),
    ]
    assert gcs.upload(1, items).type == m.MAV_MISSION_ACCEPTED
    assert gcs.command(1, m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    hb = gcs.wait("HEARTBEAT", lambda h: h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 1)
    assert hb.system_status == m.MAV_STATE_STANDBY
    assert gcs.command(1, m.MAV_CMD_DO_SET_MODE, 1, 4, 4).result == 0
    gcs.wait("HEARTBEAT", lambda h: h.custom_mode == (4 << 16 | 4 << 24), 1)
    gcs.wait("EXTENDED_SYS_STATE", lambda e: e.landed_state == 2, 1, timeout_s=10)
    reached: list[int] = []
    while len(reached) < 5:
        reached.append(gcs.wait("MISSION_ITEM_REACHED", sysid=1, timeout_s=20).seq)
    assert reached == [0, 1, 2, 3, 4]
    assert "cw 90" in [c.text for c in drone.record.motions()]  # legs after it: body frame
    gcs.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 1)
    gcs.wait("EXTENDED_SYS_STATE", lambda e: e.landed_state == 1, 1)
    # Ground truth from the SITL: on station at 1.5 m for the loiter time, lamp on, home.
    pose = _pose(drone)
    assert not drone.model.flying and math.hypot(pose.x_m, pose.y_m) < 0.3
    assert drone.model.lamp_on
    on_station = [s for s in _trace(drone)
                  if s.flying and math.hypot(s.x_m - 2.0, s.y_m - 3.0) < 0.3
                  and abs(s.height_m - 1.5) < 0.2]  # fmt: skip
    assert on_station and on_station[-1].time_s - on_station[0].time_s >= 40.0
    # A 40 s hover is longer than the Tello's 15 s auto-land: keep-alives filled the silence.
    airborne = [c.time_s for c in drone.record.received() if c.time_s > on_station[0].time_s
                and c.time_s < on_station[-1].time_s]  # fmt: skip
    gaps = [b - a for a, b in zip([on_station[0].time_s, *airborne],
                                  [*airborne, on_station[-1].time_s], strict=True)]  # fmt: skip
    assert max(gaps) < 15.0
    assert len(drone.record.motions("takeoff")) == 1 and len(drone.record.motions("land")) == 1


def test_commands_takeoff_before_arm_reposition_lamp_land(rig) -> None:
    gcs, swarm, bridge = rig
    drone = swarm.drones[1]
    cmd = gcs.command
    # QGC order: NAV_TAKEOFF first (p7 AMSL), then arm.
    assert cmd(2, m.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, NAN, NAN, NAN, HOME.alt_m + 1.6).result == 0
    gcs.wait("HEARTBEAT", lambda h: h.custom_mode == (4 << 16 | 2 << 24), 2)
    assert cmd(2, m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    gcs.wait("HEARTBEAT", lambda h: h.custom_mode == (4 << 16 | 3 << 24), 2, timeout_s=10)
    assert drone.model.flying and drone.model.pose.height_m == pytest.approx(1.6, abs=0.15)
    # A retried takeoff (lost ACK) is acknowledged again, never flown twice.
    again = (-1, 0, 0, NAN, NAN, NAN, HOME.alt_m + 1.6)
    assert cmd(2, m.MAV_CMD_NAV_TAKEOFF, *again, confirmation=1).result == 0
    assert len(drone.record.motions("takeoff")) == 1
    assert cmd(2, m.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == m.MAV_RESULT_DENIED
    assert cmd(2, m.MAV_CMD_DO_CHANGE_SPEED, 1, 0.7, -1).result == 0
    lat, lon = geo(-2.0, 1.5)
    assert cmd(2, m.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, lat, lon, HOME.alt_m + 1.2).result == 0
    assert bridge.wait_for(
        lambda b: (
            not b.vehicle(2).main_busy
            and math.hypot(b.vehicle(2).position_m[0] + 2.0, b.vehicle(2).position_m[1] - 1.5) < 0.3
        ),
        15,
    )
    # Telemetry tracks the estimate (about 4 cm per 40 degE7 here).
    gcs.wait("GLOBAL_POSITION_INT",
             lambda g: abs(g.lat - lat * 1e7) < 40 and abs(g.lon - lon * 1e7) < 40, 2)  # fmt: skip
    pose = _pose(drone)
    assert math.hypot(pose.x_m + 2.0, pose.y_m - 1.5) < 0.3 and abs(pose.height_m - 1.2) < 0.2
    # The lamp: IN_PROGRESS, then ACCEPTED once `EXT led` answers.
    gcs.mav.command_long_send(2, 1, m.MAV_CMD_DO_SET_RELAY, 0, 0, 1, 0, 0, 0, 0, 0)
    first = gcs.wait("COMMAND_ACK", lambda a: a.command == m.MAV_CMD_DO_SET_RELAY, 2)
    final = gcs.wait("COMMAND_ACK", lambda a: a.command == m.MAV_CMD_DO_SET_RELAY, 2)
    assert (first.result, final.result) == (m.MAV_RESULT_IN_PROGRESS, m.MAV_RESULT_ACCEPTED)
    assert drone.model.lamp_on
    gcs.mav.param_set_send(2, 1, b"LAMP_ON", 0, m.MAV_PARAM_TYPE_INT32)
    assert swarm.wait_for(lambda: not drone.model.lamp_on, 5)
    assert cmd(2, m.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN).result == 0
    gcs.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 2)
    assert not drone.model.flying
    assert math.hypot(_pose(drone).x_m + 2.0, _pose(drone).y_m - 1.5) < 0.3


def test_timesync_answered_and_ftp_nakked_at_once(rig) -> None:
    gcs, _, _ = rig
    gcs.drain()
    gcs.mav.timesync_send(0, 123456789)
    ts = gcs.wait("TIMESYNC", lambda t: t.ts1 == 123456789, 2, timeout_s=5)
    assert ts.tc1 > 0  # the vehicle's clock in ns
    # MAVProxy's first FTP request at connect: open @PARAM/param.pck read-only (opcode 4).
    name = b"@PARAM/param.pck"
    req = bytes([5, 0, 0, 4, len(name), 0, 0, 0, 0, 0, 0, 0]) + name
    gcs.mav.file_transfer_protocol_send(0, 2, 1, list(req.ljust(251, b"\x00")))
    nak = gcs.wait("FILE_TRANSFER_PROTOCOL", sysid=2, timeout_s=5)
    p = bytes(nak.payload)
    assert (p[0] | p[1] << 8, p[3], p[4], p[5], p[12]) == (6, 129, 1, 4, 10)  # NAK FileNotFound
    assert nak.target_system == gcs.mav.srcSystem


def test_link_loss_shows_critical_and_statustext(rig) -> None:
    gcs, _, _ = rig
    assert gcs.said(3, "Tello link lost")
    hb = gcs.wait("HEARTBEAT", sysid=3)
    assert hb.system_status == m.MAV_STATE_CRITICAL
    # On its pad, disarmed, the vehicle streams its heartbeat alone once a SYS_STATUS told
    # the loss (docs/bridge.md#a-vehicle-whose-tello-is-not-heard): ask for one.
    gcs.command(3, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_SYS_STATUS)
    st = gcs.wait("SYS_STATUS", sysid=3)
    assert not st.onboard_control_sensors_health & m.MAV_SYS_STATUS_PREARM_CHECK
    assert gcs.command(3, m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_DENIED
    assert gcs.command(3, m.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7).result == m.MAV_RESULT_DENIED
    assert gcs.said(3, "Takeoff refused: no Tello link")


def _set(gcs: Gcs, sysid: int, name: str, value: float) -> None:
    gcs.drain()
    ptype = next(p.ptype for p in PARAMS if p.name == name)
    gcs.mav.param_set_send(sysid, 1, name.encode(), param_codec.encode(value, ptype), ptype)
    gcs.wait("PARAM_VALUE",
             lambda p: p.param_id == name and param_codec.decode(p.param_value, ptype) == value,
             sysid)  # fmt: skip


def _fly_out(gcs: Gcs, sysid: int, east: float, north: float, bridge: Bridge) -> None:
    # MAVSDK order: arm, then NAV_TAKEOFF with NaN (MIS_TAKEOFF_ALT).
    assert gcs.command(sysid, m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert gcs.command(sysid, m.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7).result == 0
    assert bridge.wait_for(lambda b: b.vehicle(sysid).phase.value == "airborne"
                           and not b.vehicle(sysid).main_busy, 15)  # fmt: skip
    lat, lon = geo(east, north)
    ack = gcs.command(sysid, m.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, lat, lon, NAN)
    assert ack.result == 0
    assert bridge.wait_for(lambda b: not b.vehicle(sysid).main_busy
                           and b.vehicle(sysid).position_m[0] == pytest.approx(east, abs=0.3),
                           15)  # fmt: skip


def test_failsafes_battery_reserve_and_gcs_loss_return_home(rig) -> None:
    gcs, swarm, bridge = rig
    drone = swarm.drones[3]
    _fly_out(gcs, 4, 3.0, 0.0, bridge)
    assert drone.model.flying
    _set(gcs, 4, "BAT_RESERVE_PCT", 60)  # the drone has about 50 %
    assert gcs.said(4, "at reserve: returning")
    gcs.wait("HEARTBEAT", lambda h: h.custom_mode == (4 << 16 | 5 << 24), 4)
    gcs.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 4,
             timeout_s=20)  # fmt: skip
    pose = _pose(drone)
    assert not drone.model.flying and math.hypot(pose.x_m, pose.y_m) < 0.3

    _set(gcs, 4, "BAT_RESERVE_PCT", 20)
    _set(gcs, 4, "COM_DL_LOSS_T", 1.0)
    _fly_out(gcs, 4, 0.0, 2.5, bridge)
    gcs.heartbeat()  # a GCS is seen ... and then falls silent
    assert gcs.said(4, "GCS link lost: holding")
    assert gcs.said(4, "GCS link still lost: returning")
    gcs.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 4,
             timeout_s=20)  # fmt: skip
    _set(gcs, 4, "COM_DL_LOSS_T", 10.0)
    pose = _pose(drone)
    assert not drone.model.flying and math.hypot(pose.x_m, pose.y_m) < 0.3


def test_every_command_is_acknowledged(rig) -> None:
    """On a landed vehicle: each command the bridge knows gets its result, the rest UNSUPPORTED."""
    gcs, _, _ = rig
    c = m
    expect = [
        ((c.MAV_CMD_REQUEST_MESSAGE, c.MAVLINK_MSG_ID_EXTENDED_SYS_STATE), 0),
        ((c.MAV_CMD_REQUEST_MESSAGE, 435), 3),  # AVAILABLE_MODES: not offered
        ((c.MAV_CMD_GET_HOME_POSITION,), 0),
        ((c.MAV_CMD_SET_MESSAGE_INTERVAL, c.MAVLINK_MSG_ID_VFR_HUD, 500000), 0),
        ((c.MAV_CMD_DO_CHANGE_SPEED, 1, 0.6, -1), 0),
        ((c.MAV_CMD_DO_SET_MODE, 1, 4, 3), 0),  # Hold
        ((c.MAV_CMD_DO_SET_MODE, 1, 2, 0), 2),  # Altitude: not on a Tello
        ((c.MAV_CMD_DO_SET_MODE, 0, 4, 3), 2),  # no custom-mode flag
        ((c.MAV_CMD_NAV_LAND,), 0),
        ((c.MAV_CMD_NAV_RETURN_TO_LAUNCH,), 0),
        ((c.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, NAN, NAN, NAN), 2),  # on the ground
        ((c.MAV_CMD_DO_SET_RELAY, 3, 1), 2),  # only relay 0
        ((c.MAV_CMD_ILLUMINATOR_ON_OFF, 1), 5),  # IN_PROGRESS until `EXT led` answers
        ((c.MAV_CMD_DO_SET_RELAY, 0, 0), 5),
        ((c.MAV_CMD_COMPONENT_ARM_DISARM, 0), 0),  # disarm when disarmed
        ((c.MAV_CMD_DO_SET_MISSION_CURRENT, 0), 0),
        ((c.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1), 0),
        ((c.MAV_CMD_DO_SET_SERVO, 1, 1500), 3),
        ((c.MAV_CMD_PREFLIGHT_CALIBRATION, 1), 3),
    ]
    for (command, *params), result in expect:
        ack = gcs.command(1, command, *params)
        assert (ack.result, ack.target_system, ack.get_srcComponent()) == (result, 255, 1), command
    # COMMAND_INT too: ARM accepted (on the ground it only means "ready"), then disarm.
    gcs.drain()
    gcs.mav.command_int_send(1, 1, 6, c.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 1, 0, 0, 0, 0, 0, 0)
    assert gcs.wait("COMMAND_ACK", lambda a: a.command == 400, 1).result == 0
    gcs.wait("HEARTBEAT", lambda h: h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 1)
    assert gcs.command(1, c.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == 0
    gcs.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 1)


def test_set_mode_message_set_current_and_ping(rig) -> None:
    gcs, _, bridge = rig
    items = [raw_item(0, m.MAV_CMD_NAV_TAKEOFF, alt=1.0),
             raw_item(1, m.MAV_CMD_NAV_WAYPOINT, *geo(1.0, 0.0), alt=1.0),
             raw_item(2, m.MAV_CMD_NAV_LAND, frame=m.MAV_FRAME_MISSION)]  # fmt: skip
    assert gcs.upload(3, items).type == m.MAV_MISSION_ACCEPTED
    # QGC's PX4 path: SET_MODE, no ACK, success seen in the heartbeat.
    gcs.mav.set_mode_send(3, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4 << 16 | 6 << 24)
    gcs.wait("HEARTBEAT", lambda h: h.custom_mode == (4 << 16 | 6 << 24), 3)
    gcs.mav.set_mode_send(3, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4 << 16 | 3 << 24)
    gcs.wait("HEARTBEAT", lambda h: h.custom_mode == (4 << 16 | 3 << 24), 3)
    # Set current, both ways; MISSION_CURRENT says so.
    assert gcs.command(3, m.MAV_CMD_DO_SET_MISSION_CURRENT, 2).result == 0
    gcs.wait("MISSION_CURRENT", lambda mc: mc.seq == 2 and mc.total == 3, 3)
    gcs.mav.mission_set_current_send(3, 1, 1)
    gcs.wait("MISSION_CURRENT", lambda mc: mc.seq == 1, 3)
    assert gcs.command(3, m.MAV_CMD_DO_SET_MISSION_CURRENT, 7).result == m.MAV_RESULT_DENIED
    gcs.mav.ping_send(123456, 42, 0, 0)
    pong = gcs.wait("PING", lambda p: p.seq == 42, 3)
    assert (pong.time_usec, pong.target_system, pong.target_component) == (123456, 255, 190)
    gcs.mav.mission_clear_all_send(3, 1, 0)
    assert gcs.wait("MISSION_ACK", sysid=3).type == m.MAV_MISSION_ACCEPTED
    with bridge.lock:
        assert bridge.vehicle(3).mission.items == ()


def test_planner_mission_flies_to_the_end(rig) -> None:
    """The items `skylamp run` uploads (planner.mission) fly as planned on the SITL."""
    from planner.build import build_plan
    from planner.mission import mission_items
    from planner.scenario import load_scenario

    gcs, swarm, bridge = rig
    drone = swarm.drones[4]
    gcs.beating = True  # a GCS was seen (the failsafe test): keep it alive now
    plan = build_plan(load_scenario("planner/examples/sparse-two-groups.json"))
    items = mission_items(plan, 1)
    station = next(st for st in plan.stations if any(so.uav == 1 for so in st.sorties))
    sent = [m.MAVLink_mission_item_int_message(
        5, 1, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,
        it.param3, it.param4, round(it.x_lat * 1e7), round(it.y_lon * 1e7), it.z_alt, 0)
        for it in items]  # fmt: skip
    assert gcs.upload(5, sent).type == m.MAV_MISSION_ACCEPTED
    assert gcs.command(5, m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert gcs.command(5, m.MAV_CMD_MISSION_START, 0, 0).result == 0
    last = len(items) - 1
    gcs.wait("MISSION_ITEM_REACHED", lambda r: r.seq == last, 5, timeout_s=40)
    assert gcs.said(5, "Mission complete")
    gcs.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 5)
    (x, y), h = station.center, station.altitude_m
    lit = [s for s in _trace(drone) if s.lamp_on and s.flying
           and math.hypot(s.x_m - x, s.y_m - y) < 0.3 and abs(s.height_m - h) < 0.2]  # fmt: skip
    light_s = next(so for so in station.sorties if so.uav == 1).light_s
    assert lit and lit[-1].time_s - lit[0].time_s >= light_s - 1.0
    pose = _pose(drone)
    assert not drone.model.flying and not drone.model.lamp_on
    assert math.hypot(pose.x_m, pose.y_m) < 0.3


def test_a_tello_error_reply_is_a_statustext_and_no_vision_positioning_lands(rig) -> None:
    # "No valid imu" is the Tello's answer without vision positioning: it drifts and refuses
    # every move, so the vehicle says so and lands where it is (docs/tello-field.md#positioning).
    gcs, swarm, bridge = rig
    drone = swarm.drones[5]
    items = [raw_item(0, m.MAV_CMD_NAV_TAKEOFF, alt=0.8),
             raw_item(1, m.MAV_CMD_NAV_WAYPOINT, *geo(2.0, 0.0), alt=0.8),
             raw_item(2, m.MAV_CMD_NAV_LAND, frame=m.MAV_FRAME_MISSION)]  # fmt: skip
    assert gcs.upload(6, items).type == m.MAV_MISSION_ACCEPTED
    assert gcs.command(6, m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert gcs.command(6, m.MAV_CMD_DO_SET_MODE, 1, 4, 4).result == 0
    assert gcs.said(6, "Tello: error No valid imu")  # the SITL's reply to the 2nd motion
    assert gcs.said(6, "No vision positioning: landing here")
    gcs.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 6)
    assert not drone.model.flying
    assert [c.text for c in drone.record.motions()] == ["takeoff", "land"]  # no move ran


def test_geofence_and_rally_over_the_wire_a_breach_returns_to_the_rally_point(rig) -> None:
    gcs, swarm, bridge = rig
    drone = swarm.drones[6]
    fence_type, rally_type = m.MAV_MISSION_TYPE_FENCE, m.MAV_MISSION_TYPE_RALLY
    square = [(-1.0, -1.0), (4.0, -1.0), (4.0, 3.0), (-1.0, 3.0)]
    fence = [
        raw_item(k, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, *geo(*v), alt=0.0,
                 frame=m.MAV_FRAME_GLOBAL, p1=4, mission_type=fence_type)
        for k, v in enumerate(square)
    ]  # fmt: skip
    assert gcs.upload(7, fence, fence_type).type == m.MAV_MISSION_ACCEPTED
    rally = [raw_item(0, m.MAV_CMD_NAV_RALLY_POINT, *geo(2.5, 1.5), mission_type=rally_type)]
    assert gcs.upload(7, rally, rally_type).type == m.MAV_MISSION_ACCEPTED
    gcs.mav.mission_request_list_send(7, 1, fence_type)
    assert gcs.wait("MISSION_COUNT", lambda c: c.mission_type == fence_type, 7).count == 4
    # A mission with a leg out of the fence is refused, naming the item.
    out = [raw_item(0, m.MAV_CMD_NAV_TAKEOFF, alt=1.5),
           raw_item(1, m.MAV_CMD_NAV_WAYPOINT, *geo(6.0, 0.0), alt=1.5)]  # fmt: skip
    assert gcs.upload(7, out).type == m.MAV_MISSION_DENIED
    assert gcs.said(7, "Mission rejected: item 1: leg from home leaves inclusion polygon")
    cmd = gcs.command
    assert cmd(7, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 1.5).result == 0
    assert cmd(7, m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    gcs.wait("HEARTBEAT", lambda h: h.custom_mode == (4 << 16 | 3 << 24), 7, timeout_s=10)
    lat, lon = geo(-3.0, 0.0)
    assert cmd(7, m.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, lat, lon, NAN).result == 2
    assert gcs.said(7, "Reposition refused: leaves inclusion polygon")
    lat, lon = geo(3.0, 0.0)
    assert cmd(7, m.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, lat, lon, NAN).result == 0
    assert bridge.wait_for(lambda b: not b.vehicle(7).main_busy
                           and abs(b.vehicle(7).position_m[0] - 3.0) < 0.3, 15)  # fmt: skip
    # Return on a breach, then lower the ceiling under the drone: it breaches the fence.
    _set(gcs, 7, "GF_ACTION", 3)
    _set(gcs, 7, "GF_MAX_VER_DIST", 1.0)
    assert gcs.said(7, "Geofence breached: 1.5 m up, limit 1 m; returning")
    gcs.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 7, 20)
    # The SITL's truth: landed at the rally point (1.6 m away; home is 3 m away), and
    # never outside the fence on the way.
    pose = _pose(drone)
    assert not drone.model.flying and math.hypot(pose.x_m - 2.5, pose.y_m - 1.5) < 0.3
    assert all(-1.0 < s.x_m < 4.0 and -1.0 < s.y_m < 3.0 for s in _trace(drone))


def test_loiter_turns_flies_the_circle_with_curves(rig) -> None:
    gcs, swarm, bridge = rig
    drone = swarm.drones[7]
    centre, radius, turns = (2.0, 1.0), 1.0, 2
    items = [
        raw_item(0, m.MAV_CMD_NAV_TAKEOFF, alt=1.2),
        # Negative radius: anticlockwise seen from above (MAVLink's LOITER_TURNS param3).
        raw_item(1, m.MAV_CMD_NAV_LOITER_TURNS, *geo(*centre), alt=1.2, p1=turns, p3=-radius),
        raw_item(2, m.MAV_CMD_NAV_LAND, frame=2),
    ]
    assert gcs.upload(8, items).type == m.MAV_MISSION_ACCEPTED
    assert gcs.command(8, m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert gcs.command(8, m.MAV_CMD_MISSION_START, 0, 0).result == 0
    gcs.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 8, 60)
    curves = [c for c in drone.record.motions() if c.text.startswith("curve")]
    assert len(curves) == 2 * turns and all(c.completed for c in curves)
    # The SITL's truth: while the curves flew, the drone stayed on the circle, and the angle
    # it swept round the centre adds up to two turns anticlockwise.
    start, end = curves[0].time_s, curves[-1].reply_s
    assert end is not None
    path = [s for s in _trace(drone) if start <= s.time_s <= end]
    assert len(path) > 50
    assert all(abs(math.dist((s.x_m, s.y_m), centre) - radius) < 0.15 for s in path)
    angles = [math.atan2(s.y_m - centre[1], s.x_m - centre[0]) for s in path]
    steps = zip(angles, angles[1:], strict=False)
    swept = sum((b - a + math.pi) % (2 * math.pi) - math.pi for a, b in steps)
    assert swept == pytest.approx(2 * math.pi * turns, abs=0.3)
    assert all(abs(s.height_m - 1.2) < 0.15 for s in path)


def test_qgc_replay_connect_then_fly_a_plan_with_fence_rally_jump_and_pause(rig) -> None:
    """What QGC's PX4 support sends, in its order (docs/mavlink-vehicle.md#connect-sequence),
    from pymavlink: the connect requests, the parameter load, the three downloads, a plan
    upload (mission, fence, rally), Mission by SET_MODE then arm, a pause and a resume."""
    gcs, swarm, bridge = rig
    drone, v = swarm.drones[8], 9
    gcs.beating = True  # QGC's own 1 Hz heartbeat (255/190)
    try:
        # Connect: AUTOPILOT_VERSION, then what a PX4 has and this vehicle does not.
        assert gcs.command(v, m.MAV_CMD_REQUEST_MESSAGE, 148).result == m.MAV_RESULT_ACCEPTED
        caps = gcs.wait("AUTOPILOT_VERSION", sysid=v).capabilities
        names = ("MISSION_FENCE", "MISSION_RALLY", "MISSION_INT", "MAVLINK2")
        need = sum(getattr(m, f"MAV_PROTOCOL_CAPABILITY_{name}") for name in names)
        assert caps & need == need
        for request in ((435, 0), (397, 0)):  # AVAILABLE_MODES, COMPONENT_METADATA
            assert gcs.command(v, m.MAV_CMD_REQUEST_MESSAGE, *request).result == 3
        # Parameters: the hash check goes unanswered, then the whole list from component 1.
        gcs.drain()
        gcs.mav.param_request_read_send(v, 1, b"_HASH_CHECK", -1)
        gcs.mav.param_request_list_send(v, 0)
        seen: dict[str, float | None] = {}
        while len(seen) < len(PARAMS):
            pv = gcs.wait("PARAM_VALUE", sysid=v)
            assert pv.get_srcComponent() == 1 and pv.param_id != "_HASH_CHECK"
            seen[pv.param_id] = param_codec.decode(pv.param_value, pv.param_type)
        # What QGC's PX4 plugin reads: no RC (joystick only), the speed limit, the circle fence.
        assert seen["COM_RC_IN_MODE"] == 1 and seen["MPC_XY_VEL_MAX"] == pytest.approx(1.0)
        fence_m = seen["GF_MAX_HOR_DIST"]
        assert seen["MAV_SYS_ID"] == v and fence_m is not None and fence_m > 0
        # Downloads: mission, then fence and rally (the capability bits say they exist).
        for mtype in (0, 1, 2):
            gcs.mav.mission_request_list_send(v, 1, mtype)
            count = gcs.wait("MISSION_COUNT", lambda c, t=mtype: c.mission_type == t, v)
            assert count.count == 0
        # The plan: QGC drops its home item for PX4, puts frame 3 in MISSION_ITEM_INT, and
        # numbers DO_JUMP's target without the home item.
        plan = [
            raw_item(0, m.MAV_CMD_NAV_TAKEOFF, alt=1.2, frame=3),
            raw_item(1, m.MAV_CMD_NAV_WAYPOINT, *geo(1.5, 0.0), alt=1.2, frame=3, p4=NAN),
            raw_item(2, m.MAV_CMD_NAV_WAYPOINT, *geo(1.5, 1.5), alt=1.2, frame=3, p4=NAN),
            raw_item(3, m.MAV_CMD_DO_JUMP, frame=2, p1=1, p2=1),
            raw_item(4, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=2),
        ]
        fence_type, rally_type = m.MAV_MISSION_TYPE_FENCE, m.MAV_MISSION_TYPE_RALLY
        square = [(-1.0, -1.0), (3.0, -1.0), (3.0, 3.0), (-1.0, 3.0)]
        fence = [raw_item(k, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, *geo(*p), alt=0.0,
                          frame=0, p1=4, mission_type=fence_type)
                 for k, p in enumerate(square)]  # fmt: skip
        rally = [raw_item(0, m.MAV_CMD_NAV_RALLY_POINT, *geo(1.0, 1.0), alt=1.2, frame=3,
                          mission_type=rally_type)]  # fmt: skip
        assert gcs.upload(v, plan).type == m.MAV_MISSION_ACCEPTED
        assert gcs.upload(v, fence, fence_type).type == m.MAV_MISSION_ACCEPTED
        assert gcs.upload(v, rally, rally_type).type == m.MAV_MISSION_ACCEPTED
        # Start: SET_MODE AUTO_MISSION (no ACK: QGC watches the heartbeat), then arm.
        mission_mode, hold_mode = 4 << 16 | 4 << 24, 4 << 16 | 3 << 24
        gcs.mav.set_mode_send(v, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mission_mode)
        gcs.wait("HEARTBEAT", lambda h: h.custom_mode == mission_mode, v)
        assert gcs.command(v, m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        reached = [gcs.wait("MISSION_ITEM_REACHED", sysid=v, timeout_s=20).seq for _ in range(2)]
        # Pause as QGC does (DO_REPOSITION "here", change mode): Hold; then resume.
        pause = (-1, m.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN, NAN, NAN, NAN)
        assert gcs.command(v, m.MAV_CMD_DO_REPOSITION, *pause).result == 0
        gcs.wait("HEARTBEAT", lambda h: h.custom_mode == hold_mode, v)
        gcs.mav.set_mode_send(v, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mission_mode)
        gcs.wait("HEARTBEAT", lambda h: h.custom_mode == mission_mode, v)
        while 4 not in reached:
            reached.append(gcs.wait("MISSION_ITEM_REACHED", sysid=v, timeout_s=20).seq)
        gcs.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, v, 20)
        # A QGC connecting now downloads the fence (and rally) it finds: as uploaded.
        gcs.mav.mission_request_list_send(v, 1, fence_type)
        assert gcs.wait("MISSION_COUNT", lambda c: c.mission_type == fence_type, v).count == 4
        for seq, sent in enumerate(fence):
            gcs.mav.mission_request_int_send(v, 1, seq, fence_type)
            got = gcs.wait("MISSION_ITEM_INT", lambda i, s=seq: i.seq == s, v)
            assert (got.command, got.frame, got.x, got.y, got.param1, got.mission_type) == (
                sent.command, sent.frame, sent.x, sent.y, sent.param1, fence_type)  # fmt: skip
        gcs.mav.mission_ack_send(v, 1, 0, fence_type)
    finally:
        gcs.beating = False
    assert reached == [0, 1, 2, 1, 2, 4]  # the jump flew items 1 and 2 once more
    # The SITL's truth: both waypoints reached, never outside the fence, and the return
    # landed at the rally point (0.7 m from the last waypoint; home is 2.1 m away).
    path = _trace(drone)
    for east, north in ((1.5, 0.0), (1.5, 1.5)):
        assert any(math.hypot(s.x_m - east, s.y_m - north) < 0.3 for s in path if s.flying)
    assert all(-1.0 < s.x_m < 3.0 and -1.0 < s.y_m < 3.0 for s in path)
    pose = _pose(drone)
    assert not drone.model.flying and math.hypot(pose.x_m - 1.0, pose.y_m - 1.0) < 0.3
