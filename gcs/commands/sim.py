"""`skylamp sim`: run N SITL Tellos in this process until SIGINT/SIGTERM.

Prints one line per drone, ``<serial> <ip>:<port>``, then ``ready`` (flushed, so a parent
process can wait for it), and on a signal stops every drone, closes the sockets and exits 0.
The fault flags apply to every drone; per-drone plans are in the Python API
(:class:`sim.swarm.SwarmConfig`).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import TYPE_CHECKING

from gcs import argtypes
from planner.errors import SkylampError

if TYPE_CHECKING:
    from sim.faults import FaultPlan
    from sim.field import FieldConfig

STOPPABLE = True
HELP = "run SITL Tellos on loopback (one process, all drones) until interrupted"


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a fraction 0..1, got {text}")
    return value


def _battery_list(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not a comma-separated list of numbers: {text!r}"
        ) from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--drones", type=argtypes.count(1, 200), default=1, metavar="N", help="how many (default 1)"
    )
    parser.add_argument(
        "--first-ip", default="127.0.0.11", help="first drone's loopback address (default .11)"
    )
    parser.add_argument(
        "--port",
        type=argtypes.port,
        default=8889,
        help="command port of every drone (0 = OS-assigned)",
    )
    parser.add_argument(
        "--state-port",
        type=argtypes.port,
        default=8890,
        help="port the state stream goes to (8890)",
    )
    parser.add_argument(
        "--speed", type=argtypes.speed, default=1.0, help="clock speed-up (default 1)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed for serials, spread, faults")
    parser.add_argument(
        "--battery", type=_battery_list, metavar="PCT,...", help="start battery, one or per drone"
    )
    parser.add_argument("--hardware", choices=("RMTT", "TELLO"), default="RMTT")
    parser.add_argument(
        "--spread", type=float, default=0.03, help="σ of per-drone capacity/power (0.03)"
    )
    field = parser.add_argument_group(
        "field realism (on by default, seeded by --seed; docs/sitl.md#field-realism)"
    )
    field.add_argument(
        "--exact", action="store_true", help="no realism: exact moves, no drift, VPS, heat"
    )
    field.add_argument(
        "--floor-lux", type=float, metavar="LUX", help="floor light (default: lit, VPS holds)"
    )
    field.add_argument(
        "--pad", action="append", default=[], metavar="MID,X,Y", type=argtypes.pad,
        help="a mission pad m1..m8 at local x, y metres (repeat)",
    )  # fmt: skip
    field.add_argument("--move-error", type=_fraction, metavar="F", help="± per move (0.06)")
    field.add_argument("--drift", type=float, metavar="CM_MIN", help="hover drift (5 cm/min)")
    field.add_argument("--no-heat", action="store_true", help="no idle heating on the ground")
    faults = parser.add_argument_group("faults (every drone)")
    faults.add_argument("--loss", type=_fraction, default=0.0, help="drop P in every direction")
    faults.add_argument("--drop-command", type=_fraction, help="drop P of commands in")
    faults.add_argument("--drop-reply", type=_fraction, help="drop P of replies")
    faults.add_argument("--drop-state", type=_fraction, help="drop P of state packets")
    faults.add_argument("--delay-reply", type=_fraction, default=0.0, help="delay P of replies")
    faults.add_argument(
        "--delay", type=argtypes.positive_seconds, default=0.0, metavar="S", help="by S sim seconds"
    )
    faults.add_argument("--duplicate", type=_fraction, default=0.0, help="send P of replies twice")
    faults.add_argument("--link-loss-at", type=float, metavar="S", help="go silent at sim time S")
    faults.add_argument(
        "--imu-error", type=int, metavar="K", help="k-th motion answers `error No valid imu`"
    )
    faults.add_argument(
        "--crash-at",
        type=float,
        metavar="S",
        help="drone 1's model raises at sim time S (tests the per-drone isolation)",
    )


def _per_drone_faults(
    plan: FaultPlan, args: argparse.Namespace
) -> FaultPlan | tuple[FaultPlan | None, ...] | None:
    """The flags' plan for every drone; ``--crash-at`` applies to the first drone only, so the
    others show that one faulted drone leaves them flying."""
    from sim.faults import FaultPlan

    common = None if plan == FaultPlan(seed=args.seed) else plan
    if args.crash_at is None:
        return common
    first = (common or FaultPlan(seed=args.seed)).with_(model_crash_at_s=args.crash_at)
    drones: int = args.drones
    return (first,) + (common,) * (drones - 1)


def _field(args: argparse.Namespace) -> FieldConfig | None:
    """The realism the flags ask for: a stand-alone SITL is there to be flown like hardware,
    so it is on unless ``--exact``."""
    from sim.field import FieldConfig, MissionPad

    if args.exact:
        return None
    cfg = FieldConfig(
        floor_lux=args.floor_lux,
        pads=tuple(MissionPad(m, x, y) for m, x, y in args.pad),
        heat=not args.no_heat,
    )
    if args.move_error is not None:
        cfg = dataclasses.replace(cfg, move_error_frac=args.move_error)
    if args.drift is not None:
        cfg = dataclasses.replace(cfg, hover_drift_cm_min=args.drift)
    return cfg


def run(args: argparse.Namespace) -> int:
    from sim.faults import FaultPlan
    from sim.swarm import Swarm, SwarmConfig

    if args.speed <= 0:
        raise SkylampError(f"--speed must be > 0, got {args.speed}")
    plan = FaultPlan(
        seed=args.seed,
        drop_command=args.loss if args.drop_command is None else args.drop_command,
        drop_reply=args.loss if args.drop_reply is None else args.drop_reply,
        drop_state=args.loss if args.drop_state is None else args.drop_state,
        delay_reply=args.delay_reply,
        delay_s=args.delay,
        duplicate_reply=args.duplicate,
        link_loss_at_s=args.link_loss_at,
        imu_error_on_motion=args.imu_error,
    )
    config = SwarmConfig(
        n=args.drones,
        first_ip=args.first_ip,
        port=args.port,
        state_port=args.state_port,
        speed=args.speed,
        seed=args.seed,
        battery_pct=args.battery,
        faults=_per_drone_faults(plan, args),
        hardware=args.hardware,
        spread=args.spread,
        trace_limit=6000,  # nobody reads the trace of a CLI swarm: 10 min per drone is plenty
        field=_field(args),
    )
    with Swarm.start(config) as swarm:
        for d in swarm.drones:
            print(f"{d.serial} {d.address[0]}:{d.address[1]}", flush=True)
        print("ready", flush=True)
        reported: set[int] = set()
        while not args.stop.wait(0.5):
            if swarm.error is not None:
                raise SkylampError(f"SITL stopped: {swarm.error!r}")
            for d in swarm.faulted():
                if d.index not in reported:
                    reported.add(d.index)
                    print(
                        f"skylamp sim: drone {d.index + 1} {d.serial} {d.address[0]} faulted"
                        f" at t={d.record.fault_s:.1f} s and went silent: {d.record.fault}",
                        file=sys.stderr,
                        flush=True,
                    )
    return 0
