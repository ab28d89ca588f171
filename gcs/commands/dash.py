"""`skylamp dash [--mavlink URL]`: the live dashboard of every vehicle seen on a MAVLink link."""

from __future__ import annotations

import argparse

from gcs import argtypes

STOPPABLE = True
HELP = "live dashboard of every MAVLink vehicle on a link (watches a run started elsewhere)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--mavlink",
        type=argtypes.link_url,
        default="udpin:127.0.0.1:14550",
        metavar="URL",
        help="pymavlink URL to listen on or connect to (default udpin:127.0.0.1:14550, where a "
        "bridge sends by default)",
    )
    parser.add_argument("--speed", type=argtypes.speed, default=1.0, metavar="X",
                        help="the vehicles' clock speed (a SITL run with --speed X)")  # fmt: skip
    parser.add_argument("--duration", type=argtypes.positive_seconds, default=None, metavar="S",
                        help="stop after S wall seconds (default: until Ctrl-C)")  # fmt: skip
    parser.add_argument("--plain", action="store_true", help="plain log lines, no live view")


def run(args: argparse.Namespace) -> int:
    import threading

    from gcs.link.mavlink_gcs import GcsLink
    from gcs.views.dashboard import Dashboard
    from gcs.views.telemetry_view import telemetry_events
    from planner.clock import ScaledClock

    clock = ScaledClock(args.speed)
    stop = args.stop
    with GcsLink(args.mavlink, clock) as link:
        events = telemetry_events(link)
        source = events.frame_source(f"skylamp dash {args.mavlink}")
        with Dashboard(source, plain=True if args.plain else None):
            timer = None
            if args.duration is not None:
                timer = threading.Timer(args.duration, stop.stop, args=("--duration over",))
                timer.daemon = True
                timer.start()
            stop.wait()
            if timer is not None:
                timer.cancel()
    return 0
