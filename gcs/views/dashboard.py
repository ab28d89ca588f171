"""The live dashboard: one row per drone, an event pane and totals, in a ``rich`` Live view.

The data model is source-agnostic: a :class:`DroneView` per drone and :class:`EventLine`
per event, produced by whoever watches the drones — the flight-text runner here, MAVLink
telemetry in ``skylamp dash``. :class:`Dashboard` pulls them from a ``source`` callable at its
refresh rate, so the producer never waits on the terminal. When stdout is not a terminal it
degrades to plain log lines: each new event once, and a one-line status per drone when a
drone's phase changes.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TextIO

from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

__all__ = ["Dashboard", "DashboardFrame", "DroneView", "EventLine", "battery_style", "render"]

BATTERY_WARN_PCT = 40.0
BATTERY_LOW_PCT = 20.0


@dataclass(frozen=True)
class DroneView:
    """What the operator sees of one drone (``None``: not known yet)."""

    number: int
    serial: str = ""
    address: str = ""
    phase: str = "idle"  # bridge.phase.Phase value
    battery_pct: float | None = None
    height_m: float | None = None
    yaw_deg: float | None = None
    last_command: str = ""
    last_reply: str = ""
    reply_time_s: float | None = None  # how long the last command took
    lighting_left_s: float | None = None


@dataclass(frozen=True)
class EventLine:
    t_s: float
    text: str
    level: str = "info"  # info / warn / error


@dataclass(frozen=True)
class DashboardFrame:
    title: str
    t_s: float
    drones: Sequence[DroneView]
    events: Sequence[EventLine] = ()
    totals: dict[str, str] = field(default_factory=dict)
    # What DroneView.serial / .address hold for this source: a Tello's serial and UDP
    # address over the SDK; over MAVLink, the duty a vehicle flies and its flight mode.
    id_columns: tuple[str, str] = ("serial", "address")


_PHASE_STYLE = {
    "idle": "dim",
    "taking off": "cyan",
    "en route": "blue",
    "lighting": "bold yellow",
    "returning": "magenta",
    "landed": "green",
    "lost": "bold red",
    "off": "dim",
}


def battery_style(pct: float | None) -> str:
    if pct is None:
        return "dim"
    if pct < BATTERY_LOW_PCT:
        return "bold red"
    if pct < BATTERY_WARN_PCT:
        return "yellow"
    return "green"


def _bar(pct: float | None, width: int = 10) -> Text:
    if pct is None:
        return Text("—", style="dim")
    filled = max(0, min(width, round(pct / 100.0 * width)))
    style = battery_style(pct)
    return Text("█" * filled + "░" * (width - filled) + f" {pct:3.0f}%", style=style)


def _num(value: float | None, fmt: str) -> str:
    return "—" if value is None else format(value, fmt)


def render(frame: DashboardFrame, max_events: int = 8) -> Group:
    """The renderable of one frame (a table of drones, the event pane, totals)."""
    table = Table(title=f"{frame.title}  t={frame.t_s:7.1f} s", expand=True)
    for name, justify, width in (
        ("#", "right", 2), (frame.id_columns[0], "left", 6), (frame.id_columns[1], "left", 6),
        ("phase", "left", 10), ("battery", "left", 15), ("h m", "right", 4),
        ("yaw", "right", 4), ("last command", "left", 8), ("reply", "left", 6),
        ("light left", "right", 5),
    ):  # fmt: skip
        table.add_column(name, justify=justify, no_wrap=True, min_width=width)  # type: ignore[arg-type]
    for d in frame.drones:
        reply = d.last_reply
        if d.reply_time_s is not None:
            reply = f"{reply} ({d.reply_time_s:.1f} s)"
        table.add_row(
            str(d.number),
            d.serial,
            d.address,
            Text(d.phase, style=_PHASE_STYLE.get(d.phase, "")),
            _bar(d.battery_pct),
            _num(d.height_m, ".2f"),
            _num(d.yaw_deg, ".0f"),
            d.last_command,
            reply,
            _num(d.lighting_left_s, ".0f"),
        )
    lines = Text()
    for ev in list(frame.events)[-max_events:]:
        style = {"warn": "yellow", "error": "bold red"}.get(ev.level, "")
        lines.append(f"{ev.t_s:8.1f}  {ev.text}\n", style=style)
    totals = "   ".join(f"{k}: {v}" for k, v in frame.totals.items())
    return Group(table, Panel(lines or Text("—"), title="events"), Text(totals))


class Dashboard:
    """Shows frames from ``source()`` until closed; a context manager.

    ``plain`` forces the line mode (default: plain when ``stream`` is not a terminal).
    """

    def __init__(
        self,
        source: Callable[[], DashboardFrame],
        *,
        stream: TextIO | None = None,
        plain: bool | None = None,
        refresh_per_second: float = 4.0,
    ) -> None:
        self._source = source
        self._stream = stream or sys.stdout
        self._console = Console(file=self._stream)
        self.plain = (not self._console.is_terminal) if plain is None else plain
        self._period_s = 1.0 / refresh_per_second
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._live: Live | None = None
        self._seen_events = 0
        self._phases: dict[int, str] = {}

    def __enter__(self) -> Dashboard:
        if self.plain:
            self._thread = threading.Thread(target=self._plain_loop, name="dashboard", daemon=True)
            self._thread.start()
        else:
            self._live = Live(
                console=self._console,
                get_renderable=lambda: render(self._source()),
                refresh_per_second=1.0 / self._period_s,
                transient=False,
            )
            self._live.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        if self._live is not None:
            self._live.stop()
            self._live = None
        elif self.plain:
            self._emit_plain(self._source())  # flush the last events

    def _plain_loop(self) -> None:
        while not self._stop.wait(self._period_s):
            self._emit_plain(self._source())

    def _emit_plain(self, frame: DashboardFrame) -> None:
        out: list[tuple[float, str]] = []
        events = list(frame.events)
        if len(events) < self._seen_events:  # the source trimmed its list: start over
            self._seen_events = 0
        for ev in events[self._seen_events :]:
            out.append((ev.t_s, f"[{ev.t_s:8.1f}] {ev.level:5s} {ev.text}"))
        self._seen_events = len(events)
        for d in frame.drones:
            if self._phases.get(d.number) != d.phase:
                self._phases[d.number] = d.phase
                bat = _num(d.battery_pct, ".0f")
                h = _num(d.height_m, ".2f")
                out.append((frame.t_s,
                            f"[{frame.t_s:8.1f}] drone {d.number} {d.serial} {d.address}: "
                            f"{d.phase} battery {bat}% height {h} m"))  # fmt: skip
        if out:
            # Events and phase changes come from different sources: one time line, in order.
            out.sort(key=lambda item: item[0])
            self._stream.write("\n".join(text for _, text in out) + "\n")
            self._stream.flush()
