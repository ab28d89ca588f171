"""How close the drones came to each other, from the SITL's truth.

``figures/separation.png`` of a simulated run: per 0.1 s of run time, the least distance
between any two airborne drones (:class:`planner.deconflict.SeparationReport` ``series``, the
same report the verdict's "separation" check judges), with the rule's 1.0 m and the planning
margin's 1.25 m drawn, and the issue's figure (the least horizontal distance between two
airborne drones less than 1.0 m apart vertically) and the breaches in the title
(docs/separation.md). Pure data in, one PNG out.
"""

from __future__ import annotations

import math
from pathlib import Path

from planner.deconflict import DEFAULT_RULE, PLAN_RULE, SeparationReport

__all__ = ["FIGURE", "write_separation_figure"]

FIGURE = "separation.png"


def write_separation_figure(
    out_dir: Path, report: SeparationReport, t0_s: float = 0.0
) -> Path | None:
    """The least pairwise distance against run time (``t0_s`` is subtracted from the report's
    times); None when two drones were never in the air together."""
    pts = [(t - t0_s, d) for t, d in report.series if math.isfinite(d)]
    if not pts:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 2.8))
    ax.plot([t for t, _ in pts], [d for _, d in pts], lw=0.9, color="tab:blue",
            label="least distance, airborne pairs")  # fmt: skip
    ax.axhline(DEFAULT_RULE.horizontal_m, color="tab:red", lw=0.8, ls="--", label="rule 1.0 m")
    ax.axhline(PLAN_RULE.horizontal_m, color="tab:orange", lw=0.8, ls=":", label="plan 1.25 m")
    ax.set_ylim(0.0, min(8.0, max(d for _, d in pts) * 1.05))
    ax.set_xlabel("run time (s)")
    ax.set_ylabel("m")
    ax.legend(fontsize=7, loc="upper right")
    close = report.min_close_horizontal_m
    close_txt = "never < 1 m apart vertically" if math.isinf(close) else f"{close:.2f} m"
    ax.set_title(
        f"separation (SITL truth): min horizontal, pairs < 1 m apart vertically: {close_txt}; "
        f"{len(report.violations)} breaches",
        fontsize=8,
    )
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    path = out_dir / FIGURE
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
