"""`skylamp demo`: the main job on the embedded default, in under a minute."""

from __future__ import annotations

import argparse
from importlib import resources

from gcs.commands.run import add_common, fly, print_summary

STOPPABLE = True
HELP = "fly a bundled sparse scene (2 stations, a relief) on SITL Tellos through MAVLink"
DEMO_SCENE = "relief-demo.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_common(
        parser,
        speed_default=25.0,
        speed_help="pace of the embedded SITL: simulated seconds per wall second (default 25)",
    )


def run(args: argparse.Namespace) -> int:
    scene = resources.files("planner") / "examples" / DEMO_SCENE
    with resources.as_file(scene) as path:
        report = fly(args, str(path), mavlink_url=None, sim_drones=None, speed=args.speed,
                     title="skylamp demo")  # fmt: skip
    print_summary(report)
    if report.result.interrupted:
        return 130
    return 0 if report.verdict is None or report.verdict.passed else 1
