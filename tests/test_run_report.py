"""The run folder a user opens: figures that show each drone, and ``report.html``."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

from gcs.run.pipeline import RunOptions, fly_scenario
from gcs.run.run_outputs import read_sitl_tracks, run_clock_t0_s
from gcs.run.rundir import offset_path
from gcs.views.html_report import write_html_report

pytestmark = pytest.mark.core

EXAMPLES = Path(__file__).resolve().parent.parent / "planner" / "examples"
VOID = {"meta", "img", "br", "hr", "link", "input"}


class _Page(HTMLParser):
    """Checks nesting while collecting what the page points at and says."""

    def __init__(self) -> None:
        super().__init__()
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.refs: list[str] = []
        self.tags: set[str] = set()
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.add(tag)
        self.refs += [v for k, v in attrs if k in ("src", "href") and v is not None]
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag: str) -> None:
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:] or 'nothing'}")
        else:
            self.stack.pop()

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def _parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    page.close()
    assert page.errors == [] and page.stack == [], (page.errors, page.stack)
    return page


@pytest.fixture(scope="module")
def run_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    runs = tmp_path_factory.mktemp("runs")
    report = fly_scenario(EXAMPLES / "relief-demo.json", RunOptions(runs_dir=str(runs)))
    return Path(report.run_dir.path)


def test_the_report_shows_verdict_users_figures_and_timeline(run_path: Path) -> None:
    page = _parse(run_path / "report.html")
    text = " ".join(page.text)
    figures = sorted(p.name for p in (run_path / "figures").glob("*.png"))
    assert {"service_map_2d.png", "service_map_3d.png", "battery.png",
            "estimate_vs_truth.png", "separation.png"} <= set(figures)  # fmt: skip
    assert all(f"figures/{name}" in page.refs for name in figures)
    assert all(not r.startswith(("http:", "https:", "//", "/")) for r in page.refs)
    assert "script" not in page.tags
    verdict = json.loads((run_path / "verdict.json").read_text())
    assert ("PASS" if verdict["passed"] else "FAIL") in text
    for check in verdict["checks"]:
        assert check["name"] in text and check["detail"] in text
    for user in verdict["users"]:
        assert user["id"] in text and f"{user['delivered_s']:.1f}" in text
    events = [json.loads(x) for x in (run_path / "events.jsonl").read_text().splitlines()]
    assert {e["event"] for e in events} <= set(page.text)


def test_skylamp_report_writes_the_page_again(run_path: Path, tmp_path: Path) -> None:
    copy = tmp_path / "run"
    shutil.copytree(run_path, copy)
    (copy / "report.html").unlink()
    done = subprocess.run([sys.executable, "-m", "gcs.cli", "report", str(copy)],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert "report.html" in done.stdout, done.stderr
    page = _parse(copy / "report.html")
    assert "figures/battery.png" in page.refs


def test_the_battery_figure_reads_every_row_of_the_sitl_trace(run_path: Path) -> None:
    t0 = run_clock_t0_s(run_path)
    assert t0 is not None
    tracks = read_sitl_tracks(run_path, (0.0, 0.0))
    assert tracks is not None
    for name, rows in tracks.items():
        csv = run_path / "sitl" / f"drone{name.removeprefix('vehicle')}_trace.csv"
        lines = csv.read_text().splitlines()[1:]
        assert len(rows) == sum(1 for x in lines if float(x.split(",")[0]) >= t0 - 1.0)
        steps = [b.t_s - a.t_s for a, b in zip(rows, rows[1:], strict=False)]
        assert max(steps) < 0.2  # 10 Hz, not the thinned pose track
    total = sum(len(rows) for rows in tracks.values())
    png = (run_path / "figures" / "battery.png").read_bytes()
    assert f"from the SITL trace, 10 Hz, {total} samples".encode() in png


def test_shared_legs_draw_as_parallel_lines_on_one_side() -> None:
    out_and_back = ([0.0, 2.0, 2.0, 0.0], [0.0, 4.0, 4.0, 0.0])
    a = offset_path(*out_and_back, 0.1)
    b = offset_path(*out_and_back, -0.1)
    for (xa, ya), (xb, yb) in zip(zip(*a, strict=True), zip(*b, strict=True), strict=True):
        assert abs(((xa - xb) ** 2 + (ya - yb) ** 2) ** 0.5 - 0.2) < 1e-9
    # The way back lies on the way out's side: one line per drone, not a loop.
    assert a[0][0] == pytest.approx(a[0][3]) and a[1][0] == pytest.approx(a[1][3])


def test_text_from_files_is_escaped(tmp_path: Path) -> None:
    (tmp_path / "summary.json").write_text(json.dumps({"scenario": "<script>x()</script>"}))
    check = {"name": "users lit", "ok": False, "detail": "<img src=http://x>"}
    verdict = {"passed": False, "checks": [check], "users": []}
    (tmp_path / "verdict.json").write_text(json.dumps(verdict))
    (tmp_path / "events.jsonl").write_text(
        json.dumps({"t_s": 1, "event": "<b>", "n": "&"}) + "\n{cut"
    )
    page = _parse(write_html_report(tmp_path))
    assert {"script", "b"}.isdisjoint(page.tags)
    assert "http://x" not in page.refs
    text = "".join(page.text)
    assert "<script>x()</script>" in text and "<img src=http://x>" in text and "FAIL" in text


CHROMIUM = Path("/usr/bin/chromium")


@pytest.mark.skipif(not CHROMIUM.exists(), reason="no headless Chromium here")
def test_the_report_renders_in_a_browser(run_path: Path, tmp_path: Path) -> None:
    shot = tmp_path / "report.png"
    subprocess.run([str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu",
                    f"--screenshot={shot}", "--window-size=1200,3000",
                    (run_path / "report.html").as_uri()], capture_output=True, timeout=120,
                   check=True)  # fmt: skip
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
