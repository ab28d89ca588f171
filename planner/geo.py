"""Local ENU metres ↔ latitude/longitude/altitude around the base, on a flat tangent plane.

MAVLink tools want geodetic positions; skylamp plans in local metres (x east, y north, z up,
origin at the base). The base's geodetic position (the scenario's ``origin``, or ``--home``)
anchors a local tangent plane: one metre north is ``1/M`` radians of latitude and one metre
east ``1/((N + h0)·cos φ0)`` radians of longitude, with M and N the WGS-84 meridian and
prime-vertical radii of curvature at the origin's latitude φ0 and h0 its altitude. Altitude
is the origin's altitude plus ``up_m`` (the earth-curvature drop, 0.8 mm at 100 m, is left
out, as MAVLink's relative altitudes do).

Accuracy, against the exact local tangent plane (geodetic → ECEF → ENU at the origin): the
horizontal error is about ``d²·tan φ0 / (2R)`` for a displacement ``d`` — 0.03 mm at 20 m,
0.7 mm at 100 m and 7 cm at 1 km at 40° latitude (1.5 mm / 15 cm at 60°); the tests check
these bounds. A Tello flies within tens of metres of its base, so for skylamp the conversion
is exact. The two directions are exact inverses of each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Origin", "enu_to_geo", "geo_to_enu", "meters_per_degree"]

_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True)
class Origin:
    """Geodetic position of the base: latitude/longitude in degrees, altitude in metres AMSL."""

    lat_deg: float
    lon_deg: float
    alt_m: float


def meters_per_degree(lat_deg: float, alt_m: float = 0.0) -> tuple[float, float]:
    """Metres per degree of latitude and of longitude at ``lat_deg``, ``alt_m`` above WGS-84."""
    phi = math.radians(lat_deg)
    s2 = math.sin(phi) ** 2
    w = math.sqrt(1.0 - _WGS84_E2 * s2)
    meridian_m = _WGS84_A_M * (1.0 - _WGS84_E2) / w**3 + alt_m
    prime_vertical_m = _WGS84_A_M / w + alt_m
    return math.radians(1.0) * meridian_m, math.radians(1.0) * prime_vertical_m * math.cos(phi)


def enu_to_geo(
    origin: Origin, east_m: float, north_m: float, up_m: float = 0.0
) -> tuple[float, float, float]:
    """Latitude (deg), longitude (deg), altitude (m AMSL) of a local point."""
    m_lat, m_lon = meters_per_degree(origin.lat_deg, origin.alt_m)
    return (
        origin.lat_deg + north_m / m_lat,
        origin.lon_deg + east_m / m_lon,
        origin.alt_m + up_m,
    )


def geo_to_enu(
    origin: Origin, lat_deg: float, lon_deg: float, alt_m: float | None = None
) -> tuple[float, float, float]:
    """East, north, up (m) of a geodetic point; ``alt_m=None`` gives up = 0."""
    m_lat, m_lon = meters_per_degree(origin.lat_deg, origin.alt_m)
    up = 0.0 if alt_m is None else alt_m - origin.alt_m
    return (lon_deg - origin.lon_deg) * m_lon, (lat_deg - origin.lat_deg) * m_lat, up
