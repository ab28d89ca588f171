"""`skylamp sim` (placeholder until its issue lands)."""

from __future__ import annotations

import argparse

from planner.errors import SkylampError

HELP = "(not implemented yet)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rest", nargs="*", help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    raise SkylampError("'skylamp sim' is not implemented yet")
