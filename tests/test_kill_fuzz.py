"""Issue #19, with the deterministic harness: seeds that kill the bridge (its Tellos then hear
nothing and land themselves where they are, after 15 s) or the station (the bridge's GCS-loss
failsafe holds, then returns) at a random moment of a lockstep run. Judged from the SITL's
trace: no drone touches down within MIN_CLEARANCE_M of a user where the plan had a clear spot.
"""

from __future__ import annotations

import math
import random
import threading

import pytest

from gcs.run.orchestrator import Orchestrator
from gcs.run.steps import StepsTask
from gcs.sitl.lockstep import LockstepStack
from planner.build import build_plan
from planner.clearance import MIN_CLEARANCE_M
from planner.scenario import load_scenario
from tests.test_clearance import EXAMPLES

pytestmark = pytest.mark.core

SCENE = EXAMPLES / "sparse-wide-same-level.json"
AFTER_KILL_S = 150.0  # simulated seconds to let every drone come down by itself


def touchdowns(trace, offset) -> list[tuple[float, float, float]]:  # noqa: ANN001
    """(time, x, y) in scene metres where a drone's trace goes from flying to on the ground."""
    out = []
    for a, b in zip(trace, trace[1:], strict=False):
        if a.flying and not b.flying:
            out.append((b.time_s, b.x_m + offset[0], b.y_m + offset[1]))
    return out


def fly_and_kill(seed: int, victim: str) -> tuple[list[tuple[str, float, float, float]], float]:
    plan = build_plan(load_scenario(SCENE))
    assert all(st.clearance_m >= MIN_CLEARANCE_M for st in plan.stations)  # clear spots exist
    rng = random.Random(seed)
    n = plan.uavs_required + 1
    stop = threading.Event()
    with LockstepStack(n, speed=25.0, seed=seed, clock_start_s=rng.uniform(0, 1e5),
                       origin=plan.scenario.origin) as stack:  # fmt: skip
        link = stack.gcs_link()
        orch = Orchestrator(plan, link, expect_vehicles=n, stop=stop)
        vehicles = stack.run(orch.connect_steps(), stop)
        task = StepsTask(orch.run_steps(vehicles), stack.clock, stop)
        stack.loop.add(task)
        t0 = stack.clock.now()
        kill_at = t0 + rng.uniform(5.0, plan.end_s)
        stack.loop.run_until(lambda: task.done or stack.clock.now() >= kill_at, math.inf)
        killed_s = stack.clock.now()
        if victim == "bridge":  # the bridge process, with the Tello transport it owns
            assert stack.transport is not None
            stack.loop.remove(stack.bridge)
            stack.loop.remove(stack.transport)
        else:  # the station: its MAVLink link and the orchestrator's procedure
            stack.loop.remove(task)
            stack.loop.remove(link)
        swarm = stack.swarm
        assert swarm is not None

        def all_down() -> bool:
            return all(not d.model.flying for d in swarm.drones)

        stack.loop.run_until(all_down, AFTER_KILL_S)
        assert all_down(), "a drone was still in the air long after the kill"
        downs = []
        for d in stack.evidence(scene_offset_m=plan.scenario.base):
            for t, x, y in touchdowns(d.trace, d.scene_offset_m):
                if t >= killed_s:
                    downs.append((d.name, t, x, y))
        users = [(u.x_m, u.y_m) for u in plan.scenario.users]
        nearest = min((min(math.dist((x, y), u) for u in users) for _, _, x, y in downs),
                      default=math.inf)  # fmt: skip
    return downs, nearest


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("victim", ["bridge", "station"])
def test_killing_the_bridge_or_station_lands_no_drone_on_a_user(seed: int, victim: str) -> None:
    downs, nearest = fly_and_kill(seed, victim)
    assert nearest >= MIN_CLEARANCE_M - 0.05, (victim, seed, downs, nearest)
