"""The field SITL over raw UDP: move error, drift, vision positioning, heat, mission pads.

Each behaviour of :mod:`sim.field` is shown on the wire as a station sees it (replies and the
state string), and judged against the SITL's own truth (its model, record and trace). The
loopback block 127.0.4.x is this module's own; ports are OS-assigned.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from sim.field import FieldConfig, MissionPad, pad_fix
from sim.state import parse_state
from sim.swarm import SimDrone, Swarm
from sim.tello import Phase, SimTello
from tests.test_sim_udp import (  # noqa: F401  (the fixtures are used by name)
    Station,
    free_udp_port,
    station_factory,
    swarm_factory,
)

pytestmark = pytest.mark.loopback


@pytest.fixture
def fly(request: pytest.FixtureRequest):
    make_swarm = request.getfixturevalue("swarm_factory")
    make_station = request.getfixturevalue("station_factory")

    def make(n: int = 1, speed: float = 20.0, home: object = None, **field: object):
        swarm = make_swarm(
            n=n, speed=speed, state_port=free_udp_port(), seed=7,
            field=FieldConfig(**field), home=home,  # type: ignore[arg-type]
        )  # fmt: skip
        st: Station = make_station(swarm)
        for d in swarm.drones:
            assert st.ask(d.address, "command")[0] == "ok"
        return swarm, st

    return make


def one_in_the_air(
    fly: Callable[..., tuple[Swarm, Station]], **field: object
) -> tuple[Swarm, Station, SimDrone]:
    """A one-drone swarm (``field``: its FieldConfig's settings) whose drone has taken off."""
    swarm, st = fly(n=1, **field)
    d = swarm.drones[0]
    assert st.ask(d.address, "takeoff")[0] == "ok"
    return swarm, st, d


def hover(swarm: Swarm, seconds: float) -> None:
    """Until ``seconds`` of simulated time have passed in the drones' own trace."""
    d = swarm.drones[0]
    t = d.trace[-1].time_s + seconds
    assert swarm.wait_for(lambda: d.trace[-1].time_s >= t, seconds + 5.0)


def last_state(st: Station, addr: tuple[str, int]) -> dict:
    """The next state packet from ``addr`` after throwing away what queued up."""
    st.state.setblocking(False)
    try:
        while True:
            st.state.recvfrom(2048)
    except BlockingIOError:
        pass
    st.state.setblocking(True)
    while True:
        text, src = st.states(1)[0]
        if src == addr:
            return parse_state(text)


def test_moves_miss_by_up_to_6_percent_and_hover_drifts(fly) -> None:
    swarm, st, d = one_in_the_air(fly)
    flown = []
    for _ in range(4):
        assert st.ask(d.address, "forward 100")[0] == "ok"
        rec = d.record.motions("forward 100")[-1]
        a, b = rec.pose_before, rec.pose_after
        assert a is not None and b is not None
        flown.append(math.hypot(b.x_m - a.x_m, b.y_m - a.y_m))
    assert all(0.94 <= f <= 1.06 for f in flown) and len({round(f, 6) for f in flown}) == 4
    assert any(abs(f - 1.0) > 0.005 for f in flown)  # not the exact model
    # A minute of hover (kept alive) drifts at most 5 cm, and does drift.
    p0 = d.model.pose
    for _ in range(6):
        assert st.ask(d.address, "battery?")[0].isdigit()
        hover(swarm, 10.0)
    p1 = d.model.pose
    assert 0.0 < math.hypot(p1.x_m - p0.x_m, p1.y_m - p0.y_m) <= 0.05 * 70 / 60
    assert st.ask(d.address, "land")[0] == "ok"


def test_dark_floor_loses_vps_until_a_lamp_lights_it(fly) -> None:
    swarm, st = fly(n=2, floor_lux=5.0, home=((0.0, 0.0), (0.0, 0.0)))
    a, b = swarm.drones  # both start at the base (one pad: a stacked test, not a flight)
    # b climbs with its lamp on: its own lamp lights its floor (1100 cd at 1.4 m: ~560 lx).
    assert st.ask(b.address, "takeoff")[0] == "ok"
    assert st.ask(b.address, "EXT led 255 255 255")[0] == "led ok"
    assert st.ask(b.address, "up 60")[0] == "ok"
    assert st.ask(b.address, "forward 20")[0] == "ok"
    assert st.ask(b.address, "back 20")[0] == "ok"
    # a takes off right below b: b's lamp lights a's floor too, so a holds position.
    assert st.ask(a.address, "takeoff")[0] == "ok"
    assert a.model.vps_ok
    assert st.ask(a.address, "forward 20")[0] == "ok"
    assert st.ask(b.address, "EXT led 0 0 0")[0] == "led ok"  # the light above goes out
    assert st.ask(a.address, "back 20")[0] == "error No valid imu"
    assert not a.model.vps_ok and not a.record.motions("back 20")
    hover(swarm, 3.0)  # attitude mode: a drifts at 10 cm/s
    samples = [s for s in list(a.trace) if s.time_s > a.record[-1].time_s + 0.5]
    s0, s1 = samples[0], samples[-1]
    speed = math.hypot(s1.x_m - s0.x_m, s1.y_m - s0.y_m) / (s1.time_s - s0.time_s)
    assert speed == pytest.approx(0.10, rel=1e-6)
    s = last_state(st, a.address)
    assert (s["vgx"], s["vgy"]) != (0, 0)  # dm/s: the drift shows in the velocities
    # a's own lamp lights the floor below it (1100 cd at 0.8 m: ~1700 lx): VPS again.
    assert st.ask(a.address, "EXT led 255 255 255")[0] == "led ok"
    assert st.ask(a.address, "back 20")[0] == "ok"
    for d in (a, b):
        assert st.ask(d.address, "land")[0] == "ok"


def test_above_6_m_three_seconds_without_vps_land_it(fly) -> None:
    swarm, st, d = one_in_the_air(fly, floor_lux=500.0)
    assert st.ask(d.address, "up 500")[0] == "ok"
    assert st.ask(d.address, "up 50")[0] == "ok"  # 6.3 m, VPS holding on a lit floor
    assert swarm.scene is not None
    t_dark = swarm.clock.now()
    swarm.scene.floor_lux_now = 0.0  # the lights fail
    st.send(d.address, "battery?")  # the next piece sees the dark
    assert swarm.wait_for(lambda: d.model.phase is Phase.AUTO_LANDING, 10.0)
    assert d.model.auto_land_reason == "vps"
    assert d.model.auto_land_s is not None
    assert 3.0 <= d.model.auto_land_s - t_dark <= 3.0 + 0.5  # the tick's resolution + lag
    assert st.recv(5.0) is not None  # the battery? answer
    assert st.ask(d.address, "forward 50")[0] == "error Auto Land"
    assert swarm.wait_for(lambda: not d.model.flying, 30.0)


def test_idle_heat_shuts_a_drone_down_unless_motoron(fly) -> None:
    swarm, st = fly(n=2, speed=50.0)
    hot, cool = swarm.drones
    assert st.ask(cool.address, "motoron")[0] == "ok"
    t0 = last_state(st, hot.address)["temph"]
    assert swarm.wait_for(lambda: hot.model.temp_c >= 86.0, 300.0)
    assert last_state(st, hot.address)["temph"] > t0 + 40  # temph rises on the ground
    assert st.ask(hot.address, "takeoff")[0] == "error, high temp"
    assert swarm.wait_for(lambda: not hot.model.powered, 120.0)
    off_s = hot.model.auto_land_s
    on_s = hot.record.received("command")[0].time_s  # a SITL drone is switched on by it
    assert off_s is not None and off_s - on_s == pytest.approx(240.0, abs=0.2)
    st.send(hot.address, "battery?")
    assert st.recv(1.0, slack_s=0.5) is None  # switched off: silent
    assert hot.record[-1].kind == "off"
    assert cool.model.powered and cool.model.temp_c < 50.0
    assert st.ask(cool.address, "takeoff")[0] == "ok"  # from motoron, cool, it flies
    assert st.ask(cool.address, "land")[0] == "ok"


def test_mission_pads_in_the_state_and_go_mid(fly) -> None:
    pads = (MissionPad(1, 0.0, 0.0), MissionPad(2, 3.0, 0.0))
    swarm, st = fly(n=1, pads=pads)
    d = swarm.drones[0]
    s = last_state(st, d.address)
    assert (s["mid"], s["x"], s["y"], s["z"]) == (-2, -200, -200, -200)  # SDK 3.0: off
    assert st.ask(d.address, "mon")[0] == "ok"
    s = last_state(st, d.address)
    assert (s["mid"], s["x"], s["y"], s["z"]) == (-1, -100, -100, -100)  # on, on the ground
    assert st.ask(d.address, "takeoff")[0] == "ok"
    hover(swarm, 0.3)
    s = last_state(st, d.address)
    assert s["mid"] == 1 and s["z"] == 80 and abs(s["x"]) <= 5 and abs(s["y"]) <= 5
    assert st.ask(d.address, "go 0 0 100 50 m2")[0] == "error No valid marker"  # m2 not seen
    assert st.ask(d.address, "mdirection 1")[0] == "ok"  # forward camera only: no pad below
    assert st.ask(d.address, "go 0 0 100 50 m1")[0] == "error No valid marker"
    assert st.ask(d.address, "mdirection 0")[0] == "ok"
    # Off the pad by more than the footprint at 0.8 m (0.73 m square): not seen.
    assert st.ask(d.address, "cw 90")[0] == "ok"  # facing east
    assert st.ask(d.address, "forward 100")[0] == "ok"
    assert last_state(st, d.address)["mid"] == -1
    assert st.ask(d.address, "forward 200")[0] == "ok"  # about over m2 (move error ±6 %)
    assert last_state(st, d.address)["mid"] == 2
    # Re-anchoring: `go 0 0 z speed m-2` puts it exactly over the nearest pad.
    assert st.ask(d.address, "go 0 0 100 50 m-2")[0] == "ok"
    pose = d.model.pose
    assert (pose.x_m, pose.y_m, pose.height_m) == pytest.approx((3.0, 0.0, 1.0), abs=1e-3)
    s = last_state(st, d.address)
    assert (s["mid"], s["x"], s["y"], s["z"]) == (2, 0, 0, 100)
    assert st.ask(d.address, "moff")[0] == "ok"
    assert last_state(st, d.address)["mid"] == -2
    assert st.ask(d.address, "land")[0] == "ok"


def test_pad_footprint_grows_from_0_4_m_at_0_3_m_to_1_m_at_1_2_m() -> None:
    pads = [MissionPad(4, 0.0, 0.0)]
    assert pad_fix(pads, 0.19, 0.0, 0.3, 0.0) is not None
    assert pad_fix(pads, 0.21, 0.0, 0.3, 0.0) is None
    assert pad_fix(pads, 0.49, 0.49, 1.2, 0.0) is not None
    assert pad_fix(pads, 0.51, 0.0, 1.2, 0.0) is None
    assert pad_fix(pads, 0.0, 0.0, 0.29, 0.0) is None and pad_fix(pads, 0.0, 0.0, 1.21, 0.0) is None
    # The footprint is square in the body frame: turned 45°, a corner reaches farther.
    assert pad_fix(pads, 0.6, 0.0, 1.2, 45.0) is not None


def test_realism_is_seeded_and_off_without_a_field_config() -> None:
    def flown(field: FieldConfig | None) -> tuple[float, float]:
        m = SimTello("0TQDGTESTSERIA", now_s=0.0, field=field)
        m.feed("command", 0.0, None)
        m.feed("takeoff", 0.0, None)
        m.tick(7.0)
        m.feed("forward 200", 7.0, None)
        m.tick(12.0)
        return m.x_m, m.y_m

    assert flown(None) == pytest.approx((0.0, 2.0), abs=1e-12)
    assert flown(FieldConfig(seed=3)) == flown(FieldConfig(seed=3))
    assert flown(FieldConfig(seed=3)) != flown(FieldConfig(seed=4))


def test_turns_miss_by_up_to_2_degrees(fly) -> None:
    swarm, st, d = one_in_the_air(fly)
    ends = []
    for _ in range(4):
        before = d.model.yaw_deg
        assert st.ask(d.address, "cw 90")[0] == "ok"
        ends.append((d.model.yaw_deg - before) % 360.0)
    assert all(abs(turned - 90.0) <= 2.0 for turned in ends)
    assert any(abs(turned - 90.0) > 0.01 for turned in ends)  # not the exact model
    assert st.ask(d.address, "land")[0] == "ok"


def test_vps_needs_a_floor_neither_too_bright_nor_too_near(fly) -> None:
    """Over 100,000 lx, or under 0.3 m, the vision positioning fails and moves are refused."""
    swarm, st, d = one_in_the_air(fly, floor_lux=200_000.0)
    assert st.ask(d.address, "forward 50")[0] == "error No valid imu" and not d.model.vps_ok
    assert st.ask(d.address, "land")[0] == "ok"
    assert swarm.scene is not None
    swarm.scene.floor_lux_now = 500.0  # lit as a room
    assert st.ask(d.address, "takeoff")[0] == "ok"
    assert st.ask(d.address, "forward 50")[0] == "ok" and d.model.vps_ok
    assert st.ask(d.address, "down 60")[0] == "ok"  # 0.2 m: under the VPS's 0.3 m
    assert d.model.height_m < 0.3
    assert st.ask(d.address, "forward 50")[0] == "error No valid imu"
    assert st.ask(d.address, "land")[0] == "ok"


def test_a_plain_tello_loses_vps_above_10_m_a_tt_keeps_it(swarm_factory, station_factory) -> None:  # noqa: F811
    """The VPS works to 30 m on a RoboMaster TT, 10 m on a plain Tello: there, above 6 m, it
    lands itself 3 s later. A plain Tello reports SDK 2.0's pad sentinels (-1, 0, 0, 0)."""
    for hardware, keeps in (("RMTT", True), ("TELLO", False)):
        swarm = swarm_factory(n=1, speed=20.0, seed=7, field=FieldConfig(floor_lux=500.0),
                              hardware=hardware)  # fmt: skip
        st = station_factory(swarm)
        d = swarm.drones[0]
        assert st.ask(d.address, "command")[0] == "ok"
        if hardware == "TELLO":
            assert st.ask(d.address, "mon")[0] == "ok"
            s = last_state(st, d.address)
            assert (s["mid"], s["x"], s["y"], s["z"]) == (-1, 0, 0, 0)
        assert st.ask(d.address, "takeoff")[0] == "ok"
        for _ in range(2):
            assert st.ask(d.address, "up 500")[0] == "ok"  # to ~10.8 m
        assert d.model.height_m > 10.0 and d.model.vps_ok is keeps
        if keeps:
            assert st.ask(d.address, "land")[0] == "ok"
        else:
            model = d.model
            assert swarm.wait_for(lambda m=model: m.phase is Phase.AUTO_LANDING, 10.0)
            assert model.auto_land_reason == "vps"
            assert swarm.wait_for(lambda m=model: not m.flying, 60.0)
