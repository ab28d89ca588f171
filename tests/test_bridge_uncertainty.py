"""GPS_RAW_INT says how far to trust a Tello's dead-reckoned position: h_acc/eph (the root of
the estimate's variance) grow with the distance flown (±6 % along a move, ±2° across it) and
the time in the air, from the hand placement on the pad.

A plain pymavlink ground station, the bridge and a SITL drone on loopback (speed 20).
"""

from __future__ import annotations

import math

import pytest

from bridge.mavlink_dialect import mavlink as m
from planner.clock import sim_clock
from planner.geo import enu_to_geo
from planner.position_error import HEADING_ERROR_DEG, MOVE_ERROR_FRAC, PLACED_M
from planner.scenario import Origin
from tests import rig as sitl_rig
from tests.bridge_helpers import Gcs, raw_item
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback

HOME = Origin(39.9929, 116.3964, 45.0)


def test_position_uncertainty_grows_with_the_distance_flown(loopback: LoopbackBlock) -> None:
    clock = sim_clock(20.0)
    with (
        Gcs() as gcs,
        sitl_rig.sitl(clock, loopback.ip(11)) as (tp, swarm),
        sitl_rig.bridge_over(clock, tp, swarm, [gcs.url_for_bridge]) as bridge,
    ):
        assert bridge.wait_for(lambda b: all(v.link_ok for v in b.vehicles), 10)
        gcs.beating = True
        before = gcs.wait("GPS_RAW_INT", sysid=1)
        assert before.h_acc == round(PLACED_M * 1000) and before.eph == round(PLACED_M * 100)
        lat, lon, _ = enu_to_geo(HOME, 4.0, 0.0, 0.0)
        items = [
            raw_item(0, m.MAV_CMD_NAV_TAKEOFF, alt=1.2),
            raw_item(1, m.MAV_CMD_NAV_WAYPOINT, lat, lon, alt=1.2),
            raw_item(2, m.MAV_CMD_NAV_LOITER_TIME, lat, lon, alt=1.2, p1=2.0),
            raw_item(3, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=2),
        ]
        assert gcs.upload(1, items).type == m.MAV_MISSION_ACCEPTED
        assert gcs.command(1, m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        assert gcs.command(1, m.MAV_CMD_MISSION_START, 0, 0).result == 0
        gcs.wait("MISSION_ITEM_REACHED", lambda r: r.seq == 2, 1, timeout_s=30)
        out = gcs.wait("GPS_RAW_INT", sysid=1)
        gcs.wait("MISSION_ITEM_REACHED", lambda r: r.seq == 3, 1, timeout_s=30)
        back = gcs.wait("GPS_RAW_INT", sysid=1)
    # Each 4 m leg adds its uniform errors' variance: (6 % · d)²/3 along, (2° · d)²/3 across.
    leg_var = ((MOVE_ERROR_FRAC * 4.0) ** 2 + (math.radians(HEADING_ERROR_DEG) * 4.0) ** 2) / 3
    assert out.h_acc >= 1000 * math.sqrt(PLACED_M**2 + leg_var) - 1
    assert back.h_acc >= 1000 * math.sqrt(PLACED_M**2 + 2 * leg_var) - 1  # and the way back
    assert back.eph == round(back.h_acc / 10)
