"""Mission items: the one type every part uses, its wire form, and the sortie they make.

:class:`MissionItem` is what the planner writes to QGC files, what ``skylamp run`` uploads and
what the bridge stores: the fields of MISSION_ITEM_INT with the position in degrees (global
frames) or metres (local ones), as MISSION_ITEM and the QGC files carry it. Its wire form is
:attr:`MissionItem.wire_xy` / :meth:`MissionItem.from_wire`: MISSION_ITEM_INT's integers,
degrees × 1e7 for global frames and metres × 1e4 for local ones (MAVLink common.xml). The
conversion is exact both ways for any int32 (a float64 holds x / 1e7 to far better than half a
unit), so an item stored from the wire is sent back bit for bit.

One drone's sortie as MAVLink mission items is :func:`sortie_items` of a :class:`SortieShape`
(origin, base, the drone's pad, station, hold and exit points, transit layer, altitude, speed,
hold and light time); the planner (:func:`mission_items`, from the plan's ``Flight``) and the
station's dispatcher (``gcs.run.dispatch.duty_mission``) both call it.

PX4 convention: seq 0 is the first real item, there is no home item (the WPL writer in
:mod:`planner.qgc` prepends the home line ArduPilot and MAVProxy expect). Positional items use
``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (3): latitude/longitude in degrees, with the scenario's
``origin`` as the base's position (:meth:`planner.plan.Plan.geo`), altitude in metres above
the base. Items without a position
(speed, relay, return) use ``MAV_FRAME_MISSION`` (2), as QGC writes them.

A sortie, in order (the path of ``planner.paths.Flight``: the drone's pad P, its transit
layer, the hold point H beside the station S and the exit point X opposite it;
``docs/separation.md``; the indices are :class:`SortieSeq`)::

    0  NAV_TAKEOFF           climb at the pad to the transit layer (current = 1)
    1  DO_CHANGE_SPEED       ground speed = model speed_mps (the SDK's ≤ 1 m/s)
    2  NAV_WAYPOINT          above H, at the layer
    3  NAV_WAYPOINT          down to the station height at H
    4  DO_SET_RELAY 0 on     lamp on (the bridge maps relay 0 to the TT's `EXT led`)
    5  NAV_LOITER_TIME       hold at H until the swap (param1, s); NAV_LOITER_UNLIM for a live
                             hand-over: the station releases it (MISSION_SET_CURRENT 6)
    6  NAV_WAYPOINT          in to S
    7  NAV_LOITER_TIME       hover lighting for the sortie's on-station time (param1, s)
    8  NAV_WAYPOINT          out by the exit lane to X
    9  DO_SET_RELAY 0 off    lamp off
    10 NAV_WAYPOINT          up to the layer at X
    11 NAV_WAYPOINT          above P, at the layer
    12 NAV_LAND              land on P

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
    from planner.paths import Flight
    from planner.plan import Plan, Sortie, Station

__all__ = [
    "GLOBAL_FRAMES",
    "MAV_CMD_DO_CHANGE_SPEED",
    "MAV_CMD_DO_SET_RELAY",
    "MAV_CMD_NAV_LAND",
    "MAV_CMD_NAV_LOITER_TIME",
    "MAV_CMD_NAV_LOITER_UNLIM",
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
MAV_CMD_NAV_LOITER_UNLIM = 17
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
    TO_HOLD = 2
    DOWN_AT_HOLD = 3
    LAMP_ON = 4
    HOLD = 5
    MOVE_IN = 6
    LOITER = 7  # the lighting hover on station
    EXIT = 8
    LAMP_OFF = 9
    RISE = 10
    TO_PAD = 11
    LAND = 12


@dataclass(frozen=True)
class SortieShape:
    """What one sortie's mission depends on: where the base is on Earth (``origin``) and in
    the scene (``base_xy_m``), the drone's pad, the station's scene point and height, its
    hold and exit points, the transit layer, the ground speed, how long it holds beside the
    station (``None``: until released) and how long it lights."""

    origin: Origin
    base_xy_m: tuple[float, float]
    station_xy_m: tuple[float, float]
    altitude_m: float
    speed_mps: float
    light_s: float
    pad_xy_m: tuple[float, float]
    hold_xy_m: tuple[float, float]
    exit_xy_m: tuple[float, float]
    layer_m: float
    hold_s: float | None = 0.0


def sortie_items(shape: SortieShape) -> list[MissionItem]:
    """The mission items of one sortie, in :class:`SortieSeq` order (PX4: no home item)."""
    bx, by = shape.base_xy_m
    h, z = shape.altitude_m, shape.layer_m

    def geo(p: tuple[float, float]) -> tuple[float, float]:
        lat, lon, _ = enu_to_geo(shape.origin, p[0] - bx, p[1] - by, 0.0)
        return lat, lon

    pad, hold, st, ext = (geo(p) for p in (shape.pad_xy_m, shape.hold_xy_m,
                                           shape.station_xy_m, shape.exit_xy_m))  # fmt: skip
    rel, mis = MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_MISSION
    relay = float(LAMP_RELAY)

    def wp(p: tuple[float, float], alt: float) -> MissionItem:
        return MissionItem(MAV_CMD_NAV_WAYPOINT, rel, param2=ACCEPT_RADIUS_M, x_lat=p[0],
                           y_lon=p[1], z_alt=alt)  # fmt: skip

    if shape.hold_s is None:
        hold_item = MissionItem(MAV_CMD_NAV_LOITER_UNLIM, rel, x_lat=hold[0], y_lon=hold[1],
                                z_alt=h)  # fmt: skip
    else:
        hold_item = MissionItem(MAV_CMD_NAV_LOITER_TIME, rel, round(shape.hold_s, 1),
                                x_lat=hold[0], y_lon=hold[1], z_alt=h)  # fmt: skip
    rows = {
        SortieSeq.TAKEOFF: MissionItem(MAV_CMD_NAV_TAKEOFF, rel, x_lat=pad[0], y_lon=pad[1],
                                       z_alt=z),
        SortieSeq.SPEED: MissionItem(MAV_CMD_DO_CHANGE_SPEED, mis, 1.0, shape.speed_mps, -1.0),
        SortieSeq.TO_HOLD: wp(hold, z),
        SortieSeq.DOWN_AT_HOLD: wp(hold, h),
        SortieSeq.LAMP_ON: MissionItem(MAV_CMD_DO_SET_RELAY, mis, relay, 1.0),
        SortieSeq.HOLD: hold_item,
        SortieSeq.MOVE_IN: wp(st, h),
        SortieSeq.LOITER: MissionItem(MAV_CMD_NAV_LOITER_TIME, rel, round(shape.light_s, 1),
                                      x_lat=st[0], y_lon=st[1], z_alt=h),
        SortieSeq.EXIT: wp(ext, h),
        SortieSeq.LAMP_OFF: MissionItem(MAV_CMD_DO_SET_RELAY, mis, relay, 0.0),
        SortieSeq.RISE: wp(ext, z),
        SortieSeq.TO_PAD: wp(pad, z),
        SortieSeq.LAND: MissionItem(MAV_CMD_NAV_LAND, rel, x_lat=pad[0], y_lon=pad[1]),
    }  # fmt: skip
    return [replace(rows[seq], seq=int(seq), current=int(seq == 0)) for seq in SortieSeq]


def sortie_shape(
    plan: Plan,
    station: Station,
    light_s: float,
    *,
    flight: Flight | None = None,
    pad_xy_m: tuple[float, float] | None = None,
    layer_m: float | None = None,
    hold_s: float | None = 0.0,
) -> SortieShape:
    """The shape of a sortie that lights ``station`` of ``plan`` for ``light_s`` seconds:
    the path of ``flight`` (default: the station's first planned flight), from ``pad_xy_m``
    on ``layer_m`` where given (a run flies a duty on whichever drone is free)."""
    sc = plan.scenario
    fl = flight if flight is not None else plan.flight(station.id, 0)
    g = fl.geometry
    return SortieShape(
        origin=sc.origin,
        base_xy_m=sc.base,
        station_xy_m=station.center,
        altitude_m=station.altitude_m,
        speed_mps=sc.model.speed_mps,
        light_s=light_s,
        pad_xy_m=g.pad if pad_xy_m is None else pad_xy_m,
        hold_xy_m=g.hold,
        exit_xy_m=g.exit,
        layer_m=g.layer_m if layer_m is None else layer_m,
        hold_s=hold_s,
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
    """The mission items of drone ``uav``'s ``sortie``-th flight (PX4: no home item), with
    the plan's hold and lighting times."""
    station, so = sortie_of(plan, uav, sortie)
    fl = plan.flight(station.id, station.sorties.index(so))
    return sortie_items(sortie_shape(plan, station, fl.light_s, flight=fl, hold_s=fl.hold_s))
