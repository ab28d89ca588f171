"""The shipped regression suite, flown end to end on the SITL and judged from its record,
through the real command line (table, exit code, JUnit XML)."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from gcs.sitl.regress import SuiteError, load_case, load_suite, write_junit

pytestmark = pytest.mark.loopback

SUITE = Path(__file__).parent / "regress"


def test_the_shipped_suite_passes_and_writes_junit(tmp_path: Path) -> None:
    junit = tmp_path / "regress.xml"
    result = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "regress", str(SUITE), "--junit", str(junit),
         "-o", str(tmp_path / "runs")],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    root = ET.parse(junit).getroot()
    cases = {tc.get("name"): tc for tc in root.iter("testcase")}
    assert len(cases) >= 12 and root.get("failures") == "0"
    assert set(cases) == {p.stem for p in SUITE.glob("*.json")}
    # The verdicts come from the SITL's record: a case that flew has a verdict beside it.
    flown = tmp_path / "runs" / "loss-10pct"
    verdicts = list(flown.glob("*/verdict.json"))
    assert verdicts and json.loads(verdicts[0].read_text())["passed"]
    # ... and the 10 % loss really lost datagrams both ways on the way.
    sitl = json.loads(next(flown.glob("*/summary.json")).read_text())["sitl"]
    assert sum(d["commands_dropped"] for d in sitl.values()) > 0
    assert sum(d["replies_dropped"] for d in sitl.values()) > 0
    assert "scenarios passed" in result.stdout
    # ... with the SITL's field realism on, as by default (docs/sitl.md#field-realism): the
    # case lays mission pads on its launch pads, so its drones land by the pad, and the verdict
    # holds them to the pad's 0.3 m, a rule only the field SITL's landing model has (an exact
    # SITL's drones are judged against the 0.5 m base tolerance).
    landings = json.loads(verdicts[0].read_text())["landings"]
    assert landings and all(x["allowed_m"] == 0.3 >= x["off_m"] for x in landings.values())


def test_suite_covers_the_required_kinds() -> None:
    cases = {c.name: c for c in load_suite(SUITE)}
    assert len(cases) >= 12
    kinds = {
        "faults_loss": any(
            c.expect.get("faults", {}).get("all", {}).get("drop_command") == 0.1
            for c in cases.values()
        ),
        "lost": any(c.expect.get("lost") for c in cases.values()),
        "weak": any("battery_pct" in str(c.expect.get("faults")) for c in cases.values()),
        "refused": any("error" in c.expect for c in cases.values()),
    }
    assert all(kinds.values()), kinds


def test_a_failing_case_fails_the_command_and_names_why(tmp_path: Path) -> None:
    # Ask for more light than a fleet of one weak drone can give: the verdict must say no.
    scene = {
        "name": "impossible-expectation",
        "users": [{"id": "u", "x": 2.0, "y": 2.0, "level": 1, "duration_s": 30}],
        "expect": {"speed": 50, "max_sorties": 0},
    }
    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "impossible.json").write_text(json.dumps(scene))
    junit = tmp_path / "j.xml"
    result = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "regress", str(suite), "--junit", str(junit)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 1
    failure = ET.parse(junit).getroot().find("testcase/failure")
    assert failure is not None and "sorties 1 > 0" in failure.get("message", "")


def test_bad_expect_block_is_a_one_line_error(tmp_path: Path) -> None:
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"users": [], "expect": {"speeed": 3}}))
    with pytest.raises(SuiteError, match="expect.speeed"):
        load_case(p)
    result = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "regress", str(tmp_path)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1


def test_junit_for_no_results_is_valid(tmp_path: Path) -> None:
    root = ET.parse(write_junit([], tmp_path / "empty.xml")).getroot()
    assert root.tag == "testsuite" and root.get("tests") == "0"


def test_seeds_and_field_fly_each_case_per_seed_with_realism_on() -> None:
    """``regress --seeds A-B``: one case per seed, named case@seed, field realism on (the
    default; a case's own expect.field kept; ``--exact`` leaves it off); a bad range is refused
    by argparse before any flight."""
    import argparse

    from gcs.commands.regress import seed_range
    from gcs.sitl.regress import reseeded

    cases = [c for c in load_suite(SUITE) if c.name in ("fence-edge", "field-realism")]
    out = reseeded(cases, seed_range("3-4"), field=True)
    assert [c.name for c in out] == [
        "fence-edge@3", "fence-edge@4", "field-realism@3", "field-realism@4"
    ]  # fmt: skip
    assert [c.expect["seed"] for c in out] == [3, 4, 3, 4]
    assert all(c.expect["field"] == {} for c in out) and "field" not in cases[0].expect
    assert reseeded(cases, None)[0].expect == cases[0].expect
    assert all("field" not in c.expect for c in reseeded(cases[:1], None, field=False))
    for bad in ("4-3", "x", "1-5000"):
        with pytest.raises(argparse.ArgumentTypeError, match=bad):
            seed_range(bad)
