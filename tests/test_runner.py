"""The flight-text runner against the SITL on loopback: the SITL's own record is the judge.

Addresses: each test's SITL drones live in the loopback block the ``loopback`` fixture hands it;
every port is OS-assigned.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

from bridge.transport import TelloTransport
from gcs.tello.flight_text import parse_flight_text
from gcs.tello.flightlog import FlightLog, read_log
from gcs.tello.runner import FlightRunner, RunnerError, RunResult
from planner.build import build_plan
from planner.clock import sim_clock
from planner.flight_text import flight_lines, write_flight_text
from planner.plan import Plan
from planner.scenario import load_scenario
from planner.tello import CommandKind
from sim.faults import FaultPlan
from sim.swarm import Swarm, SwarmConfig
from tests.loopback import LoopbackBlock
from tests.procs import reaped, stop

pytestmark = pytest.mark.loopback

EXAMPLES = Path(__file__).resolve().parent.parent / "planner" / "examples"


def fly(
    text: str,
    n: int,
    tmp_path: Path,
    block: LoopbackBlock,
    *,
    speed: float = 20.0,  # higher, a busy CI core delays state by simulated seconds
    faults: FaultPlan | tuple[FaultPlan | None, ...] | None = None,
    battery: tuple[float, ...] | None = None,
    on_lost: str = "continue",
) -> tuple[RunResult, Swarm, list[dict]]:
    flight = parse_flight_text(text)
    clock = sim_clock(speed)
    threads = set(threading.enumerate())
    with TelloTransport("127.0.0.1", 0, 0, clock=clock) as tp:
        cfg = SwarmConfig(n=n, first_ip=block.ip(11), port=0, state_port=tp.state_port, seed=5,
                          battery_pct=battery, faults=faults)  # fmt: skip
        with Swarm.start(cfg, clock=clock) as swarm, FlightLog(tmp_path, clock.now()) as log:
            runner = FlightRunner(
                flight, tp, [d.address for d in swarm.drones], log=log, on_lost=on_lost,
                sim_bind=True,
            )  # fmt: skip
            result = runner.run()
            assert swarm.error is None
    assert set(threading.enumerate()) <= threads  # no thread left behind
    return result, swarm, read_log(tmp_path / "flight.jsonl")


def motions(swarm: Swarm, i: int) -> list[str]:
    return [c.text for c in swarm.drones[i].record.motions()]


def planned_motions(text: str, drone: int) -> list[str]:
    out = []
    for d in parse_flight_text(text).commands_for(drone):
        if d.command.kind in (CommandKind.MOTION, CommandKind.LAND):
            out.append(d.text)
    return out


def assert_landed_at_base(swarm: Swarm) -> None:
    """Every drone is down on its own pad (where its trace starts: the SITL's pad grid)."""
    for d in swarm.drones:
        first, last = d.trace[0], d.trace[-1]
        assert not d.model.flying, d.serial
        assert math.hypot(last.x_m - first.x_m, last.y_m - first.y_m) < 0.1, (d.serial, last)


def assert_stations_served(
    plan: Plan, swarm: Swarm, *, lamp: bool = True, slack_s: float = 2.0
) -> None:
    """Each sortie's drone hovered at its station's centre and height for the planned time."""
    bx, by = plan.scenario.base
    for st in plan.stations:
        ex, ey = st.center[0] - bx, st.center[1] - by
        for so in st.sorties:
            trace = swarm.drones[so.uav - 1].trace

            def at_station(
                s: object, ex: float = ex, ey: float = ey, h: float = st.altitude_m
            ) -> bool:
                return (
                    s.flying and math.hypot(s.x_m - ex, s.y_m - ey) < 0.15  # type: ignore[attr-defined]
                    and abs(s.height_m - h) < 0.1  # type: ignore[attr-defined]
                    and (s.lamp_on or not lamp)  # type: ignore[attr-defined]
                )  # fmt: skip

            # Time between consecutive samples both on station (the SITL samples at 10 Hz of
            # simulated time, with gaps when its thread runs late on a loaded CPU).
            served_s = sum(
                b.time_s - a.time_s
                for a, b in zip(trace, trace[1:], strict=False)
                if at_station(a) and at_station(b) and b.time_s - a.time_s < 5.0
            )
            planned_s = sum(
                s2.off_station_s - s2.on_station_s for s2 in st.sorties if s2.uav == so.uav
            )
            # Under an accelerated clock on a loaded CPU every reply the runner waits for costs
            # some simulated time, and arrival (then the lamp) slips against the delays.
            need_s = 0.96 * planned_s - slack_s
            assert served_s >= need_s, (st.id, so.uav, served_s, planned_s)


def plan_text(scene: str, tmp_path: Path | None = None) -> tuple[Plan, str]:
    """The plan of a bundled scene and the flight text `skylamp plan` writes for it."""
    plan = build_plan(load_scenario(EXAMPLES / scene))
    if tmp_path is None:
        return plan, "\n".join(flight_lines(plan)) + "\n"
    return plan, write_flight_text(plan, tmp_path / "flight.txt").read_text()


DJI_README = "scan 1\nbattery_check 20\ncorrect_ip\n1=0TQDF6GBMB5SMF\n*>takeoff\nsync 10\n1>land\n"
DJI_TEST_FOR_1 = (
    "scan 1\nbattery_check 20\ncorrect_ip\n1=0TQDF72EDB2BP8\n*>mon\n*>takeoff\nsync 15\n"
    "1>go 50 0 80 60 m3\nsync 15\n1>flip r\nsync 15\n*>land\n"
)


def test_dji_ip_script_runs(tmp_path: Path, loopback: LoopbackBlock) -> None:
    result, swarm, log = fly("scan 1\ncorrect_ip\ndelay 20\n", 1, tmp_path, loopback)
    assert result.exit_code == 0
    assert "sn?" in [c.text for c in swarm.drones[0].record.received()]
    scans = [r for r in log if r["type"] == "event" and r["event"] == "scan"]
    assert swarm.drones[0].serial in scans[0]["text"]


def test_dji_readme_script_runs(tmp_path: Path, loopback: LoopbackBlock) -> None:
    result, swarm, log = fly(DJI_README, 1, tmp_path, loopback)
    assert result.exit_code == 0, result
    assert motions(swarm, 0) == ["takeoff", "land"]
    assert_landed_at_base(swarm)
    cmds = [r for r in log if r["type"] == "command" and r["drone"] == 1]
    assert [r["command"] for r in cmds] == ["takeoff", "land"]
    assert all(r["kind"] == "ok" for r in cmds)
    dji = next(tmp_path.glob("*.txt")).read_text()
    assert "Drone: 1" in dji and "command: takeoff" in dji and "response: ok" in dji


def test_dji_mission_pad_script_runs_and_reports_the_missing_pad(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    result, swarm, log = fly(DJI_TEST_FOR_1, 1, tmp_path, loopback)
    rec = swarm.drones[0].record
    assert "mon" in [c.text for c in rec.received()]
    # No pad under a SITL drone: it hovers and says so; the script goes on to flip and land.
    go = rec.received("go 50 0 80 60 m3")
    assert len(go) == 1 and go[0].reply == "error No valid marker"
    assert motions(swarm, 0) == ["takeoff", "flip r", "land"]
    assert_landed_at_base(swarm)
    assert result.exit_code == 1 and result.errors == 1  # the refused pad move is reported


@pytest.mark.parametrize("scene", ["sparse-two-groups.json", "dense.json",
                                   "sparse-wide-same-level.json"])  # fmt: skip
def test_planned_flight_flies_to_completion(
    tmp_path: Path, scene: str, loopback: LoopbackBlock
) -> None:
    plan, text = plan_text(scene, tmp_path)
    result, swarm, log = fly(text, len(plan.uavs), tmp_path, loopback)
    assert result.exit_code == 0, result
    for i, uav in enumerate(plan.uavs):
        assert motions(swarm, i) == planned_motions(text, uav)
    assert_landed_at_base(swarm)
    assert_stations_served(plan, swarm)
    states = [r for r in log if r["type"] == "state"]
    assert {r["drone"] for r in states} == set(plan.uavs)


def test_planned_relief_flight_hands_over(tmp_path: Path, loopback: LoopbackBlock) -> None:
    plan, text = plan_text("relief-demo.json", tmp_path)
    assert any(len(st.sorties) > 1 for st in plan.stations)
    result, swarm, _ = fly(text, len(plan.uavs), tmp_path, loopback, speed=25.0)
    assert result.exit_code == 0, result
    for i, uav in enumerate(plan.uavs):
        assert motions(swarm, i) == planned_motions(text, uav)
    assert_landed_at_base(swarm)
    # The relief lights from its hold point beside the station (docs/separation.md) before it
    # moves in, so its time at the centre itself is short by the move-in (about a second).
    assert_stations_served(plan, swarm, slack_s=3.0)


def test_lossy_links_complete_and_no_move_runs_twice(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    plan, text = plan_text("sparse-two-groups.json")
    faults = FaultPlan.lossy(0.10, seed=11)
    result, swarm, log = fly(text, len(plan.uavs), tmp_path, loopback, speed=20.0, faults=faults)
    assert result.exit_code == 0, result
    for i, uav in enumerate(plan.uavs):
        # The SITL's own record: every planned motion ran exactly once, in order.
        assert motions(swarm, i) == planned_motions(text, uav)
    assert_landed_at_base(swarm)
    # A lost command on the way out costs its early re-send (1.5 s) of lighting.
    assert_stations_served(plan, swarm, slack_s=6.0)
    dropped = sum(c.kind == "dropped" for d in swarm.drones for c in d.record.commands)
    lost_replies = sum(r.dropped for d in swarm.drones for r in d.record.replies)
    assert dropped > 0 and lost_replies > 0
    assert any(r["type"] == "send" and r["attempt"] > 1 for r in log)


HOVER_TEXT = (
    "scan 2\nbattery_check 50\ncorrect_ip\n1=A\n2=B\n*>takeoff\n*>up 50\n"
    + "delay 5\n*>battery?\n" * 14
    + "*>down 50\n*>land\n"
)


def test_drone_below_battery_check_in_flight_is_landed(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    result, swarm, log = fly(HOVER_TEXT, 2, tmp_path, loopback, battery=(100.0, 52.0))
    assert result.battery_landed == (2,) and result.exit_code == 1
    assert motions(swarm, 0) == ["takeoff", "up 50", "down 50", "land"]
    weak = swarm.drones[1]
    assert "down 50" not in motions(swarm, 1) and motions(swarm, 1)[-1] == "land"
    assert not weak.model.flying
    low = [r for r in log if r["type"] == "event" and r["event"] == "battery_low"]
    assert low and low[0]["drone"] == 2
    assert weak.trace[-1].battery_pct >= 45  # landed on the threshold, not flown flat


def test_battery_check_gates_takeoff(tmp_path: Path, loopback: LoopbackBlock) -> None:
    with pytest.raises(RunnerError, match="battery_check 50"):
        fly(HOVER_TEXT, 2, tmp_path, loopback, battery=(100.0, 30.0))


# Long enough that drone 1 is still flying when drone 2 counts as lost: a framed drone rides
# out 12 s of silence first (docs/tello-link.md).
LOST_TEXT = "scan 2\ncorrect_ip\n1=A\n2=B\n*>takeoff\n" + "*>up 20\n*>down 20\n" * 24 + "*>land\n"


def fly_losing_drone_2(
    tmp_path: Path, block: LoopbackBlock, on_lost: str = "continue"
) -> tuple[RunResult, Swarm, list[dict]]:
    """LOST_TEXT flown by two drones, drone 2's link lost for good 9 s in (fault seed 2)."""
    faults = (None, FaultPlan(seed=2, link_loss_at_s=9.0))
    return fly(LOST_TEXT, 2, tmp_path, block, faults=faults, on_lost=on_lost)


def test_a_silent_drone_is_reported_and_the_others_go_on(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    result, swarm, log = fly_losing_drone_2(tmp_path, loopback)
    assert result.lost == (2,) and result.exit_code == 1
    assert motions(swarm, 0) == planned_motions(LOST_TEXT, 1)  # drone 1 flew everything
    assert not swarm.drones[0].model.flying
    lost = [r for r in log if r["type"] == "event" and r["event"] == "lost"]
    assert lost and lost[0]["drone"] == 2


def test_on_lost_land_all_lands_the_others(tmp_path: Path, loopback: LoopbackBlock) -> None:
    result, swarm, _ = fly_losing_drone_2(tmp_path, loopback, on_lost="land-all")
    assert result.lost == (2,) and result.exit_code == 1
    flown = motions(swarm, 0)
    assert flown[-1] == "land" and len(flown) < len(planned_motions(LOST_TEXT, 1))
    assert not swarm.drones[0].model.flying


def _skylamp(*args: str, **kw: Any) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", *args], stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, env=env, **kw,
    )  # fmt: skip


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_or_sigterm_lands_every_drone(tmp_path: Path, sig: signal.Signals) -> None:
    text = tmp_path / "hover.txt"
    text.write_text(
        "scan 2\ncorrect_ip\n1=A\n2=B\n*>takeoff\n*>up 50\n" + "delay 5\n*>battery?\n" * 40
    )
    run_dir = tmp_path / "run"
    proc = _skylamp("fly", str(text), "--sim", "2", "--speed", "20", "--plain", "--log",
                    str(run_dir))  # fmt: skip
    with reaped(proc):
        assert proc.stdout is not None
        airborne = set()
        for line in proc.stdout:  # the plain dashboard's lines: wait until both are up
            found = re.search(r"drone (\d) \S+ \S+: en route", line)
            if found:
                airborne.add(found.group(1))
            if len(airborne) == 2:
                break
        assert len(airborne) == 2
        out, err = stop(proc, sig, 60)
    assert proc.returncode == 130, err
    records = read_log(run_dir / "flight.jsonl")
    landed = {r["drone"] for r in records if r["type"] == "event" and r["event"] == "landed"}
    assert landed == {1, 2}
    lands = [r for r in records if r["type"] == "command" and r["command"] == "land"]
    assert {r["drone"] for r in lands if r["kind"] == "ok"} == {1, 2}
    assert "Traceback" not in err


def test_bad_flight_text_is_one_line_with_its_number_and_nothing_flies(tmp_path: Path) -> None:
    bad = tmp_path / "bad.txt"
    bad.write_text("scan 1\n1=A\n1>takeoff\n1>forward 900\n1>land\n")
    run_dir = tmp_path / "never"
    proc = _skylamp("fly", str(bad), "--sim", "1", "--log", str(run_dir))
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert err.strip().count("\n") == 0 and f"{bad}:4:" in err and "out of range" in err
    assert not run_dir.exists()


def test_log_lines_are_json_and_flushed(tmp_path: Path, loopback: LoopbackBlock) -> None:
    result, _, log = fly(DJI_README, 1, tmp_path, loopback)
    raw = (tmp_path / "flight.jsonl").read_text().splitlines()
    assert all(json.loads(line) for line in raw)
    cmd = next(r for r in log if r["type"] == "command" and r["command"] == "takeoff")
    for key in ("t_s", "drone", "serial", "address", "command", "attempt", "reply", "sent_s",
                "replied_s", "battery_pct", "height_cm"):  # fmt: skip
        assert key in cmd
    assert cmd["replied_s"] - cmd["sent_s"] >= 5.0


def test_dashboard_shows_each_drone_and_degrades_to_lines(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    import io

    from rich.console import Console

    from gcs.views.dashboard import Dashboard, DashboardFrame, DroneView, EventLine, render

    flight = parse_flight_text(DJI_README)
    clock = sim_clock(20.0)
    with TelloTransport("127.0.0.1", 0, 0, clock=clock) as tp:
        cfg = SwarmConfig(n=1, first_ip=loopback.ip(11), port=0, state_port=tp.state_port)
        with Swarm.start(cfg, clock=clock) as swarm:
            runner = FlightRunner(flight, tp, [swarm.drones[0].address], sim_bind=True)
            out = io.StringIO()
            with Dashboard(runner.frame, stream=out, refresh_per_second=20):
                runner.run()
            frame = runner.frame()
    (view,) = frame.drones
    assert view.phase == "landed" and view.serial == swarm.drones[0].serial
    assert view.last_command == "land" and view.last_reply == "ok"
    assert view.battery_pct is not None and frame.totals["commands"] == "2"
    lines = out.getvalue().splitlines()  # not a terminal: plain lines
    assert any("scan 1: found" in line for line in lines)
    assert any(": landed" in line for line in lines)
    console = Console(record=True, width=140, file=io.StringIO())
    lit = DashboardFrame("t", 1.0, [DroneView(1, "SN", "127.0.0.1:1", "lighting", 15.0, 1.2,
                                              90.0, "EXT led 255 255 255", "led ok", 0.1, 42.0)],
                         [EventLine(0.5, "drone 1 low", "warn")])  # fmt: skip
    console.print(render(lit))
    text = console.export_text()
    assert "lighting" in text and "15%" in text and "42" in text and "drone 1 low" in text
    assert "serial" in text and "address" in text
    # Fed from MAVLink, the same columns carry a vehicle's duty and flight mode: say so.
    mav = DashboardFrame("t", 1.0, [DroneView(1, "S1#1", "mission", "lighting")],
                         id_columns=("duty", "mode"))  # fmt: skip
    console = Console(record=True, width=140, file=io.StringIO())
    console.print(render(mav))
    header = console.export_text().splitlines()[2]
    assert "duty" in header and "mode" in header and "serial" not in header


def test_sync_waits_at_most_its_timeout_then_goes_on(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    text = "scan 1\n1=A\n1>takeoff\nsync 1\n1>battery?\nsync 30\n1>land\n"
    result, swarm, log = fly(text, 1, tmp_path, loopback)
    assert result.exit_code == 0
    timeouts = [r for r in log if r["type"] == "event" and r["event"] == "sync_timeout"]
    assert len(timeouts) == 1 and "line 4" in timeouts[0]["text"]
    assert motions(swarm, 0) == ["takeoff", "land"]
    # The first sync gave up after ~1 s, long before the 6 s takeoff ended.
    assert (
        0.5
        <= timeouts[0]["t_s"]
        - next(r["sent_s"] for r in log if r["type"] == "command" and r["command"] == "takeoff")
        < 5.0
    )


def test_an_unknown_serial_stops_before_takeoff(tmp_path: Path, loopback: LoopbackBlock) -> None:
    flight = parse_flight_text("scan 1\n1=SERIAL_UAV1\n1>takeoff\n1>land\n")
    clock = sim_clock(20.0)
    with TelloTransport("127.0.0.1", 0, 0, clock=clock) as tp:
        cfg = SwarmConfig(n=1, first_ip=loopback.ip(11), port=0, state_port=tp.state_port)
        with Swarm.start(cfg, clock=clock) as swarm:
            runner = FlightRunner(flight, tp, [swarm.drones[0].address])  # bind by serial
            with pytest.raises(RunnerError, match=r"line 2: drone 1: serial SERIAL_UAV1 .*--sim"):
                runner.run()
            assert swarm.drones[0].record.motions() == []
