"""The failing sequence of issue 10, replayed against the SITL over real UDP, plain and framed.

From the record of a failing run: a stale ``ok`` completed the takeoff early, ``up 80`` was
answered ``error Not joystick`` (the takeoff still climbing) and taken as done, so the drone
stayed at 0.8 m; then ``go 60 -258 0 100`` ran, its reply came 8 s late, and the leg re-planned
from the stale estimate (``go 60 -257 0 100``) was flown as well. Replayed with the same faults
on plain firmware (plausibility, the stillness gate) and on framed firmware (the "Re" index),
each leg must fly exactly once, judged from the SITL's record. Own loopback block: 127.0.71.x.
"""

from __future__ import annotations

import math
from concurrent.futures import Future
from pathlib import Path

import pytest

from bridge.tello_protocol import Framing
from bridge.translate import move_legs
from bridge.transport import Reply, TelloDrone, TelloTransport
from gcs.sitl.verdict import DroneEvidence, executed_motion, motion_excess, route_motion
from gcs.tello.flight_text import parse_flight_text
from gcs.tello.flightlog import FlightLog, read_log
from gcs.tello.runner import FlightRunner
from planner.clock import sim_clock
from sim.faults import FaultPlan
from sim.swarm import Swarm, SwarmConfig
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback

TARGET = (2.58, 0.60, 1.60)  # where `go 60 -258 0 100` from (0, 0) at heading north ends


def _late(swarm: Swarm, d: TelloDrone, text: str, delay_s: float) -> Future[Reply]:
    """Submit ``text`` with the drone's reply to it held back ``delay_s``; later ones on time."""
    sim = swarm.drones[0]
    sim.link.plan = FaultPlan(delay_reply=1.0, delay_s=delay_s)
    start = len(sim.record.commands)
    fut = d.submit(text)

    def produced() -> bool:
        return any(c.text == text and c.reply for c in sim.record.commands[start:])

    assert swarm.wait_for(produced, 60.0)
    sim.link.plan = FaultPlan()
    return fut


def _to_target(estimate: list[float]) -> tuple[float, float, float]:
    east, north, up = (t - e for t, e in zip(TARGET, estimate, strict=True))
    return east, north, up


@pytest.mark.parametrize(("hardware", "framing"),
                         [("TELLO", Framing.PLAIN), ("RMTT", Framing.FRAMED)])  # fmt: skip
def test_the_failing_sequence_flies_each_leg_once(
    hardware: str, framing: Framing, loopback: LoopbackBlock
) -> None:
    clock = sim_clock(20.0)
    with TelloTransport("127.0.0.1", 0, 0, clock=clock) as tp:
        cfg = SwarmConfig(n=1, first_ip=loopback.ip(11), port=0, state_port=tp.state_port, seed=3,
                          hardware=hardware, spread=0.0)  # fmt: skip
        with Swarm.start(cfg, clock=clock) as swarm:
            sim = swarm.drones[0]
            d = tp.drone(sim.address)
            # `command` answered 6 s late: re-sent, and its first `ok` turns up mid-takeoff.
            first = _late(swarm, d, "command", 6.0)
            assert first.result(timeout=30).ok
            assert d.send("speed 100").ok
            assert tp.drones[0]._matcher.framing is framing
            assert d.send("takeoff").ok
            assert d.send("up 80").ok
            estimate = [0.0, 0.0, 1.6]
            legs = move_legs(_to_target(estimate), 0.0, 1.0)
            assert [leg.text for leg in legs] == ["go 60 -258 0 100"]
            go = _late(swarm, d, legs[0].text, 8.0)
            reply = go.result(timeout=60)
            if reply.ok:
                estimate = [e + de for e, de in zip(estimate, legs[0].delta_m, strict=True)]
            # What the vehicle does next: plan from its estimate. Nothing is left to fly.
            again = move_legs(_to_target(estimate), 0.0, 1.0)
            assert again == [], (reply, again)
            assert d.send("land").ok
            flown = [c.text for c in sim.record.motions()]
            assert flown == ["takeoff", "up 80", "go 60 -258 0 100", "land"], flown
            # Judged by physics too (the verdict's and fuzz's one check): what the drone flew
            # against the route takeoff, climb to 1.6 m, the leg, land.
            drone = DroneEvidence("drone1", list(sim.trace), list(sim.record))
            route = [(0.0, 0.0, 0.0), (0.0, 0.0, 1.6), TARGET, (TARGET[0], TARGET[1], 0.0)]
            assert motion_excess(executed_motion(drone), route_motion(route)) == []
            ended = sim.record.motions("go 60 -258 0 100")[0].pose_after
            assert ended is not None
            assert math.hypot(ended.x_m - TARGET[0], ended.y_m - TARGET[1]) < 0.05
            assert ended.height_m == pytest.approx(TARGET[2], abs=0.05)


RE_TEXT = (
    "scan 1\ncorrect_ip\n1=A\n1>Re speed 100\n1>Re takeoff\n1>Re up 50\n1>Re go 60 -258 0 100\n"
    "1>Re cw 90\n1>Re land\n"
)


@pytest.mark.parametrize("hardware", ["RMTT", "TELLO"])
def test_re_lines_of_a_flight_text_fly_framed_each_move_once(
    hardware: str, tmp_path: Path, loopback: LoopbackBlock
) -> None:
    """`N>Re cmd` under lost, doubled and late replies: framed on EDU/TT firmware (every send
    carries its index in the log), plain with a warning on firmware that does not speak it."""
    flight = parse_flight_text(RE_TEXT)
    clock = sim_clock(20.0)
    faults = FaultPlan(seed=11, drop_reply=0.2, duplicate_reply=0.3, delay_reply=0.2, delay_s=2.0)
    with TelloTransport("127.0.0.1", 0, 0, clock=clock) as tp:
        cfg = SwarmConfig(n=1, first_ip=loopback.ip(11), port=0, state_port=tp.state_port, seed=5,
                          hardware=hardware, faults=faults)  # fmt: skip
        with Swarm.start(cfg, clock=clock) as swarm, FlightLog(tmp_path, clock.now()) as log:
            runner = FlightRunner(flight, tp, [swarm.drones[0].address], log=log, sim_bind=True)
            result = runner.run()
            sim = swarm.drones[0]
    assert result.exit_code == 0, result
    flown = [c.text for c in sim.record.motions()]
    assert flown == ["takeoff", "up 50", "go 60 -258 0 100", "cw 90", "land"], flown
    rows = read_log(tmp_path / "flight.jsonl")
    sends = [r for r in rows if r["type"] == "send" and r["command"] == "go 60 -258 0 100"]
    warned = [r for r in rows if r["type"] == "event" and r.get("event") == "framing"]
    if hardware == "RMTT":
        assert sends and all(r.get("frame_index") for r in sends)
        assert len({r["frame_index"] for r in sends}) == 1  # re-sends reuse the index
        assert not warned
    else:
        assert sends and not any("frame_index" in r for r in sends)
        assert warned


def test_doubled_and_late_framed_replies_never_complete_the_wrong_command(
    loopback: LoopbackBlock,
) -> None:
    """Every reply doubled, and the drone's replies to a motion held back 3 s past its end:
    each framed command is completed by its own index's reply only. Judged by the SITL: a
    read gets the drone's own answer, and a motion completes only once the drone has stopped
    where it should be."""
    clock = sim_clock(20.0)
    with TelloTransport("127.0.0.1", 0, 0, clock=clock) as tp:
        cfg = SwarmConfig(n=1, first_ip=loopback.ip(21), port=0, state_port=tp.state_port, seed=5,
                          hardware="RMTT", spread=0.0)  # fmt: skip
        with Swarm.start(cfg, clock=clock) as swarm:
            sim = swarm.drones[0]
            d = tp.drone(sim.address)
            assert d.send("command").ok
            assert d.send("speed 100").ok
            assert tp.drones[0]._matcher.framing is Framing.FRAMED
            sim.link.plan = FaultPlan(duplicate_reply=1.0)
            assert d.send("takeoff").ok
            for text, height_m, yaw_deg in (("up 30", 1.1, 0.0), ("cw 45", 1.1, 45.0),
                                            ("down 30", 0.8, 45.0)):  # fmt: skip
                late = _late(swarm, d, text, 3.0)  # its reply 3 s late, and doubled
                sim.link.plan = FaultPlan(duplicate_reply=1.0)
                # The next command goes at once: the late doubles of `text` must not answer it.
                assert d.send("sn?").value == sim.serial
                reply = late.result(timeout=30)
                assert reply.ok and not reply.inferred, reply
                assert not sim.model._seg  # the drone had stopped when its `ok` completed it
                assert sim.model.height_m == pytest.approx(height_m, abs=0.02)
                assert sim.model.yaw_deg == pytest.approx(yaw_deg, abs=0.5)
            assert d.send("land").ok
            flown = [c.text for c in sim.record.motions()]
            assert flown == ["takeoff", "up 30", "cw 45", "down 30", "land"], flown
