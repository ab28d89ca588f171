"""Light on the ground in lux: a drone's lamp as a point source, and what it takes to light a user.

Theory of operation
-------------------
A lamp of on-axis intensity ``I`` (candela) hovering at height ``h`` lights a floor point at
horizontal distance ``r`` with the point-source (inverse-square, cosine) law

    E = I · cos³θ / h²,   tan θ = r / h,

inside its beam (``θ ≤ β``, the beam half-angle) and not at all outside it (docs/lighting.md
gives the sources). Light from several lamps adds up.

Planning reduces to the paper's disc model exactly. For a fixed height, ``E`` falls with
``r``; the lit disc of a target ``E*`` at height ``h`` has the radius where either the beam
ends or ``E`` drops to ``E*``. The largest reach of a target is at the height where both
happen together when the beam is narrower than ``θ₀ = atan(√2) ≈ 54.74°`` (for a point at
distance ``r``, ``I·h/(h²+r²)^{3/2}`` is largest at the height ``h = r/√2``); for a wider
beam, reach peaks at ``θ₀`` itself. So with the *effective* half-angle ``α = min(β, θ₀)``
a user with target ``E*`` is lit by any station within ``h·tan α`` horizontally at any
height ``h ≤ h_max(E*)``, where

    h_max(E*) = sqrt(I · cos³α / E*),

and no station outside that region lights it on its own. That is the paper's model with the
level's altitude band replaced by ``[h_min, min(h_ceiling, h_max(E*))]``: the cover solver
(:mod:`planner.cover`) plans lux targets unchanged. Overlapping discs may add light beyond
that; :func:`redundant_stations` finds stations whose users the others already light.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = [
    "PEAK_REACH_ANGLE_DEG",
    "Lamp",
    "Source",
    "illuminance_lx",
    "illuminance_at_lx",
    "illuminance_grid_lx",
    "max_altitude_m",
    "redundant_stations",
    "required_intensity_cd",
    "uniformity",
]

#: For a floor point at distance ``r``, ``E`` is largest from the height where tan θ = √2.
PEAK_REACH_ANGLE_DEG = math.degrees(math.atan(math.sqrt(2.0)))


@dataclass(frozen=True)
class Lamp:
    """A downward lamp: on-axis intensity (cd) and beam half-angle (degrees, 0 < β < 89)."""

    intensity_cd: float = 1100.0
    beam_half_angle_deg: float = 30.0

    @property
    def cover_half_angle_deg(self) -> float:
        """The effective half-angle of the disc model (see the module's theory of operation)."""
        return min(self.beam_half_angle_deg, PEAK_REACH_ANGLE_DEG)

    @property
    def cover_tan(self) -> float:
        return math.tan(math.radians(self.cover_half_angle_deg))


@dataclass(frozen=True)
class Source:
    """A lit lamp in the air: local position (m, x east / y north) and height above the floor."""

    x_m: float
    y_m: float
    altitude_m: float


def illuminance_lx(lamp: Lamp, sources: Iterable[Source], x_m: float, y_m: float) -> float:
    """Horizontal illuminance at floor point (x, y) from every source, in lux."""
    total = 0.0
    cos_beam = math.cos(math.radians(lamp.beam_half_angle_deg))
    for s in sources:
        h = s.altitude_m
        if h <= 0.0:
            continue
        d = math.hypot(math.hypot(x_m - s.x_m, y_m - s.y_m), h)
        cos_t = h / d
        if cos_t + 1e-12 < cos_beam:
            continue  # outside the beam
        total += lamp.intensity_cd * cos_t**3 / (h * h)
    return total


def illuminance_grid_lx(
    lamp: Lamp, sources: Sequence[Source], xs_m: NDArray[np.float64], ys_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Illuminance on the grid ``xs × ys`` (shape ``(len(ys), len(xs))``), in lux."""
    gx, gy = np.meshgrid(np.asarray(xs_m, dtype=np.float64), np.asarray(ys_m, dtype=np.float64))
    total = np.zeros_like(gx)
    cos_beam = math.cos(math.radians(lamp.beam_half_angle_deg))
    for s in sources:
        h = s.altitude_m
        if h <= 0.0:
            continue
        cos_t = h / np.sqrt((gx - s.x_m) ** 2 + (gy - s.y_m) ** 2 + h * h)
        lit = cos_t + 1e-12 >= cos_beam
        total += np.where(lit, lamp.intensity_cd * cos_t**3 / (h * h), 0.0)
    return total


def contributions(
    lamp: Lamp, sources: Sequence[Source], xy_m: NDArray[np.float64]
) -> list[tuple[NDArray[np.intp], NDArray[np.float64]]]:
    """Per source: the indices of the points inside its beam and the lux it gives each.

    Points are found with a k-d tree (a beam reaches ``h·tan β``), so a plan of thousands of
    stations over tens of thousands of users costs the lit pairs only.
    """
    pts = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0:
        return [(np.zeros(0, dtype=np.intp), np.zeros(0)) for _ in sources]
    tree = cKDTree(pts)
    tan_b = math.tan(math.radians(lamp.beam_half_angle_deg))
    out: list[tuple[NDArray[np.intp], NDArray[np.float64]]] = []
    for s in sources:
        h = s.altitude_m
        if h <= 0.0:
            out.append((np.zeros(0, dtype=np.intp), np.zeros(0)))
            continue
        idx = np.asarray(tree.query_ball_point((s.x_m, s.y_m), h * tan_b * (1 + 1e-9)), np.intp)
        r2 = (pts[idx, 0] - s.x_m) ** 2 + (pts[idx, 1] - s.y_m) ** 2
        cos_t = h / np.sqrt(r2 + h * h)
        out.append((idx, lamp.intensity_cd * cos_t**3 / (h * h)))
    return out


def illuminance_at_lx(
    lamp: Lamp, sources: Sequence[Source], xy_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Illuminance at each of the points ``xy_m`` (shape ``(n, 2)``) from every source."""
    total = np.zeros(len(np.asarray(xy_m).reshape(-1, 2)), dtype=np.float64)
    for idx, lux in contributions(lamp, sources, xy_m):
        np.add.at(total, idx, lux)
    return total


def max_altitude_m(lamp: Lamp, target_lx: float) -> float:
    """The highest a station may hover and still give ``target_lx`` over its whole disc."""
    cos_a = math.cos(math.radians(lamp.cover_half_angle_deg))
    return math.sqrt(lamp.intensity_cd * cos_a**3 / target_lx)


def required_intensity_cd(target_lx: float, altitude_m: float) -> float:
    """The on-axis intensity that gives ``target_lx`` straight below a lamp at ``altitude_m``."""
    return target_lx * altitude_m * altitude_m


def uniformity(values_lx: Sequence[float]) -> float:
    """EN 1838's max:min ratio over the given points (inf if a point is dark)."""
    lo = min(values_lx)
    return math.inf if lo <= 0.0 else max(values_lx) / lo


def redundant_stations(
    lamp: Lamp,
    stations: Sequence[Source],
    users_xy: Sequence[tuple[float, float]],
    targets_lx: Sequence[float],
) -> list[int]:
    """Stations that can go because the others' summed light already meets every target.

    Greedy, smallest contribution first: a station is dropped when every user it reaches
    still gets at least its target from the stations that remain. Returns the dropped
    indices, ascending.
    """
    xy = np.asarray(users_xy, dtype=np.float64).reshape(-1, 2)
    need = np.asarray(targets_lx, dtype=np.float64) * (1.0 - 1e-9)
    per = contributions(lamp, stations, xy)
    total = np.zeros(len(xy), dtype=np.float64)
    for idx, lux in per:
        np.add.at(total, idx, lux)
    gone: list[int] = []
    order = sorted(range(len(stations)), key=lambda k: (float(per[k][1].sum()), k))
    for k in order:
        if len(gone) == len(stations) - 1:
            break
        idx, lux = per[k]
        left = total.copy()
        np.subtract.at(left, idx, lux)
        if np.all(left[idx] >= need[idx]):
            total = left
            gone.append(k)
    return sorted(gone)
