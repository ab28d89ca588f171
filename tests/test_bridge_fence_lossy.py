"""A fenced plan with a LOITER_TURNS circle and a breach that returns to a rally point, on a
lossy Wi-Fi, many seeded runs: in every run the drone flies the circle, never leaves the
fence, and lands at the rally point.

The whole stack on the lockstep path (SITL core, transport, bridge, the station's MAVLink
link; one virtual clock), so each seed replays exactly. The SITL (plain firmware, one copy
per datagram) loses commands, replies and state packets, so the `curve`s and legs are hit:
a lost reply is settled from the state stream, a lost command sent again. Judged from the
SITL's own trace.
"""

from __future__ import annotations

import math
from concurrent.futures import Future
from typing import Any

import pytest

from bridge.modes import Mode, Phase
from gcs.link.mavlink_ids import mavlink as m
from gcs.sitl.lockstep import LockstepStack
from planner.geo import enu_to_geo
from planner.mission import MissionItem
from sim.faults import FaultPlan

pytestmark = pytest.mark.core

SPEED = 5.0
SEEDS = range(8)
CENTRE, RADIUS = (2.0, 0.0), 1.0
HOVER, RALLY = (3.5, 0.0), (2.5, 1.5)
SQUARE = ((-1.0, -2.0), (5.0, -2.0), (5.0, 2.5), (-1.0, 2.5))  # the inclusion fence
ALT = 1.2


def _done(stack: LockstepStack, fut: Future[Any], seed: int) -> Any:
    stack.loop.run_until(fut.done, 60)
    assert fut.done(), seed
    return fut.result()


def fly(seed: int) -> dict[str, Any]:
    """One seeded run: upload fence, rally and plan, fly it, breach, return. What happened."""
    faults = FaultPlan(seed=seed, drop_command=0.2, drop_reply=0.1, drop_state=0.1)
    with LockstepStack(1, speed=SPEED, seed=seed, faults=faults, speaks_re=False) as stack:
        link = stack.gcs_link()
        loop, v = stack.loop, stack.bridge.vehicle(1)
        assert stack.swarm is not None
        drone = stack.swarm.drones[0]
        loop.run_until(lambda: v.link_ok, 30)

        def at(east: float, north: float) -> tuple[float, float]:
            lat, lon, _ = enu_to_geo(v.home, east, north, 0.0)
            return lat, lon

        fence = [
            MissionItem(m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, m.MAV_FRAME_GLOBAL, 4,
                        *(0.0,) * 3, *at(*p), 0.0, seq=k, mission_type=m.MAV_MISSION_TYPE_FENCE)
            for k, p in enumerate(SQUARE)
        ]  # fmt: skip
        rally = [MissionItem(m.MAV_CMD_NAV_RALLY_POINT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             x_lat=at(*RALLY)[0], y_lon=at(*RALLY)[1], z_alt=ALT,
                             mission_type=m.MAV_MISSION_TYPE_RALLY)]  # fmt: skip
        rel = m.MAV_FRAME_GLOBAL_RELATIVE_ALT
        plan = [
            MissionItem(m.MAV_CMD_NAV_TAKEOFF, rel, z_alt=ALT, seq=0),
            # Anticlockwise (negative radius), one turn round CENTRE.
            MissionItem(
                m.MAV_CMD_NAV_LOITER_TURNS, rel, 1.0, 0.0, -RADIUS, 0.0, *at(*CENTRE), ALT, seq=1
            ),  # fmt: skip
            MissionItem(
                m.MAV_CMD_NAV_WAYPOINT, rel, 120.0, 0.0, 0.0, math.nan, *at(*HOVER), ALT, seq=2
            ),  # fmt: skip
        ]
        for items, mtype in ((fence, 1), (rally, 2), (plan, 0)):
            assert _done(stack, link.upload_mission(1, items, mission_type=mtype), seed).ok, seed

        def command(cmd: int, *p: float) -> None:
            link.send(m.MAVLink_command_long_message(1, 1, cmd, 0, *p, *[0.0] * (7 - len(p))))

        command(m.MAV_CMD_DO_SET_MODE, 1, 4, 4)
        loop.run_until(lambda: v.mode is Mode.MISSION, 5)
        command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        loop.run_until(lambda: v.mission.current_seq == 2 and not v.main_busy
                       and math.dist(v.position_m[:2], HOVER) < 0.3, 200)  # fmt: skip
        assert v.mission.current_seq == 2 and drone.model.flying, seed
        # Return on a breach, then the fence shrinks under the hovering drone (3.5 m out).
        int32 = m.MAV_PARAM_TYPE_INT32
        assert _done(stack, link.set_param(1, "GF_ACTION", 3, param_type=int32), seed) == 3
        assert _done(stack, link.set_param(1, "GF_MAX_HOR_DIST", 3.0), seed) == 3.0
        loop.run_until(lambda: v.phase is Phase.LANDED and not v.armed, 120)
        assert v.phase is Phase.LANDED and not drone.model.flying, seed
        assert any(t.startswith("Geofence breached: 3.5 m from home") for t in v.statustexts)
        pad = drone.trace[0]
        track = [(s.time_s, s.x_m - pad.x_m, s.y_m - pad.y_m) for s in drone.trace]
        curves = [c for c in drone.record.motions() if c.text.startswith("curve")]
        # From the first curve's start to the next motion after the last one.
        after = min(c.time_s for c in drone.record.motions() if c.time_s > curves[-1].time_s)
        window = [(e, n) for t, e, n in track if curves[0].time_s <= t <= after]
        angles = [math.atan2(n - CENTRE[1], e - CENTRE[0]) for e, n in window]
        steps = zip(angles, angles[1:], strict=False)
        end = drone.model.pose
        return {
            "curves": len(curves),
            "off_circle_m": max(abs(math.dist(p, CENTRE) - RADIUS) for p in window),
            "swept": sum((b - a + math.pi) % (2 * math.pi) - math.pi for a, b in steps),
            "inside": all(-1.0 < e < 5.0 and -2.0 < n < 2.5 for _, e, n in track),
            "at_rally_m": math.dist((end.x_m - pad.x_m, end.y_m - pad.y_m), RALLY),
            "lost": sum(1 for r in drone.record if not r.delivered),
            "curve_hits": _hits(drone.record, "curve"),
            "move_hits": _hits(drone.record, "go"),
        }


def _hits(record: Any, word: str) -> int:
    """How many of the drone's ``word`` commands, or their replies, the faults lost."""
    dropped = {r.command_index for r in record.replies if r.dropped}
    return sum(1 for c in record if c.text.startswith(word)
               and (not c.delivered or c.index in dropped))  # fmt: skip


def test_circle_fence_and_rally_return_hold_on_a_lossy_link_in_every_seeded_run() -> None:
    runs = [fly(seed) for seed in SEEDS]
    for seed, run in zip(SEEDS, runs, strict=True):
        assert run["curves"] == 2, (seed, run)  # a turn in two half-circle curves, none twice
        assert run["off_circle_m"] < 0.2 and run["swept"] == pytest.approx(2 * math.pi, abs=0.4)
        assert run["inside"] and run["at_rally_m"] < 0.3, (seed, run)
    # The faults did hit what the runs lean on: curves and legs (or their replies) lost.
    assert sum(run["curve_hits"] for run in runs) > 0 and sum(run["move_hits"] for run in runs)
