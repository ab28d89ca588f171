"""One drone's sortie as MAVLink mission items — what QGC files hold and `skylamp run` uploads.

PX4 convention: seq 0 is the first real item, there is no home item (the WPL writer in
:mod:`planner.qgc` prepends the home line ArduPilot and MAVProxy expect). Positional items use
``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (3): latitude/longitude in degrees, with the scenario's
``origin`` as the base's position (:meth:`planner.plan.Plan.geo`), altitude in metres above
the base. Items without a position
(speed, relay, return) use ``MAV_FRAME_MISSION`` (2), as QGC writes them.

A sortie, in order (times and heights from the plan)::

    0  NAV_TAKEOFF           climb at the base to the station altitude (current = 1)
    1  DO_CHANGE_SPEED       ground speed = model speed_mps (the SDK's ≤ 1 m/s)
    2  NAV_WAYPOINT          the station, at its altitude
    3  DO_SET_RELAY 0 on     lamp on (the bridge maps relay 0 to the TT's `EXT led`)
    4  NAV_LOITER_TIME       hover lighting for the sortie's on-station time (param1, s)
    5  DO_SET_RELAY 0 off    lamp off
    6  NAV_RETURN_TO_LAUNCH  fly back to the base at the station altitude
    7  NAV_LAND              land at the base

The mission has no start time: ``skylamp run`` starts each drone's mission at its sortie's
``takeoff_s``. Yaw is 0 (north) throughout, the heading a Tello takes off with.
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.errors import SkylampError
from planner.plan import Plan, Sortie, Station

__all__ = [
    "MAV_CMD_DO_CHANGE_SPEED",
    "MAV_CMD_DO_SET_RELAY",
    "MAV_CMD_NAV_LAND",
    "MAV_CMD_NAV_LOITER_TIME",
    "MAV_CMD_NAV_RETURN_TO_LAUNCH",
    "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_NAV_WAYPOINT",
    "MAV_FRAME_GLOBAL",
    "MAV_FRAME_GLOBAL_RELATIVE_ALT",
    "MAV_FRAME_MISSION",
    "MissionError",
    "MissionItem",
    "mission_items",
    "sortie_of",
]

# MAVLink common.xml values (checked against pymavlink in the tests).
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_RELAY = 181

LAMP_RELAY = 0
ACCEPT_RADIUS_M = 0.1  # a Tello holds position to about ±0.1 m over a textured floor


class MissionError(SkylampError):
    """A mission asked for a drone or sortie the plan does not have."""


@dataclass(frozen=True)
class MissionItem:
    """One MAVLink mission item (the fields of MISSION_ITEM_INT, lat/lon in degrees)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x_lat: float
    y_lon: float
    z_alt: float


def sortie_of(plan: Plan, uav: int, sortie: int = 0) -> tuple[Station, Sortie]:
    """The ``sortie``-th flight (0-based, takeoff order) of drone ``uav``, with its station."""
    flights = plan.sorties_of(uav)
    if not flights:
        raise MissionError(f"uav: {uav!r} flies no sortie (plan has UAVs {list(plan.uavs)})")
    if not 0 <= sortie < len(flights):
        raise MissionError(f"sortie: {sortie!r} is not in 0..{len(flights) - 1} for UAV {uav}")
    return flights[sortie]


def mission_items(plan: Plan, uav: int, sortie: int = 0) -> list[MissionItem]:
    """The mission items of drone ``uav``'s ``sortie``-th flight (PX4: no home item)."""
    station, flight = sortie_of(plan, uav, sortie)
    bx, by = plan.scenario.base
    h = station.altitude_m
    base_lat, base_lon, _ = plan.geo(bx, by)
    st_lat, st_lon, _ = plan.geo(station.center[0], station.center[1])
    speed = plan.scenario.model.speed_mps
    rel, mis = MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_MISSION
    rows: list[tuple[int, int, tuple[float, float, float, float], tuple[float, float, float]]] = [
        (rel, MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, 0.0), (base_lat, base_lon, h)),
        (mis, MAV_CMD_DO_CHANGE_SPEED, (1.0, speed, -1.0, 0.0), (0.0, 0.0, 0.0)),
        (rel, MAV_CMD_NAV_WAYPOINT, (0.0, ACCEPT_RADIUS_M, 0.0, 0.0), (st_lat, st_lon, h)),
        (mis, MAV_CMD_DO_SET_RELAY, (float(LAMP_RELAY), 1.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        (
            rel,
            MAV_CMD_NAV_LOITER_TIME,
            (round(flight.light_s, 1), 0.0, 0.0, 0.0),
            (st_lat, st_lon, h),
        ),
        (mis, MAV_CMD_DO_SET_RELAY, (float(LAMP_RELAY), 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        (mis, MAV_CMD_NAV_RETURN_TO_LAUNCH, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        (rel, MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, 0.0), (base_lat, base_lon, 0.0)),
    ]
    return [
        MissionItem(
            seq=i,
            frame=frame,
            command=command,
            current=1 if i == 0 else 0,
            autocontinue=1,
            param1=p[0],
            param2=p[1],
            param3=p[2],
            param4=p[3],
            x_lat=pos[0],
            y_lon=pos[1],
            z_alt=pos[2],
        )
        for i, (frame, command, p, pos) in enumerate(rows)
    ]
