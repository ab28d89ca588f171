"""Geofence and rally points (sans-I/O): the geometry, the FENCE/RALLY uploads, the leg checks
and the breach action, fed messages and state packets by hand."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from bridge import param_codec
from bridge.geofence import Circle, Fence, Polygon
from bridge.mavlink_dialect import mavlink as m
from bridge.mission import MissionLimits, MissionServer
from bridge.state import TelloState, parse_state
from bridge.tello_protocol import Reply, ReplyKind
from bridge.vehicle import Mode, Phase, Vehicle
from planner.geo import enu_to_geo
from planner.scenario import Origin
from tests.bridge_helpers import from_gcs, item

pytestmark = pytest.mark.core

HOME = Origin(39.9929, 116.3964, 45.0)
FENCE, RALLY = m.MAV_MISSION_TYPE_FENCE, m.MAV_MISSION_TYPE_RALLY
OK = Reply(ReplyKind.OK, "ok")
# An L-shaped (concave) inclusion polygon: 0..6 m east by 0..2 m north, plus 0..2 east by
# 2..6 north. The leg from (5, 1) to (1, 5) cuts the missing corner.
L_SHAPE = ((-1.0, -1.0), (6.0, -1.0), (6.0, 2.0), (2.0, 2.0), (2.0, 6.0), (-1.0, 6.0))


def geo(east: float, north: float) -> tuple[float, float]:
    lat, lon, _ = enu_to_geo(HOME, east, north, 0.0)
    return lat, lon


def polygon_items(vertices, command=m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, first=0):
    return [
        item(first + k, command, *geo(*v), alt=0.0, frame=m.MAV_FRAME_GLOBAL, p1=len(vertices),
             mission_type=FENCE)
        for k, v in enumerate(vertices)
    ]  # fmt: skip


def circle_item(seq, centre, radius, inclusion=True):
    command = (
        m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if inclusion else m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    )
    return item(seq, command, *geo(*centre), alt=0.0, frame=m.MAV_FRAME_GLOBAL, p1=radius,
                mission_type=FENCE)  # fmt: skip


def rally_item(seq, point):
    return item(seq, m.MAV_CMD_NAV_RALLY_POINT, *geo(*point), alt=1.0, mission_type=RALLY)


def upload(handle, items, mtype=0):
    """Feed a whole upload to ``handle`` (a server's or a vehicle's); return every reply."""
    outs = list(handle(from_gcs(m.MAVLink_mission_count_message(1, 1, len(items), mtype))))
    for it in items:
        outs += handle(it)
    return outs


def result(outs) -> int:
    (ack,) = [o.msg for o in outs if o.msg.get_type() == "MISSION_ACK"]
    return int(ack.type)


def texts(outs) -> list[str]:
    return [o.msg.text for o in outs if o.msg.get_type() == "STATUSTEXT"]


def test_geometry_follows_px4_inside_every_inclusion_outside_every_exclusion() -> None:
    poly = Polygon(L_SHAPE, True, 0)
    assert poly.contains((5.0, 1.0)) and poly.contains((1.0, 5.0))
    assert not poly.contains((4.0, 4.0))  # the missing corner
    assert poly.leg_ok((5.0, 1.0), (1.0, 1.0)) and poly.leg_ok((1.0, 1.0), (1.0, 5.0))
    assert not poly.leg_ok((5.0, 1.0), (1.0, 5.0))  # both ends inside, the leg is not
    hole = Circle((3.0, 0.0), 1.0, False, 6)
    assert not hole.leg_ok((0.0, 0.0), (5.0, 0.0))  # passes through the hole
    assert hole.leg_ok((0.0, 0.0), (5.0, 3.0))
    fence = Fence((poly, hole))
    assert fence.why_outside((3.0, 0.5)) == "inside exclusion circle (item 6)"
    assert fence.why_outside((4.0, 4.0)) == "outside inclusion polygon (items 0..5)"
    assert fence.why_leg((5.0, 1.0), (1.0, 5.0)) == "leaves inclusion polygon (items 0..5)"
    assert fence.why_leg((5.0, 1.5), (0.0, 1.5)) is None


def test_fence_and_rally_upload_download_and_refusals_name_the_item() -> None:
    s = MissionServer(MissionLimits(home=HOME))

    def handle(msg):
        return s.handle(msg, 0.0)

    fence = [*polygon_items(L_SHAPE), circle_item(6, (3.0, 0.0), 0.5, inclusion=False)]
    outs = upload(handle, fence, FENCE)
    assert result(outs) == m.MAV_MISSION_ACCEPTED and len(s.fence.zones) == 2
    # Downloaded back exactly, with the mission type echoed.
    (c,) = handle(from_gcs(m.MAVLink_mission_request_list_message(1, 1, FENCE)))
    assert c.msg.count == 7 and c.msg.mission_type == FENCE
    (back,) = handle(from_gcs(m.MAVLink_mission_request_int_message(1, 1, 6, FENCE)))
    sent = fence[6]
    assert (back.msg.command, back.msg.x, back.msg.y, back.msg.param1, back.msg.mission_type) == (
        sent.command, sent.x, sent.y, sent.param1, FENCE)  # fmt: skip
    # A mission whose leg cuts the missing corner is refused, naming the item and the zone.
    mission = [
        item(0, m.MAV_CMD_NAV_TAKEOFF, alt=1.0),
        item(1, m.MAV_CMD_NAV_WAYPOINT, *geo(5.0, 1.5), alt=1.0),
        item(2, m.MAV_CMD_NAV_WAYPOINT, *geo(1.0, 5.0), alt=1.0),
    ]
    outs = upload(handle, mission)
    assert result(outs) == m.MAV_MISSION_DENIED and s.items == ()
    assert texts(outs) == [
        "Mission rejected: item 2: leg from item 1 leaves inclusion polygon (items 0..5)"
    ]
    # The first leg starts at home: home -> (5, 0) goes through the exclusion circle.
    outs = upload(handle, [mission[0], item(1, m.MAV_CMD_NAV_WAYPOINT, *geo(5.0, 0.0), alt=1.0)])
    want = "Mission rejected: item 1: leg from home enters exclusion circle (item 6)"
    assert texts(outs) == [want]
    # A LOITER_TURNS circle must fit: the polygon round it is checked leg by leg.
    for radius, want in ((1.0, m.MAV_MISSION_ACCEPTED), (2.0, m.MAV_MISSION_DENIED)):
        circle = item(1, m.MAV_CMD_NAV_LOITER_TURNS, *geo(0.5, 4.0), alt=1.0, p1=1, p3=radius)
        outs = upload(handle, [mission[0], circle])
        assert result(outs) == want
    assert texts(outs) == [
        "Mission rejected: item 1: leg from item 1 leaves inclusion polygon (items 0..5)"
    ]
    # Rally points must lie inside the fence.
    outs = upload(handle, [rally_item(0, (1.0, 4.0)), rally_item(1, (4.0, 4.0))], RALLY)
    assert result(outs) == m.MAV_MISSION_DENIED
    assert texts(outs) == [
        "Rally rejected: item 1: rally point outside inclusion polygon (items 0..5)"
    ]
    assert result(upload(handle, [rally_item(0, (1.0, 4.0))], RALLY)) == m.MAV_MISSION_ACCEPTED
    assert s.rally == (pytest.approx((1.0, 4.0), abs=0.01),)
    # A fence that leaves home outside is refused; a polygon cut short too. The old one stays.
    outs = upload(handle, [circle_item(0, (10.0, 10.0), 3.0)], FENCE)
    assert result(outs) == m.MAV_MISSION_DENIED and "does not hold home" in texts(outs)[0]
    outs = upload(handle, polygon_items(L_SHAPE)[:4], FENCE)
    assert result(outs) == m.MAV_MISSION_INVALID and "cut short" in texts(outs)[0]
    assert len(s.fence.zones) == 2
    # A mission item is no fence item, and a fence needs a global frame.
    outs = upload(handle, [item(0, m.MAV_CMD_NAV_WAYPOINT, mission_type=FENCE)], FENCE)
    assert result(outs) == m.MAV_MISSION_UNSUPPORTED
    # Clearing ALL clears all three stores.
    (ack, _) = handle(from_gcs(m.MAVLink_mission_clear_all_message(1, 1, m.MAV_MISSION_TYPE_ALL)))
    assert ack.msg.type == m.MAV_MISSION_ACCEPTED and s.fence.zones == () and s.rally == ()


def state(t: float, h_cm: int = 100) -> TelloState:
    return parse_state(f"pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;h:{h_cm};bat:90;", t)


def fly(v: Vehicle, t: float, seconds: int) -> tuple[float, list[str]]:
    """Run the vehicle ``seconds`` simulated seconds, answering every SDK string ``ok``."""
    sent: list[str] = []
    for _ in range(seconds):
        t += 1.0
        v.on_state(state(t), t)
        v.tick(t, t)
        for req in v.take_sdk():
            sent.append(req.text)
            v.on_reply(req.token, OK, t)
        v.advance(t)
    return t, sent


def airborne(**params: float) -> tuple[Vehicle, float]:
    v = Vehicle(1, HOME, params=params)
    v.on_state(state(0.0, 0), 0.0)
    v.tick(0.0, 0.0)
    for req in v.take_sdk():
        v.on_reply(req.token, OK, 0.0)
    v.arm()
    v.takeoff(1.0)
    t, _ = fly(v, 0.0, 3)
    assert v.phase is Phase.AIRBORNE
    return v, t


def reposition(v: Vehicle, t: float, east: float, north: float) -> int:
    """DO_REPOSITION as MAVSDK's goto sends it: COMMAND_INT, degE7, 1 m relative."""
    lat, lon = geo(east, north)
    msg = m.MAVLink_command_int_message(
        1, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0,
        float("nan"), round(lat * 1e7), round(lon * 1e7), 1.0,
    )  # fmt: skip
    outs = v.handle(from_gcs(msg), t, t)
    (ack,) = [o.msg for o in outs if o.msg.get_type() == "COMMAND_ACK"]
    return int(ack.result)


def hover_then_leg(
    v: Vehicle,
    t: float,
    handle: Callable[[Any], list[Any]],
    hover_at: tuple[float, float],
    then: tuple[float, float],
) -> tuple[float, list[str]]:
    """Upload (accepted) a mission at 1 m that hovers 5 s at ``hover_at`` (east, north m) and
    then flies to ``then``; switch to Mission mode and fly its first 2 s."""
    mission = [
        item(0, m.MAV_CMD_NAV_WAYPOINT, *geo(*hover_at), alt=1.0, p1=5.0),
        item(1, m.MAV_CMD_NAV_WAYPOINT, *geo(*then), alt=1.0),
    ]
    assert result(upload(handle, mission)) == m.MAV_MISSION_ACCEPTED
    v.set_mode(Mode.MISSION)
    return fly(v, t, 2)


def test_reposition_and_a_late_fence_leg_are_refused_with_the_reason() -> None:
    v, t = airborne()

    def handle(msg):
        return v.handle(msg, t, t)

    # The mission first (legal without a fence), then a fence it no longer fits.
    mission = [item(0, m.MAV_CMD_NAV_WAYPOINT, *geo(4.0, 4.0), alt=1.0)]
    assert result(upload(handle, mission)) == m.MAV_MISSION_ACCEPTED
    outs = upload(handle, polygon_items(L_SHAPE), FENCE)
    assert result(outs) == m.MAV_MISSION_ACCEPTED
    assert texts(outs) == [
        "Stored mission now refused by the fence: item 0: leg from home leaves inclusion "
        "polygon (items 0..5)"
    ]
    assert reposition(v, t, 4.0, 4.0) == m.MAV_RESULT_DENIED
    assert v.statustexts[-1] == "Reposition refused: leaves inclusion polygon (items 0..5)"
    # Flown anyway (Mission mode): the leg is checked as it starts, and the vehicle holds.
    assert v.set_mode(Mode.MISSION) == m.MAV_RESULT_ACCEPTED
    t, sent = fly(v, t, 2)
    assert not any(s.startswith("go") for s in sent) and v.mode is Mode.HOLD
    assert "Geofence: leg refused, leaves inclusion polygon (items 0..5); holding" in v.statustexts


@pytest.mark.parametrize(("action", "mode"), [(2, Mode.HOLD), (3, Mode.RTL)])
def test_a_breach_in_flight_takes_gf_action_and_a_return_lands_at_the_nearer_rally_point(
    action: int, mode: Mode
) -> None:
    v, t = airborne(GF_ACTION=action)

    def handle(msg):
        return v.handle(msg, t, t)

    assert result(upload(handle, [rally_item(0, (3.0, 3.0))], RALLY)) == m.MAV_MISSION_ACCEPTED
    t, sent = hover_then_leg(v, t, handle, (4.0, 0.0), (0.0, 2.0))
    assert sent == ["go 0 -400 0 50"] and v.mode is Mode.MISSION
    assert v.snapshot(t).healthy & m.MAV_SYS_STATUS_GEOFENCE
    # The fence shrinks under the hovering drone (GF_MAX_HOR_DIST 4 -> 3): a breach.
    v.handle(from_gcs(m.MAVLink_param_set_message(1, 1, b"GF_MAX_HOR_DIST", 3.0, 9)), t, t)
    t, sent = fly(v, t, 1)
    assert not v.snapshot(t).healthy & m.MAV_SYS_STATUS_GEOFENCE  # while it lasts
    t, more = fly(v, t, 8)
    sent += more
    (said,) = [s for s in v.statustexts if s.startswith("Geofence breached")]
    assert said.startswith("Geofence breached: 4.0 m from home, limit 3 m; ")
    if mode is Mode.HOLD:  # the mission stops where it is: its next leg is never flown
        assert said.endswith("holding") and v.mode is Mode.HOLD
        assert not any(s.startswith("go") for s in sent)
        return
    # Return: to the rally point at (3, 3), 3.2 m away (home is 4 m away), and land there.
    assert said.endswith("returning")
    assert sent == ["go 300 100 0 50", "land"] and v.phase is Phase.LANDED
    assert v.position_m[:2] == pytest.approx((3.0, 3.0), abs=0.02)


def test_a_fence_that_would_breach_at_once_is_refused_in_flight_and_warn_only_warns() -> None:
    v, t = airborne(GF_ACTION=1)

    def handle(msg):
        return v.handle(msg, t, t)

    t, sent = hover_then_leg(v, t, handle, (3.0, 0.0), (1.0, 0.0))
    assert sent == ["go 0 -300 0 50"]
    # A circle round home that leaves the flying drone outside: refused (PX4 drops it).
    outs = upload(handle, [circle_item(0, (0.0, 0.0), 2.0)], FENCE)
    assert result(outs) == m.MAV_MISSION_DENIED
    assert texts(outs) == [
        "Fence rejected: fence does not hold the vehicle (outside inclusion circle (item 0))"
    ]
    # GF_ACTION 1 (warn): the breach is said, and the mission flies on.
    v.handle(from_gcs(m.MAVLink_param_set_message(1, 1, b"GF_MAX_HOR_DIST", 2.0, 9)), t, t)
    t, sent = fly(v, t, 8)
    assert "Geofence breached: 3.0 m from home, limit 2 m" in v.statustexts
    assert sent == ["go 0 200 0 50"] and v.mission_complete


def test_arming_outside_the_fence_is_denied_as_px4_does() -> None:
    v, t = airborne()

    def handle(msg):
        return v.handle(msg, t, t)

    assert reposition(v, t, 3.0, 0.0) == m.MAV_RESULT_ACCEPTED
    t, _ = fly(v, t, 3)
    v.set_mode(Mode.LAND)
    t, _ = fly(v, t, 3)
    assert v.phase is Phase.LANDED and not v.armed
    # Landed 3 m out; a fence of 2 m round home leaves it outside (landed: accepted).
    assert result(upload(handle, [circle_item(0, (0.0, 0.0), 2.0)], FENCE)) == 0
    assert v.arm() == m.MAV_RESULT_DENIED
    assert v.statustexts[-1] == (
        "Arming denied: outside the geofence (outside inclusion circle (item 0))"
    )
    assert not v.snapshot(t).healthy & m.MAV_SYS_STATUS_PREARM_CHECK  # MAVSDK: not armable
    v.handle(from_gcs(m.MAVLink_param_set_message(1, 1, b"GF_ACTION", 0.0, 6)), t, t)
    assert v.arm() == m.MAV_RESULT_ACCEPTED  # no fence action: no pre-arm check either


@pytest.mark.parametrize(("rtl_type", "lands_at"), [(0, (0.0, 0.0)), (3, (-1.0, 2.0))])
def test_rtl_type_picks_home_or_the_rally_point(rtl_type: int, lands_at: tuple) -> None:
    """RTL_TYPE 0: the nearer of home (1 m) and the rally point (2.2 m); 3: the rally point."""
    v, t = airborne()

    def handle(msg):
        return v.handle(msg, t, t)

    assert result(upload(handle, [rally_item(0, (-1.0, 2.0))], RALLY)) == m.MAV_MISSION_ACCEPTED
    refused = v.table.refusal("RTL_TYPE", 1.0)  # a mission's landing: not offered
    assert refused == "RTL_TYPE=1 is not offered (only 0, 3)"
    wire = param_codec.encode(rtl_type, m.MAV_PARAM_TYPE_INT32)
    v.handle(from_gcs(m.MAVLink_param_set_message(1, 1, b"RTL_TYPE", wire, 6)), t, t)
    assert v.table["RTL_TYPE"] == rtl_type
    assert reposition(v, t, 1.0, 0.0) == m.MAV_RESULT_ACCEPTED
    t, _ = fly(v, t, 3)
    assert command_ok(v, t, m.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    t, _ = fly(v, t, 8)
    assert v.phase is Phase.LANDED
    assert v.position_m[:2] == pytest.approx(lands_at, abs=0.02)


def command_ok(v: Vehicle, t: float, cmd: int) -> bool:
    outs = v.handle(from_gcs(m.MAVLink_command_long_message(1, 1, cmd, 0, *[0.0] * 7)), t, t)
    return any(o.msg.get_type() == "COMMAND_ACK" and o.msg.result == 0 for o in outs)
