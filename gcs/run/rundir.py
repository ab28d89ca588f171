"""A run's folder: ``runs/<timestamp>-<scene>/`` with everything needed to judge it later.

Layout::

    plan.json, flight.txt, missions/ ...   the planner's outputs for the scenario flown
    telemetry.tlog                         every MAVLink frame in and out (mavlogdump.py reads it)
    events.jsonl                           what the station decided and saw, one JSON per line
    verdict.json                           the judgement from the SITL's record (simulated runs)
    summary.json                           light delivered vs asked, sorties, battery at landing
    figures/                               SA convergence, 2D/3D service maps with the flown
                                           paths, battery per drone, per-station light timeline
    report.html                            all of it on one page (gcs/views/html_report.py)

The event log is flushed line by line so a crash loses nothing already written. Times in it
are ``t_s``, simulated seconds since the run started (the shared clock), plus ``wall`` (Unix
seconds) for correlation with other logs.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

__all__ = ["EventLog", "RunDir", "Track", "TrackSample", "write_figures"]


class EventLog:
    """JSON-lines event log, thread-safe, flushed per line."""

    def __init__(self, path: Path, now_s: Any, wall_s: Any = None) -> None:
        self.path = path
        self._now_s = now_s  # callable: simulated seconds since the run started
        # callable: the "wall" stamp (Unix seconds); the lockstep path gives a virtual one
        self._wall_s = wall_s or time.time
        self._file: TextIO = open(path, "a", encoding="utf-8")  # noqa: SIM115 - see close()
        self._lock = threading.Lock()
        self.events: list[dict[str, Any]] = []

    def emit(self, kind: str, **fields: Any) -> dict[str, Any]:
        event = {"t_s": round(float(self._now_s()), 3), "wall": round(self._wall_s(), 3)}
        event["event"] = kind
        event.update(fields)
        line = json.dumps(event, default=_json_default)
        with self._lock:
            self.events.append(event)
            if not self._file.closed:
                self._file.write(line + "\n")
                self._file.flush()
        return event

    def close(self) -> None:
        with self._lock:
            self._file.close()


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "as_dict"):
        return obj.as_dict()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, set | frozenset | tuple):
        return list(obj)
    return str(obj)


def _slug(name: str) -> str:
    from planner.scenario import safe_file_name

    return safe_file_name(name)


@dataclass
class RunDir:
    """The folder of one run; ``create`` makes a fresh, unique one."""

    path: Path

    @classmethod
    def create(cls, runs_dir: Path, scene: str, *, when: datetime | None = None) -> RunDir:
        when = when or datetime.now(UTC)
        stamp = when.strftime("%Y%m%d-%H%M%S")
        base = Path(runs_dir) / f"{stamp}-{_slug(scene)}"
        path = base
        k = 1
        while True:
            try:
                path.mkdir(parents=True, exist_ok=False)
                break
            except FileExistsError:
                k += 1
                path = base.with_name(f"{base.name}-{k}")
        (path / "figures").mkdir()
        return cls(path)

    @property
    def tlog_path(self) -> Path:
        return self.path / "telemetry.tlog"

    @property
    def events_path(self) -> Path:
        return self.path / "events.jsonl"

    @property
    def figures_dir(self) -> Path:
        return self.path / "figures"

    def write_json(self, name: str, data: Any) -> Path:
        p = self.path / name
        p.write_text(json.dumps(data, indent=2, default=_json_default) + "\n", encoding="utf-8")
        return p


# --- figures --------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrackSample:
    """One observed pose of a drone, scene frame: x east, y north, z up (metres)."""

    t_s: float
    x_m: float
    y_m: float
    z_m: float
    battery_pct: float | None
    lamp_on: bool | None = None
    flying: bool | None = None


Track = Sequence[TrackSample]


@dataclass(frozen=True)
class StationView:
    """What a figure needs of a planned station."""

    id: str
    x_m: float
    y_m: float
    altitude_m: float
    radius_m: float
    level: int
    light_from_s: float
    light_until_s: float


@dataclass(frozen=True)
class UserView:
    id: str
    x_m: float
    y_m: float
    level: int


_LEVEL_COLOURS = {1: "#d62728", 2: "#ff7f0e", 3: "#1f77b4"}


def station_occupancy(
    track: Track, st: StationView, *, tolerance_m: float = 0.3, height_tolerance_m: float = 0.3
) -> list[tuple[float, float]]:
    """Intervals when a drone of ``track`` hovered on station ``st`` (lamp on if known)."""
    spans: list[tuple[float, float]] = []
    start: float | None = None
    prev_t: float | None = None
    for s in track:
        on = (
            math.hypot(s.x_m - st.x_m, s.y_m - st.y_m) <= tolerance_m
            and abs(s.z_m - st.altitude_m) <= height_tolerance_m
            and s.lamp_on is not False
            and s.flying is not False
        )
        if on and start is None:
            start = s.t_s
        elif not on and start is not None:
            spans.append((start, s.t_s))
            start = None
        prev_t = s.t_s
    if start is not None and prev_t is not None:
        spans.append((start, prev_t))
    return spans


def offset_path(
    xs: Sequence[float], ys: Sequence[float], offset_m: float
) -> tuple[list[float], list[float]]:
    """The polyline shifted sideways by ``offset_m``, so drones that flew the same legs draw
    side by side instead of one over the other. The normal is turned to point east (north
    when the leg runs east-west) so a leg flown out and back stays on one side; points where
    the drone did not move keep the last leg's normal."""
    out_x: list[float] = []
    out_y: list[float] = []
    nx, ny = 0.0, 0.0
    for i in range(len(xs)):
        j = min(i + 1, len(xs) - 1)
        k = max(i - 1, 0)
        dx, dy = xs[j] - xs[k], ys[j] - ys[k]
        norm = math.hypot(dx, dy)
        if norm > 1e-6:
            nx, ny = -dy / norm, dx / norm
            if nx < -1e-9 or (abs(nx) <= 1e-9 and ny < 0):
                nx, ny = -nx, -ny
        out_x.append(xs[i] + offset_m * nx)
        out_y.append(ys[i] + offset_m * ny)
    return out_x, out_y


_STYLES = ("-", "--", "-.", ":")


def write_figures(
    out_dir: Path,
    *,
    stations: Sequence[StationView],
    users: Sequence[UserView],
    tracks: Mapping[str, Track],
    base_xy_m: tuple[float, float] = (0.0, 0.0),
    tan_alpha: float = math.tan(math.radians(30)),
    sa_trace: Sequence[tuple[float, float]] | None = None,
    reserve_pct: float | None = None,
    battery_tracks: Mapping[str, Track] | None = None,
) -> list[Path]:
    """Write the run's figures; returns their paths. ``battery_tracks`` (the SITL's full
    10 Hz trace) draws the battery figure when given, else ``tracks`` does."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    names = sorted(tracks, key=_natural)
    # tab10 without its red: red means "dark" in the light timeline.
    palette = [plt.cm.tab10(i) for i in (0, 1, 2, 4, 5, 6, 7, 8, 9)]
    colours = {n: palette[i % len(palette)] for i, n in enumerate(names)}
    styles = {n: _STYLES[i % len(_STYLES)] for i, n in enumerate(names)}

    if sa_trace:
        fig, ax = plt.subplots(figsize=(6, 4))
        temps = [t for t, _ in sa_trace]
        objs = [f for _, f in sa_trace]
        ax.plot(temps, objs, color="#1f77b4")
        ax.set_xscale("log")
        ax.invert_xaxis()
        ax.set_xlabel("temperature")
        ax.set_ylabel("objective f (m)")
        ax.set_title("SA convergence")
        written.append(_save(fig, out_dir / "sa_convergence.png"))

    # 2D service map with flown paths: each drone its own colour and dash, shifted sideways
    # by a few percent of the map so shared legs show as parallel lines.
    xs_all = [u.x_m for u in users] + [st.x_m for st in stations] + [base_xy_m[0]]
    ys_all = [u.y_m for u in users] + [st.y_m for st in stations] + [base_xy_m[1]]
    span_m = max(max(xs_all) - min(xs_all), max(ys_all) - min(ys_all), 1.0)
    step_m = 0.012 * span_m
    fig, ax = plt.subplots(figsize=(8, 6))
    for st in stations:
        disc = plt.Circle(
            (st.x_m, st.y_m), st.altitude_m * tan_alpha, color=_LEVEL_COLOURS.get(st.level, "k"),
            alpha=0.13,
        )  # fmt: skip
        ax.add_patch(disc)
        ax.annotate(f"{st.id}  {st.altitude_m:.1f} m", (st.x_m, st.y_m), fontsize=9,
                    xytext=(6, -12), textcoords="offset points", weight="bold")  # fmt: skip
    for level in (1, 2, 3):
        pts = [(u.x_m, u.y_m) for u in users if u.level == level]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.scatter(xs, ys, s=22, color=_LEVEL_COLOURS[level], label=f"users, level {level}",
                       zorder=3, edgecolors="white", linewidths=0.5)  # fmt: skip
    flown = [n for n in names if tracks[n]]
    # A spare that never left the pad is named so in the legends, not drawn as a dot.
    labels = {n: n if any(_airborne(x) for x in tracks[n]) else f"{n} (did not fly)"
              for n in flown}  # fmt: skip
    for i, n in enumerate(flown):
        tr = tracks[n]
        off = (i - (len(flown) - 1) / 2) * step_m
        px, py = offset_path([s.x_m for s in tr], [s.y_m for s in tr], off)
        ax.plot(px, py, color=colours[n], ls=styles[n], lw=2.0, label=labels[n], zorder=2)
    ax.scatter([base_xy_m[0]], [base_xy_m[1]], marker="s", s=50, color="k", label="base",
               zorder=4)  # fmt: skip
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.25)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title("Service map and flown paths (paths shifted apart to show each drone)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    written.append(_save(fig, out_dir / "service_map_2d.png"))

    # 3D map
    fig = plt.figure(figsize=(8, 6.5))
    ax3 = fig.add_subplot(projection="3d")
    for level in (1, 2, 3):
        pts = [(u.x_m, u.y_m) for u in users if u.level == level]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax3.scatter(xs, ys, [0.0] * len(xs), s=14, color=_LEVEL_COLOURS[level])
    for st in stations:
        r = st.altitude_m * tan_alpha
        th = [i * 2 * math.pi / 48 for i in range(49)]
        ax3.plot([st.x_m + r * math.cos(a) for a in th], [st.y_m + r * math.sin(a) for a in th],
                 [0] * len(th), color=_LEVEL_COLOURS.get(st.level, "k"), lw=0.8)  # fmt: skip
        ax3.plot([st.x_m, st.x_m], [st.y_m, st.y_m], [0, st.altitude_m], color="grey", lw=0.5)
        ax3.text(st.x_m, st.y_m, st.altitude_m + 0.1, st.id, fontsize=8)
    for i, n in enumerate(flown):
        tr = tracks[n]
        off = (i - (len(flown) - 1) / 2) * step_m
        px, py = offset_path([s.x_m for s in tr], [s.y_m for s in tr], off)
        ax3.plot(px, py, [s.z_m for s in tr], color=colours[n], ls=styles[n], lw=1.4)
    ax3.scatter([base_xy_m[0]], [base_xy_m[1]], [0.0], marker="s", s=40, color="k")
    handles = [Line2D([], [], ls="", marker="o", color=_LEVEL_COLOURS[lv],
                      label=f"users, level {lv}")
               for lv in (1, 2, 3) if any(u.level == lv for u in users)]  # fmt: skip
    handles += [
        Line2D([], [], color=colours[n], ls=styles[n], lw=1.6, label=labels[n]) for n in flown
    ]
    handles.append(Line2D([], [], color="grey", lw=0.8, label="lit disc on the ground"))
    handles.append(Line2D([], [], ls="", marker="s", color="k", label="base"))
    ax3.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(0.0, 1.0))
    ax3.set_xlabel("x east (m)")
    ax3.set_ylabel("y north (m)")
    ax3.set_zlabel("height (m)")
    ax3.set_title("3D service map and flown paths")
    written.append(_save(fig, out_dir / "service_map_3d.png"))

    # battery per drone: bold while flying, faint on the ground.
    bat = battery_tracks if battery_tracks else tracks
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for n in sorted(bat, key=_natural):
        samples = [(s, s.battery_pct) for s in bat[n] if s.battery_pct is not None]
        if not samples:
            continue
        colour = colours.get(n, "k")
        ts = [s.t_s for s, _ in samples]
        bs = [b for _, b in samples]
        ax.plot(ts, bs, color=colour, lw=0.9, alpha=0.45)
        air = [b if s.flying is not False else math.nan for s, b in samples]
        ax.plot(ts, air, color=colour, lw=2.2, label=n)
    if reserve_pct is not None:
        ax.axhline(reserve_pct, color="red", ls="--", lw=1, label=f"reserve {reserve_pct:g}%")
    ax.grid(alpha=0.25)
    ax.set_xlabel("time (s, simulated)")
    ax.set_ylabel("battery (%)")
    source = "SITL trace, 10 Hz" if battery_tracks else "telemetry"
    ax.set_title(f"Battery per drone ({source}; bold = flying, faint = on the ground)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    n_samples = sum(len(v) for v in bat.values())
    # Said in the PNG's own text chunk too, so a reader (or a test) can tell which it is.
    note = f"battery per drone from the {source}, {n_samples} samples"
    written.append(_save(fig, out_dir / "battery.png", description=note))

    # per-station light timeline
    fig, ax = plt.subplots(figsize=(8, 1.4 + 0.6 * max(2, len(stations))))
    for row, st in enumerate(stations):
        lit: list[tuple[float, float]] = []
        for n in names:
            for a, b in station_occupancy(tracks[n], st):
                ax.broken_barh([(a, b - a)], (row - 0.3, 0.6), color=colours[n])
                lit.append((a, b))
        lit.sort()
        # Dark gaps inside the station's service window, in red.
        cursor = lit[0][0] if lit else st.light_from_s
        end = max((b for _, b in lit), default=st.light_until_s)
        for a, b in lit:
            if a > cursor + 0.5:
                ax.broken_barh([(cursor, a - cursor)], (row - 0.3, 0.6), color="red")
            cursor = max(cursor, b)
        if not lit:
            ax.broken_barh([(st.light_from_s, end - st.light_from_s)], (row - 0.3, 0.6),
                           color="red")  # fmt: skip
    ax.set_yticks(range(len(stations)), [st.id for st in stations])
    ax.set_xlabel("time (s, simulated)")
    ax.set_title("Light per station (colour = drone, red = dark)")
    swatches = [plt.Rectangle((0, 0), 1, 1, color=colours[n]) for n in names]
    if swatches:
        ax.legend(
            swatches,
            names,
            fontsize=8,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0,
        )
    written.append(_save(fig, out_dir / "light_timeline.png"))
    return written


def _airborne(s: TrackSample) -> bool:
    return bool(s.flying) if s.flying is not None else s.z_m > 0.1


def _natural(name: str) -> tuple[str, int]:
    """``vehicle10`` after ``vehicle9``."""
    head = name.rstrip("0123456789")
    tail = name[len(head) :]
    return (head, int(tail) if tail else -1)


def _save(fig: Any, path: Path, *, description: str | None = None) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Description": description} if description else None)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
