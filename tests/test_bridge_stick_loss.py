"""Stick loss on a lossy Wi-Fi, many seeded runs: the drone always ends hovering where the
joystick left it, and stays up.

The whole stack on the lockstep path (SITL core, transport, bridge, a MAVLink station link;
one virtual clock, no wall time), so each seed replays exactly. The SITL (plain firmware, one
copy per datagram) loses commands,
replies and state packets: a lost ``rc`` is corrected by the next repeat, a lost ``rc 0 0 0 0``
by the ``stop`` behind it (answered, so re-sent). Judged from the SITL's own model.
"""

from __future__ import annotations

import math

import pytest

from bridge.modes import Mode, Phase
from gcs.link.mavlink_ids import mavlink as m
from gcs.sitl.lockstep import LockstepStack
from sim.faults import FaultPlan

pytestmark = pytest.mark.core

SPEED = 5.0  # simulated seconds per link (wall) second on the bridge's GCS timeouts
SEEDS = range(16)


class Joystick:
    """MANUAL_CONTROL every 50 link ms while ``on`` (a lockstep component)."""

    def __init__(self, link: object, now_s: float) -> None:
        self.link, self.on, self.sticks = link, True, (0, 0, 500, 0)
        self._next_s = now_s

    def next_deadline_s(self) -> float:
        return self._next_s if self.on else math.inf

    def step(self, now_s: float) -> None:
        if self.on and now_s >= self._next_s:
            x, y, z, r = self.sticks
            self.link.send(m.MAVLink_manual_control_message(1, x, y, z, r, 0))  # type: ignore[attr-defined]
            self._next_s = now_s + 0.05 * SPEED


def fly(seed: int) -> tuple[bool, bool]:
    """One seeded run; whether the faults lost the final ``rc 0 0 0 0`` and a ``stop`` reply
    (or datagram), so the run tested the retry behind it."""
    faults = FaultPlan(seed=seed, drop_command=0.25, drop_reply=0.1, drop_state=0.1)
    # Plain firmware (no "Re" framing): each rc goes once, not in four framed copies, so the
    # losses do hit rc and stop.
    with LockstepStack(1, speed=SPEED, seed=seed, faults=faults, speaks_re=False) as stack:
        link = stack.gcs_link()
        bridge, loop = stack.bridge, stack.loop
        assert stack.swarm is not None
        drone = stack.swarm.drones[0]
        v = bridge.vehicle(1)
        loop.run_until(lambda: v.link_ok, 30)

        def command(cmd: int, *p: float) -> None:
            link.send(m.MAVLink_command_long_message(1, 1, cmd, 0, *p, *[0.0] * (7 - len(p))))

        command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        command(m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)
        loop.run_until(lambda: v.phase is Phase.AIRBORNE and v.mode is Mode.HOLD
                       and not v.main_busy, 60)  # fmt: skip
        assert v.mode is Mode.HOLD and drone.model.flying, seed
        stick = Joystick(link, stack.clock.now())
        loop.add(stick)
        loop.run_until(lambda: False, 0.2)  # a first stick reaches the bridge
        link.send(m.MAVLink_set_mode_message(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                             int(Mode.POSCTL)))  # fmt: skip
        loop.run_until(lambda: v.mode is Mode.POSCTL, 5)
        assert v.mode is Mode.POSCTL, seed
        y0 = drone.model.pose.y_m
        stick.sticks = (550, 0, 500, 0)  # half forward: north
        loop.run_until(lambda: drone.model.pose.y_m - y0 >= 1.0, 30)
        assert drone.model.pose.y_m - y0 >= 1.0, seed
        stick.on = False  # the joystick goes silent with the stick forward
        lost_s = stack.clock.now()
        loop.run_until(lambda: v.mode is Mode.HOLD, 10)
        assert v.mode is Mode.HOLD and "Manual control lost: holding" in v.statustexts, seed
        # Within COM_RC_LOSS_T (link s) and what a lost stop costs to re-send, it hovers.
        assert stack.clock.now() - lost_s <= 0.5 * SPEED + 0.5, seed
        loop.run_until(lambda: drone.model.velocity_mps == (0.0, 0.0, 0.0), 5)
        assert drone.model.velocity_mps == (0.0, 0.0, 0.0), seed
        here = drone.model.pose
        loop.run_until(lambda: False, 20)  # past the Tello's 15 s watchdog, in Hold
        assert drone.model.flying and drone.model.auto_land_reason is None, seed
        assert math.dist((here.x_m, here.y_m), (drone.model.pose.x_m, drone.model.pose.y_m)) < 0.1
        after = [r for r in drone.record if r.time_s >= lost_s]
        zero_lost = any(r.text == "rc 0 0 0 0" and not r.delivered for r in after)
        stop_again = sum(r.text == "stop" for r in after) > 1  # it, or its reply, was lost
        return zero_lost, stop_again


def test_stick_loss_ends_hovering_on_a_lossy_link_in_every_seeded_run() -> None:
    runs = [fly(seed) for seed in SEEDS]
    # The faults did hit what the failsafe leans on (a lost last rc 0 0 0 0, a stop sent
    # again), and those runs hovered all the same.
    zeros, stops = sum(z for z, _ in runs), sum(s for _, s in runs)
    assert zeros >= 1 and stops >= 1, (zeros, stops)
