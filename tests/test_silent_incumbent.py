"""A hand-over onto a drone that cannot leave: its Tello unheard (a Wi-Fi link lost), or
coming down where it hovers (the Tello's 15 s watchdog landed it). The relief must not move
in onto it (three-stations seeds 165, 181: collisions; 101, 264: a relief over a drone
landing itself; docs/station.md#a-swap-onto-a-silent-drone).

Sans-I/O: the bridge's vehicle fed state by hand, and the dispatcher fed telemetry over the
orchestrator tests' two-sortie plan."""

from __future__ import annotations

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.vehicle import JUMP_UNHEARD_S, Phase, Vehicle
from gcs.link.mavlink_ids import Px4Mode
from gcs.link.telemetry import LandedState, VehicleTelemetry
from gcs.run.dispatch import Dispatcher, Duty, DutyState, Release, SendHome
from planner.mission import SortieSeq
from planner.plan import Plan
from tests.test_bridge_vehicle import _mission_seconds, state
from tests.test_dispatch_relief import _dispatcher, _first_drone_out, _heard
from tests.test_dispatch_relief import plan as plan  # noqa: F401  (the module fixture)

pytestmark = pytest.mark.core


def _hovering_vehicle() -> Vehicle:
    """A bridge vehicle flying a four-item mission, hovering on its loiter (item 1) from 4 s."""
    from planner.geo import enu_to_geo
    from tests.bridge_helpers import item
    from tests.test_bridge_vehicle import HOME, _upload, up

    lat, lon, _ = enu_to_geo(HOME, 0.0, 2.0, 0.0)
    v = Vehicle(1, HOME)
    up(v)
    _upload(v, [item(0, m.MAV_CMD_NAV_TAKEOFF, alt=0.8),
                item(1, m.MAV_CMD_NAV_LOITER_TIME, lat, lon, alt=0.8, p1=30.0),
                item(2, m.MAV_CMD_NAV_WAYPOINT, lat, lon, alt=1.3),
                item(3, m.MAV_CMD_NAV_LAND, frame=m.MAV_FRAME_MISSION)])  # fmt: skip
    v.arm()
    v.set_mode(v.mode.MISSION)
    _mission_seconds(v, 1.0, 4)
    return v


def test_a_mission_jump_is_refused_while_the_tello_is_unheard() -> None:
    v = _hovering_vehicle()  # the last state at 4.0 s
    assert v.phase is not Phase.LANDED
    t = 4.0 + JUMP_UNHEARD_S + 0.5  # nothing from the drone since
    assert v.set_mission_current(3, t) == m.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Tello not heard" in v.statustexts[-1]
    v.on_state(state(t, h_cm=80), t)  # the link is back
    assert v.set_mission_current(3, t) == m.MAV_RESULT_ACCEPTED


def _swap_due(plan: Plan) -> tuple[Dispatcher, dict[int, VehicleTelemetry], Duty, Duty, float]:
    """The first duty lit on station in its mission, its relief holding beside the station
    (gated), and the first duty's off time: the hand-over is due."""
    disp = _dispatcher(plan, [])
    tel, launch = _first_drone_out(plan, disp)
    duty, nxt = launch.duty, disp.duties[1]
    st = disp.stations[duty.station_id]
    v = tel[launch.vehicle]
    v.east_m, v.north_m, v.up_m = st.x_m, st.y_m, st.altitude_m
    v.mission_seq = SortieSeq.LOITER
    _heard(tel, 20.0)
    disp.tick(20.0, tel, 20.0)
    assert duty.state is DutyState.ON_STATION
    t = nxt.launch_at_s
    _heard(tel, t)
    (relief,) = [a for a in disp.tick(t, tel, t) if not isinstance(a, SendHome)]
    r = tel[relief.vehicle]
    r.landed_state, r.armed, r.mode = LandedState.IN_AIR, True, Px4Mode.MISSION
    assert st.hold_xy_m is not None
    r.east_m, r.north_m, r.up_m = st.hold_xy_m[0], st.hold_xy_m[1], st.altitude_m
    r.mission_seq = SortieSeq.HOLD
    t = max(duty.off_at_s, t + 1.0)
    return disp, tel, duty, relief.duty, t


def test_a_refused_exit_holds_the_relief_and_is_sent_again(plan: Plan) -> None:
    disp, tel, duty, relief, t = _swap_due(plan)
    _heard(tel, t)
    acts = disp.tick(t, tel, t)
    homes = [a for a in acts if isinstance(a, SendHome)]
    (rel,) = [a for a in acts if isinstance(a, Release)]
    assert [(a.vehicle, a.seq) for a in homes] == [(duty.vehicle, SortieSeq.EXIT)]
    # The release waits on the incumbent's answer: the orchestrator moves the relief in
    # only once the exit was accepted.
    assert rel.vehicle == relief.vehicle and rel.after == (duty,)
    disp.exit_refused(duty)  # the bridge: TEMPORARILY_REJECTED, its Tello unheard
    assert duty.state is DutyState.ON_STATION and not duty.home_ordered
    assert not relief.released
    _heard(tel, t + 0.5)
    acts = disp.tick(t + 0.5, tel, t + 0.5)
    assert [(a.vehicle, a.seq) for a in acts if isinstance(a, SendHome)] == [
        (duty.vehicle, SortieSeq.EXIT)
    ]
    assert [a.after for a in acts if isinstance(a, Release)] == [(duty,)]


def test_a_relief_waits_for_a_drone_landing_itself_on_station(plan: Plan) -> None:
    disp, tel, duty, relief, t = _swap_due(plan)
    assert duty.vehicle is not None
    v = tel[duty.vehicle]
    v.up_m = 0.9  # the watchdog: coming straight down where it hovered, not sent home
    t = duty.off_at_s - 1.0
    _heard(tel, t)
    acts = disp.tick(t, tel, t)
    assert duty.state is DutyState.RETURNING and not duty.exit_sent
    assert not [a for a in acts if isinstance(a, Release)]  # still in the station's column
    v.up_m, v.landed_state, v.armed = 0.0, LandedState.ON_GROUND, False
    _heard(tel, t + 1.0)
    acts = disp.tick(t + 1.0, tel, t + 1.0)
    assert [a.vehicle for a in acts if isinstance(a, Release)] == [relief.vehicle]


def test_a_refused_exit_during_a_stop_is_sent_again_by_the_landing_sequence(plan: Plan) -> None:
    disp, tel, duty, _relief, t = _swap_due(plan)
    _heard(tel, t - 5.0)
    acts = disp.stop(t - 5.0)
    homes = [a for a in acts if isinstance(a, SendHome) and a.duty is duty]
    assert [(a.vehicle, a.seq) for a in homes] == [(duty.vehicle, SortieSeq.EXIT)]
    disp.exit_refused(duty)
    _heard(tel, t - 4.5)
    acts = disp.tick(t - 4.5, tel, t - 4.5)
    assert [(a.vehicle, a.seq) for a in acts if isinstance(a, SendHome) and a.duty is duty] == [
        (duty.vehicle, SortieSeq.EXIT)
    ]


def test_a_mission_jump_is_refused_while_the_tello_lands_itself() -> None:
    from bridge.state import parse_state

    v = _hovering_vehicle()
    assert not v.sdk.moving
    t = 4.2  # the watchdog: coming down at 0.4 m/s with nothing of ours in flight
    v.on_state(parse_state("pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:-4;h:60;bat:90;", t), t)
    assert v.set_mission_current(3, t) == m.MAV_RESULT_TEMPORARILY_REJECTED
    assert "landing itself" in v.statustexts[-1]
    v.on_state(state(t + 0.1, h_cm=80), t + 0.1)  # holding its height
    assert v.set_mission_current(3, t + 0.1) == m.MAV_RESULT_ACCEPTED


def test_a_refused_move_in_is_released_again(plan: Plan) -> None:
    disp, tel, duty, relief, t = _swap_due(plan)
    _heard(tel, t)
    (rel,) = [a for a in disp.tick(t, tel, t) if isinstance(a, Release)]
    disp.move_in_refused(relief)  # the relief's bridge: TEMPORARILY_REJECTED
    assert relief.state is DutyState.HOLDING and not relief.released
    _heard(tel, t + 0.5)
    acts = disp.tick(t + 0.5, tel, t + 0.5)
    assert [a.vehicle for a in acts if isinstance(a, Release)] == [rel.vehicle]
