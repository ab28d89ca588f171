"""A plain fleet's flight text (``skylamp plan``, firmware without the "Re" framing): every level
``go`` carries its height witness, taken back so each drone is where the framed text puts it
at every lamp switch, keep-alive and landing (docs/tello-link.md#the-height-witness)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from gcs.tello.homing import Pose, legs_home
from planner.build import build_plan
from planner.flight_text import LAMP_OFF, flight_lines
from planner.legs import WITNESS_CM
from planner.plan import Plan
from planner.scenario import Firmware, load_scenario
from planner.tello import CommandKind, parse_command
from tests.link_fuzz import run_link

pytestmark = pytest.mark.core

EXAMPLES = Path(__file__).resolve().parent.parent / "planner" / "examples"


def _plans(scene: str) -> tuple[Plan, Plan]:
    sc = load_scenario(EXAMPLES / scene)
    plain = dataclasses.replace(sc, fleet=dataclasses.replace(sc.fleet, firmware=Firmware.PLAIN))
    return build_plan(sc), build_plan(plain)


def _anchors(lines: list[str]) -> dict[int, list[tuple[str, tuple[int, int, int]]]]:
    """Per drone: each non-motion command (lamp, keep-alive, landing) and where the drone is
    then, in cm from its takeoff spot (forward, left, up)."""
    pos: dict[int, tuple[int, int, int]] = {}
    out: dict[int, list[tuple[str, tuple[int, int, int]]]] = {}
    for line in lines:
        head, sep, text = line.partition(">")
        if not sep or line.startswith("//"):
            continue
        n, text = int(head), text.removeprefix("Re ")
        x, y, z = pos.get(n, (0, 0, 0))
        cmd = parse_command(text)
        if cmd.word == "go":
            dx, dy, dz = (int(v) for v in cmd.args[:3])
            pos[n] = (x + dx, y + dy, z + dz)
        elif cmd.word in ("up", "down"):
            pos[n] = (x, y, z + int(cmd.args[0]) * (1 if cmd.word == "up" else -1))
        elif cmd.kind is not CommandKind.MOTION or cmd.word == "land":
            out.setdefault(n, []).append((text, pos.get(n, (0, 0, 0))))
    return out


@pytest.mark.parametrize("scene", ["relief-demo.json", "sparse-two-groups.json"])
def test_plain_fleet_text_witnesses_every_level_go_and_keeps_the_framed_positions(
    scene: str,
) -> None:
    framed_plan, plain_plan = _plans(scene)
    framed, plain = flight_lines(framed_plan), flight_lines(plain_plan)
    gos = [parse_command(ln.partition(">")[2]) for ln in plain if ">go " in ln]
    assert gos and all(abs(int(c.args[2])) >= WITNESS_CM for c in gos)
    assert not any(">Re " in ln for ln in plain)
    # Same anchors at the same places: each keep-alive (so each lit hover), each landing and
    # the lamp going on find the drone where the framed (unwitnessed) text has it; the lamp
    # goes off on the exit lane, its witness below the leg until the climb after takes it,
    # and a landing may start from the last leg's witness (land takes it).
    got, want = _anchors(plain), _anchors(framed)
    assert got.keys() == want.keys()
    for n in want:
        assert [a for a, _ in got[n]] == [a for a, _ in want[n]]
        for (text, (x, y, z)), (_, (wx, wy, wz)) in zip(got[n], want[n], strict=True):
            assert (x, y) == (wx, wy), (n, text)
            allowed = {LAMP_OFF: (-WITNESS_CM,), "land": (0, WITNESS_CM)}.get(text, (0,))
            assert z - wz in allowed, (n, text)


def test_a_plain_way_home_is_witnessed_and_the_landing_takes_it() -> None:
    legs = legs_home(Pose(east_m=3.0, north_m=-2.0, up_m=2.0), WITNESS_CM)
    assert legs and all(abs(int(t.split()[3])) >= WITNESS_CM for t in legs)


# Seeds of the first 100 where a raw level move a state gap hid was flagged unconfirmed and
# never flown (tests/test_transport_witness.py): shaped as `skylamp plan` writes a plain
# fleet's text, each motion flies once and none is left unconfirmed (the SITL's record).
CANNOT_TELL_SEEDS = (2, 22, 27, 44)


def test_link_fuzz_seeds_a_state_gap_hid_fly_once_as_the_flight_text_writes_them() -> None:
    raw = [run_link(seed, "plain", raw=True) for seed in CANNOT_TELL_SEEDS]
    assert all(r.skipped and set(r.skipped) <= r.unconfirmed for r in raw)
    runs = [run_link(seed, "plain", flight_text=True) for seed in CANNOT_TELL_SEEDS]
    assert all(any(" 20 " in s or " -20 " in s for s in r.steps) for r in runs)
    assert [r.line() for r in runs if r.doubles or r.skipped or r.unconfirmed] == []
