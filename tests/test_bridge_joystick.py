"""A joystick (pymavlink MANUAL_CONTROL at 20 Hz, as QGC sends it) flies a SITL Tello in
Position mode through the bridge; the stick stream stopping makes it hold.

Verdicts are the SITL's truth: where the drone went and how it turned (``drone.model``), not
what the bridge believes. The clock runs at 10x so a stick held for a wall second moves the
drone metres, not tens of metres.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.modes import Mode
from bridge.server import Bridge
from planner.clock import sim_clock
from planner.scenario import Origin
from tests import rig as sitl_rig
from tests.bridge_helpers import Gcs
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback

HOME = Origin(39.9929, 116.3964, 45.0)
Rig = tuple[Gcs, Any, Bridge]


class Joystick:
    """QGC's virtual joystick: the current sticks as MANUAL_CONTROL every 50 ms (its own
    thread and socket, as QGC's joystick timer is independent of everything else)."""

    def __init__(self, gcs: Gcs, sysid: int) -> None:
        self.sysid, self.sticks = sysid, (0, 0, 500, 0)
        self._gcs = gcs
        self._send()  # the first before anything else the test sends (one socket, in order)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):  # the stream's rate, not a synchronisation
            self._send()

    def _send(self) -> None:
        x, y, z, r = self.sticks
        self._gcs.mav.manual_control_send(self.sysid, x, y, z, r, 0)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def until(pred: Callable[[], bool], timeout_s: float = 15.0) -> None:
    """Poll the SITL's state until ``pred`` holds (wall timeout)."""
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError("not within the timeout")
        time.sleep(0.01)  # polling the SITL model; every check reads its truth


@pytest.fixture(scope="module")
def rig(module_loopback: LoopbackBlock) -> Iterator[Rig]:
    clock = sim_clock(10.0)
    with (
        Gcs() as gcs,
        sitl_rig.sitl(clock, module_loopback.ip(11)) as (tp, swarm),
        sitl_rig.bridge_over(clock, tp, swarm, [gcs.url_for_bridge]) as bridge,
    ):
        gcs.wait("HEARTBEAT", sysid=1)
        assert bridge.wait_for(lambda b: b.vehicle(1).link_ok, 10)
        yield gcs, swarm.drones[0], bridge
        assert bridge.errors == 0, bridge.last_error


def test_sticks_fly_the_drone_in_position_mode_and_their_loss_holds_it(rig: Rig) -> None:
    gcs, drone, bridge = rig
    pad = drone.trace[0]
    assert gcs.command(1, m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert gcs.command(1, m.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 7).result == 0
    gcs.wait("HEARTBEAT", lambda h: h.custom_mode == Mode.HOLD and drone.model.flying, 1, 20)
    # Position without a joystick is refused (PX4: no manual control input).
    gcs.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(Mode.POSCTL))
    assert gcs.said(1, "Position refused: no manual control")
    stick = Joystick(gcs, 1)
    try:
        gcs.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(Mode.POSCTL))
        gcs.wait("HEARTBEAT", lambda h: h.custom_mode == Mode.POSCTL, 1)
        stick.sticks = (400, 0, 500, 0)  # pitch forward; facing north at takeoff
        until(lambda: drone.model.pose.y_m - pad.y_m >= 1.0)
        stick.sticks = (0, 0, 500, 600)  # centred, yaw right
        until(lambda: drone.model.pose.yaw_deg >= 45)
        stick.sticks = (0, 0, 800, 0)  # throttle up: climb
        height = drone.model.pose.height_m
        until(lambda: drone.model.pose.height_m >= height + 0.3)
        pose = drone.model.pose
        assert abs(pose.x_m - pad.x_m) < 0.5  # forward was north: little sideways drift
        with bridge.lock:  # the bridge's estimate followed the stick flight (state velocity)
            e, n, _ = bridge.vehicle(1).position_m
        assert abs(n - (pose.y_m - pad.y_m)) < 0.3 and abs(e - (pose.x_m - pad.x_m)) < 0.3
        # Centred sticks for longer than the Tello's 15 s watchdog: the repeated rc keeps it up.
        stick.sticks = (0, 0, 500, 0)
        t0 = bridge.clock.now()
        until(lambda: bridge.clock.now() >= t0 + 16.0, 10)
        assert drone.model.flying and drone.model.auto_land_reason is None
        stick.sticks = (400, 0, 500, 0)
        until(lambda: drone.model.velocity_mps[0] > 0.1)  # flying forward (now north-east)
    finally:
        stick.stop()  # the joystick goes silent mid-flight
    gcs.wait("HEARTBEAT", lambda h: h.custom_mode == Mode.HOLD, 1, 10)
    assert gcs.said(1, "Manual control lost: holding")
    until(lambda: drone.model.velocity_mps == (0.0, 0.0, 0.0), 5)  # hovering where it was
    with bridge.lock:
        log = list(bridge.vehicle(1).sdk_log)
    last_stop = max(k for k, text in enumerate(log) if text == "stop")
    assert log[last_stop - 1] == "rc 0 0 0 0"  # at once, then the answered stop
    assert not any(text.startswith("rc ") for text in log[last_stop:])
    assert {"rc 0 33 0 0", "rc 0 0 0 56", "rc 0 0 56 0"} <= set(log)  # the dead-band rescaled
    assert gcs.command(1, m.MAV_CMD_NAV_LAND).result == 0
    gcs.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 1, 20)
    assert not drone.model.flying and drone.model.auto_land_reason is None
