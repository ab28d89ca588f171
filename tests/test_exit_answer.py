"""A hand-over's exit is answered once it flies: the bridge answers a mission jump in the air
IN_PROGRESS and ACCEPTED only once the state shows the jump's first motion under way, and the
station moves the relief in on that answer (docs/station.md#an-exit-answered-once-it-flies).

Before, the jump was ACCEPTED when it was queued: an exit `go` waiting behind a keep-alive
whose reply was late or lost, or whose four framed copies were all lost, left the incumbent on
station while its relief flew in (fuzz three-stations seeds 10, 153, 322, 352, 593, 663, 856,
967: 0.82-0.97 m, and in 153, 352, 856, 967 SITL collisions)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.state import parse_state
from bridge.tello_protocol import ErrorKind, Reply, ReplyKind
from bridge.vehicle import Vehicle
from gcs.fuzz.engine import load_scene, run_seed
from tests.test_bridge_vehicle import OK, state
from tests.test_silent_incumbent import _hovering_vehicle

pytestmark = pytest.mark.core

THREE_STATIONS = Path(__file__).parent.parent / "gcs" / "fuzz" / "scenes" / "three-stations.json"
ACK_TO = (255, 190, m.MAV_CMD_DO_SET_MISSION_CURRENT)


def _acks(outs: list[Any]) -> list[int]:
    return [o.msg.result for o in outs if o.msg.get_type() == "COMMAND_ACK"]


def _moving(t: float, vgz: int) -> Any:
    return parse_state(f"pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:{vgz};h:80;bat:90;", t)


def _keepalive_in_flight() -> tuple[Vehicle, float, int]:
    """The hovering vehicle with a keep-alive asked for and not yet answered (the one
    command in flight): the time and the keep-alive's token."""
    v = _hovering_vehicle()
    t = 4.0
    while t < 20.0:
        t += 0.5
        v.on_state(state(t, h_cm=80), t)
        v.tick(t, t)
        reqs = v.take_sdk()
        if any(r.text == "battery?" for r in reqs):
            (req,) = [r for r in reqs if r.text == "battery?"]
            return v, t, req.token
    raise AssertionError("no keep-alive")


@pytest.mark.core
def test_an_exit_jump_is_answered_once_its_first_motion_is_seen_under_way() -> None:
    v, t, keepalive = _keepalive_in_flight()
    # The station's jump to the next item (a climb of 0.5 m) while the keep-alive is out.
    assert v.set_mission_current(2, t, ACK_TO) == m.MAV_RESULT_IN_PROGRESS
    outs = v.tick(t + 0.1, t + 0.1) + v.tick(t + 0.2, t + 0.2)
    assert _acks(outs) == [] and v.take_sdk() == []  # the climb waits behind the keep-alive
    # The keep-alive answered at last (seed 322: a reply 2 s late): the climb goes now, but
    # nothing the drone did yet says it flies.
    t += 2.0
    outs = v.on_reply(keepalive, Reply(ReplyKind.VALUE, "90", value=90), t) + v.advance(t)
    (leg,) = v.take_sdk()
    assert leg.text.startswith("up") and _acks(outs) == []
    outs = v.tick(t + 0.1, t + 0.1)  # a sample still hovering (its copies may all be lost)
    assert _acks(outs) == []
    v.on_state(_moving(t + 0.2, vgz=5), t + 0.2)  # climbing
    assert _acks(v.tick(t + 0.2, t + 0.2)) == [m.MAV_RESULT_ACCEPTED]
    assert _acks(v.on_reply(leg.token, OK, t + 1.2) + v.advance(t + 1.2)) == []  # once only


@pytest.mark.core
def test_an_exit_jump_whose_motion_is_refused_is_answered_failed() -> None:
    v, t, keepalive = _keepalive_in_flight()
    v.on_reply(keepalive, Reply(ReplyKind.VALUE, "90", value=90), t)
    v.advance(t)
    assert v.set_mission_current(2, t, ACK_TO) == m.MAV_RESULT_IN_PROGRESS
    v.tick(t + 0.1, t + 0.1)
    (leg,) = v.take_sdk()
    stop = Reply(ReplyKind.ERROR, "error Motor stop", error=ErrorKind.MOTOR_STOP)
    outs = v.on_reply(leg.token, stop, t + 0.5) + v.advance(t + 0.5)
    outs += v.tick(t + 0.5, t + 0.5)
    assert _acks(outs) == [m.MAV_RESULT_FAILED]  # the station keeps the relief holding


@pytest.mark.core
def test_a_jump_on_the_ground_or_from_an_other_client_is_accepted_at_once() -> None:
    v, t, keepalive = _keepalive_in_flight()
    assert v.set_mission_current(2, t) == m.MAV_RESULT_ACCEPTED  # no final ACK asked for
    assert _acks(v.tick(t + 0.1, t + 0.1)) == []


@pytest.mark.core
def test_three_stations_seed_352_command_loss_swaps_without_a_collision() -> None:
    """The lockstep stack under 28 % command loss alone (`--faults 0`): at S3's swap (148 s)
    all four copies of drone3's exit `go` were lost; drone4's move-in flew into it (0.88 m,
    a SITL collision, four drones then landed 6-8 m off). Now the relief holds until the exit
    is seen flying."""
    r = run_seed(load_scene(THREE_STATIONS), 352, "default", kept=[0])
    assert r.passed, [v.line() for v in r.violations]


@pytest.mark.core
def test_an_exit_refused_at_once_is_sent_again_at_the_next_tick_not_the_same_instant() -> None:
    """Seed 165's 13.6 s outage of drone1 (`--faults 3`): its exit jump is refused in no time
    (Tello unheard) again and again. Woken by that answer, a station that ticked at once sent
    the exit again in the same instant, for ever (the lockstep loop stopped: "Bridge due but
    makes no progress"). The run now goes on to its end, and passes."""
    r = run_seed(load_scene(THREE_STATIONS), 165, "default", kept=[3])
    assert r.passed, [v.line() for v in r.violations]
