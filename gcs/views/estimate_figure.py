"""Where the station thought each drone was against where the SITL says it was.

``figures/estimate_vs_truth.png`` of a simulated run: per drone, the horizontal distance
between the bridge's position estimate (its LOCAL_POSITION_NED as the station sampled it,
from the drone's own launch pad) and the SITL's true pose at the same run time, with the
times its lamp was on shaded. It shows drift honestly: in a dark scene (``site.floor_lux``
under the vision positioning's 300 lx) the truth runs away from the estimate wherever no lamp
lights the floor below (docs/bridge.md#position-in-the-field). Pure data in, one PNG out.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["DriftSeries", "drift_series", "write_estimate_figure"]

FIGURE = "estimate_vs_truth.png"


@dataclass(frozen=True)
class DriftSeries:
    """One drone's estimate error over run time (seconds, metres) and its lamp-on spans."""

    name: str
    times_s: tuple[float, ...]
    error_m: tuple[float, ...]
    lamp_spans_s: tuple[tuple[float, float], ...]

    @property
    def worst_m(self) -> float:
        return max(self.error_m, default=0.0)


def drift_series(
    estimates: Mapping[int, Sequence[tuple[float, float, float, float, float | None]]],
    truth: Mapping[str, Sequence[Any]],
) -> list[DriftSeries]:
    """Pair each vehicle's sampled estimate (run s, east, north from its home) with the
    SITL's trace of the same drone (``vehicle<N>`` TrackSamples, scene frame, run s; its
    first sample is its pad, the bridge's home). Only airborne samples count."""
    out: list[DriftSeries] = []
    for sysid in sorted(estimates):
        track = list(truth.get(f"vehicle{sysid}", ()))
        if not track:
            continue
        times = [s.t_s for s in track]
        pad = (track[0].x_m, track[0].y_m)
        ts: list[float] = []
        errs: list[float] = []
        for t, e, n, _u, _b in estimates[sysid]:
            k = bisect.bisect_left(times, t)
            if not 0 <= k < len(track):
                continue
            s = track[k]
            if s.flying is False or s.z_m < 0.1:
                continue
            ts.append(t)
            errs.append(math.hypot(pad[0] + e - s.x_m, pad[1] + n - s.y_m))
        if ts:
            out.append(DriftSeries(f"drone{sysid}", tuple(ts), tuple(errs), _lamp_spans(track)))
    return out


def _lamp_spans(track: Sequence[Any]) -> tuple[tuple[float, float], ...]:
    spans: list[tuple[float, float]] = []
    start: float | None = None
    for s in track:
        on = bool(getattr(s, "lamp_on", False))
        if on and start is None:
            start = s.t_s
        elif not on and start is not None:
            spans.append((start, s.t_s))
            start = None
    if start is not None:
        spans.append((start, track[-1].t_s))
    return tuple(spans)


def write_estimate_figure(
    out_dir: Path, series: Sequence[DriftSeries], floor_lux: float | None = None
) -> Path | None:
    """One panel per drone (error against time, lamp-on shaded); None if nothing flew."""
    if not series:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    rows = len(series)
    fig, axes = plt.subplots(rows, 1, figsize=(7, 1.3 + 1.1 * rows), sharex=True, squeeze=False)
    top = max(0.3, max(s.worst_m for s in series) * 1.1)
    for ax, s in zip(axes[:, 0], series, strict=True):
        for a, b in s.lamp_spans_s:
            ax.axvspan(a, b, color="gold", alpha=0.25, lw=0)
        ax.plot(s.times_s, s.error_m, lw=1.0, color="tab:blue")
        ax.set_ylim(0, top)
        ax.set_ylabel(s.name, rotation=0, ha="right", va="center", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.text(0.99, 0.85, f"worst {s.worst_m:.2f} m", transform=ax.transAxes,
                ha="right", va="top", fontsize=7)  # fmt: skip
    axes[-1, 0].set_xlabel("run time (s)")
    light = "lit floor" if floor_lux is None else f"floor {floor_lux:g} lx"
    fig.suptitle(f"estimate vs truth, horizontal error (m); {light}; lamp on shaded",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    path = out_dir / FIGURE
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
