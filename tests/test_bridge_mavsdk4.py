"""MAVSDK-Python 4.x (the native binding) flies SITL Tellos through the bridge.

4.x and the 3.17 of ``tests/test_bridge_mavsdk.py`` are both the package ``mavsdk``, so each
4.x client runs in a child process (``tests/mavsdk4.py``). A MAVSDK instance binds to the
first autopilot it hears: each vehicle has its own ``udpin`` link, and the client connects
``udpout://`` to it. Verdicts come from the SITL drone's own trace, not from the client.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest

from bridge.geofence import Polygon
from bridge.modes import Mode, Phase
from bridge.server import Bridge, LinkSpec
from planner.clock import sim_clock
from planner.geo import enu_to_geo
from planner.scenario import Origin
from sim.swarm import Swarm
from tests import rig as sitl_rig
from tests.loopback import LoopbackBlock
from tests.mavsdk4 import run_client

pytestmark = [pytest.mark.loopback, pytest.mark.peer]

HOME = Origin(39.9929, 116.3964, 45.0)
Rig = tuple[Swarm, Bridge, list[str]]


@pytest.fixture(scope="module")
def rig(module_loopback: LoopbackBlock) -> Iterator[Rig]:
    clock = sim_clock(10.0)
    # Vehicle 3 flies only the geofence/param/mission test: from its pad, whatever the
    # Offboard tests on vehicle 2 left (how far a dropped client drifts depends on the load).
    links = [LinkSpec("udpin:127.0.0.1:0", (k,)) for k in (1, 2, 3)]
    with (
        sitl_rig.sitl(clock, module_loopback.ip(11), n=3) as (tp, swarm),
        sitl_rig.bridge_over(clock, tp, swarm, links) as bridge,
    ):
        assert bridge.wait_for(lambda b: all(v.link_ok for v in b.vehicles), 10)
        urls = []
        for link in bridge.links:
            assert link.address is not None
            host, port = link.address
            urls.append(f"udpout://{host}:{port}")
        yield swarm, bridge, urls
        assert bridge.errors == 0, bridge.last_error


def _from_pad(drone: Any) -> tuple[float, float]:
    """The drone's east/north from its own launch pad (the bridge's home)."""
    first, pose = drone.trace[0], drone.model.pose
    return pose.x_m - first.x_m, pose.y_m - first.y_m


def test_goto_location_with_yaw_flies_there_and_turns(rig: Rig) -> None:
    swarm, bridge, urls = rig
    drone = swarm.drones[0]
    lat, lon, _ = enu_to_geo(HOME, 1.5, -1.0, 0.0)
    out = run_client("goto_yaw", urls[0], lat=lat, lon=lon, alt_amsl=HOME.alt_m + 1.2,
                     yaw_deg=90.0)  # fmt: skip
    assert out["version"].startswith("4.")
    # The SITL's truth: it flew to the point, faced east there, and landed.
    pad = drone.trace[0]
    arrived = [
        s for s in drone.trace if math.hypot(s.x_m - pad.x_m - 1.5, s.y_m - pad.y_m + 1.0) < 0.3
    ]
    assert arrived, "never reached the go-to point"
    assert any(abs((s.yaw_deg - 90.0 + 180) % 360 - 180) < 3 for s in arrived)
    east, north = _from_pad(drone)
    assert not drone.model.flying and math.hypot(east - 1.5, north + 1.0) < 0.3
    with bridge.lock:
        assert any(t.startswith("cw 90") for t in bridge.vehicle(1).sdk_log)


def test_offboard_velocity_starts_flies_and_stops_to_hold(rig: Rig) -> None:
    swarm, bridge, urls = rig
    drone = swarm.drones[1]
    out = run_client("offboard_velocity", urls[1], vn_mps=0.4, north_m=1.5, yaw_deg=0.0)
    assert out["modes"] == ["OFFBOARD", "HOLD"]
    # The SITL's truth: it flew north (not sideways) under rc, stopped, and landed.
    pad = drone.trace[0]
    top = max(s.y_m - pad.y_m for s in drone.trace)
    assert top >= 1.5 and all(abs(s.x_m - pad.x_m) < 0.3 for s in drone.trace)
    assert not drone.model.flying and drone.model.auto_land_reason is None
    with bridge.lock:
        log = list(bridge.vehicle(2).sdk_log)
    assert "rc 0 40 0 0" in log  # 0.4 m/s north, facing north: 40 % forward
    stop = log.index("stop")
    assert log[stop - 1] == "rc 0 0 0 0" and log.index("land") > stop


def test_offboard_setpoints_stopping_mid_flight_hold_the_drone(rig: Rig) -> None:
    swarm, bridge, urls = rig
    drone = swarm.drones[1]
    out = run_client("offboard_abandon", urls[1], vn_mps=0.4, north_m=1.0)
    assert out["version"].startswith("4.")
    # The client is gone with the drone flying north: after COM_OF_LOSS_T the bridge holds.
    assert bridge.wait_for(lambda b: b.vehicle(2).mode is Mode.HOLD, 10)
    assert bridge.wait_for(lambda b: drone.model.velocity_mps == (0.0, 0.0, 0.0), 5)
    with bridge.lock:
        v = bridge.vehicle(2)
        assert "Offboard setpoints lost: holding" in v.statustexts
        assert v.phase is Phase.AIRBORNE and drone.model.flying
        log = list(v.sdk_log)
    stop = len(log) - 1 - log[::-1].index("stop")
    assert log[stop - 1] == "rc 0 0 0 0" and "rc 0 40 0 0" in log
    run_client("land", urls[1])  # a new client lands it
    assert not drone.model.flying and drone.model.auto_land_reason is None


def test_offboard_position_flies_legs_to_the_setpoint_and_turns(rig: Rig) -> None:
    swarm, bridge, urls = rig
    drone = swarm.drones[0]
    with bridge.lock:
        before = len(bridge.vehicle(1).sdk_log)
    start = drone.model.pose
    yaw = (start.yaw_deg + 90.0) % 360.0  # a quarter turn from wherever it faces
    run_client("offboard_position", urls[0], north_m=1.0, yaw_deg=yaw)
    # The SITL's truth: a metre north of where it took off, turned, then landed.
    pose = drone.model.pose
    assert abs(pose.y_m - start.y_m - 1.0) < 0.25 and abs(pose.x_m - start.x_m) < 0.25
    assert abs((pose.yaw_deg - yaw + 180) % 360 - 180) < 3 and not drone.model.flying
    with bridge.lock:
        log = list(bridge.vehicle(1).sdk_log)[before:]
    moves = [t for t in log if t.split()[0] in ("go", "forward", "back", "left", "right", "cw")]
    assert len(moves) == 2 and moves[1] == "cw 90", moves  # one leg, one turn: planned once


def test_geofence_param_int_and_a_mission_with_loiter_time_fly_to_the_end(rig: Rig) -> None:
    swarm, bridge, urls = rig
    drone = swarm.drones[2]
    a = enu_to_geo(HOME, 1.0, 0.0, 0.0)[:2]
    b = enu_to_geo(HOME, 1.0, 1.0, 0.0)[:2]
    fence = [enu_to_geo(HOME, e, n, 0.0)[:2] for e, n in ((-2, -2), (3, -2), (3, 4), (-2, 4))]
    out = run_client("param_and_loiter_mission", urls[2], param="BAT_RESERVE_PCT", value=12,
                     alt_m=1.2, points=[[*a, 0.0], [*b, 8.0]], fence=fence)  # fmt: skip
    # INT32 parameters bytewise, as PX4: 10 read as 10, 12 set takes.
    assert (out["before"], out["after"]) == (10, 12)
    # 4.x's health as 3.17's: every flag but the magnetometer (a Tello has none), so
    # health_all_ok is false (docs/mavlink-vehicle.md#health).
    assert {k for k, ok in out["health"].items() if not ok} == {"is_magnetometer_calibration_ok"}
    assert out["health_all_ok"] is False
    with bridge.lock:
        v = bridge.vehicle(3)
        assert v.table["BAT_RESERVE_PCT"] == 12
        commands = [it.command for it in v.mission.items]
        zones = v.mission.fence.zones  # MAVSDK's geofence upload, stored
    (zone,) = zones
    assert isinstance(zone, Polygon) and zone.inclusion and len(zone.vertices) == 4
    # loiter_time_s became NAV_DELAY (93), which the bridge flies as a hover (once refused).
    assert 93 in commands and out["total"] == 2
    # The SITL's truth: on the second point at 1.2 m for the 8 s hover, then landed.
    pad = drone.trace[0]
    on_b = [s for s in drone.trace if s.flying and abs(s.height_m - 1.2) < 0.15
            and math.hypot(s.x_m - pad.x_m - 1.0, s.y_m - pad.y_m - 1.0) < 0.3]  # fmt: skip
    assert on_b and on_b[-1].time_s - on_b[0].time_s >= 8.0
    assert not drone.model.flying
