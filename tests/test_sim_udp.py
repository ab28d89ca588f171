"""SITL Tellos over real UDP on loopback: raw datagrams, state stream, swarm, faults, clock.

Every drone binds an OS-assigned port (``port=0``) in the loopback block the ``loopback``
fixture hands its test, so tests never share addresses. Waits are on datagrams or on the swarm's
own condition, with generous timeouts; no sleeps stand in for synchronisation.
"""

from __future__ import annotations

import re
import socket
import sys
import threading
import time
from collections.abc import Iterator

import pytest

from planner.clock import ScaledClock, sim_clock
from planner.energy import TELLO_TT
from planner.errors import SkylampError
from sim.faults import FaultPlan
from sim.state import parse_state
from sim.swarm import Swarm, SwarmConfig, drone_serial
from sim.tello import Phase
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback

SLACK_S = 5.0  # wall seconds of grace on every wait: the machine may be loaded


class Station:
    """A minimal ground station: one command socket, one state socket, both on 127.0.0.1."""

    def __init__(self, swarm: Swarm) -> None:
        self.clock = swarm.clock
        self.cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.cmd.bind(("127.0.0.1", 0))
        self.state = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.state.bind(("127.0.0.1", swarm.config.state_port))

    def close(self) -> None:
        self.cmd.close()
        self.state.close()

    def send(self, to: tuple[str, int], text: str) -> None:
        self.cmd.sendto(text.encode(), to)

    def recv(
        self, timeout_s: float, slack_s: float = SLACK_S
    ) -> tuple[str, tuple[str, int]] | None:
        wall = self.clock.wall_timeout(timeout_s)
        self.cmd.settimeout((wall or 0.0) + slack_s)
        try:
            data, addr = self.cmd.recvfrom(2048)
        except TimeoutError:
            return None
        return data.decode(), addr

    def ask(self, to: tuple[str, int], text: str, timeout_s: float = 30.0) -> tuple[str, float]:
        """Send and wait for one reply; return it and the simulated seconds it took."""
        t0 = self.clock.now()
        self.send(to, text)
        got = self.recv(timeout_s)
        assert got is not None, f"no reply to {text!r}"
        assert got[1] == to
        return got[0], self.clock.now() - t0

    def silent(self, to: tuple[str, int], text: str) -> None:
        """Send something that must get no reply: a `battery?` after it must be the next one."""
        self.send(to, text)
        reply, _ = self.ask(to, "sn?")
        assert len(reply) == 14, f"{text!r} was answered: {reply!r}"

    def states(self, n: int, timeout_s: float = 10.0) -> list[tuple[str, tuple[str, int]]]:
        out = []
        wall = self.clock.wall_timeout(timeout_s) or 0.0
        self.state.settimeout(wall + SLACK_S)
        for _ in range(n):
            data, addr = self.state.recvfrom(2048)
            out.append((data.decode(), addr))
        return out


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def swarm_factory(loopback: LoopbackBlock) -> Iterator:
    started: list[Swarm] = []

    def make(**kwargs: object) -> Swarm:
        kwargs.setdefault("first_ip", loopback.ip(11))
        kwargs.setdefault("port", 0)
        kwargs.setdefault("state_port", free_udp_port())
        swarm = Swarm.start(SwarmConfig(**kwargs))  # type: ignore[arg-type]
        started.append(swarm)
        return swarm

    yield make
    for swarm in started:
        swarm.stop()
        assert swarm.error is None


@pytest.fixture
def station_factory() -> Iterator:
    made: list[Station] = []

    def make(swarm: Swarm) -> Station:
        st = Station(swarm)
        made.append(st)
        return st

    yield make
    for st in made:
        st.close()


def _one_up(swarm_factory, station_factory, speed: float):
    """One SITL drone at ``speed``, in SDK mode and taken off by a station."""
    swarm = swarm_factory(n=1, speed=speed)
    st = station_factory(swarm)
    d = swarm.drones[0]
    st.ask(d.address, "command")
    st.ask(d.address, "takeoff")
    return swarm, st, d


def test_raw_datagrams_get_the_drones_exact_replies(swarm_factory, station_factory) -> None:
    swarm = swarm_factory(n=1, speed=10.0)
    st = station_factory(swarm)
    d = swarm.drones[0]
    to = d.address
    st.send(to, "takeoff")  # before `command`: ignored, not answered
    assert st.ask(to, "command")[0] == "ok"
    assert d.record[0].kind == "ignored" and not d.model.flying
    ground = [
        ("battery?", "100"), ("sn?", d.serial), ("sdk?", "30"), ("hardware?", "RMTT"),
        ("speed?", "100.0"), ("height?", "0dm"), ("time?", "0s"), ("tof?", "100mm"),
        ("forward 20", "error Motor stop"), ("land", "error Motor stop"),
        ("speed 9", "out of range"), ("speed 10", "ok"), ("speed 101", "out of range"),
        ("speed 100", "ok"), ("bogus", "unknown command: bogus"), ("cw", "error"),
        ("EXT led 255 255 255", "led ok"), ("EXT mled g rrr", "matrix ok"),
    ]  # fmt: skip
    for text, want in ground:
        assert st.ask(to, text)[0] == want, text
    assert d.model.lamp_on
    reply, took = st.ask(to, "takeoff")
    assert reply == "ok" and took >= 6.0 - 0.05
    flying = [
        ("forward 19", "out of range", 0.0), ("forward 20", "ok", 0.7),
        ("back 500", "ok", 5.5), ("back 501", "out of range", 0.0),
        ("up 20", "ok", 0.7), ("down 20", "ok", 0.7), ("left 20", "ok", 0.7),
        ("right 20", "ok", 0.7), ("cw 0", "out of range", 0.0), ("cw 1", "ok", 0.5),
        ("ccw 360", "ok", 4.5), ("ccw 361", "out of range", 0.0),
        ("go 20 20 20 10", "out of range", 0.0), ("go 21 20 20 10", "ok", 3.5),
        ("go -500 0 0 100", "ok", 5.5), ("go -501 0 0 100", "out of range", 0.0),
        ("go 100 0 0 9", "out of range", 0.0), ("go 100 0 0 101", "out of range", 0.0),
        ("go 100 0 0 50 m1", "error No valid marker", 0.0), ("takeoff", "error", 0.0),
        ("rc 0 0 0 101", "out of range", 0.0), ("rc -101 0 0 0", "out of range", 0.0),
        ("curve 100 100 0 200 0 0 61", "out of range", 0.0),
        ("curve 100 100 0 200 0 0 60", "ok", 5.7), ("flip b", "ok", 1.5),
    ]  # fmt: skip
    for text, want, min_s in flying:
        reply, took = st.ask(to, text)
        assert reply == want, text
        assert took >= min_s - 0.05, (text, took)  # never answered before the move ends
    st.send(to, "forward 300")
    assert st.ask(to, "cw 90")[0] == "error Not joystick"
    assert st.ask(to, "stop")[0] == "ok"  # the forward never answers
    st.silent(to, "rc 0 0 0 0")
    reply, took = st.ask(to, "land")
    assert reply == "ok" and took >= 4.0 - 0.05
    assert st.ask(to, "ap skynet secret")[0] == "OK,drone will reboot in 3s"
    assert [c.text for c in d.record.motions("forward 20")] == ["forward 20"]
    # Every reply in the record went onto the wire exactly once.
    assert all(not r.dropped and not r.duplicate for r in d.record.replies)


def test_emergency_is_not_answered_and_drops_the_drone(swarm_factory, station_factory) -> None:
    swarm, st, d = _one_up(swarm_factory, station_factory, speed=20.0)
    st.silent(d.address, "emergency")
    assert not d.model.flying and d.model.height_m == 0.0


_STATE_RE = re.compile(
    r"mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:-?\d+;roll:-?\d+;yaw:-?\d+;vgx:-?\d+;vgy:-?\d+;"
    r"vgz:-?\d+;templ:\d+;temph:\d+;tof:\d+;h:-?\d+;bat:\d+;baro:-?\d+\.\d\d;time:\d+;"
    r"agx:-?\d+\.\d\d;agy:-?\d+\.\d\d;agz:-?\d+\.\d\d;\r\n"
)


def test_state_string_field_by_field(swarm_factory, station_factory) -> None:
    swarm, st, d = _one_up(swarm_factory, station_factory, speed=10.0)
    st.ask(d.address, "cw 90")
    st.ask(d.address, "speed 50")
    st.send(d.address, "forward 200")  # east at 0.5 m/s for 4 s
    assert swarm.wait_for(lambda: d.model.velocity_mps[0] > 0.4, 10.0)
    _drain(st.state)
    text, addr = st.states(2)[-1]
    assert addr == d.address  # from the drone's own address
    assert _STATE_RE.fullmatch(text), text
    s = parse_state(text)
    assert list(s) == [
        "mid", "x", "y", "z", "mpry", "pitch", "roll", "yaw", "vgx", "vgy", "vgz", "templ",
        "temph", "tof", "h", "bat", "baro", "time", "agx", "agy", "agz",
    ]  # fmt: skip
    assert s["yaw"] == 90
    assert (s["vgx"], s["vgy"], s["vgz"]) == (5, 0, 0)  # dm/s, world frame: east
    assert s["h"] == 80 and s["tof"] == 80
    assert s["bat"] == round(d.model.battery_pct)
    motor_s = s["time"]
    assert isinstance(motor_s, int) and 6 <= motor_s <= int(d.model.motor_time_s) + 1
    assert s["agz"] == -1000.0
    assert s["baro"] == pytest.approx(d.model.baro_base_m + 0.8, abs=0.01)


def test_state_goes_at_10_hz_to_whoever_sent_command(
    swarm_factory, station_factory, loopback: LoopbackBlock
) -> None:
    swarm = swarm_factory(n=1, speed=2.0)
    st = station_factory(swarm)
    d = swarm.drones[0]
    st.state.settimeout(swarm.clock.wall_timeout(1.0))
    with pytest.raises(TimeoutError):  # no state before `command`
        st.state.recvfrom(2048)
    st.ask(d.address, "command")
    st.states(1)
    t0 = swarm.clock.now()
    n = 0
    st.state.settimeout(SLACK_S)
    while swarm.clock.now() - t0 < 3.0:
        st.state.recvfrom(2048)
        n += 1
    assert 0.6 * 30 <= n <= 32  # 10 Hz in simulated time (a stalled loop skips, never bursts)
    # A `command` from another station's address takes the stream over.
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as cmd2,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as state2,
    ):
        cmd2.bind((loopback.ip(201), 0))
        state2.bind((loopback.ip(201), swarm.config.state_port))
        state2.settimeout(SLACK_S)
        cmd2.settimeout(SLACK_S)
        cmd2.sendto(b"command", d.address)
        assert cmd2.recvfrom(2048) == (b"ok", d.address)
        data, addr = state2.recvfrom(2048)
        assert addr == d.address and data.startswith(b"mid:-1;")
    # `port` moves the stream to another port of the station that sent it.
    assert st.ask(d.address, "command")[0] == "ok"
    other = free_udp_port()
    assert st.ask(d.address, f"port {other} 11111")[0] == "ok"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s2:
        s2.bind(("127.0.0.1", other))
        s2.settimeout(SLACK_S)
        data, addr = s2.recvfrom(2048)
        assert addr == d.address and data.startswith(b"mid:-1;")


def test_auto_land_after_15_s_of_silence_and_not_before(swarm_factory, station_factory) -> None:
    swarm = swarm_factory(n=2, speed=15.0)
    st = station_factory(swarm)
    quiet, kept = swarm.drones
    for d in (quiet, kept):
        st.ask(d.address, "command")
        st.ask(d.address, "takeoff")
    t_quiet = quiet.record.received("takeoff")[0].reply_s  # the watchdog counts from here
    assert t_quiet is not None
    deadline = swarm.clock.now() + 40.0
    while swarm.clock.now() < deadline:  # keep one alive with a read every 5 s
        st.ask(kept.address, "battery?")
        swarm.wait_for(lambda: False, 5.0)
    assert kept.model.phase is Phase.HOVERING
    assert not quiet.model.flying and quiet.model.auto_land_reason == "watchdog"
    hover = [s for s in quiet.trace if s.time_s > t_quiet and s.height_m >= 0.8 - 1e-9]
    descent = [s for s in quiet.trace if s.time_s > t_quiet and s.height_m < 0.8 - 1e-9]
    assert quiet.model.auto_land_s == pytest.approx(t_quiet + 15.0, abs=1e-6)
    assert t_quiet + 14.5 <= hover[-1].time_s <= t_quiet + 15.0 + 1e-6  # hovering until then
    assert descent[0].time_s > t_quiet + 15.0
    assert st.ask(quiet.address, "forward 50")[0] == "error Motor stop"


def _scripted_flight(speed: float, swarm_factory, station_factory) -> tuple[list[float], tuple]:
    swarm = swarm_factory(n=1, speed=speed, seed=5)
    st = station_factory(swarm)
    d = swarm.drones[0]
    for text in ("command", "speed 50", "takeoff", "forward 50", "cw 90"):
        assert st.ask(d.address, text)[0] == "ok"
    arrivals = [c.time_s - d.model.start_s for c in d.record]
    last = d.record.motions()[-1]  # the state as the last move ended
    assert last.pose_after is not None
    return arrivals, (*last.pose_after, last.battery_after_pct, last.motor_time_after_s)


def test_speed_20_gives_the_real_time_final_state(swarm_factory, station_factory) -> None:
    fast_at, fast = _scripted_flight(20.0, swarm_factory, station_factory)
    real_at, real = _scripted_flight(1.0, swarm_factory, station_factory)  # 9.5 s of flight
    assert fast[:4] == pytest.approx(real[:4], abs=1e-9)  # moves are exact
    # The model is exact between datagrams, so the runs differ only by when each datagram
    # arrived (the client's reaction time, scaled by the clock): bound the drift by that.
    shift_s = 2.0 * sum(abs(a - b) for a, b in zip(fast_at, real_at, strict=True))
    max_power_w = 25.0
    capacity_j = TELLO_TT.battery_j * 0.9  # the spread is at most ±3σ = ±9 %
    assert fast[4] == pytest.approx(real[4], abs=100.0 * max_power_w * shift_s / capacity_j + 1e-6)
    assert fast[5] == pytest.approx(real[5], abs=shift_s + 1e-6)  # motor time s


def test_ten_drones_fly_squares_on_one_state_socket(swarm_factory, station_factory) -> None:
    swarm = swarm_factory(n=10, speed=10.0)
    st = station_factory(swarm)
    addresses = [d.address for d in swarm.drones]
    assert len({a[0] for a in addresses}) == 10
    errors: list[BaseException] = []

    def fly(i: int) -> None:
        try:
            d = swarm.drones[i]
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind(("127.0.0.1", 0))
                s.settimeout(swarm.clock.wall_timeout(30.0) + SLACK_S)
                for text in ["command", "takeoff", f"up {20 + 10 * i}"] + [
                    "forward 100", "cw 90"
                ] * 4 + ["land"]:  # fmt: skip
                    s.sendto(text.encode(), d.address)
                    reply, addr = s.recvfrom(2048)
                    assert (reply, addr) == (b"ok", d.address), (i, text, reply)
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=fly, args=(i,)) for i in range(10)]
    for t in threads:
        t.start()
    seen: dict[tuple[str, int], list[dict]] = {a: [] for a in addresses}
    st.state.settimeout(SLACK_S)
    while any(t.is_alive() for t in threads):
        data, addr = st.state.recvfrom(2048)
        seen[addr].append(parse_state(data.decode()))
    for t in threads:
        t.join()
    assert not errors, errors
    for i, d in enumerate(swarm.drones):
        states = seen[d.address]
        assert max(s["h"] for s in states) == 100 + 10 * i  # demultiplexed: its own climb
        assert {round(s["yaw"]) for s in states} >= {0, 90, 180, -90}
        # back on its own pad (the default 1 m grid: drone i's start)
        assert (d.model.x_m, d.model.y_m) == pytest.approx(d.model.trace[0][1:3], abs=1e-9)
        assert d.model.yaw_deg == pytest.approx(0.0, abs=1e-9) and not d.model.flying
        assert len(d.record.motions("forward 100")) == 4


def test_dropped_commands_at_the_configured_rate_reproducibly(swarm_factory) -> None:
    def run() -> list[int]:
        swarm = swarm_factory(n=1, speed=20.0, faults=FaultPlan(seed=7, drop_command=0.3))
        d = swarm.drones[0]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            for i in range(300):
                s.sendto(f"sn? {i}".encode(), d.address)  # malformed reads: answered `error`
                if i % 50 == 49:  # stay well inside the socket buffer
                    assert swarm.wait_for(lambda n=i + 1: len(d.record) == n, 30.0)
        swarm.stop()
        return [c.index for c in d.record if not c.delivered]

    first = run()
    assert 0.22 * 300 <= len(first) <= 0.38 * 300
    assert run() == first  # same seed, same losses


def test_reply_faults_drop_duplicate_and_delay(swarm_factory, station_factory) -> None:
    plan = FaultPlan(seed=3, drop_reply=0.2, duplicate_reply=0.2)
    swarm = swarm_factory(n=1, speed=20.0, faults=plan)
    d = swarm.drones[0]
    st = station_factory(swarm)
    for i in range(200):
        st.send(d.address, "command")
        if i % 50 == 49:
            assert swarm.wait_for(lambda n=i + 1: len(d.record) == n, 30.0)
    replies = d.record.replies
    dropped = sum(r.dropped for r in replies)
    dups = sum(r.duplicate for r in replies)
    assert 0.12 * 200 <= dropped <= 0.28 * 200
    assert 0.12 * 160 <= dups <= 0.28 * 160
    received = 0
    while st.recv(2.0, slack_s=0.5) is not None:
        received += 1
    assert received == len(replies) - dropped  # what the record says went out, went out

    slow = swarm_factory(n=1, speed=20.0, faults=FaultPlan(delay_reply=1.0, delay_s=3.0))
    to = slow.drones[0].address
    st2 = station_factory(slow)
    reply, took = st2.ask(to, "command")
    assert reply == "ok" and took >= 3.0 - 0.05


def test_state_loss_and_link_loss(swarm_factory, station_factory, loopback: LoopbackBlock) -> None:
    clock = sim_clock(20.0)
    plans = (FaultPlan(seed=1, drop_state=0.5), FaultPlan(link_loss_at_s=clock.now() + 10.0))
    cfg = SwarmConfig(
        n=2, first_ip=loopback.ip(11), port=0, state_port=free_udp_port(), faults=plans
    )
    with Swarm.start(cfg, clock=clock) as swarm:
        assert swarm.clock is clock
        st = Station(swarm)
        try:
            lossy, lost = swarm.drones
            st.ask(lossy.address, "command")
            st.ask(lost.address, "command")
            st.ask(lost.address, "takeoff")
            swarm.wait_for(lambda: lossy.state_sent + lossy.state_dropped >= 100, 30.0)
            total = lossy.state_sent + lossy.state_dropped
            assert 0.35 <= lossy.state_dropped / total <= 0.65
            swarm.wait_for(lambda: clock.now() > 10.5, 20.0)
            _drain(st.state)  # what was sent before the loss
            st.send(lost.address, "battery?")
            assert st.recv(4.0, slack_s=0.5) is None
            assert not lost.record[-1].delivered
            # The drone itself flies on and lands on its watchdog, as a real one would.
            assert swarm.wait_for(lambda: not lost.model.flying, 40.0)
            assert lost.model.auto_land_reason == "watchdog"
            state_after = [a for _, a in _drain(st.state) if a == lost.address]
            assert state_after == []  # not one state packet after the loss
        finally:
            st.close()
    assert swarm.error is None


def _stall_this_process(wall_s: float) -> None:
    """Hold every thread of this process off for ``wall_s``, as a full garbage collection or a
    core taken by another process does: a busy loop that keeps the GIL (no thread switch
    before the interval)."""
    interval = sys.getswitchinterval()
    sys.setswitchinterval(60.0)
    try:
        end = time.perf_counter() + wall_s
        while time.perf_counter() < end:
            pass
    finally:
        sys.setswitchinterval(interval)


@pytest.mark.parametrize("one_process_clock", [True, False], ids=["sim_clock", "plain"])
def test_a_stalled_process_does_not_land_a_hovering_drone(
    loopback: LoopbackBlock, one_process_clock: bool
) -> None:
    # 0.8 wall s at 25x is 20 simulated s, past the Tello's 15 s watchdog: with the plain
    # clock the drone lands itself though nothing but the host paused (the flake this clock
    # fixes, tests/test_runner.py at 25x); with the one-process clock the world paused too.
    clock = sim_clock(25.0) if one_process_clock else ScaledClock(25.0)
    cfg = SwarmConfig(n=1, first_ip=loopback.ip(11), port=0, state_port=free_udp_port())
    with Swarm.start(cfg, clock=clock) as swarm:
        st = Station(swarm)
        try:
            d = swarm.drones[0]
            st.ask(d.address, "command")
            st.ask(d.address, "takeoff")
            st.ask(d.address, "battery?")  # the watchdog counts from here
            _stall_this_process(0.8)
            after = clock.now()
            # Nothing sent since: let the SITL run 1 simulated s past the stall.
            swarm.wait_for(lambda: clock.now() > after + 1.0, 10.0)
            still_flying = d.model.flying
            if still_flying:
                st.ask(d.address, "land")
        finally:
            st.close()
    assert swarm.error is None
    if one_process_clock:
        assert still_flying and d.model.auto_land_reason is None
        assert clock.stalled_s > 15.0
    else:
        assert not still_flying and d.model.auto_land_reason == "watchdog"


def _drain(sock: socket.socket) -> list[tuple[bytes, tuple[str, int]]]:
    sock.setblocking(False)
    out = []
    try:
        while True:
            out.append(sock.recvfrom(2048))
    except BlockingIOError:
        return out


def test_weak_battery_and_imu_faults(swarm_factory, station_factory) -> None:
    plans = (FaultPlan(battery_pct=30.0), FaultPlan(imu_error_on_motion=2))
    swarm = swarm_factory(n=2, speed=20.0, faults=plans, battery_pct=(90.0,))
    st = station_factory(swarm)
    weak, imu = swarm.drones
    st.ask(weak.address, "command")
    assert st.ask(weak.address, "battery?")[0] == "30"
    st.ask(imu.address, "command")
    assert st.ask(imu.address, "battery?")[0] == "90"
    assert st.ask(imu.address, "takeoff")[0] == "ok"
    assert st.ask(imu.address, "up 50")[0] == "error No valid imu"
    assert st.ask(imu.address, "up 50")[0] == "ok"


def test_per_drone_spread_makes_measured_differ_from_forecast(
    swarm_factory, loopback: LoopbackBlock
) -> None:
    swarm = swarm_factory(n=4, speed=20.0, seed=2)
    caps = {d.model.capacity_j for d in swarm.drones}
    powers = {d.model.power_factor for d in swarm.drones}
    assert len(caps) == 4 and len(powers) == 4
    assert all(0.9 < p < 1.1 for p in powers)
    again = swarm_factory(n=4, speed=20.0, seed=2, first_ip=loopback.ip(31))
    assert [d.model.capacity_j for d in again.drones] == [d.model.capacity_j for d in swarm.drones]
    assert [d.serial for d in again.drones] == [d.serial for d in swarm.drones]


def test_serials_addresses_and_config_errors(loopback: LoopbackBlock) -> None:
    serials = [drone_serial(0, i) for i in range(50)]
    assert all(len(s) == 14 and s.isalnum() and s.isupper() for s in serials)
    assert len(set(serials)) == 50 and drone_serial(0, 3) == serials[3]
    rollover = ["127.0.3.254", "127.0.3.255", "127.0.4.0"]  # arithmetic only: nothing is bound
    assert SwarmConfig(n=3, first_ip=rollover[0]).addresses() == rollover
    for bad in ("10.0.0.1", "192.168.10.1", "0.0.0.0", "::1", "tello"):
        with pytest.raises(SkylampError, match="first_ip"):
            SwarmConfig(first_ip=bad).addresses()
    with pytest.raises(SkylampError, match="battery"):
        Swarm.start(SwarmConfig(n=3, first_ip=loopback.ip(11), port=0, battery_pct=(1.0, 2.0)))


def test_stop_leaves_no_thread_or_socket(loopback: LoopbackBlock) -> None:
    before = {t.ident for t in threading.enumerate()}
    swarm = Swarm.start(SwarmConfig(n=5, first_ip=loopback.ip(11), port=0, speed=20.0))
    socks = [d.sock for d in swarm.drones if isinstance(d.sock, socket.socket)]
    assert len(socks) == 5
    with swarm:
        assert len({d.address[1] for d in swarm.drones}) >= 1
        assert all(s.fileno() >= 0 for s in socks)
    assert all(s.fileno() == -1 for s in socks)
    assert {t.ident for t in threading.enumerate()} <= before
    swarm.stop()  # idempotent
    # The same addresses and ports can be bound again at once.
    cfg = SwarmConfig(n=1, first_ip=loopback.ip(11), port=swarm.drones[0].address[1])
    with Swarm.start(cfg) as again:
        assert again.drones[0].address == swarm.drones[0].address


def test_record_shows_a_move_run_twice_after_a_lost_reply(swarm_factory, station_factory) -> None:
    swarm, st, d = _one_up(swarm_factory, station_factory, speed=20.0)
    # From now on every reply is lost: a naive client re-sends the move it heard nothing about.
    d.link.plan = d.link.plan.with_(drop_reply=1.0)
    st.send(d.address, "forward 100")
    assert st.recv(3.0, slack_s=0.5) is None
    st.send(d.address, "forward 100")
    assert swarm.wait_for(lambda: len(d.record.motions("forward 100")) == 2, 10.0)
    assert swarm.wait_for(lambda: d.model.phase is Phase.HOVERING, 10.0)
    assert d.model.y_m == pytest.approx(2.0)  # it flew both
    lost = [r for r in d.record.replies if r.text == "ok" and r.dropped]
    assert len(lost) == 2


def test_one_faulted_drone_leaves_the_others_answering(swarm_factory, station_factory) -> None:
    swarm = swarm_factory(n=3, speed=10.0)
    st = station_factory(swarm)
    bad, *good = swarm.drones
    for d in swarm.drones:
        assert st.ask(d.address, "command")[0] == "ok"
        assert st.ask(d.address, "takeoff")[0] == "ok"
    for d in good:
        st.send(d.address, "forward 50")  # in flight when the other drone faults
    bad.model.crash_at_s = swarm.clock.now()  # its model raises at the next thing it does
    st.send(bad.address, "battery?")
    assert swarm.wait_for(lambda: bad.record.fault is not None, 10.0)
    answered = {st.recv(10.0) for _ in good}
    assert answered == {("ok", d.address) for d in good}
    for d in good:
        assert st.ask(d.address, "battery?")[0].isdigit()
        assert st.ask(d.address, "land")[0] == "ok"
    st.send(bad.address, "sn?")
    assert st.recv(1.0, slack_s=0.5) is None  # silent, like a crashed Tello
    assert "injected model fault" in (bad.record.fault or "")
    assert bad.record[-1].kind == "faulted"
    fault_s = bad.record.fault_s
    assert fault_s is not None and bad.trace[-1].time_s <= fault_s  # its trace ends there
    assert all(g.trace[-1].time_s > fault_s for g in good)
    assert swarm.error is None and swarm.faulted() == [bad]
