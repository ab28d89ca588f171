"""Endurance: 10 SITL Tellos at 20x behind ``skylamp bridge``, a pymavlink station flying missions.

    python bench/sim_endurance.py [--minutes 10] [--drones 10] [--speed 20]

Three processes, as a user runs them: the SITL swarm (the :mod:`sim.swarm` API in a child
process, so that its faults can be counted from its own record), ``skylamp bridge`` (the CLI,
a subprocess) and this process, a single-threaded pymavlink ground station. The station keeps
every vehicle busy: upload a mission (takeoff 1.2 m, lamp on, a waypoint, a 20 s lit hover,
RTL), arm, MISSION_START, wait until it has landed and disarmed, pause, again. Reported:

- SITL faults (drones whose model faulted: issue 18's failure mode) and whether the SITL and
  bridge processes are still alive at the end; the SITL's loop error, if it died;
- RSS (MiB) and thread counts of the SITL and bridge processes at start and end (``/proc``);
- missions completed / failed per vehicle, and station-side timeouts; takeoffs the SITL's
  own record shows, and how many record entries it holds (they grow with the run).

The SITL batteries are 20x the Tello's (``--battery-scale``): at 20x a 10-minute run is 200
simulated minutes, more than any Tello battery (or its 2 W idle draw) lasts, and this measures
the software's endurance, not the pack's. Everything else is the stock model.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import multiprocessing
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path

# Run as `python bench/sim_endurance.py`: drop this folder from the path (bench/sim.py and
# bench/bridge.py would shadow the packages).
_HERE = str(Path(__file__).resolve().parent)
sys.path[:] = [p for p in sys.path if str(Path(p or ".").resolve()) != _HERE]

from pymavlink import mavutil  # noqa: E402

from bridge.mavlink_dialect import mavlink as m  # noqa: E402
from planner.geo import Origin, enu_to_geo  # noqa: E402

HOME = Origin(39.9929, 116.3964, 45.0)
FIRST_IP = "127.0.230.11"
STEP_TIMEOUT_WALL_S = 20.0  # one upload/arm/start exchange
FLIGHT_TIMEOUT_SIM_S = 240.0  # a mission that has not landed by then is counted failed


def proc_status(pid: int) -> tuple[float, int]:
    """(RSS MiB, threads) of a process, from /proc."""
    rss_kb = threads = 0
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            rss_kb = int(line.split()[1])
        elif line.startswith("Threads:"):
            threads = int(line.split()[1])
    return rss_kb / 1024.0, threads


def _sitl_child(conn: Connection, n: int, speed: float, scale: float, state_port: int) -> None:
    from planner.energy import TELLO_TT
    from sim.swarm import Swarm, SwarmConfig

    energy = dataclasses.replace(TELLO_TT, battery_j=TELLO_TT.battery_j * scale)
    cfg = SwarmConfig(
        n=n, first_ip=FIRST_IP, port=0, state_port=state_port, speed=speed, seed=18,
        energy=energy, trace_limit=6000,
    )  # fmt: skip
    with Swarm.start(cfg) as swarm:
        conn.send([d.address for d in swarm.drones])
        conn.recv()  # the end
        faults = [(d.index, d.record.fault) for d in swarm.faulted()]
        error = repr(swarm.error) if swarm.error is not None else None
        flown = [len(d.record.motions("takeoff")) for d in swarm.drones]  # the SITL's truth
        records = sum(len(d.record.commands) + len(d.record.replies) for d in swarm.drones)
        conn.send((faults, error, swarm.clock.now(), flown, records))


class Step(enum.Enum):
    IDLE = "idle"
    UPLOAD = "upload"
    ARM = "arm"
    START = "start"
    FLYING = "flying"


@dataclass
class Vehicle:
    sysid: int
    step: Step = Step.IDLE
    next_at: float = 0.0  # wall time to start the next mission
    since: float = 0.0  # wall time the current step began
    items: list[m.MAVLink_mission_item_int_message] = field(default_factory=list)
    armed_seen: bool = False
    done: int = 0
    failed: int = 0
    reasons: list[str] = field(default_factory=list)


def mission(sysid: int) -> list[m.MAVLink_mission_item_int_message]:
    east, north = 1.0 + 0.3 * sysid, 2.0
    lat, lon, _ = enu_to_geo(HOME, east, north, 0.0)
    rel = m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    def item(seq: int, cmd: int, x: float = 0.0, y: float = 0.0, z: float = 1.2,
             p1: float = 0.0, p2: float = 0.0) -> m.MAVLink_mission_item_int_message:  # fmt: skip
        return m.MAVLink_mission_item_int_message(
            sysid, 1, seq, rel, cmd, int(seq == 0), 1, p1, p2, 0.0, float("nan"),
            round(x * 1e7), round(y * 1e7), z, 0)  # fmt: skip

    return [
        item(0, m.MAV_CMD_NAV_TAKEOFF),
        item(1, m.MAV_CMD_DO_SET_RELAY, p1=0, p2=1),
        item(2, m.MAV_CMD_NAV_WAYPOINT, lat, lon),
        item(3, m.MAV_CMD_NAV_LOITER_TIME, lat, lon, p1=20.0),
        item(4, m.MAV_CMD_NAV_RETURN_TO_LAUNCH),
    ]


class Station:
    """The single-threaded ground station: every vehicle's mission loop on one socket."""

    def __init__(self, n: int, speed: float, pause_sim_s: float) -> None:
        self.conn = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0", source_system=255, source_component=190
        )
        self.speed = speed
        self.pause_wall_s = pause_sim_s / speed
        self.vehicles = {k: Vehicle(k, next_at=time.monotonic() + 0.2 * k) for k in range(1, n + 1)}
        self.heard: set[int] = set()
        self._beat = 0.0

    @property
    def url_for_bridge(self) -> str:
        host, port = self.conn.port.getsockname()[:2]
        return f"udpout:{host}:{port}"

    def run(self, until: float) -> None:
        while time.monotonic() < until:
            now = time.monotonic()
            if now - self._beat >= 1.0:
                self._beat = now
                self.conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            for v in self.vehicles.values():
                self._poll(v, now)
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            while msg is not None:
                self._on(msg)
                msg = self.conn.recv_match(blocking=False)

    def _poll(self, v: Vehicle, now: float) -> None:
        if v.step is Step.IDLE and v.sysid in self.heard and now >= v.next_at:
            v.items = mission(v.sysid)
            self._enter(v, Step.UPLOAD, now)
            self.conn.mav.mission_count_send(v.sysid, 1, len(v.items), 0)
            return
        limit = FLIGHT_TIMEOUT_SIM_S / self.speed if v.step is Step.FLYING else STEP_TIMEOUT_WALL_S
        if v.step is not Step.IDLE and now - v.since > limit:
            self._fail(v, f"timeout in {v.step.value}", now)

    def _enter(self, v: Vehicle, step: Step, now: float) -> None:
        v.step, v.since = step, now

    def _fail(self, v: Vehicle, why: str, now: float) -> None:
        v.failed += 1
        v.reasons.append(why)
        self.conn.mav.command_long_send(
            v.sysid, 1, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0
        )
        self._enter(v, Step.IDLE, now)
        v.next_at = now + self.pause_wall_s

    def _on(self, msg: m.MAVLink_message) -> None:
        kind = msg.get_type()
        v = self.vehicles.get(msg.get_srcSystem())
        if v is None:
            return
        now = time.monotonic()
        if kind == "HEARTBEAT":
            self.heard.add(v.sysid)
            armed = bool(msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
            if v.step is Step.FLYING:
                if armed:
                    v.armed_seen = True
                elif v.armed_seen and now - v.since > 2.0:
                    v.done += 1
                    self._enter(v, Step.IDLE, now)
                    v.next_at = now + self.pause_wall_s
        elif kind == "MISSION_REQUEST_INT" and v.step is Step.UPLOAD:
            it = v.items[msg.seq]
            self.conn.mav.send(it)
        elif kind == "MISSION_ACK" and v.step is Step.UPLOAD:
            if msg.type != m.MAV_MISSION_ACCEPTED:
                self._fail(v, f"mission refused {msg.type}", now)
                return
            self._enter(v, Step.ARM, now)
            self.conn.mav.command_long_send(
                v.sysid, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )
        elif kind == "COMMAND_ACK" and v.step in (Step.ARM, Step.START):
            if msg.result != m.MAV_RESULT_ACCEPTED:
                self._fail(v, f"command {msg.command} result {msg.result}", now)
                return
            if v.step is Step.ARM and msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
                self._enter(v, Step.START, now)
                self.conn.mav.command_long_send(
                    v.sysid, 1, m.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0
                )
            elif v.step is Step.START and msg.command == m.MAV_CMD_MISSION_START:
                v.armed_seen = False
                self._enter(v, Step.FLYING, now)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="wall minutes (10)")
    parser.add_argument("--drones", type=int, default=10)
    parser.add_argument("--speed", type=float, default=20.0)
    parser.add_argument("--pause", type=float, default=30.0, help="sim s on the ground between")
    parser.add_argument("--battery-scale", type=float, default=20.0)
    args = parser.parse_args()

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        state_port = probe.getsockname()[1]
    ctx = multiprocessing.get_context("spawn")
    ours, theirs = ctx.Pipe()
    sitl = ctx.Process(
        target=_sitl_child, args=(theirs, args.drones, args.speed, args.battery_scale, state_port)
    )
    sitl.start()
    addrs = [tuple(a) for a in ours.recv()]
    assert sitl.pid is not None
    station = Station(args.drones, args.speed, args.pause)
    cmd = [sys.executable, "-m", "gcs.cli", "bridge", "--speed", str(args.speed),
           "--state-port", str(state_port), "--mavlink", station.url_for_bridge,
           "--home", f"{HOME.lat_deg},{HOME.lon_deg},{HOME.alt_m}"]  # fmt: skip
    for ip, port in addrs:
        cmd += ["--tello", f"{ip}:{port}"]
    bridge = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    try:
        station.run(t0 + 15.0)  # every vehicle heard, the first missions under way
        start = {"sitl": proc_status(sitl.pid), "bridge": proc_status(bridge.pid)}
        station.run(t0 + args.minutes * 60.0)
        end = {"sitl": proc_status(sitl.pid), "bridge": proc_status(bridge.pid)}
        alive = {"sitl": sitl.is_alive(), "bridge": bridge.poll() is None}
        ours.send("end")
        faults, error, sim_now, flown, records = ours.recv()
    finally:
        bridge.terminate()
        try:
            _, bridge_err = bridge.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            bridge.kill()
            _, bridge_err = bridge.communicate()
        sitl.join(timeout=20)
        if sitl.is_alive():
            sitl.kill()
    wall = time.monotonic() - t0
    done = sum(v.done for v in station.vehicles.values())
    failed = sum(v.failed for v in station.vehicles.values())
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"endurance: {args.drones} drones at {args.speed:g}x behind skylamp bridge, "
          f"{wall / 60:.1f} min wall = {sim_now / 60:.0f} simulated min; "
          f"{os.cpu_count()} cores, load {load}")  # fmt: skip
    print(f"SITL faults: {len(faults)} {faults if faults else ''}; SITL loop error: {error}")
    print(f"alive at the end: SITL {alive['sitl']}, bridge {alive['bridge']}")
    for name in ("sitl", "bridge"):
        (r0, t0_), (r1, t1) = start[name], end[name]
        print(f"{name:>6}: RSS {r0:.1f} -> {r1:.1f} MiB, threads {t0_} -> {t1}")
    print(f"missions: {done} completed, {failed} failed (station's view); takeoffs the SITL "
          f"flew: {sum(flown)}; SITL record entries (commands + replies): {records}")  # fmt: skip
    for v in station.vehicles.values():
        why = f" ({'; '.join(sorted(set(v.reasons)))})" if v.reasons else ""
        print(f"  vehicle {v.sysid:>2}: {v.done} done, {v.failed} failed{why}")
    tail = [ln for ln in (bridge_err or "").splitlines() if ln.strip()][-5:]
    if tail:
        print("bridge stderr (last lines):", *tail, sep="\n  ")
    return 0 if not faults and error is None and all(alive.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
