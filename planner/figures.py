"""The plan's figures, as PNG files in ``DIR/figures/`` (matplotlib, Agg, no pyplot state).

- ``sa_convergence.png``: the paper's Fig. 9/10 — SA's objective f (current and best so
  far) against the temperature, per station, with the exact optimum dashed.
- ``service_map_2d.png``: Fig. 12–14 (a) — users coloured by level, each station's lit disc,
  the paths from the base.
- ``service_map_3d.png``: Fig. 12–14 (b) — the same in 3D with the hover heights and the
  light cones' footprints.
- ``battery.png``: forecast battery of every drone over time, with the landing floor.
- ``illuminance_map.png``: the ground's planned illuminance with every station lit (log
  colour scale, isolux contours at the EN 1838 targets), users marked by whether their
  target is met.

Figures are drawn on :class:`matplotlib.figure.Figure` objects (the Agg canvas), never through
``pyplot``, so nothing global is touched and nothing is left open.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.patches import Circle as DiscPatch

from planner.illuminance import illuminance_grid_lx
from planner.plan import Plan, battery_trace
from planner.tello import AUTO_LAND_BATTERY_PCT

__all__ = ["LEVEL_COLOURS", "write_figures"]

LEVEL_COLOURS = {1: "#e6b800", 2: "#e67300", 3: "#7a3db8"}
_DPI = 110
_MAX_LABELLED = 12  # beyond this many stations/drones, labels would hide the figure


def _saved(fig: Figure, path: Path) -> Path:
    """Lay ``fig`` out and write it to ``path``."""
    fig.tight_layout()
    fig.savefig(path)
    return path


def _sa_convergence(plan: Plan, path: Path) -> Path:
    fig = Figure(figsize=(7.0, 4.2), dpi=_DPI)
    ax = fig.add_subplot()
    for st in plan.stations:
        if not st.sa.ran:
            continue
        temps = [row[0] for row in st.sa.trace]
        line = ax.plot(temps, [row[2] for row in st.sa.trace], lw=1.6, label=f"{st.id} best f")
        colour = line[0].get_color()
        ax.plot(temps, [row[1] for row in st.sa.trace], lw=0.6, alpha=0.45, color=colour)
        ax.axhline(st.sa.exact_radius_m, ls="--", lw=0.9, color=colour)
    ax.set_xscale("log")
    ax.invert_xaxis()
    ax.set_xlabel("temperature T (cooling 0.99 per level, 100 proposals each)")
    ax.set_ylabel("f = distance to farthest user (m)")
    gap = plan.solver.sa_gap_pct
    ax.set_title(
        f"{plan.scenario.name}: simulated annealing vs exact (dashed); worst gap "
        + ("n/a" if gap is None else f"{gap:.4f} %"),
        fontsize=9,
    )
    if any(st.sa.ran for st in plan.stations):
        ax.legend(fontsize=8, loc="upper right")
    else:
        ax.text(0.5, 0.5, "no station with two or more users", transform=ax.transAxes, ha="center")
    ax.grid(alpha=0.3)
    return _saved(fig, path)


def _polylines(rows: Sequence[Sequence[tuple[float, ...]]]) -> list[list[float]]:
    """Many polylines as one: coordinate lists joined by NaN breaks (one artist, fast)."""
    dims = len(rows[0][0]) if rows and rows[0] else 2
    out: list[list[float]] = [[] for _ in range(dims)]
    for row in rows:
        for pt in row:
            for d in range(dims):
                out[d].append(pt[d])
        for d in range(dims):
            out[d].append(math.nan)
    return out


_MAX_COLOURED_FLIGHTS = 20


def _draw_flights(ax: Any, plan: Plan, three_d: bool) -> None:
    """Each sortie's deconflicted path (pad → layer → hold → station → exit → pad), one
    colour per drone; beyond :data:`_MAX_COLOURED_FLIGHTS` one grey artist for all."""
    rows = [
        [(w.x_m, w.y_m, w.z_m) if three_d else (w.x_m, w.y_m) for w in f.track.points]
        for f in plan.flights
    ]
    if not rows:
        return
    if len(rows) > _MAX_COLOURED_FLIGHTS:
        ax.plot(*_polylines(rows), color="0.4", lw=0.6, alpha=0.6)
        return
    cmap = matplotlib.colormaps["tab10"]
    seen: set[int] = set()
    for f, row in zip(plan.flights, rows, strict=True):
        colour = cmap((f.uav - 1) % 10)
        label = None if f.uav in seen else f"UAV {f.uav} path"
        seen.add(f.uav)
        ax.plot(*_polylines([row]), color=colour, lw=1.0, alpha=0.85, label=label)
    pads = sorted({f.geometry.pad for f in plan.flights})
    if three_d:
        ax.scatter([p[0] for p in pads], [p[1] for p in pads], [0.0] * len(pads), color="0.3",
                   marker="s", s=12)  # fmt: skip
    else:
        ax.plot([p[0] for p in pads], [p[1] for p in pads], ls="none", marker="s", ms=4,
                color="0.3", label="pads")  # fmt: skip


def _service_map(plan: Plan, path: Path) -> Path:
    sc = plan.scenario
    fig = Figure(figsize=(6.4, 6.0), dpi=_DPI)
    ax = fig.add_subplot()
    bx, by = sc.base
    discs = [DiscPatch(st.center, st.radius_m) for st in plan.stations]
    ax.add_collection(
        PatchCollection(
            discs,
            facecolors=[LEVEL_COLOURS[st.level] for st in plan.stations],
            edgecolors="k",
            linewidths=0.6,
            linestyles="--",
            alpha=0.25,
        )
    )
    _draw_flights(ax, plan, three_d=False)
    ax.plot(
        [st.center[0] for st in plan.stations],
        [st.center[1] for st in plan.stations],
        ls="none",
        marker="+",
        color="k",
        ms=9,
    )
    if len(plan.stations) <= _MAX_LABELLED:
        for st in plan.stations:
            uavs = ",".join(str(u) for u in sorted({so.uav for so in st.sorties}))
            ax.annotate(
                f"{st.id} h={st.altitude_m:.2f} m\nUAV {uavs}",
                st.center,
                textcoords="offset points",
                xytext=(6, 6),
                fontsize=7,
            )
    for level, colour in LEVEL_COLOURS.items():
        xs = [u.x_m for u in sc.users if u.level == level]
        ys = [u.y_m for u in sc.users if u.level == level]
        if xs:
            ax.scatter(xs, ys, s=16, color=colour, edgecolor="k", lw=0.4, label=f"level {level}")
    ax.plot(bx, by, marker="s", color="k", ms=7, ls="none", label="base")
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(f"{sc.name}: {len(plan.stations)} stations, {plan.uavs_required} UAVs", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    return _saved(fig, path)


def _service_map_3d(plan: Plan, path: Path) -> Path:
    sc = plan.scenario
    fig = Figure(figsize=(6.6, 5.6), dpi=_DPI)
    ax = fig.add_subplot(projection="3d")
    bx, by = sc.base
    ring = [2.0 * math.pi * k / 48 for k in range(49)]
    _draw_flights(ax, plan, three_d=True)
    for level, colour in LEVEL_COLOURS.items():
        mine = [st for st in plan.stations if st.level == level]
        if not mine:
            continue
        rings = [
            [
                (
                    st.center[0] + st.radius_m * math.cos(a),
                    st.center[1] + st.radius_m * math.sin(a),
                    0.0,
                )
                for a in ring
            ]
            for st in mine
        ]
        ax.plot(*_polylines(rings), color=colour, lw=1.0)
        spokes = [
            [
                (st.center[0], st.center[1], st.altitude_m),
                (
                    st.center[0] + st.radius_m * math.cos(a),
                    st.center[1] + st.radius_m * math.sin(a),
                    0.0,
                ),
            ]
            for st in mine
            for a in ring[::12]
        ]
        ax.plot(*_polylines(spokes), color=colour, lw=0.5, alpha=0.6)
    ax.scatter(
        [st.center[0] for st in plan.stations],
        [st.center[1] for st in plan.stations],
        [st.altitude_m for st in plan.stations],
        color="k",
        marker="^",
        s=30,
    )
    if len(plan.stations) <= _MAX_LABELLED:
        for st in plan.stations:
            ax.text(st.center[0], st.center[1], st.altitude_m + 0.15, st.id, fontsize=7)
    for level, colour in LEVEL_COLOURS.items():
        us = [u for u in sc.users if u.level == level]
        if us:
            ax.scatter(
                [u.x_m for u in us],
                [u.y_m for u in us],
                [0.0] * len(us),
                color=colour,
                s=12,
                label=f"level {level}",
            )
    ax.scatter([bx], [by], [0.0], color="k", marker="s", s=30, label="base")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("height (m)")
    top = max([*(st.altitude_m for st in plan.stations), *plan.layers_m], default=1.0)
    ax.set_zlim(0.0, top * 1.15)
    ax.set_title(f"{sc.name}: hover points and lit footprints", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    return _saved(fig, path)


def _battery(plan: Plan, path: Path) -> Path:
    fig = Figure(figsize=(7.0, 3.8), dpi=_DPI)
    ax = fig.add_subplot()
    labelled = len(plan.uavs) <= _MAX_LABELLED
    for uav in plan.uavs:
        pts = battery_trace(plan, uav)
        ax.plot(
            [p[0] for p in pts],
            [p[1] for p in pts],
            lw=1.4 if labelled else 0.6,
            label=f"UAV {uav}" if labelled else None,
        )
    model = plan.scenario.model
    ax.axhline(
        model.min_landing_pct, color="r", ls="--", lw=0.9, label="land by (auto-land + reserve)"
    )
    ax.axhline(AUTO_LAND_BATTERY_PCT, color="r", ls=":", lw=0.9, label="Tello auto-land")
    ax.set_ylim(0.0, 102.0)
    ax.set_xlabel("time from first takeoff (s)")
    ax.set_ylabel("battery (%)")
    ax.set_title(f"{plan.scenario.name}: forecast battery per drone", fontsize=9)
    ax.legend(fontsize=7, loc="lower left", ncol=2)
    ax.grid(alpha=0.3)
    return _saved(fig, path)


def _illuminance_map(plan: Plan, path: Path) -> Path:
    sc = plan.scenario
    lamp = sc.model.lamp
    xs = [u.x_m for u in sc.users] + [st.center[0] for st in plan.stations]
    ys = [u.y_m for u in sc.users] + [st.center[1] for st in plan.stations]
    reach = max((st.altitude_m * math.tan(math.radians(lamp.beam_half_angle_deg)))
                for st in plan.stations)  # fmt: skip
    pad = max(1.0, reach * 1.2)
    gx = np.linspace(min(xs) - pad, max(xs) + pad, 240)
    gy = np.linspace(min(ys) - pad, max(ys) + pad, 240)
    lux = illuminance_grid_lx(lamp, plan.sources(), gx, gy)
    floor = 0.05  # lx: darker than this is drawn as dark
    fig = Figure(figsize=(7.0, 6.0), dpi=_DPI)
    ax = fig.add_subplot()
    vmax = max(float(lux.max()), 1.0)
    mesh = ax.pcolormesh(gx, gy, np.maximum(lux, floor), shading="auto", cmap="magma",
                         norm=LogNorm(vmin=floor, vmax=vmax))  # fmt: skip
    fig.colorbar(mesh, ax=ax, label="illuminance (lx, log scale)")
    # Isolux lines at the targets the users ask for (EN 1838's 0.5 / 1 / 15 lx by default).
    levels = sorted(
        {sc.model.target_lx(u) for u in sc.users if floor < sc.model.target_lx(u) < vmax}
    )
    if levels:
        cs = ax.contour(gx, gy, lux, levels=levels, colors="w", linewidths=0.8)
        ax.clabel(cs, fmt=lambda v: f"{v:g} lx", fontsize=7)
    met = [plan.illuminance_lx(u.id) >= sc.model.target_lx(u) * (1 - 1e-9) for u in sc.users]
    for ok, marker, label in ((True, "o", "target met"), (False, "X", "target NOT met")):
        pts = [(u.x_m, u.y_m) for u, m in zip(sc.users, met, strict=True) if m is ok]
        if pts:
            px, py = zip(*pts, strict=True)
            ax.scatter(px, py, marker=marker, s=28, c="#00d5ff" if ok else "red",
                       edgecolors="k", linewidths=0.5, label=label, zorder=3)  # fmt: skip
    for st in plan.stations:
        ax.plot(*st.center, "+", color="w", ms=9, mew=1.5, zorder=4)
        if len(plan.stations) <= _MAX_LABELLED:
            ax.annotate(f"{st.id} {st.altitude_m:.1f} m", st.center, color="w", fontsize=7,
                        xytext=(4, 4), textcoords="offset points")  # fmt: skip
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(
        f"{sc.name}: planned ground illuminance ({sc.model.light.value} model, "
        f"{lamp.intensity_cd:g} cd, beam ±{lamp.beam_half_angle_deg:g}°)",
        fontsize=9,
    )
    ax.legend(fontsize=8, loc="upper right")
    return _saved(fig, path)


def write_figures(plan: Plan, out_dir: str | Path) -> list[Path]:
    """Draw every figure of the plan into ``out_dir``; returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        _sa_convergence(plan, out / "sa_convergence.png"),
        _service_map(plan, out / "service_map_2d.png"),
        _service_map_3d(plan, out / "service_map_3d.png"),
        _battery(plan, out / "battery.png"),
        _illuminance_map(plan, out / "illuminance_map.png"),
    ]
