"""``report.html``: one page a person opens from the run folder in any browser.

It is built from the folder alone (``summary.json``, ``verdict.json`` or
``verdict_recomputed.json``, ``figures/*.png``, ``events.jsonl``), so ``skylamp report RUN_DIR``
can write it again for any run, a killed one too. Plain HTML with inline CSS: no script, no
fetch; the figures are linked by relative path (``figures/NAME.png``) so the page stays small
and opens from the folder with no server. Every string read from a file is escaped.
"""

from __future__ import annotations

import json
from html import escape
from pathlib import Path
from typing import Any

__all__ = ["REPORT_NAME", "write_html_report"]

REPORT_NAME = "report.html"

# The order a reader wants them; any other PNG in figures/ follows, by name.
_FIGURE_ORDER = (
    "service_map_2d.png",
    "service_map_3d.png",
    "light_timeline.png",
    "battery.png",
    "sa_convergence.png",
    "illuminance_map.png",
    "height.png",
    "timeline.png",
)

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 70em; color: #222;
       padding: 0 1em; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; }
h2 { font-size: 1.15em; border-bottom: 1px solid #ccc; padding-bottom: 0.2em; margin-top: 2em; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.92em; }
th, td { border: 1px solid #ddd; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #f4f4f4; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.pass { color: #fff; background: #2a7d2a; padding: 0.1em 0.6em; border-radius: 0.3em; }
.fail { color: #fff; background: #b22222; padding: 0.1em 0.6em; border-radius: 0.3em; }
.ok { color: #2a7d2a; font-weight: bold; }
.no { color: #b22222; font-weight: bold; }
figure { display: inline-block; margin: 0.5em 1em 1em 0; vertical-align: top; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
.muted { color: #777; }
"""


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None


def _events(path: Path) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    if not path.is_file():
        return out
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by a kill
        if isinstance(rec, dict):
            out.append(rec)
    return out


def _cell(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list) and all(not isinstance(v, (list, dict)) for v in value):
        return escape(", ".join(str(v) for v in value)) if value else "none"
    if isinstance(value, (list, dict)):
        return escape(json.dumps(value, default=str))
    return escape(str(value))


def _num(value: Any, fmt: str = "{:.1f}") -> str:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return fmt.format(value)
    return _cell(value)


def figure_names(run_path: Path) -> list[str]:
    """The PNGs in ``figures/``, in reading order."""
    folder = run_path / "figures"
    have = sorted(p.name for p in folder.glob("*.png")) if folder.is_dir() else []
    ordered = [n for n in _FIGURE_ORDER if n in have]
    return ordered + [n for n in have if n not in ordered]


def _summary_rows(summary: dict[str, Any]) -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = []
    labels = (
        ("scenario", "scenario"),
        ("stations", "stations"),
        ("users", "users"),
        ("users_lit", "users lit"),
        ("light_asked_min", "light asked (user-min)"),
        ("light_delivered_min", "light delivered (user-min)"),
        ("sorties_planned", "sorties planned"),
        ("sorties_flown", "sorties flown"),
        ("vehicles", "vehicles"),
        ("lost", "vehicles lost"),
        ("interrupted", "interrupted"),
        ("duration_s", "duration (s, simulated)"),
        ("first_takeoff_latency_s", "first take-off latency (s, wall)"),
    )
    for key, label in labels:
        if key in summary:
            rows.append((label, _cell(summary[key])))
    landing = summary.get("battery_at_landing_pct")
    if isinstance(landing, dict) and landing:
        text = ", ".join(f"{k} {v}%" for k, v in sorted(landing.items()))
        rows.append(("battery at landing", escape(text)))
    return rows


def _verdict_html(verdict: dict[str, Any] | None, source: str) -> str:
    if not isinstance(verdict, dict):
        return '<p class="muted">No verdict: not a simulated run (nothing to judge from).</p>'
    passed = bool(verdict.get("passed"))
    badge = '<span class="pass">PASS</span>' if passed else '<span class="fail">FAIL</span>'
    parts = [f"<p>{badge} <span class='muted'>judged from {escape(source)}</span></p>"]
    parts.append("<table><tr><th>check</th><th>ok</th><th>detail</th></tr>")
    for c in verdict.get("checks") or []:
        if not isinstance(c, dict):
            continue
        ok = bool(c.get("ok"))
        mark = '<td class="ok">yes</td>' if ok else '<td class="no">NO</td>'
        parts.append(
            f"<tr><td>{_cell(c.get('name'))}</td>{mark}<td>{_cell(c.get('detail'))}</td></tr>"
        )
    parts.append("</table>")
    return "\n".join(parts)


def _users_html(verdict: dict[str, Any] | None, summary: dict[str, Any]) -> str:
    users = verdict.get("users") if isinstance(verdict, dict) else None
    if not users:
        return '<p class="muted">No per-user record.</p>'
    raw_lux = summary.get("lux")
    lux: dict[str, Any] = raw_lux if isinstance(raw_lux, dict) else {}
    show_lux = bool(lux)
    head = ["user", "asked (s)", "delivered (s)", "delivered", "first lit (s)", "longest gap (s)"]
    if show_lux:
        head += ["target lx", "min lx", "median lx"]
    parts = ["<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    for u in users:
        if not isinstance(u, dict):
            continue
        asked, got = u.get("asked_s"), u.get("delivered_s")
        share = "—"
        if isinstance(asked, (int, float)) and isinstance(got, (int, float)) and asked > 0:
            share = f"{100.0 * got / asked:.1f}%"
        first, gap = u.get("first_lit_s"), u.get("longest_gap_s")
        row = [_cell(u.get("id")), _num(asked), _num(got), share, _num(first, "{:.2f}"),
               _num(gap, "{:.2f}")]  # fmt: skip
        if show_lux:
            lx = lux.get(str(u.get("id"))) or {}
            row += [_num(lx.get("target_lx"), "{:.3g}"), _num(lx.get("min_lx"), "{:.3g}"),
                    _num(lx.get("median_lx"), "{:.3g}")]  # fmt: skip
        cells = [f"<td>{row[0]}</td>"] + [f'<td class="num">{c}</td>' for c in row[1:]]
        parts.append("<tr>" + "".join(cells) + "</tr>")
    parts.append("</table>")
    return "\n".join(parts)


def _duties_html(summary: dict[str, Any]) -> str:
    duties = summary.get("duties")
    if not duties:
        return ""
    keys = ("id", "station", "vehicle", "state", "reason", "launched_s", "on_station_s",
            "landed_s", "battery_start_pct", "battery_end_pct")  # fmt: skip
    parts = ["<h2>Sorties</h2><table><tr>" + "".join(f"<th>{k}</th>" for k in keys) + "</tr>"]
    for d in duties:
        if isinstance(d, dict):
            parts.append("<tr>" + "".join(f"<td>{_cell(d.get(k))}</td>" for k in keys) + "</tr>")
    parts.append("</table>")
    return "\n".join(parts)


def _timeline_html(events: list[dict[str, Any]]) -> str:
    if not events:
        return '<p class="muted">No events.jsonl.</p>'
    parts = ["<table><tr><th>t (s)</th><th>event</th><th>details</th></tr>"]
    for e in events:
        rest = ", ".join(
            f"{escape(str(k))}={_cell(v)}"
            for k, v in e.items()
            if k not in ("t_s", "wall", "event")
        )
        parts.append(f'<tr><td class="num">{_num(e.get("t_s"), "{:.2f}")}</td>'
                     f"<td>{_cell(e.get('event'))}</td><td>{rest}</td></tr>")  # fmt: skip
    parts.append("</table>")
    return "\n".join(parts)


def render_html_report(run_path: Path) -> str:
    """The page for the run folder ``run_path``, as text."""
    summary = _read_json(run_path / "summary.json")
    summary = summary if isinstance(summary, dict) else {}
    verdict = _read_json(run_path / "verdict.json")
    source = "the SITL's record at the end of the run (verdict.json)"
    if not isinstance(verdict, dict):
        verdict = _read_json(run_path / "verdict_recomputed.json")
        source = "the run folder's SITL evidence (verdict_recomputed.json)"
    title = f"skylamp run: {summary.get('scenario', run_path.name)}"
    body = [f"<h1>{escape(str(title))}</h1>",
            f'<p class="muted">{escape(str(run_path.resolve()))}</p>',
            "<h2>Verdict</h2>", _verdict_html(verdict, source)]  # fmt: skip
    rows = _summary_rows(summary)
    if rows:
        body.append("<h2>Summary</h2><table>")
        body += [f"<tr><th>{label}</th><td>{value}</td></tr>" for label, value in rows]
        body.append("</table>")
    body += ["<h2>Light per user</h2>", _users_html(verdict, summary), _duties_html(summary)]
    names = figure_names(run_path)
    body.append("<h2>Figures</h2>")
    if not names:
        body.append('<p class="muted">No figures (run with figures off).</p>')
    for n in names:
        ref = escape(f"figures/{n}", quote=True)
        body.append(f'<figure><a href="{ref}"><img src="{ref}" alt="{escape(n)}"></a>'
                    f"<figcaption>{escape(n)}</figcaption></figure>")  # fmt: skip
    body += ["<h2>Timeline (events.jsonl)</h2>", _timeline_html(_events(run_path / "events.jsonl"))]
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{escape(str(title))}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


def write_html_report(run_path: str | Path) -> Path:
    """Write ``report.html`` into the run folder; returns its path."""
    path = Path(run_path)
    out = path / REPORT_NAME
    out.write_text(render_html_report(path), encoding="utf-8")
    return out
