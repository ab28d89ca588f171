"""Figures and a summary from a flight log (``flight.jsonl`` written by :mod:`gcs.tello.flightlog`).

Three figures, drawn with matplotlib's Agg backend (no display needed):

* ``battery.png`` — battery over time per drone (the paper's Fig. 17), from the state samples
  and the battery readings logged with each command;
* ``height.png`` — height over time per drone;
* ``timeline.png`` — per drone, one bar per command from send to reply, coloured by outcome
  (ok, inferred from the state stream, error, timeout), with the run's warnings and errors
  marked.

:func:`summarise` is pure (records in, numbers out); :func:`write_report` draws the files.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs.tello.flightlog import read_log
from planner.errors import SkylampError

__all__ = ["DroneSummary", "FlightSummary", "ReportError", "summarise", "write_report"]


class ReportError(SkylampError):
    """The run folder has no readable flight log."""


@dataclass
class DroneSummary:
    drone: int
    serial: str = ""
    commands: int = 0
    errors: int = 0
    retries: int = 0  # extra sends beyond the first, over all commands
    inferred: int = 0  # commands completed from the state stream (reply lost)
    battery_start_pct: float | None = None
    battery_end_pct: float | None = None
    battery_min_pct: float | None = None
    max_height_cm: float | None = None
    battery: list[tuple[float, float]] = field(default_factory=list)
    height: list[tuple[float, float]] = field(default_factory=list)
    bars: list[tuple[float, float, str, str]] = field(default_factory=list)  # t0, t1, kind, text


@dataclass
class FlightSummary:
    drones: dict[int, DroneSummary]
    events: list[dict[str, Any]]
    duration_s: float

    @property
    def warnings(self) -> list[dict[str, Any]]:
        return [e for e in self.events if e.get("level") in ("warn", "error")]


def summarise(records: list[dict[str, Any]]) -> FlightSummary:
    """Per-drone series and counts from the log's records (pure)."""
    drones: dict[int, DroneSummary] = {}
    events: list[dict[str, Any]] = []
    end = 0.0

    def of(n: int) -> DroneSummary:
        return drones.setdefault(n, DroneSummary(n))

    for r in records:
        t = float(r.get("t_s", 0.0))
        end = max(end, t)
        kind = r.get("type")
        if kind == "event":
            events.append(r)
            continue
        n = r.get("drone")
        if not isinstance(n, int) or n <= 0:
            continue
        d = of(n)
        if kind == "state":
            if r.get("battery_pct") is not None:
                d.battery.append((t, float(r["battery_pct"])))
            if r.get("height_cm") is not None:
                d.height.append((t, float(r["height_cm"])))
        elif kind == "command":
            d.serial = r.get("serial") or d.serial
            d.commands += 1
            d.retries += max(0, int(r.get("attempt") or 1) - 1)
            outcome = str(r.get("kind"))
            if outcome in ("error", "timeout"):
                d.errors += 1
            if r.get("inferred"):
                d.inferred += 1
                outcome = "inferred"
            if r.get("battery_pct") is not None:
                d.battery.append((t, float(r["battery_pct"])))
            t0 = float(r.get("sent_s", t))
            t1 = float(r.get("replied_s", t))
            d.bars.append((t0, max(t1, t0), outcome, str(r.get("command", ""))))
    for d in drones.values():
        d.battery.sort()
        d.height.sort()
        if d.battery:
            d.battery_start_pct = d.battery[0][1]
            d.battery_end_pct = d.battery[-1][1]
            d.battery_min_pct = min(b for _, b in d.battery)
        if d.height:
            d.max_height_cm = max(h for _, h in d.height)
    return FlightSummary(dict(sorted(drones.items())), events, end)


_COLOURS = {"ok": "tab:green", "value": "tab:blue", "inferred": "tab:olive",
            "error": "tab:red", "timeout": "black", "cancelled": "tab:gray",
            "no_reply": "tab:purple"}  # fmt: skip


def write_report(run_dir: str | Path) -> tuple[FlightSummary, list[Path]]:
    """Read ``RUN_DIR/flight.jsonl``, write ``RUN_DIR/figures/{battery,height,timeline}.png``."""
    run = Path(run_dir)
    log = run / "flight.jsonl"
    if not log.is_file():
        raise ReportError(f"{run}: no flight.jsonl (a run folder of `skylamp fly --log DIR`)")
    summary = summarise(read_log(log))
    if not summary.drones:
        raise ReportError(f"{log}: no drone records to report")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = run / "figures"
    figures.mkdir(exist_ok=True)
    written: list[Path] = []

    def save(fig: Any, name: str) -> None:
        path = figures / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for d in summary.drones.values():
        if d.battery:
            ts, vs = zip(*d.battery, strict=True)
            ax.plot(ts, vs, label=f"drone {d.drone} {d.serial}")
    ax.set(xlabel="time (s)", ylabel="battery (%)", title="Battery over time per drone")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "battery.png")

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for d in summary.drones.values():
        if d.height:
            ts, hs = zip(*d.height, strict=True)
            ax.plot(ts, [h / 100.0 for h in hs], label=f"drone {d.drone}")
    ax.set(xlabel="time (s)", ylabel="height (m)", title="Height over time per drone")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "height.png")

    fig, ax = plt.subplots(figsize=(10, 1.2 + 0.6 * len(summary.drones)))
    rows = list(summary.drones.values())
    for i, d in enumerate(rows):
        by_kind: dict[str, list[tuple[float, float]]] = defaultdict(list)
        for t0, t1, kind, _ in d.bars:
            by_kind[kind].append((t0, max(t1 - t0, summary.duration_s / 2000.0)))
        for kind, spans in by_kind.items():
            ax.broken_barh(spans, (i - 0.35, 0.7), color=_COLOURS.get(kind, "tab:gray"),
                           label=kind)  # fmt: skip
    for e in summary.warnings:
        ax.axvline(float(e.get("t_s", 0.0)), color="tab:red" if e.get("level") == "error"
                   else "tab:orange", lw=0.8, alpha=0.7)  # fmt: skip
    ax.set_yticks(range(len(rows)), [f"drone {d.drone}" for d in rows])
    ax.set(xlabel="time (s)", title="Commands: send to reply")
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(unique.values(), unique.keys(), fontsize=7, ncol=6, loc="upper right")
    save(fig, "timeline.png")
    return summary, written
