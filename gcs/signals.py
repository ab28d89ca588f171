"""The one signal helper of every ``skylamp`` command: SIGINT/SIGTERM set a stop token.

A Python signal handler runs in the main thread between two bytecodes, wherever that thread
is — including inside ``Event.wait`` or a ``with lock:`` — so a handler that sets an Event or
raises ``KeyboardInterrupt`` can deadlock on a lock the interrupted code holds, or tear
through a landing half done. Instead, :func:`stop_on_signals` blocks both signals in the
calling (main) thread, which every thread started later inherits, and one watcher thread
takes them with ``sigtimedwait``: the first sets the :class:`~planner.stopping.StopToken`
(the run lands everyone and ends), a second only says that landing is in progress.

Call it before any other thread starts (the CLI does, around the command), so no thread is
left with the signals unblocked.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Iterator

from planner.stopping import StopToken, ThreadGroup

__all__ = ["SIGNALS", "stop_on_signals"]

SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})
_POLL_S = 0.1


@contextlib.contextmanager
def stop_on_signals(token: StopToken, prog: str = "skylamp") -> Iterator[StopToken]:
    """SIGINT and SIGTERM set ``token`` while the block runs; the mask is restored after."""
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    done = StopToken()

    def watch() -> None:
        while not done.is_set():
            info = signal.sigtimedwait(SIGNALS, _POLL_S)
            if info is None:
                continue
            name = signal.Signals(info.si_signo).name
            if token.is_set():
                print(f"{prog}: {name}: landing in progress, please wait", file=sys.stderr,
                      flush=True)  # fmt: skip
            else:
                token.stop(f"{name} received")

    group = ThreadGroup("signals")
    group.spawn(watch, name="signal-watch")
    try:
        yield token
    finally:
        done.stop()
        group.join()
        # A signal that came after the watcher's last look is still ours: take it, so
        # unblocking does not deliver it to the default handler.
        while signal.sigtimedwait(SIGNALS, 0) is not None:
            token.stop("signal received")
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
