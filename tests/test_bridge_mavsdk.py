"""MAVSDK-Python 3.17 (bundled mavsdk_server) flies SITL Tellos through the bridge.

One mavsdk_server binds to the first autopilot it hears, so each vehicle gets its own
``udpin`` link on the bridge (OS-assigned port, ``LinkSpec(sysids=(k,))``) and its own
``System`` with its own gRPC port; MAVSDK connects ``udpout://`` to it. One event loop and
one set of servers per module (mavsdk_server takes a second or two to start).
"""

from __future__ import annotations

import asyncio
import math
import socket
import warnings
from typing import Any

import pytest

from bridge.server import LinkSpec
from planner.clock import sim_clock
from planner.geo import enu_to_geo
from planner.scenario import Origin
from tests import rig as sitl_rig
from tests.loopback import LoopbackBlock

pytestmark = [pytest.mark.loopback, pytest.mark.peer]

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from mavsdk import System
    from mavsdk.geofence import Circle, FenceType, GeofenceData, Point, Polygon
    from mavsdk.mission import MissionError, MissionItem, MissionPlan
    from mavsdk.offboard import VelocityBodyYawspeed

HOME = Origin(39.9929, 116.3964, 45.0)
NAN = float("nan")


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _waypoint(
    east: float, north: float, alt_m: float, speed_mps: float, *, fly_through: bool
) -> MissionItem:
    """A MAVSDK mission item at ``east``, ``north`` of HOME: no camera, no vehicle action."""
    lat, lon, _ = enu_to_geo(HOME, east, north, 0.0)
    return MissionItem(
        lat, lon, alt_m, speed_mps, fly_through, NAN, NAN, MissionItem.CameraAction.NONE, NAN,
        NAN, 0.3, NAN, NAN, MissionItem.VehicleAction.NONE,
    )  # fmt: skip


async def within(aiter, pred, timeout_s: float = 20.0):
    """The first item of an async telemetry stream that satisfies ``pred``."""

    async def first():
        async for item in aiter:
            if pred(item):
                return item
        raise AssertionError("stream ended")

    return await asyncio.wait_for(first(), timeout_s)


@pytest.fixture(scope="module")
def rig(module_loopback: LoopbackBlock):
    clock = sim_clock(20.0)
    loop = asyncio.new_event_loop()
    systems: list[System] = []
    links = [LinkSpec("udpin:127.0.0.1:0", (k,)) for k in (1, 2, 3)]
    battery = (90.0, 80.0, 90.0)
    with (
        sitl_rig.sitl(clock, module_loopback.ip(11), n=3, battery_pct=battery) as (tp, swarm),
        sitl_rig.bridge_over(clock, tp, swarm, links) as bridge,
    ):
        assert bridge.wait_for(lambda b: all(v.link_ok for v in b.vehicles), 10)
        try:
            for link in bridge.links:
                address = link.address
                assert address is not None
                host, port = address
                system = System(port=free_tcp_port())
                systems.append(system)
                loop.run_until_complete(system.connect(f"udpout://{host}:{port}"))

            async def connected(system: System) -> None:
                await within(system.core.connection_state(), lambda s: s.is_connected)

            for system in systems:
                loop.run_until_complete(connected(system))
            yield loop, systems, swarm, bridge
        finally:
            for system in systems:
                proc = system._server_process
                if proc is not None:
                    proc.kill()
                    proc.wait()
                    system._server_process = None
            loop.run_until_complete(asyncio.sleep(0))
            loop.close()
        assert bridge.errors == 0, bridge.last_error


def test_discovers_each_vehicle_and_telemetry_tracks_the_sitl(rig) -> None:
    loop, systems, swarm, bridge = rig

    async def check() -> None:
        for k, system in enumerate(systems):
            want = swarm.drones[k].model.battery_pct
            bat = await within(system.telemetry.battery(), lambda b: b.remaining_percent > 0)
            assert bat.remaining_percent == pytest.approx(want, abs=2.0)
            pos = await within(system.telemetry.position(), lambda p: p.latitude_deg != 0)
            assert pos.latitude_deg == pytest.approx(HOME.lat_deg, abs=1e-6)
            assert pos.absolute_altitude_m == pytest.approx(HOME.alt_m, abs=0.2)
            mode = await within(system.telemetry.flight_mode(), lambda m: True)
            assert mode.name == "HOLD"
            health = await within(system.telemetry.health(), lambda h: h.is_home_position_ok)
            assert health.is_global_position_ok and health.is_local_position_ok
            assert health.is_armable
            assert health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok
            # A Tello has no magnetometer and the bridge claims none, so MAVSDK's all-ok,
            # which wants one, stays false (docs/mavlink-vehicle.md#health).
            assert not health.is_magnetometer_calibration_ok
            assert not await within(system.telemetry.health_all_ok(), lambda ok: True)
            info = await system.info.get_identification()
            assert info.hardware_uid  # a uid per Tello
        # MAVSDK decodes and encodes INT32 parameters bytewise (PX4): 10 reads as 10, and a
        # set of 15 takes (C-cast once left the bridge holding 0).
        param = systems[0].param
        assert await param.get_param_int("BAT_RESERVE_PCT") == 10
        await param.set_param_int("BAT_RESERVE_PCT", 15)
        assert await param.get_param_int("BAT_RESERVE_PCT") == 15
        with bridge.lock:
            assert bridge.vehicle(1).table["BAT_RESERVE_PCT"] == 15
        await param.set_param_int("BAT_RESERVE_PCT", 10)

    loop.run_until_complete(check())


def test_mission_plugin_upload_start_progress_to_the_end_and_land(rig) -> None:
    loop, systems, swarm, bridge = rig
    system, drone = systems[0], swarm.drones[0]
    points = [(2.0, 0.0), (2.0, 2.0)]

    def item(east: float, north: float) -> MissionItem:
        return _waypoint(east, north, 1.5, 0.8, fly_through=False)

    async def fly() -> None:
        await system.mission.set_return_to_launch_after_mission(False)
        await system.mission.upload_mission(MissionPlan([item(*p) for p in points]))
        await system.action.arm()
        await system.mission.start_mission()
        progress = await within(
            system.mission.mission_progress(), lambda p: p.current == p.total, 40
        )
        assert progress.total == len(points)

        async def finished() -> None:  # MAVSDK decides from MISSION_ITEM_REACHED of the last
            while not await system.mission.is_mission_finished():
                await asyncio.sleep(0.05)

        await asyncio.wait_for(finished(), 10)
        # The SITL really flew through both points at 1.5 m.
        for east, north in points:
            assert any(math.hypot(s.x_m - east, s.y_m - north) < 0.3 and
                       abs(s.height_m - 1.5) < 0.2 for s in drone.trace)  # fmt: skip
        await system.action.land()
        await within(system.telemetry.in_air(), lambda a: not a, 20)
        await within(system.telemetry.armed(), lambda a: not a, 20)

    loop.run_until_complete(fly())
    pose = _from_pad(drone)
    assert not drone.model.flying and math.hypot(pose.x_m - 2.0, pose.y_m - 2.0) < 0.3


def test_action_takeoff_land_and_return_to_launch(rig) -> None:
    loop, systems, swarm, bridge = rig
    system, drone = systems[1], swarm.drones[1]

    async def fly() -> None:
        alt = await system.action.get_takeoff_altitude()
        assert alt == pytest.approx(1.2)
        await system.action.arm()
        await system.action.takeoff()
        await within(system.telemetry.position(),
                     lambda p: abs(p.relative_altitude_m - 1.2) < 0.15, 20)  # fmt: skip
        assert drone.model.flying
        lat, lon, _ = enu_to_geo(HOME, -1.5, 1.0, 0.0)
        await system.action.goto_location(lat, lon, HOME.alt_m + 1.2, -90.0)  # face west
        near = 3e-6  # degrees: about 0.3 m

        def there(p) -> bool:
            return abs(p.latitude_deg - lat) < near and abs(p.longitude_deg - lon) < near

        await within(system.telemetry.position(), there, 20)
        await within(system.telemetry.heading(), lambda h: abs(h.heading_deg - 270) < 3, 20)
        assert abs(drone.model.pose.yaw_deg + 90) < 3  # the SITL's truth: it turned west
        await system.action.land()
        await within(system.telemetry.armed(), lambda a: not a, 20)
        assert not drone.model.flying
        await system.action.arm()
        await system.action.takeoff()
        await within(system.telemetry.in_air(), lambda a: a, 20)
        await within(system.telemetry.flight_mode(), lambda m: m.name == "HOLD", 20)
        await system.action.return_to_launch()
        await within(system.telemetry.flight_mode(), lambda m: m.name == "RETURN_TO_LAUNCH")
        await within(system.telemetry.armed(), lambda a: not a, 30)

    loop.run_until_complete(fly())
    pose = _from_pad(drone)
    assert not drone.model.flying and math.hypot(pose.x_m, pose.y_m) < 0.3
    assert len(drone.record.motions("takeoff")) == 2


def test_offboard_body_velocity_starts_flies_and_stops_to_hold(rig) -> None:
    loop, systems, swarm, bridge = rig
    system, drone = systems[2], swarm.drones[2]

    async def fly() -> None:
        await system.action.arm()
        await system.action.takeoff()
        await within(system.telemetry.position(),
                     lambda p: abs(p.relative_altitude_m - 1.2) < 0.15, 20)  # fmt: skip
        north0 = (await within(system.telemetry.position_velocity_ned(), lambda _: True)).position
        # A setpoint first: PX4 (and the bridge) refuse Offboard without a stream.
        await system.offboard.set_velocity_body(VelocityBodyYawspeed(0.4, 0.0, 0.0, 0.0))
        await system.offboard.start()
        await within(system.telemetry.flight_mode(), lambda m: m.name == "OFFBOARD")
        await within(system.telemetry.position_velocity_ned(),
                     lambda pv: pv.position.north_m - north0.north_m >= 1.5, 20)  # fmt: skip
        await system.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        await system.offboard.stop()
        await within(system.telemetry.flight_mode(), lambda m: m.name == "HOLD")
        await system.action.land()
        await within(system.telemetry.armed(), lambda a: not a, 20)

    loop.run_until_complete(fly())
    # The SITL's truth: forward (north at takeoff) under rc, not sideways, then down.
    pad = drone.trace[0]
    assert max(s.y_m - pad.y_m for s in drone.trace) >= 1.5
    assert all(abs(s.x_m - pad.x_m) < 0.3 for s in drone.trace)
    assert not drone.model.flying and drone.model.auto_land_reason is None
    with bridge.lock:
        log = list(bridge.vehicle(3).sdk_log)
    assert "rc 0 40 0 0" in log and log[log.index("stop") - 1] == "rc 0 0 0 0"


def test_geofence_plugin_upload_is_stored_and_refuses_a_mission_leg_out_of_it(rig) -> None:
    loop, systems, swarm, bridge = rig
    system = systems[1]

    def point(east: float, north: float) -> Point:
        lat, lon, _ = enu_to_geo(HOME, east, north, 0.0)
        return Point(lat, lon)

    def item(east: float, north: float) -> MissionItem:
        return _waypoint(east, north, 1.2, 0.5, fly_through=True)

    square = [point(-3.0, -3.0), point(3.0, -3.0), point(3.0, 3.0), point(-3.0, 3.0)]
    fence = GeofenceData(
        [Polygon(square, FenceType.INCLUSION)], [Circle(point(1.5, 0.0), 0.5, FenceType.EXCLUSION)]
    )

    async def run() -> None:
        await system.geofence.upload_geofence(fence)
        with bridge.lock:
            zones = bridge.vehicle(2).mission.fence.zones
        assert [(type(z).__name__, z.inclusion) for z in zones] == [
            ("Polygon", True), ("Circle", False)]  # fmt: skip
        with bridge.lock:
            before = bridge.vehicle(2).mission.items
        # home -> (3, 0) passes through the exclusion circle. (One mission upload only:
        # MAVSDK 3.17 answers Busy to an upload right behind another, a client race,
        # MAVSDK-Python #692.)
        with pytest.raises(MissionError, match="DENIED"):
            await system.mission.upload_mission(MissionPlan([item(3.0, 0.0)]))
        with bridge.lock:  # atomic: the mission before it stays
            assert bridge.vehicle(2).mission.items == before

    loop.run_until_complete(run())


def _from_pad(drone: Any) -> Any:
    """The drone's pose from its own launch pad (the SITL starts each on a pad of a grid;
    the bridge flies from there as home)."""
    first = drone.trace[0]
    pose = drone.model.pose
    return pose._replace(x_m=pose.x_m - first.x_m, y_m=pose.y_m - first.y_m)
