"""Geofence zones and rally points: what the FENCE and RALLY mission types hold (pure).

Theory of operation
-------------------
A GCS uploads a geofence as mission items of type FENCE and rally points as items of type
RALLY, with the mission protocol (:mod:`bridge.mission` runs it for every type). This module
turns the stored items into local geometry (metres east and north of home, via
:mod:`planner.geo`) and answers the two questions the vehicle asks:

* is a *point* inside the fence (the breach check, every tick in flight), and
* does a *leg* from one point to another stay inside it (every mission leg at upload, every
  leg as it starts, every reposition).

PX4's rule is followed: a point is inside when it is inside **every** inclusion zone and
outside **every** exclusion zone (and within ``GF_MAX_HOR_DIST`` of home, which the vehicle
checks beside). A leg stays inside an inclusion circle when both its ends do (a disc is
convex); inside an inclusion polygon when both ends do and it crosses no edge (a polygon
may be concave); clear of an exclusion circle when its closest approach to the centre is
beyond the radius; clear of an exclusion polygon when neither end is inside and it crosses
no edge. Altitude limits stay with ``GF_MAX_VER_DIST`` (fence items carry none).

Items (``docs/mavlink-vehicle.md#geofence-and-rally-points``):

=================================== ============================================
item                                meaning
=================================== ============================================
NAV_FENCE_POLYGON_VERTEX_INCLUSION  one vertex (x/y) of a polygon of param1 vertices
NAV_FENCE_POLYGON_VERTEX_EXCLUSION  the same, an area not to enter
NAV_FENCE_CIRCLE_INCLUSION          centre x/y, radius param1 (m)
NAV_FENCE_CIRCLE_EXCLUSION          the same, an area not to enter
NAV_FENCE_RETURN_POINT              kept and downloaded, not used (PX4 ignores it too)
NAV_RALLY_POINT (type RALLY)        a place Return may land instead of home
=================================== ============================================

A polygon's vertices come as ``param1`` consecutive items of the same command, each carrying
the count. Frames must be global (0/3/5/6); a fence that does not contain home, or (in
flight) the vehicle, is refused, where PX4 drops such a zone with a warning.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from bridge.mavlink_dialect import mavlink
from planner.geo import Origin, geo_to_enu
from planner.mission import MissionItem

__all__ = [
    "Circle",
    "Fence",
    "FenceError",
    "Polygon",
    "check_fence_item",
    "check_rally_item",
    "compile_fence",
    "compile_rally",
    "nearest",
]

m = mavlink
POLY_IN = m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_OUT = m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_IN = m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_OUT = m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RETURN_POINT = m.MAV_CMD_NAV_FENCE_RETURN_POINT
FENCE_COMMANDS = {POLY_IN, POLY_OUT, CIRCLE_IN, CIRCLE_OUT, RETURN_POINT}
GLOBAL_FRAMES = {
    m.MAV_FRAME_GLOBAL,
    m.MAV_FRAME_GLOBAL_INT,
    m.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}
MAX_VERTICES = 100

Point = tuple[float, float]  # metres east, north of home


class FenceError(Exception):
    """A fence or rally item (or the set) that cannot be stored: the MAV_MISSION_RESULT and
    a one-line reason naming the item."""

    def __init__(self, result: int, text: str) -> None:
        super().__init__(text)
        self.result = result


@dataclass(frozen=True)
class Circle:
    centre: Point
    radius_m: float
    inclusion: bool
    seq: int  # the item it came from, to name it in a refusal

    @property
    def label(self) -> str:
        side = "inclusion" if self.inclusion else "exclusion"
        return f"{side} circle (item {self.seq})"

    def contains(self, p: Point) -> bool:
        return math.dist(p, self.centre) <= self.radius_m

    def leg_ok(self, a: Point, b: Point) -> bool:
        if self.inclusion:
            return self.contains(a) and self.contains(b)
        return _segment_distance(self.centre, a, b) > self.radius_m


@dataclass(frozen=True)
class Polygon:
    vertices: tuple[Point, ...]
    inclusion: bool
    seq: int  # its first vertex item

    @property
    def label(self) -> str:
        side = "inclusion" if self.inclusion else "exclusion"
        return f"{side} polygon (items {self.seq}..{self.seq + len(self.vertices) - 1})"

    def contains(self, p: Point) -> bool:
        """Ray casting (even-odd); the polygon must not cross itself."""
        x, y = p
        inside = False
        vs = self.vertices
        for i in range(len(vs)):
            (x1, y1), (x2, y2) = vs[i - 1], vs[i]
            if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
                inside = not inside
        return inside

    def crosses(self, a: Point, b: Point) -> bool:
        vs = self.vertices
        return any(_segments_cross(a, b, vs[i - 1], vs[i]) for i in range(len(vs)))

    def leg_ok(self, a: Point, b: Point) -> bool:
        if self.inclusion:
            return self.contains(a) and self.contains(b) and not self.crosses(a, b)
        return not (self.contains(a) or self.contains(b) or self.crosses(a, b))


Zone = Circle | Polygon


@dataclass(frozen=True)
class Fence:
    """The uploaded zones; an empty fence allows everything (the distance limits remain)."""

    zones: tuple[Zone, ...] = ()

    def why_outside(self, p: Point) -> str | None:
        """The first zone the point ``p`` breaks, or None."""
        for zone in self.zones:
            if zone.contains(p) != zone.inclusion:
                return f"outside {zone.label}" if zone.inclusion else f"inside {zone.label}"
        return None

    def why_leg(self, a: Point, b: Point) -> str | None:
        """The first zone the leg from ``a`` to ``b`` leaves or enters, or None."""
        for zone in self.zones:
            if not zone.leg_ok(a, b):
                return f"leaves {zone.label}" if zone.inclusion else f"enters {zone.label}"
        return None


def _cross(o: Point, a: Point, b: Point) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _segments_cross(a: Point, b: Point, c: Point, d: Point) -> bool:
    """Whether segment ab and segment cd intersect (touching counts)."""
    d1, d2 = _cross(c, d, a), _cross(c, d, b)
    d3, d4 = _cross(a, b, c), _cross(a, b, d)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 and d2 and d3 and d4:
        return True

    def on(p: Point, q: Point, r: Point) -> bool:  # r on segment pq, given collinear
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(
            p[1], q[1]
        )

    return (
        (d1 == 0 and on(c, d, a))
        or (d2 == 0 and on(c, d, b))
        or (d3 == 0 and on(a, b, c))
        or (d4 == 0 and on(a, b, d))
    )


def _segment_distance(p: Point, a: Point, b: Point) -> float:
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / length2))
    return math.dist(p, (ax + t * dx, ay + t * dy))


def _position(item: MissionItem, home: Origin) -> Point:
    east, north, _ = geo_to_enu(home, item.x_lat, item.y_lon, None)
    return east, north


def _check_frame(item: MissionItem) -> None:
    if item.frame not in GLOBAL_FRAMES:
        raise FenceError(m.MAV_MISSION_UNSUPPORTED_FRAME, f"item {item.seq}: frame {item.frame}")
    if not (-90 <= item.x_lat <= 90 and -180 <= item.y_lon <= 180):
        raise FenceError(m.MAV_MISSION_INVALID_PARAM5_X, f"item {item.seq}: not on Earth")


def check_fence_item(item: MissionItem) -> None:
    """Refuse a FENCE item that can never be part of a fence (raises :class:`FenceError`)."""
    seq, cmd = item.seq, item.command
    if cmd not in FENCE_COMMANDS:
        raise FenceError(m.MAV_MISSION_UNSUPPORTED, f"item {seq}: command {cmd} is no fence item")
    _check_frame(item)
    if cmd in (CIRCLE_IN, CIRCLE_OUT) and not (math.isfinite(item.param1) and item.param1 > 0):
        raise FenceError(m.MAV_MISSION_INVALID_PARAM1, f"item {seq}: radius {item.param1:g} m")
    if cmd in (POLY_IN, POLY_OUT) and not (
        math.isfinite(item.param1) and item.param1 == int(item.param1)
        and 3 <= item.param1 <= MAX_VERTICES
    ):  # fmt: skip
        raise FenceError(
            m.MAV_MISSION_INVALID_PARAM1, f"item {seq}: polygon of {item.param1:g} vertices"
        )


def check_rally_item(item: MissionItem) -> None:
    if item.command != m.MAV_CMD_NAV_RALLY_POINT:
        text = f"item {item.seq}: command {item.command} is no rally point"
        raise FenceError(m.MAV_MISSION_UNSUPPORTED, text)
    _check_frame(item)


def compile_fence(items: Sequence[MissionItem], home: Origin) -> Fence:
    """The fence a complete FENCE upload describes (each item already passed
    :func:`check_fence_item`); raises :class:`FenceError` for a polygon cut short."""
    zones: list[Zone] = []
    i = 0
    while i < len(items):
        item = items[i]
        if item.command == RETURN_POINT:
            i += 1
        elif item.command in (CIRCLE_IN, CIRCLE_OUT):
            centre = _position(item, home)
            zones.append(Circle(centre, item.param1, item.command == CIRCLE_IN, item.seq))
            i += 1
        else:
            count = int(item.param1)
            group = items[i : i + count]
            if len(group) < count or any(
                v.command != item.command or v.param1 != item.param1 for v in group
            ):
                raise FenceError(
                    m.MAV_MISSION_INVALID,
                    f"item {item.seq}: polygon of {count} vertices is cut short",
                )
            zones.append(
                Polygon(tuple(_position(v, home) for v in group), item.command == POLY_IN, item.seq)
            )
            i += count
    return Fence(tuple(zones))


def compile_rally(items: Sequence[MissionItem], home: Origin) -> tuple[Point, ...]:
    """The rally points (metres east, north of home) of a complete RALLY upload."""
    return tuple(_position(item, home) for item in items)


def nearest(p: Point, points: Sequence[Point]) -> Point | None:
    """The point of ``points`` nearest ``p`` (None if there are none)."""
    return min(points, key=lambda q: math.dist(p, q), default=None)
