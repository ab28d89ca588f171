"""Mission items: the one type every part uses, its wire form, and the sortie they make.

:class:`MissionItem` is what the planner writes to QGC files, what ``skylamp run`` uploads and
what the bridge stores: the fields of MISSION_ITEM_INT with the position in degrees (global
frames) or metres (local ones), as MISSION_ITEM and the QGC files carry it. Its wire form is
:attr:`MissionItem.wire_xy` / :meth:`MissionItem.from_wire`: MISSION_ITEM_INT's integers,
degrees × 1e7 for global frames and metres × 1e4 for local ones (MAVLink common.xml). The
conversion is exact both ways for any int32 (a float64 holds x / 1e7 to far better than half a
unit), so an item stored from the wire is sent back bit for bit.

One drone's sortie as MAVLink mission items is :func:`sortie_items` of a :class:`SortieShape`
(origin, base, station, altitude, speed, light time); the planner
(:func:`mission_items`) and the station's dispatcher (``gcs.dispatch.duty_mission``) both call it.

PX4 convention: seq 0 is the first real item, there is no home item (the WPL writer in
:mod:`planner.qgc` prepends the home line ArduPilot and MAVProxy expect). Positional items use
``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (3): latitude/longitude in degrees, with the scenario's
``origin`` as the base's position (:meth:`planner.plan.Plan.geo`), altitude in metres above
the base. Items without a position
(speed, relay, return) use ``MAV_FRAME_MISSION`` (2), as QGC writes them.

A sortie, in order (times and heights from the plan; the indices are :class:`SortieSeq`)::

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

import enum
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from planner.errors import SkylampError
from planner.geo import Origin, enu_to_geo

if TYPE_CHECKING:  # the item and the builder need no plan; only the plan's helpers name it
    from planner.plan import Plan, Sortie, Station

__all__ = [
    "GLOBAL_FRAMES",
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
    "SortieSeq",
    "SortieShape",
    "mission_items",
    "sortie_items",
    "sortie_of",
    "sortie_shape",
    "wire_scale",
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
MAV_MISSION_TYPE_MISSION = 0
# GLOBAL, GLOBAL_RELATIVE_ALT, GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT, GLOBAL_TERRAIN_ALT(_INT):
# x/y are latitude/longitude; every other frame has them in metres.
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})

LAMP_RELAY = 0
ACCEPT_RADIUS_M = 0.1  # a Tello holds position to about ±0.1 m over a textured floor


class MissionError(SkylampError):
    """A mission asked for a drone or sortie the plan does not have."""


def wire_scale(frame: int) -> float:
    """MISSION_ITEM_INT's x/y units per degree (global frames) or per metre (local ones)."""
    return 1e7 if frame in GLOBAL_FRAMES else 1e4


@dataclass(frozen=True)
class MissionItem:
    """One MAVLink mission item: MISSION_ITEM_INT's fields, the position in degrees (global
    frames) or metres (local ones)."""

    command: int
    frame: int = MAV_FRAME_MISSION
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x_lat: float = 0.0
    y_lon: float = 0.0
    z_alt: float = 0.0
    seq: int = 0
    current: int = 0
    autocontinue: int = 1
    mission_type: int = MAV_MISSION_TYPE_MISSION

    @property
    def wire_xy(self) -> tuple[int, int]:
        """x and y as MISSION_ITEM_INT carries them (degE7, or metres × 1e4)."""
        scale = wire_scale(self.frame)
        return round(self.x_lat * scale), round(self.y_lon * scale)

    @classmethod
    def from_wire(cls, *, frame: int, x: int, y: int, **fields: Any) -> MissionItem:
        """The item whose MISSION_ITEM_INT carries integer ``x``/``y``; the other fields by
        their names here."""
        scale = wire_scale(frame)
        return cls(frame=frame, x_lat=x / scale, y_lon=y / scale, **fields)


class SortieSeq(enum.IntEnum):
    """Where each item of a sortie stands in its mission (:func:`sortie_items`)."""

    TAKEOFF = 0
    SPEED = 1
    STATION = 2
    LAMP_ON = 3
    LOITER = 4
    LAMP_OFF = 5
    RETURN = 6
    LAND = 7


@dataclass(frozen=True)
class SortieShape:
    """What one sortie's mission depends on: where the base is on Earth (``origin``) and in
    the scene (``base_xy_m``), the station's scene point and height, the ground speed and how
    long it lights."""

    origin: Origin
    base_xy_m: tuple[float, float]
    station_xy_m: tuple[float, float]
    altitude_m: float
    speed_mps: float
    light_s: float


def sortie_items(shape: SortieShape) -> list[MissionItem]:
    """The mission items of one sortie, in :class:`SortieSeq` order (PX4: no home item)."""
    bx, by = shape.base_xy_m
    h = shape.altitude_m
    base_lat, base_lon, _ = enu_to_geo(shape.origin, 0.0, 0.0, 0.0)
    sx, sy = shape.station_xy_m
    st_lat, st_lon, _ = enu_to_geo(shape.origin, sx - bx, sy - by, 0.0)
    rel, mis = MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_MISSION
    relay = float(LAMP_RELAY)
    rows = {
        SortieSeq.TAKEOFF: MissionItem(MAV_CMD_NAV_TAKEOFF, rel, x_lat=base_lat, y_lon=base_lon,
                                       z_alt=h),
        SortieSeq.SPEED: MissionItem(MAV_CMD_DO_CHANGE_SPEED, mis, 1.0, shape.speed_mps, -1.0),
        SortieSeq.STATION: MissionItem(MAV_CMD_NAV_WAYPOINT, rel, param2=ACCEPT_RADIUS_M,
                                       x_lat=st_lat, y_lon=st_lon, z_alt=h),
        SortieSeq.LAMP_ON: MissionItem(MAV_CMD_DO_SET_RELAY, mis, relay, 1.0),
        SortieSeq.LOITER: MissionItem(MAV_CMD_NAV_LOITER_TIME, rel, round(shape.light_s, 1),
                                      x_lat=st_lat, y_lon=st_lon, z_alt=h),
        SortieSeq.LAMP_OFF: MissionItem(MAV_CMD_DO_SET_RELAY, mis, relay, 0.0),
        SortieSeq.RETURN: MissionItem(MAV_CMD_NAV_RETURN_TO_LAUNCH, mis),
        SortieSeq.LAND: MissionItem(MAV_CMD_NAV_LAND, rel, x_lat=base_lat, y_lon=base_lon),
    }  # fmt: skip
    return [replace(rows[seq], seq=int(seq), current=int(seq == 0)) for seq in SortieSeq]


def sortie_shape(plan: Plan, station: Station, light_s: float) -> SortieShape:
    """The shape of a sortie that lights ``station`` of ``plan`` for ``light_s`` seconds."""
    sc = plan.scenario
    return SortieShape(
        origin=sc.origin,
        base_xy_m=sc.base,
        station_xy_m=station.center,
        altitude_m=station.altitude_m,
        speed_mps=sc.model.speed_mps,
        light_s=light_s,
    )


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
    return sortie_items(sortie_shape(plan, station, flight.light_s))
