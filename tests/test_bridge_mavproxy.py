"""MAVProxy 1.8.75 (a real ground station, as a subprocess) flies a SITL Tello through the bridge.

MAVProxy reads its commands from stdin (interactive mode; ``--non-interactive`` ignores stdin)
and connects ``udpout`` to the bridge's ``udpin`` link on an OS-assigned port. What works with a
PX4-identity vehicle is in ``docs/mavlink-vehicle.md#mavproxy``: ``wp load``/``wp list``,
``long DO_SET_MODE 1 4 4`` (Mission), ``arm throttle``, ``takeoff ALT`` and
``long NAV_RETURN_TO_LAUNCH``.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from bridge.geofence import Polygon
from planner.clock import sim_clock
from planner.geo import enu_to_geo
from planner.scenario import Origin
from tests import rig as sitl_rig
from tests.loopback import LoopbackBlock

pytestmark = [pytest.mark.loopback, pytest.mark.peer]

HOME = Origin(39.9929, 116.3964, 45.0)


class MavProxy:
    """A MAVProxy process: ``send`` a console line, ``expect`` output (wall timeouts)."""

    def __init__(self, master: str, cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master={master}",
             f"--state-basedir={cwd}"],
            cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1,
        )  # fmt: skip
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip())
                self._cond.notify_all()

    def send(self, line: str) -> int:
        """Send a console line; returns the output position to ``expect`` from."""
        with self._cond:
            mark = len(self.lines)
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return mark

    def expect(self, text: str, since: int = 0, timeout_s: float = 30.0) -> str:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for line in self.lines[since:]:
                    if text in line:
                        return line
                left = deadline - time.monotonic()
                if left <= 0:
                    tail = "\n".join(self.lines[-30:])
                    raise AssertionError(f"MAVProxy never printed {text!r}; last lines:\n{tail}")
                self._cond.wait(left)

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.terminate()
                try:
                    self.proc.wait(5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
        self._reader.join(5)
        for pipe in (self.proc.stdin, self.proc.stdout):
            if pipe is not None:
                pipe.close()


def write_wpl(path: Path, rows: list[tuple[float, ...]]) -> None:
    """A QGC WPL 110 file whose line 0 is home, as ArduPilot-style tools (and the planner)
    write it: rows of (frame, command, lat, lon, alt[, param1, param2])."""
    lines = ["QGC WPL 110"]
    for seq, (frame, cmd, lat, lon, alt, *p) in enumerate(rows):
        p1, p2 = (*p, 0, 0)[:2]
        lines.append("\t".join(str(v) for v in (
            seq, int(seq == 0), int(frame), int(cmd), p1, p2, 0, 0, f"{lat:.7f}", f"{lon:.7f}",
            f"{alt:.6f}", 1,
        )))  # fmt: skip
    path.write_text("\n".join(lines) + "\n")


def visits(track: list, east: float, north: float, within_m: float = 0.3) -> int:
    """How many separate times the SITL track came within ``within_m`` of a point."""
    near = [math.hypot(s.x_m - east, s.y_m - north) < within_m for s in track]
    return sum(1 for k, here in enumerate(near) if here and (k == 0 or not near[k - 1]))


def read_wpl(path: Path) -> list[list[float]]:
    rows = [line.split("\t") for line in path.read_text().splitlines()[1:] if line.strip()]
    return [[float(v) for v in row] for row in rows]


def test_mavproxy_loads_lists_flies_mission_takes_off_and_returns(
    tmp_path: Path, loopback: LoopbackBlock
) -> None:
    clock = sim_clock(20.0)
    lat, lon, _ = enu_to_geo(HOME, 2.0, 1.0, 0.0)
    lat_b, lon_b, _ = enu_to_geo(HOME, 2.0, 0.0, 0.0)
    mission = tmp_path / "mission.waypoints"
    write_wpl(mission, [
        (0, 16, HOME.lat_deg, HOME.lon_deg, HOME.alt_m),  # home line
        (3, 22, 0.0, 0.0, 1.5),
        (3, 16, lat, lon, 1.5),
        (3, 16, lat_b, lon_b, 1.5),
        (2, 177, 0.0, 0.0, 0.0, 2, 1),  # DO_JUMP back to seq 2 (the file's numbering), once
        (2, 20, 0.0, 0.0, 0.0),
    ])  # fmt: skip
    # MAVProxy's own fence and rally files: "lat lon" lines (return point, the vertices,
    # the closing point) and "RALLY lat lon alt break_alt land_dir flags" lines.
    corners = [enu_to_geo(HOME, e, n, 0.0)[:2] for e, n in ((-4, -4), (4, -4), (4, 4), (-4, 4))]
    fence = tmp_path / "fence.txt"
    points = [(HOME.lat_deg, HOME.lon_deg), *corners, corners[0]]
    fence.write_text("".join(f"{a:.7f} {b:.7f}\n" for a, b in points))
    rally_lat, rally_lon, _ = enu_to_geo(HOME, -3.0, -3.0, 0.0)
    rally = tmp_path / "rally.txt"
    rally.write_text(f"RALLY {rally_lat:.7f} {rally_lon:.7f} 1.5 0 0 0\n")
    with (
        sitl_rig.sitl(clock, loopback.ip(11), n=2) as (tp, swarm),
        sitl_rig.bridge_over(clock, tp, swarm, ["udpin:127.0.0.1:0"]) as bridge,
    ):
        assert bridge.wait_for(lambda b: all(v.link_ok for v in b.vehicles), 10)
        address = bridge.links[0].address
        assert address is not None
        host, port = address
        mp = MavProxy(f"udpout:{host}:{port}", tmp_path)
        try:
            mp.expect("Detected vehicle 1:1")
            mp.expect("Detected vehicle 2:1")
            # Integers travel bytewise (PX4): MAVProxy shows 10, and its set of 15 takes.
            mark = mp.send("param fetch BAT_RESERVE_PCT")
            shown = mp.expect("BAT_RESERVE_PCT = ", mark)
            assert shown.split("=")[-1].strip() == "10"  # C-cast showed 1092616192
            mark = mp.send("param set BAT_RESERVE_PCT 15")
            assert bridge.wait_for(lambda b: b.vehicle(1).table["BAT_RESERVE_PCT"] == 15, 10)
            # MAVProxy's fence and rally modules, headless: both stored, and listed back.
            mark = mp.send(f"fence load {fence.name}")
            mp.expect("Got MISSION_ACK: TYPE_FENCE: ACCEPTED", mark)
            mark = mp.send(f"rally load {rally.name}")
            mp.expect("Got MISSION_ACK: TYPE_RALLY: ACCEPTED", mark)
            with bridge.lock:
                zones = bridge.vehicle(1).mission.fence.zones
                rally_points = bridge.vehicle(1).mission.rally
            (zone,) = zones
            assert isinstance(zone, Polygon) and zone.inclusion and len(zone.vertices) == 4
            assert rally_points[0] == pytest.approx((-3.0, -3.0), abs=0.01)
            mark = mp.send("fence list")
            mp.expect("Saved 5 fence items", mark)  # the return point and 4 vertices
            mark = mp.send(f"wp load {mission.name}")
            mp.expect("Got MISSION_ACK: TYPE_MISSION: ACCEPTED", mark)
            mark = mp.send("wp list")
            mp.expect("Saved 6 waypoints", mark)
            # The console listing (command frame lat lon alt) is the downloaded items at
            # full precision; way.txt is the same rounded to MAVProxy's 6 decimals.
            start = mp.lines.index(mp.expect("Requesting 6 waypoints", mark))
            listed = [line.split()[:5] for line in mp.lines[start + 1 : start + 7]]
            sent = read_wpl(mission)
            assert [[float(v) for v in row] for row in listed] == [
                [row[3], row[2], row[8], row[9], row[10]] for row in sent
            ]
            for got, want in zip(read_wpl(tmp_path / "way.txt"), sent, strict=True):
                assert got == pytest.approx(want, abs=1e-6)
            mark = mp.send("long DO_SET_MODE 1 4 4")
            mp.expect("Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", mark)
            mark = mp.send("arm throttle")
            mp.expect("Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", mark)
            mp.expect("Mission complete", mark, timeout_s=40)
            drone = swarm.drones[0]
            assert bridge.wait_for(lambda b: not b.vehicle(1).armed, 20)
            track = [s for s in drone.trace if s.flying]
            # DO_JUMP flew the two waypoints twice; the return went home (2 m), not to
            # the rally point (5.8 m), the nearer of the two; all inside the fence.
            assert visits(track, 2.0, 1.0) == 2 and visits(track, 2.0, 0.0) == 2
            assert all(abs(s.x_m) < 4.0 and abs(s.y_m) < 4.0 for s in drone.trace)
            pose = drone.model.pose
            assert not drone.model.flying and math.hypot(pose.x_m, pose.y_m) < 0.3

            mark = mp.send("arm throttle")
            mp.expect("Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", mark)
            mark = mp.send("takeoff 2")
            mp.expect("Got COMMAND_ACK: NAV_TAKEOFF: ACCEPTED", mark)
            assert swarm.wait_for(
                lambda: drone.model.flying and abs(drone.model.pose.height_m - 2.0) < 0.2, 20
            )
            mark = mp.send("long NAV_RETURN_TO_LAUNCH")
            mp.expect("Got COMMAND_ACK: NAV_RETURN_TO_LAUNCH: ACCEPTED", mark)
            assert bridge.wait_for(lambda b: not b.vehicle(1).armed, 30)
            pose = drone.model.pose
            assert not drone.model.flying and math.hypot(pose.x_m, pose.y_m) < 0.3
            assert len(drone.record.motions("takeoff")) == 2
        finally:
            mp.close()
        assert bridge.errors == 0, bridge.last_error
