"""Benchmark the flight-text runner: overhead per command and the parallel speed-up.

    python bench/runner.py [--drones 10] [--moves 50] [--speed 20]

Flies N SITL drones (in-process, loopback, OS-assigned ports) through a text where every drone
gets M short moves (``up 20`` / ``down 20``, 0.7 s each in the SITL's model), twice:

* **parallel**: the moves interleaved across drones (``1>up 20``, ``2>up 20``, …), as a
  flight text from ``skylamp plan`` is;
* **sequential**: the same moves drone after drone (``sync`` between drones).

Reported from the SITL's own record (its clock is the shared one):

* *runner overhead per command*: for consecutive moves of one drone, the time from the SITL
  sending a move's reply to it receiving the next move — reply transit, matcher, runner
  callback, next send — i.e. wall time beyond the SITL's modelled durations (converted to
  wall milliseconds by the clock speed). Target < 5 ms.
* *parallel speed-up*: sequential move phase over parallel move phase; and the parallel move
  phase against the slowest drone's own move phase in the sequential run. Target: within 10 %.
* *framed vs plain*: the parallel flight again on plain firmware (``TELLO``: no "Re" framing),
  so the same overhead is measured under the plain-firmware rules (``docs/tello-link.md``):
  the first flights are framed (``RMTT``: every command in four copies, matched by index);
  on plain firmware a motion waits until the drone has been still longer than the largest
  reply delay seen (at least 1 s), which shows as overhead per command.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bridge.transport import TelloTransport  # noqa: E402
from gcs.tello.flight_text import parse_flight_text  # noqa: E402
from gcs.tello.runner import FlightRunner  # noqa: E402
from planner.clock import ScaledClock  # noqa: E402
from sim.swarm import Swarm, SwarmConfig  # noqa: E402

MOVES = ("up 20", "down 20")


def _header(n: int) -> list[str]:
    return [f"scan {n}", "correct_ip", *(f"{k}=SERIAL_UAV{k}" for k in range(1, n + 1)),
            "*>takeoff", "sync 60"]  # fmt: skip


def parallel_text(n: int, m: int) -> str:
    lines = _header(n)
    for i in range(m):
        lines += [f"{k}>{MOVES[i % 2]}" for k in range(1, n + 1)]
    return "\n".join([*lines, "sync 600", "*>land"]) + "\n"


def sequential_text(n: int, m: int) -> str:
    lines = _header(n)
    for k in range(1, n + 1):
        lines += [f"{k}>{MOVES[i % 2]}" for i in range(m)]
        lines.append("sync 600")
    return "\n".join([*lines, "*>land"]) + "\n"


def fly(
    text: str, n: int, speed: float, first_ip: str, hardware: str = "RMTT"
) -> tuple[list, float]:
    clock = ScaledClock(speed)
    with TelloTransport("127.0.0.1", 0, 0, clock=clock) as tp:
        cfg = SwarmConfig(n=n, first_ip=first_ip, port=0, state_port=tp.state_port, seed=1,
                          hardware=hardware)  # fmt: skip
        with Swarm.start(cfg, clock=clock) as swarm:
            runner = FlightRunner(
                parse_flight_text(text), tp, [d.address for d in swarm.drones], sim_bind=True
            )
            t0 = time.perf_counter()
            result = runner.run()
            wall = time.perf_counter() - t0
            if result.exit_code != 0:
                raise SystemExit(f"flight failed: {result}")
            return [d.record for d in swarm.drones], wall


def move_records(record: object) -> list:
    return [c for c in record if c.executed and c.text in MOVES]  # type: ignore[attr-defined]


def gaps_s(records: list) -> list[float]:
    """Reply-to-next-command gaps (simulated s) between one drone's consecutive moves."""
    out = []
    for rec in records:
        moves = move_records(rec)
        for a, b in zip(moves, moves[1:], strict=False):
            if a.reply_s is not None:
                out.append(b.time_s - a.reply_s)
    return out


def phase_s(records: list) -> float:
    """From the first move received by any drone to the last move's reply."""
    moves = [c for rec in records for c in move_records(rec)]
    return max(c.reply_s for c in moves) - min(c.time_s for c in moves)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", type=int, default=10)
    ap.add_argument("--moves", type=int, default=50)
    ap.add_argument("--speed", type=float, default=20.0)
    args = ap.parse_args()
    n, m, speed = args.drones, args.moves, args.speed

    par_records, par_wall = fly(parallel_text(n, m), n, speed, "127.0.9.11")
    seq_records, seq_wall = fly(sequential_text(n, m), n, speed, "127.0.9.111")
    plain_records, plain_wall = fly(parallel_text(n, m), n, speed, "127.0.9.161", "TELLO")
    plain_gaps = gaps_s(plain_records)

    par_gaps = gaps_s(par_records)
    seq_gaps = gaps_s(seq_records)
    modelled = [c.reply_s - c.time_s for rec in par_records for c in move_records(rec)]
    par_phase = phase_s(par_records)
    seq_phase = phase_s(seq_records)
    singles = [phase_s([rec]) for rec in seq_records]
    slowest = max(singles)

    def ms(sim_s: float) -> float:
        return 1000.0 * sim_s / speed

    print(f"runner benchmark: {n} SITL drones x {m} moves ({', '.join(MOVES)}), speed {speed:g}")
    print(f"  modelled move duration       {statistics.mean(modelled):.3f} s simulated")
    print(
        f"  overhead/command, parallel   mean {ms(statistics.mean(par_gaps)):.2f} ms wall, "
        f"median {ms(statistics.median(par_gaps)):.2f}, "
        f"p95 {ms(sorted(par_gaps)[int(0.95 * len(par_gaps))]):.2f} ({len(par_gaps)} gaps)"
    )
    print(
        f"  overhead/command, one drone  mean {ms(statistics.mean(seq_gaps)):.2f} ms wall, "
        f"median {ms(statistics.median(seq_gaps)):.2f}"
    )
    print(f"  move phase parallel          {par_phase:.2f} s sim = {par_phase / speed:.2f} s wall")
    print(f"  move phase sequential        {seq_phase:.2f} s sim = {seq_phase / speed:.2f} s wall")
    print(f"  slowest single drone         {slowest:.2f} s sim")
    print(f"  speed-up (sequential/parallel) {seq_phase / par_phase:.2f}x (ideal {n}x)")
    print(f"  parallel vs slowest single   {100.0 * (par_phase / slowest - 1.0):+.1f} % "
          f"(target within +10 %)")  # fmt: skip
    print(f"  whole runs (wall)            parallel {par_wall:.2f} s, sequential {seq_wall:.2f} s")
    print('  framed (RMTT, "Re" x4) vs plain firmware (TELLO), parallel flight:')
    runs = (("framed", par_gaps, par_records, par_wall),
            ("plain ", plain_gaps, plain_records, plain_wall))  # fmt: skip
    for name, gaps, records, wall in runs:
        p95 = sorted(gaps)[int(0.95 * len(gaps))]
        print(f"    {name} overhead/command mean {ms(statistics.mean(gaps)):.2f} ms wall "
              f"({statistics.mean(gaps):.3f} s sim), median {ms(statistics.median(gaps)):.2f}, "
              f"p95 {ms(p95):.2f}; move phase {phase_s(records):.2f} s sim, run {wall:.2f} s "
              "wall")  # fmt: skip


if __name__ == "__main__":
    main()
