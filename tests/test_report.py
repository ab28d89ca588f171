"""`skylamp report` from a real flight log: a short SITL flight, then the figures and summary.

Addresses: the module's SITL drones live in the block ``module_loopback`` hands it.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from bridge.transport import TelloTransport
from gcs.tello.flight_text import parse_flight_text
from gcs.tello.flightlog import FlightLog, read_log
from gcs.tello.runner import FlightRunner
from gcs.views.report import ReportError, summarise, write_report
from planner.clock import sim_clock
from sim.swarm import Swarm, SwarmConfig
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback

TEXT = (
    "scan 2\ncorrect_ip\n1=A\n2=B\n*>takeoff\n1>up 60\n2>up 100\n"
    + "delay 5\n*>battery?\n" * 6
    + "*>land\n"
)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory, module_loopback: LoopbackBlock) -> Path:
    out = tmp_path_factory.mktemp("flight")
    clock = sim_clock(20.0)
    with TelloTransport("127.0.0.1", 0, 0, clock=clock) as tp:
        cfg = SwarmConfig(n=2, first_ip=module_loopback.ip(11), port=0, state_port=tp.state_port,
                          battery_pct=(90.0, 60.0))  # fmt: skip
        with Swarm.start(cfg, clock=clock) as swarm, FlightLog(out, clock.now()) as log:
            result = FlightRunner(
                parse_flight_text(TEXT), tp, [d.address for d in swarm.drones], log=log,
                sim_bind=True,
            ).run()  # fmt: skip
    assert result.exit_code == 0
    return out


def test_summary_has_each_drones_battery_and_height(run_dir: Path) -> None:
    s = summarise(read_log(run_dir / "flight.jsonl"))
    assert set(s.drones) == {1, 2}
    one, two = s.drones[1], s.drones[2]
    assert one.battery_start_pct is not None and 85 <= one.battery_start_pct <= 90
    assert two.battery_start_pct is not None and 55 <= two.battery_start_pct <= 60
    assert one.battery_end_pct is not None
    assert one.battery_end_pct < one.battery_start_pct  # it drained in flight
    assert one.max_height_cm == pytest.approx(140, abs=3)  # takeoff 80 cm + up 60
    assert two.max_height_cm == pytest.approx(180, abs=3)
    assert one.commands >= 9 and one.errors == 0
    assert len(one.bars) == one.commands


def test_figures_are_written(run_dir: Path) -> None:
    _, written = write_report(run_dir)
    names = sorted(p.name for p in written)
    assert names == ["battery.png", "height.png", "timeline.png"]
    for p in written:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000


def test_cli_prints_the_table_and_a_missing_log_is_one_line(run_dir: Path, tmp_path: Path) -> None:
    ok = subprocess.run([sys.executable, "-m", "gcs.cli", "report", str(run_dir)],
                        capture_output=True, text=True, timeout=120)  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert "battery.png" in ok.stdout
    bad = subprocess.run([sys.executable, "-m", "gcs.cli", "report", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "no flight.jsonl" in bad.stderr
    with pytest.raises(ReportError):
        write_report(tmp_path)
