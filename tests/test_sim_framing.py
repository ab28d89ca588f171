"""The SITL's "Re" sequence framing and abnormal-reply faults, over real UDP on loopback.

Judged from the SITL's own record and trace (what the drone did), with raw datagrams from a
socket standing in for a station. Addresses come from the ``loopback`` fixture.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest

from planner.tello_frame import frame, frame_key, unframe
from sim.faults import GARBAGE_REPLY, FaultPlan
from sim.swarm import Swarm, SwarmConfig
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback

SLACK_S = 5.0


def _state_port() -> int:
    """A port no one listens on: these tests read the SITL's record, not its state stream."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Raw:
    """One command socket on 127.0.0.1 speaking to one SITL drone."""

    def __init__(self, swarm: Swarm) -> None:
        self.swarm = swarm
        self.to = swarm.drones[0].address
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))

    def send(self, data: str) -> None:
        self.sock.sendto(data.encode(), self.to)

    def recv(self, timeout_s: float = 30.0) -> bytes | None:
        wall = self.swarm.clock.wall_timeout(timeout_s) or 0.0
        self.sock.settimeout(wall + SLACK_S)
        try:
            return self.sock.recvfrom(2048)[0]
        except TimeoutError:
            return None


@pytest.fixture
def edu(loopback: LoopbackBlock) -> Iterator[tuple[Swarm, Raw]]:
    with Swarm.start(SwarmConfig(n=1, first_ip=loopback.ip(11), port=0, state_port=_state_port(),
                                 speed=20.0)) as swarm:  # fmt: skip
        raw = Raw(swarm)
        try:
            yield swarm, raw
        finally:
            raw.sock.close()


def _up(swarm: Swarm, raw: Raw) -> None:
    raw.send("command")
    assert raw.recv() == b"ok"
    raw.send(frame(1, 0, "takeoff"))
    reply = raw.recv()
    assert reply is not None and unframe(reply) == (frame_key(1), 2, "ok")


def test_four_copies_of_one_framed_up_climb_once_and_a_new_index_climbs_again(edu) -> None:
    swarm, raw = edu
    d = swarm.drones[0]
    _up(swarm, raw)
    h0 = d.model.height_m
    for copy in range(4):
        raw.send(frame(2, copy, "up 50"))
    replies = [raw.recv()]
    assert swarm.wait_for(lambda: not d.model._seg, 30.0)
    assert d.model.height_m == pytest.approx(h0 + 0.5, abs=1e-6)
    assert len(d.record.motions("up 50")) == 1
    assert [c.kind for c in d.record if c.text == "up 50"] == ["motion", "copy", "copy", "copy"]
    # The copies that arrived while it climbed were absorbed: one reply, with index 2.
    assert [unframe(r).key for r in replies if r] == [frame_key(2)]  # type: ignore[union-attr]
    # A late copy of index 2 is answered again, and does not fly.
    raw.send(frame(2, 3, "up 50"))
    again = unframe(raw.recv() or b"")
    assert again is not None and again.key == frame_key(2) and again.payload == "ok"
    assert d.model.height_m == pytest.approx(h0 + 0.5, abs=1e-6)
    # A new index is a new command: it climbs again.
    raw.send(frame(3, 0, "up 50"))
    new = unframe(raw.recv() or b"")
    assert new is not None and new.key == frame_key(3) and new.payload == "ok"
    assert d.model.height_m == pytest.approx(h0 + 1.0, abs=1e-6)
    assert len(d.record.motions("up 50")) == 2


def test_every_reply_carries_its_index(edu) -> None:
    swarm, raw = edu
    _up(swarm, raw)
    asks = {5: "battery?", 6: "sn?", 7: "speed 50", 8: "bogus", 9: "up 600", 130: "time?"}
    for index, text in asks.items():
        raw.send(frame(index, 0, text))
        got = unframe(raw.recv() or b"")
        assert got is not None and got.key == frame_key(index), text
        assert got.payload == swarm.drones[0].record[-1].reply
    # Plain commands still get plain replies from the same drone.
    raw.send("battery?")
    assert (raw.recv() or b"").isdigit()


def test_plain_firmware_does_not_speak_it(loopback: LoopbackBlock) -> None:
    config = SwarmConfig(n=1, first_ip=loopback.ip(11), port=0, state_port=_state_port(),
                         speed=20.0, hardware="TELLO")  # fmt: skip
    with Swarm.start(config) as swarm:
        raw = Raw(swarm)
        try:
            raw.send("command")
            assert raw.recv() == b"ok"
            raw.send(frame(1, 0, "takeoff"))
            reply = (raw.recv() or b"").decode()
            assert reply.startswith("unknown command: Re") and unframe(reply) is None
            assert not swarm.drones[0].model.flying
        finally:
            raw.sock.close()


def _faulty(ip: str, plan: FaultPlan) -> Swarm:
    return Swarm.start(SwarmConfig(n=1, first_ip=ip, port=0, state_port=_state_port(), speed=20.0,
                                   faults=plan))  # fmt: skip


def test_fault_garbage_first_reply_and_takeoff_ok_twice(loopback: LoopbackBlock) -> None:
    with _faulty(loopback.ip(11), FaultPlan(garbage_first_reply=True, takeoff_ok_twice=True)) as sw:
        raw = Raw(sw)
        try:
            raw.send("command")
            assert raw.recv() == GARBAGE_REPLY
            raw.send("command")
            assert raw.recv() == b"ok"
            raw.send("takeoff")
            assert raw.recv() == b"ok"
            assert raw.recv(5.0) == b"ok"  # the same takeoff, answered twice
            assert len(sw.drones[0].record.motions("takeoff")) == 1
        finally:
            raw.sock.close()


def test_fault_replies_shift_by_one_after_a_lost_one(loopback: LoopbackBlock) -> None:
    plan = FaultPlan(seed=3, drop_reply=1.0, shift_after_loss=True)
    with _faulty(loopback.ip(11), plan) as sw:
        raw = Raw(sw)
        try:
            raw.send("command")  # its `ok` is lost ... and held back
            raw.send("sn?")
            assert raw.recv() == b"ok"  # `sn?` answered `ok`: the reply of `command`
            raw.send("battery?")
            assert raw.recv() == sw.drones[0].serial.encode()
        finally:
            raw.sock.close()
