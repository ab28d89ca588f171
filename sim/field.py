"""How a real Tello differs from a perfect one: the SITL's field realism, as plain data.

:class:`FieldConfig` holds every number (each with its source in ``docs/sitl.md#field-realism``
and ``docs/tello-field.md``; *unsourced* ones are marked and configurable). A
:class:`~sim.tello.SimTello` given one flies with per-move distance and heading error, drifts in
hover, loses its vision positioning (VPS) in the dark or too high and then drifts in attitude
mode and refuses moves, lands itself after 3 s without VPS above 6 m, heats up on the ground
and shuts down, and sees mission pads. Without one (``field=None``) it is the exact model the
unit tests need.

:class:`FieldScene` is what the drones of one swarm share: the site's floor light and pads,
and every drone's lamp, so a drone overhead with its lamp on lights the floor that another
drone's VPS looks at. Pure functions here; the model calls them with its own state.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Protocol

from planner.illuminance import Lamp, Source, illuminance_lx
from planner.scenario import Site

__all__ = [
    "FieldConfig",
    "FieldScene",
    "LampCarrier",
    "MissionPad",
    "PadFix",
    "pad_fix",
    "with_site",
]

# Mission pad detection window (Mission Pad user guide): 0.3-1.2 m, footprint 0.4 m square at
# 0.3 m growing linearly to 1.0 m square at 1.2 m.
PAD_MIN_H_M = 0.3
PAD_MAX_H_M = 1.2
PAD_FOOT_MIN_M = 0.4
PAD_FOOT_MAX_M = 1.0


@dataclass(frozen=True)
class MissionPad:
    """A mission pad on the floor: its number (``m1``..``m8``) and local position (m).
    Pads lie with their x axis east and y axis north (a convention of this SITL)."""

    mid: int
    x_m: float
    y_m: float


@dataclass(frozen=True)
class FieldConfig:
    """Real-Tello imperfections; ``FieldConfig()`` is all of them with the documented values."""

    seed: int = 0
    move_error_frac: float = 0.06  # ± uniform per move: `forward 90` flies 85-95 cm
    heading_error_deg: float = 2.0  # ± uniform per move and per turn (unsourced)
    hover_drift_cm_min: float = 5.0  # with VPS, a constant drift per hover (unsourced)
    atti_drift_cm_s: float = 10.0  # without VPS, attitude mode (unsourced)
    floor_lux: float | None = None  # the site's floor light; None: a lit floor (VPS has light)
    vps_min_lux: float = 300.0  # RMTT manual
    vps_max_lux: float = 100_000.0  # RMTT manual
    vps_min_h_m: float = 0.3  # RMTT manual
    vps_max_h_m: float = 30.0  # RMTT manual (10 m for a plain Tello; see vps_max_for)
    atti_land_above_m: float = 6.0  # RMTT manual: above 6 m, 3 s without VPS lands it
    atti_land_after_s: float = 3.0
    heat: bool = True
    ambient_c: float = 40.0  # temph of a cold drone (the SITL's old fixed floor)
    shutdown_c: float = 96.0  # highest temph seen on the ground before the shutdown
    idle_shutdown_s: float = 240.0  # on the ground, powered, no `motoron`: ~4 min
    high_temp_c: float = 85.0  # takeoff answers `error, high temp` from here (unsourced)
    cool_c_s: float = 0.5  # flying or `motoron` (unsourced)
    motoron_w: float = 4.0  # props idling on the ground (unsourced)
    pads: tuple[MissionPad, ...] = ()
    lamp: Lamp = field(default_factory=Lamp)  # a drone's lamp, lighting the floor below it

    @property
    def heat_c_s(self) -> float:
        """How fast temph rises on the ground: cold to shutdown in ``idle_shutdown_s``."""
        return (self.shutdown_c - self.ambient_c) / self.idle_shutdown_s

    def vps_max_for(self, hardware: str) -> float:
        return self.vps_max_h_m if hardware == "RMTT" else min(self.vps_max_h_m, 10.0)


class LampCarrier(Protocol):
    """What the scene reads of a drone: where it is and whether its lamp is on."""

    x_m: float
    y_m: float
    height_m: float

    @property
    def lamp_on(self) -> bool: ...


class FieldScene:
    """The site the drones of one swarm share: its config and every drone's lamp."""

    def __init__(self, config: FieldConfig) -> None:
        self.config = config
        self.floor_lux_now = config.floor_lux  # the site's light may change (a power cut)
        self._drones: list[LampCarrier] = []

    def register(self, drone: LampCarrier) -> None:
        self._drones.append(drone)

    def floor_lux(self, x_m: float, y_m: float) -> float:
        """Light on the floor at (x, y): the site's own plus every lit lamp above it."""
        base = self.floor_lux_now
        if base is None:
            return math.inf  # a lit site: no need to add the lamps
        lamps = [Source(d.x_m, d.y_m, d.height_m) for d in self._lit()]
        return base + illuminance_lx(self.config.lamp, lamps, x_m, y_m)

    def _lit(self) -> Iterable[LampCarrier]:
        return (d for d in self._drones if d.lamp_on and d.height_m > 0.0)


@dataclass(frozen=True)
class PadFix:
    """A pad seen below: its number and the drone's position in the pad's frame (cm)."""

    mid: int
    x_cm: int
    y_cm: int
    z_cm: int


def pad_fix(
    pads: Iterable[MissionPad], x_m: float, y_m: float, h_m: float, yaw_deg: float
) -> PadFix | None:
    """The nearest pad inside the downward camera's footprint, or None.

    The footprint is a square in the drone's body frame whose side grows linearly from 0.4 m at
    0.3 m to 1.0 m at 1.2 m; outside 0.3-1.2 m no pad is seen."""
    if not PAD_MIN_H_M <= h_m <= PAD_MAX_H_M:
        return None
    f = (h_m - PAD_MIN_H_M) / (PAD_MAX_H_M - PAD_MIN_H_M)
    half = (PAD_FOOT_MIN_M + f * (PAD_FOOT_MAX_M - PAD_FOOT_MIN_M)) / 2.0
    psi = math.radians(yaw_deg)
    best: tuple[float, MissionPad] | None = None
    for p in pads:
        de, dn = p.x_m - x_m, p.y_m - y_m
        fwd = de * math.sin(psi) + dn * math.cos(psi)
        right = de * math.cos(psi) - dn * math.sin(psi)
        if abs(fwd) <= half and abs(right) <= half:
            d = math.hypot(de, dn)
            if best is None or d < best[0]:
                best = (d, p)
    if best is None:
        return None
    pad = best[1]
    return PadFix(
        pad.mid, round((x_m - pad.x_m) * 100), round((y_m - pad.y_m) * 100), round(h_m * 100)
    )


def with_site(config: FieldConfig | None, site: Site | None) -> FieldConfig | None:
    """``config`` with a scene's floor light and mission pads in it (None stays None: the
    exact model knows no site)."""
    if config is None or site is None:
        return config
    return dataclasses.replace(
        config,
        floor_lux=site.floor_lux if site.floor_lux is not None else config.floor_lux,
        pads=tuple(MissionPad(m, x, y) for m, x, y in site.pads) or config.pads,
    )
