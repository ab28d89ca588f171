# mypy: ignore-errors
"""A MAVSDK-Python 4.x (native binding) client, run as a child by ``tests/mavsdk4.py``.

Usage: ``python tests/mavsdk4_client.py SCENARIO URL JSON_ARGS`` with 4.x first on
PYTHONPATH. Each scenario flies one vehicle through the bridge, waiting on telemetry (never
on a timer), and prints what it saw as one JSON line. mypy skips this file: the interpreter
that type-checks the tests has 3.17's ``mavsdk``, a different API.
"""

from __future__ import annotations

import asyncio
import json
import os
import sys

import mavsdk
from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.geofence import FenceType, GeofenceAsync, GeofenceData, Point, Polygon
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.component_type import ComponentType


async def first(stream, pred, timeout_s: float = 30.0):
    async def scan():
        async for item in stream:
            if pred(item):
                return item
        raise AssertionError("stream ended")

    return await asyncio.wait_for(scan(), timeout_s)


async def take_off(action, telemetry) -> None:
    await first(telemetry.subscribe_health(), lambda h: h.is_armable and h.is_home_position_ok)
    await action.arm()
    await action.takeoff()
    alt = await action.get_takeoff_altitude()
    await first(telemetry.subscribe_position(), lambda p: abs(p.relative_altitude_m - alt) < 0.15)


async def land(action, telemetry) -> None:
    await action.land()
    await first(telemetry.subscribe_armed(), lambda armed: not armed)


async def goto_yaw(system, args) -> dict:
    """Take off, ``goto_location`` with a yaw, land."""
    action, telemetry = ActionAsync(system), TelemetryAsync(system)
    await take_off(action, telemetry)
    lat, lon, alt, yaw = args["lat"], args["lon"], args["alt_amsl"], args["yaw_deg"]
    await action.goto_location(lat, lon, alt, yaw)
    near = 3e-6  # degrees: about 0.3 m

    def there(p) -> bool:
        return abs(p.latitude_deg - lat) < near and abs(p.longitude_deg - lon) < near

    await first(telemetry.subscribe_position(), there)
    heading = await first(
        telemetry.subscribe_heading(),
        lambda h: abs((h.heading_deg - yaw + 180) % 360 - 180) < 3,
    )
    await land(action, telemetry)
    return {"heading_deg": heading.heading_deg}


async def offboard_velocity(system, args) -> dict:
    """Take off, Offboard at a NED velocity until the position shows ``north_m`` flown, zero
    the velocity, stop Offboard (MAVSDK selects Hold), land."""
    action, telemetry = ActionAsync(system), TelemetryAsync(system)
    offboard = OffboardAsync(system)
    await take_off(action, telemetry)
    start = await first(telemetry.subscribe_position_velocity_ned(), lambda pv: True)
    north0 = start.position.north_m
    # PX4 (and the bridge) enter Offboard only with a setpoint stream already flowing.
    await offboard.set_velocity_ned(VelocityNedYaw(args["vn_mps"], 0.0, 0.0, args["yaw_deg"]))
    await offboard.start()
    modes = [(await first(telemetry.subscribe_flight_mode(), lambda m: True)).name]
    await first(
        telemetry.subscribe_position_velocity_ned(),
        lambda pv: pv.position.north_m - north0 >= args["north_m"],
    )
    await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, args["yaw_deg"]))
    await offboard.stop()
    hold = await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "HOLD")
    modes.append(hold.name)
    await land(action, telemetry)
    return {"modes": modes}


async def offboard_position(system, args) -> dict:
    """Take off, Offboard to a NED position ``north_m`` ahead with a yaw (a stream of the
    same setpoint, as MAVSDK repeats it at 20 Hz), stop there (Hold), land."""
    action, telemetry = ActionAsync(system), TelemetryAsync(system)
    offboard = OffboardAsync(system)
    await take_off(action, telemetry)
    start = (await first(telemetry.subscribe_position_velocity_ned(), lambda pv: True)).position
    north = start.north_m + args["north_m"]
    target = PositionNedYaw(north, start.east_m, start.down_m, args["yaw_deg"])
    await offboard.set_position_ned(target)
    await offboard.start()
    await first(
        telemetry.subscribe_position_velocity_ned(),
        lambda pv: abs(pv.position.north_m - north) < 0.2,
    )
    heading = await first(
        telemetry.subscribe_heading(),
        lambda h: abs((h.heading_deg - args["yaw_deg"] + 180) % 360 - 180) < 3,
    )
    await offboard.stop()
    await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "HOLD")
    await land(action, telemetry)
    return {"heading_deg": heading.heading_deg}


async def param_and_loiter_mission(system, args) -> dict:
    """A geofence upload (``fence``, if given), ``get/set_param_int``, then a mission of
    waypoints (``[lat, lon, hover_s]``) whose hovers are ``loiter_time_s`` (MAVSDK writes them
    as NAV_DELAY), flown to its end, land."""
    action, telemetry = ActionAsync(system), TelemetryAsync(system)
    param, mission = ParamAsync(system), MissionAsync(system)
    if args.get("fence"):  # an inclusion polygon of [lat, lon] corners
        corners = [Point(lat, lon) for lat, lon in args["fence"]]
        polygon = Polygon(corners, FenceType.INCLUSION)
        await GeofenceAsync(system).upload_geofence(GeofenceData([polygon], []))
    before = await param.get_param_int(args["param"])
    await param.set_param_int(args["param"], args["value"])
    after = await param.get_param_int(args["param"])
    items = [
        MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=args["alt_m"],
                    speed_m_s=0.5, is_fly_through=False, loiter_time_s=hover,
                    acceptance_radius_m=0.3)
        for lat, lon, hover in args["points"]
    ]  # fmt: skip
    await mission.set_return_to_launch_after_mission(False)
    await mission.upload_mission(MissionPlan(items))
    health = await first(
        telemetry.subscribe_health(), lambda h: h.is_armable and h.is_home_position_ok
    )
    all_ok = await telemetry.health_all_ok()
    await action.arm()
    await mission.start_mission()
    done = await first(mission.subscribe_mission_progress(), lambda p: p.current == p.total, 90)
    await land(action, telemetry)
    flags = {name: getattr(health, name) for name in dir(health) if name.startswith("is_")}
    return {"before": before, "after": after, "total": done.total, "health": flags,
            "health_all_ok": all_ok}  # fmt: skip


async def offboard_abandon(system, args) -> dict:
    """Take off, Offboard at a NED velocity until it has flown ``north_m``, then the client
    dies (no stop, no more setpoints): what a crashed companion computer does."""
    action, telemetry = ActionAsync(system), TelemetryAsync(system)
    offboard = OffboardAsync(system)
    await take_off(action, telemetry)
    north0 = (await first(telemetry.subscribe_position_velocity_ned(), lambda pv: True)).position
    await offboard.set_velocity_ned(VelocityNedYaw(args["vn_mps"], 0.0, 0.0, 0.0))
    await offboard.start()
    await first(
        telemetry.subscribe_position_velocity_ned(),
        lambda pv: pv.position.north_m - north0.north_m >= args["north_m"],
    )
    print(json.dumps({"version": mavsdk.__version__}), flush=True)
    os._exit(0)  # the setpoint stream stops mid-flight


async def land_now(system, args) -> dict:
    action, telemetry = ActionAsync(system), TelemetryAsync(system)
    await land(action, telemetry)
    return {}


SCENARIOS = {
    "param_and_loiter_mission": param_and_loiter_mission,
    "land": land_now,
    "offboard_abandon": offboard_abandon,
    "goto_yaw": goto_yaw,
    "offboard_velocity": offboard_velocity,
    "offboard_position": offboard_position,
}


async def main(scenario: str, url: str, args: dict) -> dict:
    assert mavsdk.__version__.startswith("4."), mavsdk.__version__
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=20.0)
        assert system is not None, "no autopilot heard"
        result = await SCENARIOS[scenario](system, args)
    return {"version": mavsdk.__version__, **result}


if __name__ == "__main__":
    out = asyncio.run(main(sys.argv[1], sys.argv[2], json.loads(sys.argv[3])))
    print(json.dumps(out, default=str))
