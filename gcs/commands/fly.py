"""`skylamp fly FLIGHT_TXT`: run a flight text over the Tello SDK (real drones or ``--sim N``)."""

from __future__ import annotations

import argparse
import time
from contextlib import ExitStack
from pathlib import Path

from rich.console import Console

from bridge.discovery import candidate_range, local_ipv4_interfaces, subnets_24
from bridge.transport import TelloTransport
from gcs import argtypes
from gcs.tello.flight_text import load_flight_text
from gcs.tello.flightlog import FlightLog
from gcs.tello.runner import LOST_POLICIES, FlightRunner
from gcs.views.dashboard import Dashboard
from planner.clock import WallClock, sim_clock
from planner.errors import SkylampError
from planner.tello import COMMAND_PORT, STATE_PORT

STOPPABLE = True
HELP = "fly a flight text (DJI swarm grammar) over the Tello SDK; --sim N flies SITL drones"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("flight_txt", metavar="FLIGHT_TXT", help="the flight text to run")
    parser.add_argument(
        "--sim", type=argtypes.count(1, 100), metavar="N", help="fly N in-process SITL drones"
    )
    parser.add_argument("--log", metavar="DIR", help="run folder for the logs (default runs/fly-…)")
    parser.add_argument(
        "--force",
        action="store_true",
        help="write into a --log folder that already holds a flight log",
    )
    parser.add_argument(
        "--speed", type=argtypes.speed, help="SITL clock speed (with --sim; default 10)"
    )
    parser.add_argument("--on-lost", choices=LOST_POLICIES, default="continue",
                        help="a drone stops answering: the others go on, or all land")  # fmt: skip
    parser.add_argument("--drone", action="append", default=[], metavar="IP[:PORT]",
                        help="address to scan (repeatable; default: the local /24s)")  # fmt: skip
    parser.add_argument("--local-ip", default=None, help="address to bind (default: all; "
                        "127.0.0.1 with --sim)")  # fmt: skip
    parser.add_argument("--command-port", type=argtypes.port, default=None,
                        help="local command port "
                        "(default 8889; OS-assigned with --sim)")  # fmt: skip
    parser.add_argument("--state-port", type=argtypes.port, default=None,
                        help="local state port "
                        "(default 8890; OS-assigned with --sim)")  # fmt: skip
    parser.add_argument(
        "--loss", type=argtypes.fraction, default=0.0, help="SITL datagram loss each way"
    )
    parser.add_argument("--seed", type=int, default=0, help="SITL seed (serials, faults)")
    parser.add_argument("--battery", default=None, metavar="PCT[,PCT...]",
                        help="SITL starting battery, one for all or one per drone")  # fmt: skip
    parser.add_argument("--plain", action="store_true", help="log lines instead of the live view")
    parser.add_argument(
        "--scan-timeout", type=argtypes.positive_seconds, default=15.0, help="seconds for `scan N`"
    )


def _addresses(values: list[str]) -> list[tuple[str, int]]:
    out = []
    for v in values:
        ip, _, port = v.partition(":")
        try:
            out.append((ip, int(port) if port else COMMAND_PORT))
        except ValueError:
            raise SkylampError(f"--drone: {v!r} is not IP[:PORT]") from None
    return out


def run(args: argparse.Namespace) -> int:
    flight = load_flight_text(args.flight_txt)  # parsed completely before anything flies
    console = Console(stderr=True)
    if args.speed is not None and not args.sim:
        raise SkylampError("--speed applies to --sim only (real drones fly in real time)")
    if args.sim is not None and args.sim < 1:
        raise SkylampError(f"--sim: need at least 1 drone, got {args.sim}")
    run_dir = Path(args.log or f"runs/fly-{time.strftime('%Y%m%d-%H%M%S')}")
    if (run_dir / "flight.jsonl").exists() and not args.force:
        raise SkylampError(f"--log {run_dir}: already holds a flight log; --force to add to it")
    with ExitStack() as stack:
        if args.sim:
            from sim.faults import FaultPlan
            from sim.swarm import Swarm, SwarmConfig

            clock = sim_clock(args.speed or 10.0)
            tp = stack.enter_context(
                TelloTransport(args.local_ip or "127.0.0.1", args.command_port or 0,
                               args.state_port or 0, clock=clock)
            )  # fmt: skip
            battery = tuple(float(v) for v in args.battery.split(",")) if args.battery else None
            faults = FaultPlan.lossy(args.loss, args.seed) if args.loss else None
            swarm = stack.enter_context(
                Swarm.start(
                    SwarmConfig(n=args.sim, port=0, state_port=tp.state_port, seed=args.seed,
                                battery_pct=battery, faults=faults),
                    clock=clock,
                )
            )  # fmt: skip
            candidates = [d.address for d in swarm.drones]
            for d in swarm.drones:
                console.print(f"SITL drone {d.index + 1}: {d.serial} at {d.address[0]}:"
                              f"{d.address[1]}")  # fmt: skip
        else:
            tp = stack.enter_context(
                TelloTransport(args.local_ip or "", args.command_port or COMMAND_PORT,
                               args.state_port or STATE_PORT, clock=WallClock())
            )  # fmt: skip
            candidates = _addresses(args.drone) or [
                a
                for host in subnets_24(local_ipv4_interfaces())
                for a in candidate_range(host, 1, COMMAND_PORT)
            ]
        log = stack.enter_context(FlightLog(run_dir, tp.clock.now()))
        runner = FlightRunner(
            flight, tp, candidates, log=log, on_lost=args.on_lost, sim_bind=bool(args.sim),
            scan_timeout_s=args.scan_timeout, stop=args.stop,
        )  # fmt: skip
        with Dashboard(lambda: runner.frame(f"skylamp fly {flight.source}"),
                       plain=True if args.plain else None):  # fmt: skip
            result = runner.run()
    console.print(
        f"flight {'interrupted' if result.interrupted else 'done'} in {result.duration_s:.1f} s:"
        f" {result.commands} commands, {result.errors} errors"
        + (f", lost {list(result.lost)}" if result.lost else "")
        + (
            f", landed on low battery {list(result.battery_landed)}"
            if result.battery_landed
            else ""
        )
        + (f", failed {list(result.failed)}" if result.failed else "")
    )
    console.print(f"log: {log.path}  (DJI text log: {log.dji_path})")
    return result.exit_code
