"""Child processes in tests: ``skylamp`` run to its end, a stop by signal, and the clean-up every
test needs whatever fails."""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

P = TypeVar("P", bound="subprocess.Popen[Any]")


@contextmanager
def reaped(proc: P) -> Iterator[P]:
    """Kill and reap ``proc`` if the body leaves it running (a failed assertion, a timeout),
    and close its pipes either way."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        for pipe in (proc.stdin, proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()


def stop(
    proc: subprocess.Popen[str], sig: int = signal.SIGINT, timeout_s: float = 120.0
) -> tuple[str, str]:
    """Send ``sig`` and wait (bounded) for the process to finish: its stdout and stderr."""
    proc.send_signal(sig)
    return proc.communicate(timeout=timeout_s)


def skylamp(*args: str, timeout_s: float = 120.0, **kw: Any) -> subprocess.CompletedProcess[str]:
    """``python -m gcs.cli ARGS`` run to its end (bounded), its output captured as text."""
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        **kw,
    )
