"""Mission protocol core (sans-I/O), fed pymavlink messages as a GCS sends them."""

from __future__ import annotations

from pathlib import Path

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.mission import MAX_RETRIES, RETRY_S, MissionLimits, MissionServer
from planner.geo import enu_to_geo
from planner.scenario import Origin
from tests.bridge_helpers import GCS, from_gcs, item

EXAMPLES = Path(__file__).resolve().parent.parent / "planner" / "examples"

pytestmark = pytest.mark.core

HOME = Origin(39.9929, 116.3964, 45.0)


def geo(east: float, north: float) -> tuple[float, float]:
    lat, lon, _ = enu_to_geo(HOME, east, north, 0.0)
    return lat, lon


def server() -> MissionServer:
    return MissionServer(MissionLimits(home=HOME))


def count(n: int, mtype: int = 0, src=GCS) -> m.MAVLink_message:
    return from_gcs(m.MAVLink_mission_count_message(1, 1, n, mtype), src)


def kinds(outs) -> list[str]:
    return [o.msg.get_type() for o in outs]


def acks(outs) -> list[int]:
    return [o.msg.type for o in outs if o.msg.get_type() == "MISSION_ACK"]


def statustexts(outs) -> list[str]:
    return [o.msg.text for o in outs if o.msg.get_type() == "STATUSTEXT"]


def three_items():
    return [
        item(0, m.MAV_CMD_NAV_TAKEOFF, alt=1.5),
        item(1, m.MAV_CMD_NAV_LOITER_TIME, *geo(3.0, 4.0), alt=1.2, p1=20.0),
        item(2, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=m.MAV_FRAME_MISSION),
    ]


def upload(s: MissionServer, items, t: float = 0.0):
    outs = s.handle(count(len(items)), t)
    for it in items:
        assert outs[-1].msg.get_type() == "MISSION_REQUEST_INT"
        assert outs[-1].msg.seq == it.seq and outs[-1].reply
        outs = s.handle(it, t)
    return outs


def test_upload_then_download_reads_back_identical_items() -> None:
    s = server()
    items = three_items()
    outs = upload(s, items)
    assert acks(outs) == [m.MAV_MISSION_ACCEPTED]
    assert [st.command for st in s.steps] == [22, 19, 20]
    east, north, up = s.steps[1].target_m
    assert east == pytest.approx(3.0, abs=0.01) and north == pytest.approx(4.0, abs=0.01)
    assert up == pytest.approx(1.2) and s.steps[1].hold_s == 20.0
    (c,) = s.handle(from_gcs(m.MAVLink_mission_request_list_message(1, 1, 0)), 1.0)
    assert c.msg.get_type() == "MISSION_COUNT" and c.msg.count == 3
    for seq in (2, 0, 1):  # any order
        (o,) = s.handle(from_gcs(m.MAVLink_mission_request_int_message(1, 1, seq, 0)), 1.0)
        got, sent = o.msg, items[seq]
        fields = ("seq", "frame", "command", "current", "x", "y", "z", "param1")
        assert [getattr(got, f) for f in fields] == [getattr(sent, f) for f in fields]
    (bad,) = s.handle(from_gcs(m.MAVLink_mission_request_int_message(1, 1, 3, 0)), 1.0)
    assert acks([bad]) == [m.MAV_MISSION_INVALID_SEQUENCE]
    # Legacy MISSION_REQUEST is answered with MISSION_ITEM_INT.
    (legacy,) = s.handle(from_gcs(m.MAVLink_mission_request_message(1, 1, 1, 0)), 1.0)
    assert legacy.msg.get_type() == "MISSION_ITEM_INT" and legacy.msg.seq == 1


def test_count_zero_clears_and_fence_rally_start_their_own_uploads() -> None:
    s = server()
    upload(s, three_items())
    assert acks(s.handle(count(0), 0.0)) == [m.MAV_MISSION_ACCEPTED]
    assert s.items == ()
    for mtype in (1, 2):
        (c,) = s.handle(from_gcs(m.MAVLink_mission_request_list_message(1, 1, mtype)), 0.0)
        assert c.msg.count == 0 and c.msg.mission_type == mtype
        assert acks(s.handle(count(0, mtype), 0.0)) == [m.MAV_MISSION_ACCEPTED]
        (req,) = s.handle(count(2, mtype), 0.0)  # no longer refused: the first item is asked
        assert req.msg.get_type() == "MISSION_REQUEST_INT" and req.msg.mission_type == mtype
        s.handle(from_gcs(m.MAVLink_mission_ack_message(1, 1, 0, mtype)), 0.0)  # give up
    assert acks(s.handle(count(2, m.MAV_MISSION_TYPE_ALL), 0.0)) == [m.MAV_MISSION_UNSUPPORTED]


def test_out_of_order_item_is_dropped_and_expected_one_re_requested() -> None:
    s = server()
    items = three_items()
    s.handle(count(3), 0.0)
    (req,) = s.handle(items[0], 0.0)
    assert req.msg.seq == 1
    (again,) = s.handle(items[2], 0.0)  # skipped seq 1
    assert again.msg.get_type() == "MISSION_REQUEST_INT" and again.msg.seq == 1
    assert s.handle(items[0], 0.0) == []  # duplicate: ignored
    s.handle(items[1], 0.0)
    assert acks(s.handle(items[2], 0.0)) == [m.MAV_MISSION_ACCEPTED]


def test_dropped_item_is_re_requested_then_upload_cancelled_after_retries() -> None:
    s = server()
    items = three_items()
    s.handle(count(3), 0.0)
    s.handle(items[0], 0.0)
    assert s.tick(RETRY_S / 2) == []
    (req,) = s.tick(RETRY_S + 0.01)
    assert req.msg.seq == 1  # the retry of the dropped item
    s.handle(items[1], 1.0)
    t = 1.0
    outs = []
    for _ in range(MAX_RETRIES + 1):
        t += RETRY_S + 0.01
        outs = s.tick(t)
    assert acks(outs) == [m.MAV_MISSION_OPERATION_CANCELLED]
    assert s.items == () and not s.receiving


def test_unsupported_item_is_named_and_old_mission_kept() -> None:
    s = server()
    upload(s, three_items())
    before = s.items
    s.handle(count(2), 0.0)
    s.handle(item(0, m.MAV_CMD_NAV_TAKEOFF), 0.0)
    outs = s.handle(item(1, m.MAV_CMD_NAV_VTOL_TAKEOFF, frame=m.MAV_FRAME_MISSION), 0.0)
    assert acks(outs) == [m.MAV_MISSION_UNSUPPORTED]
    assert any("VTOL_TAKEOFF" in t for t in statustexts(outs))
    assert s.items == before  # atomic: nothing of the failed upload


def test_waypoint_beyond_fence_is_denied() -> None:
    s = server()
    s.handle(count(1), 0.0)
    outs = s.handle(item(0, m.MAV_CMD_NAV_WAYPOINT, *geo(25.0, 25.0)), 0.0)
    assert acks(outs) == [m.MAV_MISSION_DENIED]
    s.handle(count(1), 0.0)
    assert acks(s.handle(item(0, m.MAV_CMD_NAV_WAYPOINT, *geo(1, 1), alt=9.0), 0.0)) == [14]
    s.limits.fence_radius_m = 50.0
    s.handle(count(1), 0.0)
    assert acks(s.handle(item(0, 16, *geo(25.0, 25.0)), 0.0)) == [m.MAV_MISSION_ACCEPTED]


def test_amsl_frames_and_home_item_from_wpl_files() -> None:
    s = server()
    lat, lon = geo(0.0, 0.0)
    items = [
        item(0, m.MAV_CMD_NAV_WAYPOINT, lat, lon, alt=45.0, frame=m.MAV_FRAME_GLOBAL),
        item(1, m.MAV_CMD_NAV_WAYPOINT, *geo(2.0, 0.0), alt=47.0, frame=m.MAV_FRAME_GLOBAL_INT),
    ]
    assert acks(upload(s, items)) == [m.MAV_MISSION_ACCEPTED]
    assert s.steps[0].home and not s.steps[1].home
    assert s.steps[1].target_m[2] == pytest.approx(2.0)
    assert s.current_seq == 1 == s.first_flown_seq()


def test_lost_final_ack_is_resent_and_other_gcs_is_refused_while_busy() -> None:
    s = server()
    items = three_items()
    upload(s, items, t=0.0)
    assert acks(s.handle(items[2], 1.0)) == [m.MAV_MISSION_ACCEPTED]
    s.handle(count(3), 2.0)
    outs = s.handle(count(1, src=(250, 1)), 2.0)
    assert acks(outs) == [m.MAV_MISSION_DENIED] and outs[0].msg.target_system == 250
    assert s.receiving


def test_upload_refused_while_mission_flies_and_set_current() -> None:
    s = server()
    upload(s, three_items())
    ok, outs = s.set_current(2)
    assert ok and kinds(outs) == ["MISSION_CURRENT"] and outs[0].msg.seq == 2
    ok, outs = s.set_current(5)
    assert not ok and statustexts(outs)
    s.limits.refuse_upload = "Mission running: upload refused"
    assert acks(s.handle(count(1), 0.0)) == [m.MAV_MISSION_DENIED]
    clear = from_gcs(m.MAVLink_mission_clear_all_message(1, 1, 0))
    assert acks(s.handle(clear, 0.0)) == [m.MAV_MISSION_DENIED]


# --- the one mission item and its wire form -----------------------------------------------


def vars_of(msg: m.MAVLink_message) -> dict[str, object]:
    return {name: getattr(msg, name) for name in msg.get_fieldnames()}


def test_a_mission_item_crosses_the_wire_and_back_unchanged() -> None:
    """The station's upload and the bridge's store share one conversion: every int32 x/y
    the wire can carry comes back bit for bit, in global (degE7) and local (1e4) frames."""
    from bridge.mission_wire import item_from_message, item_int_message
    from planner.mission import MissionItem

    for frame, x, y in [(6, 399929000, 1163964000), (3, -2**31, 2**31 - 1), (0, 1, -1),
                        (1, 12345, -67890), (2, 0, 0)]:  # fmt: skip
        msg = item_int_message(
            MissionItem.from_wire(command=16, frame=frame, x=x, y=y, z_alt=1.5, seq=3), 1, 1
        )
        assert (msg.x, msg.y, msg.seq, msg.frame) == (x, y, 3, frame)
        back = item_from_message(msg)
        assert back.wire_xy == (x, y) and back.z_alt == 1.5
        again = item_int_message(back, 1, 1)
        assert vars_of(again) == vars_of(msg)


def test_the_dispatcher_flies_the_planners_sortie() -> None:
    """``duty_mission`` (a relief or replacement the station decides) is the same builder as
    the planner's files: a duty with a planned sortie's light time gives its items exactly."""
    from gcs.run.dispatch import duty_mission
    from planner.build import build_plan
    from planner.mission import SortieSeq, mission_items
    from planner.scenario import load_scenario

    plan = build_plan(load_scenario(EXAMPLES / "relief-demo.json"))
    for st in plan.stations:
        for so in st.sorties:
            k = [s for _, s in plan.sorties_of(so.uav)].index(so)
            planned = mission_items(plan, so.uav, k)
            fl = plan.flight(st.id, st.sorties.index(so))
            ungated = duty_mission(plan, st.id, fl.light_s, pad_xy_m=fl.geometry.pad,
                                   layer_m=fl.geometry.layer_m)  # fmt: skip
            # the same path; the planner's files hold beside the station for the planned
            # time, a live duty (gated) until the station releases it
            assert [i for i in ungated if i.seq != SortieSeq.HOLD] == [
                i for i in planned if i.seq != SortieSeq.HOLD
            ]
            gated = duty_mission(plan, st.id, fl.light_s, pad_xy_m=fl.geometry.pad,
                                 layer_m=fl.geometry.layer_m, gated=True)  # fmt: skip
            assert gated[SortieSeq.HOLD].command == m.MAV_CMD_NAV_LOITER_UNLIM
            loiter = planned[SortieSeq.LOITER]
            assert loiter.command == m.MAV_CMD_NAV_LOITER_TIME
            assert loiter.param1 == round(fl.light_s, 1)
