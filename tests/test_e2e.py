"""End to end through the command line: `skylamp demo`, `skylamp run` against `skylamp sim` +
`skylamp bridge` in their own processes (same outcome as the embedded default), and bad input
refused with one line and nothing flown.

SITL drones live in the block the ``loopback`` fixture hands each test; every port is OS-assigned.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
import pytest
from pymavlink import mavutil  # noqa: E402

from gcs.run.pipeline import RunOptions, fly_scenario  # noqa: E402
from gcs.sitl.embedded import free_udp_port  # noqa: E402
from planner.errors import SkylampError  # noqa: E402
from tests.loopback import LoopbackBlock  # noqa: E402
from tests.procs import reaped, stop

pytestmark = pytest.mark.loopback

SCENE: dict[str, Any] = {
    "name": "e2e-two-stations",
    "users": [
        {"id": "a1", "x": 2.5, "y": 2.0, "level": 1, "duration_s": 60},
        {"id": "a2", "x": 2.8, "y": 2.3, "level": 1, "duration_s": 60},
        {"id": "b1", "x": -3.0, "y": 3.5, "level": 2, "duration_s": 45},
    ],
}
SPEED = 30.0


def _skylamp(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def _error_lines(stderr: str) -> list[str]:
    """stderr without the preflight warnings a run prints before it starts (they are not the
    error: a refused run still says what it would have warned about)."""
    return [ln for ln in stderr.strip().splitlines() if not ln.startswith("skylamp: warning:")]


def _write_scene(tmp_path: Path, scene: dict = SCENE) -> Path:  # type: ignore[type-arg]
    p = tmp_path / f"{scene['name']}.json"
    p.write_text(json.dumps(scene))
    return p


@contextmanager
def _process(
    args: list[str], ready: str | None = None
) -> Iterator[tuple[subprocess.Popen[str], list[str]]]:  # noqa: E501
    """A skylamp subprocess; yields it with the stdout lines read until ``ready``; on exit
    SIGINT, then wait (it must stop cleanly)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    lines: queue.Queue[str | None] = queue.Queue()
    every: list[str] = []  # all lines, for the caller to read after the process ends

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            every.append(line.rstrip("\n"))
            lines.put(line.rstrip("\n"))
        lines.put(None)

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    seen: list[str] = []
    try:
        while ready is not None:
            line = lines.get(timeout=60)
            assert line is not None, (
                f"{args[0]} exited: {proc.stderr.read() if proc.stderr else ''}"
            )
            seen.append(line)
            if line.strip() == ready or (ready.startswith("~") and ready[1:] in line):
                break
        yield proc, every
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        reader.join(timeout=10)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def _summary(run_dir_line: str) -> dict:  # type: ignore[type-arg]
    path = Path(run_dir_line.split("run folder:", 1)[1].strip())
    return json.loads((path / "summary.json").read_text())


def _run_folder(stdout: str) -> Path:
    line = next(x for x in stdout.splitlines() if x.startswith("run folder:"))
    return Path(line.split(":", 1)[1].strip())


def test_demo_completes_and_writes_the_run_folder(tmp_path: Path) -> None:
    result = _skylamp("demo", "--speed", "40", "--no-dash", "-o", str(tmp_path))
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    folder = _run_folder(result.stdout)
    assert folder.parent == tmp_path and folder.name.endswith("-relief-demo")
    for name in ("plan.json", "telemetry.tlog", "events.jsonl", "summary.json", "verdict.json"):
        assert (folder / name).is_file(), name
    figures = {p.name for p in (folder / "figures").glob("*.png")}
    assert {"sa_convergence.png", "service_map_2d.png", "service_map_3d.png", "battery.png",
            "light_timeline.png"} <= figures  # fmt: skip
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["passed"] and summary["stations"] >= 2
    assert summary["sorties_flown"] >= 3  # two stations and at least one relief
    assert "users lit 6/6" in result.stdout and "battery at landing" in result.stdout
    # The telemetry log is a real .tlog: pymavlink reads MAVLink 2 frames from it in order.
    log = mavutil.mavlink_connection(str(folder / "telemetry.tlog"))
    kinds: set[str] = set()
    stamps: list[float] = []
    while (m := log.recv_match()) is not None:
        kinds.add(m.get_type())
        stamps.append(m._timestamp)
    log.close()
    assert {"HEARTBEAT", "MISSION_ITEM_INT", "MISSION_ACK", "COMMAND_ACK", "SYS_STATUS",
            "GLOBAL_POSITION_INT", "EXTENDED_SYS_STATE"} <= kinds  # fmt: skip
    assert stamps == sorted(stamps)
    # Stamped in simulated time: the log spans the flight's simulated duration, not the wall.
    assert stamps[-1] - stamps[0] >= 0.9 * summary["duration_s"]
    lines = (folder / "events.jsonl").read_text().splitlines()
    assert all(json.loads(line)["event"] for line in lines)
    # The relief took over by the hand-over choreography (docs/separation.md): it held beside
    # the station and moved in as the other left by its exit lane. (Relief on the measured
    # battery is the regression scene relief-measured-battery's; at 54 % the demo's plan
    # holds, so its forecast need not move anything.)
    events = [json.loads(line) for line in lines]
    what = {e.get("what") for e in events if e["event"] == "choreography"}
    assert {"holding", "exit", "move_in"} <= what


def test_run_against_separate_sim_and_bridge_matches_the_embedded_run(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    scene = _write_scene(tmp_path)
    embedded = _skylamp("run", str(scene), "--sim", "3", "--speed", str(SPEED), "--no-dash",
                        "--exact", "-o", str(tmp_path / "embedded"))  # fmt: skip
    assert embedded.returncode == 0, embedded.stdout[-3000:] + embedded.stderr[-2000:]
    emb = json.loads((_run_folder(embedded.stdout) / "summary.json").read_text())

    state_port = free_udp_port()
    mav_port = free_udp_port()
    # --exact on both: `skylamp sim` and the embedded run fly with field realism by default,
    # each seeded its own way; compare like with like (with realism the duties match and
    # batteries differ by ~4 %).
    sim_args = ["sim", "--drones", "3", "--first-ip", loopback.ip(11), "--port", "0",
                "--state-port", str(state_port), "--speed", str(SPEED), "--exact"]  # fmt: skip
    with _process(sim_args, ready="ready") as (_, lines):
        tellos = [line.split()[1] for line in lines[:-1]]
        assert len(tellos) == 3 and all(t.split(":")[0] in loopback for t in tellos)
        bridge_args = ["bridge", *sum((["--tello", t] for t in tellos), []),
                       "--mavlink", f"udpin:127.0.0.1:{mav_port}", "--speed", str(SPEED),
                       "--state-port", str(state_port)]  # fmt: skip
        with _process(bridge_args) as (bridge, _):
            separate = _skylamp("run", str(scene), "--mavlink", f"udpout:127.0.0.1:{mav_port}",
                                "--speed", str(SPEED), "--no-dash", "-o",
                                str(tmp_path / "separate"))  # fmt: skip
            assert bridge.poll() is None, "the bridge died during the run"
    assert separate.returncode == 0, separate.stdout[-3000:] + separate.stderr[-2000:]
    sep = json.loads((_run_folder(separate.stdout) / "summary.json").read_text())
    # Same plan, same duties, every one flown to the end and landed. Which free vehicle takes a
    # duty may differ: the launch check asks whether a neighbour is clear of its pad at the
    # instant of the last telemetry, and wall-clock telemetry lands at other instants than
    # the lockstep clock's (seen: S2#1 on vehicle 2 in one, 3 in the other).
    assert sep["stations"] == emb["stations"] and sep["sorties_planned"] == emb["sorties_planned"]
    assert sep["sorties_flown"] == emb["sorties_flown"]
    key = [(d["id"], d["station"], d["state"]) for d in sep["duties"]]
    assert key == [(d["id"], d["station"], d["state"]) for d in emb["duties"]]
    assert all(d["vehicle"] is not None for d in sep["duties"])
    assert all(d["state"] == "done" for d in sep["duties"])
    for a, b in zip(sep["duties"], emb["duties"], strict=True):
        # What the sortie drew (the separate SITL's drones idle powered on for longer before
        # their first command, so they start a few percent lower).
        drawn_a = a["battery_start_pct"] - a["battery_end_pct"]
        drawn_b = b["battery_start_pct"] - b["battery_end_pct"]
        assert abs(drawn_a - drawn_b) <= 3
    assert emb["passed"]  # and the embedded one is judged passing from the SITL's record


def test_a_scenario_no_fleet_can_serve_is_refused_in_one_line(tmp_path: Path) -> None:
    far = {"name": "far", "users": [{"id": "x", "x": 900, "y": 0, "level": 1, "duration_s": 60}]}
    result = _skylamp("run", str(_write_scene(tmp_path, far)), "-o", str(tmp_path / "runs"))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
    assert "899.5 m from base" in result.stderr  # 0.5 m off its user (planner.clearance)
    assert not (tmp_path / "runs").exists()  # refused while planning: nothing started


def test_a_mavlink_url_that_does_not_answer_is_refused_in_one_line(tmp_path: Path) -> None:
    port = free_udp_port()
    result = _skylamp("run", str(_write_scene(tmp_path)), "--mavlink",
                      f"udpout:127.0.0.1:{port}", "--timeout", "2", "--no-dash",
                      "-o", str(tmp_path / "runs"))  # fmt: skip
    assert result.returncode == 2, result.stderr
    assert len(_error_lines(result.stderr)) == 1 and "Traceback" not in result.stderr
    assert "no MAVLink vehicle answered" in result.stderr


def test_fewer_vehicles_than_the_plan_needs_flies_nothing(tmp_path: Path) -> None:
    result = _skylamp("run", str(_write_scene(tmp_path)), "--sim", "1", "--speed", "30",
                      "--no-dash", "-o", str(tmp_path / "runs"))  # fmt: skip
    assert result.returncode == 2, result.stdout + result.stderr
    assert len(_error_lines(result.stderr)) == 1 and "Traceback" not in result.stderr
    assert "the plan needs 2 vehicles, 1 answered" in result.stderr
    events = "".join(p.read_text() for p in (tmp_path / "runs").glob("*/events.jsonl"))
    assert '"event": "launch"' not in events and '"event": "started"' not in events


def test_bad_scenario_field_is_a_one_line_error(tmp_path: Path) -> None:
    bad = {"name": "bad", "users": [{"id": "x", "x": 1, "y": 1, "level": 7, "duration_s": 5}]}
    result = _skylamp("run", str(_write_scene(tmp_path, bad)))
    assert result.returncode == 2 and "level" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_refused_mission_stops_the_run_on_the_ground(tmp_path: Path) -> None:
    beyond = {"name": "beyond", "users": [{"id": "f", "x": 35, "y": 5, "level": 1,
                                           "duration_s": 30}]}  # fmt: skip
    try:
        fly_scenario(beyond, RunOptions(runs_dir=str(tmp_path), speed=40.0, figures=False))
    except SkylampError as exc:
        assert "mission refused" in str(exc) and "MAV_MISSION_DENIED" in str(exc)
    else:
        raise AssertionError("a mission beyond the geofence flew")
    events = "".join(p.read_text() for p in tmp_path.glob("*/events.jsonl"))
    assert '"event": "started"' not in events


def test_dash_watches_vehicles_flown_by_another_station(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    """`skylamp dash` on the bridge's link sees both vehicles and the one another station
    (here: this test's own GcsLink) takes off."""
    from gcs.link.command_tx import arm_command, mission_start_command
    from gcs.link.mavlink_gcs import GcsLink
    from gcs.sitl.embedded import EmbeddedStack
    from planner.mission import MissionItem

    with (
        EmbeddedStack(2, speed=20.0, first_ip=loopback.ip(11)) as stack,
        GcsLink(stack.gcs_url, stack.clock) as link,
    ):
        assert link.wait_vehicles(2, 30.0) == [1, 2]
        with _process(["dash", "--mavlink", stack.gcs_url, "--speed", "20", "--plain",
                       "--duration", "8"], ready="~drone 2") as (dash, lines):  # fmt: skip
            takeoff = MissionItem(command=22, frame=3, z_alt=1.0)
            hover = MissionItem(command=19, frame=3, param1=40.0, z_alt=1.0)
            land = MissionItem(command=21, frame=3)
            assert link.upload_mission(1, [takeoff, hover, land]).result(30).ok
            assert link.command(1, arm_command()).result(30).ok
            assert link.command(1, mission_start_command()).result(30).ok
            dash.wait(timeout=60)
    assert dash.returncode == 0
    out = "\n".join(lines)
    assert any("drone 2" in line for line in lines)
    phases = [line for line in lines if "drone 1" in line]
    assert any("taking off" in p or "en route" in p or "hovering" in p for p in phases), out


def test_sigterm_mid_run_lands_everyone_and_exits_130(tmp_path: Path) -> None:
    scene = dict(SCENE, name="sigterm", users=[dict(u, duration_s=400) for u in SCENE["users"]])
    runs = tmp_path / "runs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "run", str(_write_scene(tmp_path, scene)), "--sim",
         "3", "--speed", "20", "--no-dash", "-o", str(runs)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    with reaped(proc):
        # Wait (bounded) for the event log to say a drone is lighting, then SIGTERM.
        deadline = time.monotonic() + 120
        lit = False
        while not lit and time.monotonic() < deadline and proc.poll() is None:
            logs = list(runs.glob("*/events.jsonl"))
            lit = bool(logs) and '"event": "on_station"' in logs[0].read_text()
            if not lit:
                threading.Event().wait(0.1)
        assert lit, "no drone reached its station"
        out, err = stop(proc, signal.SIGTERM)
    assert proc.returncode == 130, err
    folder = _run_folder(out)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["interrupted"] and all(
        d["state"] in ("done", "skipped") for d in summary["duties"]
    ), summary["duties"]
    verdict = json.loads((folder / "verdict.json").read_text())
    checks = {c["name"]: c for c in verdict["checks"]}
    assert checks["landed at base"]["ok"], checks["landed at base"]["detail"]
