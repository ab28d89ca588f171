"""Lockstep benchmark: the regression suite's simulated seconds per wall second, deterministic
(one thread, virtual clock) against realtime (threads, loopback sockets, scaled clock), and
the fuzz scene's cost per seed.

Run: ``python bench/lockstep.py [--quick] [--no-realtime] [--seeds N] [--profiles a,b]
[--state-path]``.
Every figure comes from this one run on this machine; the baselines are measured in the same
run (issue 9 quotes 25x for the realtime path).

1. **Suite** (``tests/regress``): each case flown on the lockstep path, then on the realtime
   path. Simulated seconds are the run's own clock (the last event's ``t_s``); wall is the
   whole case (planning, flight, verdict, run folder); CPU is this process's CPU time (the
   lockstep path is one thread, so CPU seconds are seconds of one core). Target: >= 200x.
2. **Fuzz scene** (``gcs/fuzz/scenes/three-stations.json``, 5 minutes, three stations,
   reliefs, 13 drones): N seeds of each fault profile (``default`` and ``harsh``) on the
   lockstep path, CPU per seed and the projection for 1,000 seeds on 2 cores (target: under
   10 minutes, so at most 1.2 CPU s a seed). Its baseline, from the same run: what one seed
   puts on the wire (state packets, MAVLink messages, counted in one extra untimed run) and
   what pymavlink alone costs to pack and parse those messages here (timed on this machine).
3. **State path** (``--state-path``, alone): CPU µs per 10 Hz state packet through the SITL,
   the network and the transport (13 drones, 7 hovering lit), against the string alone.
``--quick`` runs three suite cases and two seeds. On a machine shared with other work the
wall figures move with the load; the CPU figures (one thread: seconds of one core) much less.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path[0] = str(Path(__file__).resolve().parents[1])

from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from gcs.sitl.regress import load_suite, run_case  # noqa: E402

SUITE = Path(__file__).resolve().parents[1] / "tests" / "regress"
QUICK = ("dense-one-station", "loss-10pct", "relief-measured-battery")
FUZZ_SCENE = Path(__file__).resolve().parents[1] / "gcs" / "fuzz" / "scenes" / "three-stations.json"


def _sim_s(run_dir: str | None) -> float:
    """The run's simulated seconds: the last event's clock stamp."""
    if run_dir is None:
        return 0.0
    lines = (Path(run_dir) / "events.jsonl").read_text(encoding="utf-8").splitlines()
    return float(json.loads(lines[-1])["t_s"]) if lines else 0.0


def suite_rows(names: tuple[str, ...] | None, realtime: bool, tmp: Path) -> list[dict[str, Any]]:
    rows = []
    for case in load_suite(SUITE):
        if names is not None and case.name not in names:
            continue
        wall0, cpu0 = time.perf_counter(), time.process_time()
        r = run_case(case, tmp / ("rt" if realtime else "ls"), realtime=realtime)
        rows.append(
            {
                "case": case.name,
                "passed": r.passed,
                "sim_s": _sim_s(r.run_dir),
                "wall_s": time.perf_counter() - wall0,
                "cpu_s": time.process_time() - cpu0,
            }
        )
    return rows


def fuzz_rows(seeds: int, profile: str) -> list[dict[str, Any]]:
    from gcs.fuzz.engine import load_scene, run_seed

    scene = load_scene(FUZZ_SCENE)
    rows = []
    for seed in range(seeds):
        wall0, cpu0 = time.perf_counter(), time.process_time()
        r = run_seed(scene, seed, profile)
        rows.append(
            {
                "seed": seed,
                "passed": r.passed,
                "sim_s": r.sim_s,
                "wall_s": time.perf_counter() - wall0,
                "cpu_s": time.process_time() - cpu0,
            }
        )
    return rows


def wire_counts(profile: str) -> dict[str, int]:
    """State packets the transport took in and MAVLink messages the station parsed in one
    untimed seed (counted by wrapping the two entry points for this run only)."""
    from bridge.transport import TransportCore
    from gcs.fuzz.engine import load_scene, run_seed
    from gcs.sitl.lockstep import GcsEndpointConn

    counts = {"state": 0, "mavlink": 0}
    on_state, recv_msg = TransportCore._on_state, GcsEndpointConn.recv_msg

    def counted_state(self: Any, data: bytes, src: Any) -> None:
        counts["state"] += 1
        on_state(self, data, src)

    def counted_msg(self: Any) -> Any:
        msg = recv_msg(self)
        counts["mavlink"] += msg is not None
        return msg

    TransportCore._on_state = counted_state  # type: ignore[method-assign]
    GcsEndpointConn.recv_msg = counted_msg  # type: ignore[method-assign]
    try:
        run_seed(load_scene(FUZZ_SCENE), 0, profile)
    finally:
        TransportCore._on_state = on_state  # type: ignore[method-assign]
        GcsEndpointConn.recv_msg = recv_msg  # type: ignore[method-assign]
    return counts


def pymavlink_us() -> float:
    """CPU µs pymavlink takes here to pack one telemetry message and parse it back."""
    from bridge.mavlink_dialect import mavlink

    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = mavlink.MAVLink_global_position_int_message(1000, 399929000, 1163964000, 45000,
                                                      1000, 10, 20, 30, 9000)  # fmt: skip
    n = 20_000
    cpu0 = time.process_time()
    for _ in range(n):
        dec.decode(bytearray(msg.pack(enc)))
    return (time.process_time() - cpu0) / n * 1e6


def state_path_us(duration_s: float = 120.0) -> tuple[float, float, int]:
    """CPU µs per state packet through the SITL (13 drones in SDK mode, 7 hovering lit, 6 on
    the ground), the in-memory network and the transport (parse, matcher), and, as its
    baseline, the string alone (the SITL's format and the transport's parse of one packet)."""
    from bridge.state import parse_state
    from gcs.sitl.lockstep_edges import LockstepTransport
    from sim.lockstep.clock import VirtualClock
    from sim.lockstep.loop import Lockstep
    from sim.lockstep.network import DatagramNetwork
    from sim.lockstep.sitl import LockstepSwarm
    from sim.state import StateValues, format_state
    from sim.swarm import SwarmConfig

    clock = VirtualClock(25.0, start_s=1000.0)
    net = DatagramNetwork(clock.now, seed=1)
    loop = Lockstep(clock, net)
    transport = LockstepTransport(net, clock)
    config = SwarmConfig(n=13, port=0, speed=25.0, seed=1, state_port=transport.state_port)
    swarm = LockstepSwarm(config, clock, net)
    loop.add(swarm)
    loop.add(transport)
    drones = [transport.drone(d.address) for d in swarm.drones]
    for d in drones:
        d.submit("command")
    loop.run_until(None, 3.0)
    for d in drones[:7]:
        d.submit("takeoff")
    loop.run_until(None, 10.0)
    for d in drones[:7]:
        d.submit("EXT led 255 255 255")
    sent0 = sum(d.state_sent for d in swarm.drones)
    cpu0 = time.process_time()
    loop.run_until(None, duration_s)
    cpu = time.process_time() - cpu0
    packets = sum(d.state_sent for d in swarm.drones) - sent0
    values = StateValues(0, 0, 12, 1, -2, 0, 63, 66, 120, 120, 87, 45.2, 41, 0.0, 0.0, -1000.0,
                         -1, 0, 0, 0)  # fmt: skip
    n = 20_000
    cpu1 = time.process_time()
    for k in range(n):
        parse_state(format_state(values._replace(bat=k % 100)).encode(), 0.0)
    alone = (time.process_time() - cpu1) / n * 1e6
    return cpu / packets * 1e6, alone, packets


def _total(rows: list[dict[str, Any]], key: str) -> float:
    return sum(float(r[key]) for r in rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="three suite cases, two fuzz seeds")
    ap.add_argument("--no-realtime", action="store_true", help="skip the realtime baseline")
    ap.add_argument("--seeds", type=int, default=None, help="fuzz seeds (default 5; quick 2)")
    ap.add_argument("--profiles", default="default,harsh", help="fuzz fault profiles")
    ap.add_argument("--state-path", action="store_true", help="only the state packets' path")
    args = ap.parse_args()
    if args.state_path:
        us, alone, packets = state_path_us()
        Console().print(
            f"state path: {packets:,} packets, {us:.1f} CPU µs each (SITL tick and string, "
            f"network, transport parse and matcher); baseline (same run): the string alone "
            f"(format and parse) {alone:.1f} µs"
        )
        return
    names = QUICK if args.quick else None
    seeds = args.seeds if args.seeds is not None else (2 if args.quick else 5)
    console = Console()
    with tempfile.TemporaryDirectory(prefix="skylamp-bench-lockstep-") as tmp_name:
        tmp = Path(tmp_name)
        suite_rows(("loss-10pct",), False, tmp / "warm-up")  # imports and caches, not timed
        lock = suite_rows(names, False, tmp)
        real = [] if args.no_realtime else suite_rows(names, True, tmp)
    by_case = {r["case"]: r for r in real}
    table = Table(title="regression suite: simulated s per wall s", title_justify="left")
    for col in ("case", "sim s", "lockstep wall s", "cpu s", "x wall", "realtime wall s", "x"):
        table.add_column(col, justify="left" if col == "case" else "right")
    for r in lock:
        rt = by_case.get(r["case"])
        x = r["sim_s"] / r["wall_s"] if r["wall_s"] else 0.0
        table.add_row(
            r["case"] + ("" if r["passed"] else " (FAIL)"),
            f"{r['sim_s']:.0f}",
            f"{r['wall_s']:.2f}",
            f"{r['cpu_s']:.2f}",
            f"{x:.0f}",
            "—" if rt is None else f"{rt['wall_s']:.1f}" + ("" if rt["passed"] else " (FAIL)"),
            "—" if rt is None or not rt["wall_s"] else f"{rt['sim_s'] / rt['wall_s']:.0f}",
        )
    console.print(table)
    sim, wall, cpu = _total(lock, "sim_s"), _total(lock, "wall_s"), _total(lock, "cpu_s")
    console.print(
        f"lockstep: {sum(r['passed'] for r in lock)}/{len(lock)} passed, {sim:.0f} simulated s "
        f"in {wall:.2f} wall s ({sim / wall:.0f}x wall), {cpu:.2f} CPU s of one core "
        f"({sim / cpu:.0f}x per core); target >= 200x"
    )
    if real:
        rsim, rwall = _total(real, "sim_s"), _total(real, "wall_s")
        console.print(
            f"baseline realtime (threads + sockets, same run): {sum(r['passed'] for r in real)}"
            f"/{len(real)} passed, {rsim:.0f} simulated s in {rwall:.1f} wall s "
            f"({rsim / rwall:.0f}x); lockstep is {rwall / wall:.1f}x faster in wall time"
        )
    if seeds <= 0:
        return
    for profile in args.profiles.split(","):
        fz = fuzz_rows(seeds, profile)
        cpus = [r["cpu_s"] for r in fz]
        per = statistics.mean(cpus)
        fsim = statistics.mean(r["sim_s"] for r in fz)
        console.print(
            f"fuzz scene three-stations ({profile}), {len(fz)} seeds: {fsim:.0f} "
            f"simulated s each; CPU per seed mean {per:.2f} s (min {min(cpus):.2f}, max "
            f"{max(cpus):.2f}), wall mean {statistics.mean(r['wall_s'] for r in fz):.2f} s; "
            f"1,000 seeds on 2 cores ~ {1000 * per / 2 / 60:.1f} min (target < 10 min, "
            f"<= 1.2 CPU s a seed); {sum(r['passed'] for r in fz)}/{len(fz)} seeds passed"
        )
        counts, us = wire_counts(profile), pymavlink_us()
        console.print(
            f"  baseline (same run): seed 0 puts {counts['state']:,} state packets and "
            f"{counts['mavlink']:,} MAVLink messages on the wire; pymavlink packs and parses "
            f"one in {us:.1f} CPU µs here, {counts['mavlink'] * us / 1e6:.2f} CPU s a seed "
            "for the MAVLink alone"
        )


if __name__ == "__main__":
    main()
