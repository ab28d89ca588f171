"""``skylamp``: parse the command line, hand over to one command module, report errors.

Each subcommand is a module in :mod:`gcs.commands` with ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. This file only wires them together and
turns a :class:`~planner.errors.SkylampError` into one line on stderr and exit code 2.

A command that flies or serves until stopped says ``STOPPABLE = True``: it gets the run's
:class:`~planner.stopping.StopToken` as ``args.stop``, set by SIGINT/SIGTERM through the one
signal helper (:func:`gcs.signals.stop_on_signals`), and lands everything itself when it is
set. The other commands (plan, report) are stopped by Ctrl-C as any program is.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
from collections.abc import Sequence

from planner.errors import SkylampError

COMMANDS = (
    "demo", "plan", "sim", "fly", "bridge", "run", "dash", "regress", "fuzz", "report",
    "setup-ap",
)  # fmt: skip


class _Parser(argparse.ArgumentParser):
    """argparse that exits 2 with a one-line reason (never a usage dump plus a traceback)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="skylamp",
        description="Emergency lighting from the air with Tello EDU / RoboMaster TT swarms.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f"gcs.commands.{name.replace('-', '_')}")
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def _run(args: argparse.Namespace, unblocked: set[int | signal.Signals] | None = None) -> int:
    module = importlib.import_module(f"gcs.commands.{args.command.replace('-', '_')}")
    if not getattr(module, "STOPPABLE", False):
        if unblocked is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, unblocked)  # Ctrl-C as any program
        return int(args._run(args) or 0)
    from gcs.signals import stop_on_signals
    from planner.stopping import StopToken

    args.stop = StopToken()
    with stop_on_signals(args.stop, f"skylamp {args.command}"):
        return int(args._run(args) or 0)


def main(argv: Sequence[str] | None = None) -> int:
    # Block SIGINT/SIGTERM before the command modules load: a library thread started on
    # import (numpy's OpenBLAS pool) keeps the mask it was born with, and one with the
    # signals open takes a SIGTERM itself, which kills the process before `fly` lands its
    # drones. gcs.signals' watcher takes them for the stoppable commands.
    original = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except BaseException:
        signal.pthread_sigmask(signal.SIG_SETMASK, original)
        raise
    try:
        return _run(args, original)
    except SkylampError as exc:
        print(f"skylamp {args.command}: error: {exc}", file=sys.stderr, flush=True)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"skylamp {args.command}: interrupted", file=sys.stderr, flush=True)
        return 130
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, original)


if __name__ == "__main__":
    sys.exit(main())
