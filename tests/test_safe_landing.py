"""Issue #19: landings forced in flight go home first, a lossy link is not a lost drone, and
`fly` never returns with a drone in the air unreported. The SITL's trace is the judge."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from bridge.tello_protocol import MatcherConfig
from bridge.transport import TelloTransport, TransportEvent
from gcs.tello.flight_text import parse_flight_text
from gcs.tello.flightlog import FlightLog, read_log
from gcs.tello.homing import Pose, after, legs_home
from gcs.tello.runner import FlightRunner
from planner.clock import sim_clock
from planner.tello import parse_command
from sim.faults import FaultPlan
from sim.swarm import Swarm, SwarmConfig
from tests.loopback import LoopbackBlock
from tests.procs import reaped, stop
from tests.test_runner import LOST_TEXT, fly, fly_losing_drone_2

pytestmark = pytest.mark.loopback

AWAY_TEXT = (
    "scan 1\nbattery_check 50\ncorrect_ip\n1=A\n1>takeoff\n1>forward 200\n1>cw 90\n1>forward 100\n"
    + "delay 5\n1>battery?\n" * 14
    + "1>back 100\n1>ccw 90\n1>back 200\n1>land\n"
)


def final_offset_m(swarm: Swarm, i: int = 0) -> float:
    last = swarm.drones[i].trace[-1]
    return math.hypot(last.x_m, last.y_m)


def test_homing_pose_and_legs_are_exact_for_body_moves() -> None:
    pose: Pose | None = None
    for text in ("takeoff", "forward 200", "cw 90", "forward 100", "up 50"):
        pose = after(pose, parse_command(text))
    assert pose is not None
    assert (round(pose.east_m, 6), round(pose.north_m, 6), round(pose.up_m, 6)) == (1, 2, 1.3)
    (leg,) = legs_home(pose)
    back = after(pose, parse_command(leg))
    assert back is not None and back.from_home_m < 1e-6
    assert after(pose, parse_command("go 50 50 0 60 m1")) is None  # a pad frame: unknown


def test_a_drone_below_battery_check_far_from_home_flies_home_before_landing(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    result, swarm, log = fly(AWAY_TEXT, 1, tmp_path, loopback, battery=(52.0,))
    assert result.battery_landed == (1,)
    assert not swarm.drones[0].model.flying
    # It was lighting 2.2 m away (over its users); it landed on its takeoff spot.
    assert max(math.hypot(s.x_m, s.y_m) for s in swarm.drones[0].trace) > 2.0
    assert final_offset_m(swarm) < 0.3, swarm.drones[0].trace[-1]
    assert any(r["type"] == "event" and r["event"] == "going_home" for r in log)


def test_ctrl_c_brings_a_drone_home_before_landing(tmp_path: Path, loopback: LoopbackBlock) -> None:
    text = AWAY_TEXT.replace("battery_check 50\n", "")
    clock = sim_clock(20.0)
    with TelloTransport("127.0.0.1", 0, 0, clock=clock) as tp:
        cfg = SwarmConfig(n=1, first_ip=loopback.ip(11), port=0,
                          state_port=tp.state_port, seed=5)  # fmt: skip
        with Swarm.start(cfg, clock=clock) as swarm, FlightLog(tmp_path, clock.now()) as log:
            runner = FlightRunner(parse_flight_text(text), tp, [d.address for d in swarm.drones],
                                  log=log, sim_bind=True)  # fmt: skip

            def interrupt_when_away(ev: TransportEvent) -> None:
                ok = ev.kind == "reply" and ev.reply is not None and ev.reply.ok
                if ok and ev.reply is not None and "forward 100" in ev.reply.command:
                    runner.stop()

            tp.add_listener(interrupt_when_away)
            result = runner.run()
    assert result.interrupted and result.exit_code == 130
    assert not swarm.drones[0].model.flying
    assert final_offset_m(swarm) < 0.3, swarm.drones[0].trace[-1]


HOVER = "scan 1\ncorrect_ip\n1=A\n1>takeoff\n1>up 50\n" + "delay 2\n1>battery?\n" * 12 + "1>land\n"


def test_a_lossy_link_whose_state_still_comes_is_not_a_lost_drone(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    # Half the replies lost and each read sent once (no re-sends), the 10 Hz state untouched:
    # some reads go unanswered (1 - 0.5**12 ~ 99.98 %), yet the drone is plainly alive.
    clock = sim_clock(20.0)
    # plain firmware, no re-sends (not even the extra ones fresh state allows a live drone)
    config = MatcherConfig(probe_framing=False, max_attempts=1, max_attempts_alive=1)
    with TelloTransport("127.0.0.1", 0, 0, clock=clock, config=config) as tp:
        cfg = SwarmConfig(n=1, first_ip=loopback.ip(11), port=0,
                          state_port=tp.state_port, seed=5,
                          faults=FaultPlan(seed=3, drop_reply=0.5))  # fmt: skip
        with Swarm.start(cfg, clock=clock) as swarm, FlightLog(tmp_path, clock.now()) as log:
            runner = FlightRunner(parse_flight_text(HOVER), tp, [d.address for d in swarm.drones],
                                  log=log, sim_bind=True)  # fmt: skip
            result = runner.run()
    records = read_log(tmp_path / "flight.jsonl")
    unanswered = [r for r in records if r["type"] == "event" and r["event"] == "unanswered"]
    assert unanswered, "half the replies lost should have left some read unanswered"
    assert result.lost == ()
    assert not swarm.drones[0].model.flying


def test_a_drone_lost_in_the_air_is_reported_at_exit_as_a_hazard(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    result, swarm, log = fly_losing_drone_2(tmp_path, loopback)
    assert result.lost == (2,) and result.exit_code == 1
    # The station last heard it in the air and cannot know more: said at exit, as an error.
    hazard = [r for r in log if r["type"] == "event" and r["event"] == "airborne_at_exit"]
    assert hazard and hazard[0]["drone"] == 2 and hazard[0]["level"] == "error"
    assert not swarm.drones[0].model.flying


def test_lost_drones_stay_on_the_dashboard(tmp_path: Path, loopback: LoopbackBlock) -> None:
    faults = (None, FaultPlan(seed=2, link_loss_at_s=9.0))
    clock = sim_clock(20.0)
    with TelloTransport("127.0.0.1", 0, 0, clock=clock) as tp:
        cfg = SwarmConfig(n=2, first_ip=loopback.ip(11), port=0,
                          state_port=tp.state_port, seed=5, faults=faults)  # fmt: skip
        with Swarm.start(cfg, clock=clock) as swarm:
            runner = FlightRunner(parse_flight_text(LOST_TEXT), tp,
                                  [d.address for d in swarm.drones], sim_bind=True)  # fmt: skip
            result = runner.run()
            frame = runner.frame()
    assert result.lost == (2,)
    phases = {v.number: v.phase for v in frame.drones}
    assert phases.get(2) == "lost" and frame.totals["lost"] == "1"


def test_only_the_signal_watcher_can_take_a_sigterm_during_fly(tmp_path: Path) -> None:
    """A thread with SIGTERM open (a library's, started at import) would take the signal
    and the default action kills `fly` before it lands anything."""
    import os
    import signal
    import subprocess
    import sys

    text = tmp_path / "hover.txt"
    text.write_text("scan 1\ncorrect_ip\n1=A\n1>takeoff\n" + "delay 5\n1>battery?\n" * 20)
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "fly", str(text), "--sim", "1", "--speed", "20",
         "--plain", "--log", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )  # fmt: skip
    with reaped(proc):
        assert proc.stdout is not None
        for line in proc.stdout:
            if "taking off" in line or "en route" in line:
                break
        open_threads = []
        for tid in os.listdir(f"/proc/{proc.pid}/task"):
            with open(f"/proc/{proc.pid}/task/{tid}/status") as f:
                status = f.read()
            blocked = int(status.split("SigBlk:")[1].split()[0], 16)
            if not blocked & (1 << (signal.SIGTERM - 1)):
                open_threads.append(tid)
        assert len(open_threads) <= 1, open_threads  # the watcher, inside sigtimedwait
        stop(proc, signal.SIGTERM, 60)
    assert proc.returncode == 130
