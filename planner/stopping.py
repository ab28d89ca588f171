"""Stopping a run: one token that says "stop", one group that owns a run's threads.

Theory of operation
-------------------
The realtime path runs edges in threads (the Tello transport, the SITL's servers, the MAVLink
bridge and station links, the dashboard, the flight runner's landing helpers). Ctrl-C and
SIGTERM must land every drone, so nothing may be killed from outside: a stop is a *request*
that each loop reads at its next step.

* :class:`StopToken` is that request: created once per command by the CLI
  (``gcs.signals.stop_on_signals`` sets it from SIGINT/SIGTERM), passed down to whoever runs
  the flight, set by anyone (an operator, a test, a failing part) with a reason. It is a
  :class:`threading.Event`, so :meth:`planner.clock.Clock.wait` sleeps on it and wakes the
  moment it is set; :meth:`StopToken.on_stop` calls back code that must react at once (a
  runner that notifies its lanes). No ``KeyboardInterrupt`` is ever raised into a thread.
* :class:`ThreadGroup` starts threads and joins all of them, and :meth:`ThreadGroup.join`
  re-raises the first exception any of them died of (the others are kept on
  :attr:`ThreadGroup.errors`), so a helper thread's failure reaches the code that started it
  instead of dying with a printed traceback. With a token, the first failure also sets it:
  one part failing stops the rest the same safe way an operator's Ctrl-C does.

Edges create their threads here or in their ``start()``/``__enter__``, never in a
constructor, so an object can be built, inspected and thrown away without anything running.

This lives beside the clock in the bottom layer because the SITL, the bridge and the station
all run threads and must stop the same way.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from typing import Any

__all__ = ["StopToken", "ThreadGroup"]


class StopToken(threading.Event):
    """A request to stop, with the reason of whoever asked first. Safe from any thread."""

    def __init__(self) -> None:
        super().__init__()
        self.reason = ""
        self._callbacks: list[Callable[[], None]] = []
        self._guard = threading.Lock()

    def stop(self, reason: str = "stop requested") -> None:
        """Ask everyone to stop; the first reason is kept, callbacks run once."""
        with self._guard:
            if self.is_set():
                return
            self.reason = reason
            callbacks = list(self._callbacks)
            super().set()
        for fn in callbacks:
            fn()

    def set(self) -> None:  # an Event's set() is a stop with no reason given
        self.stop()

    def on_stop(self, fn: Callable[[], None]) -> None:
        """Call ``fn`` when the token is set (now, if it already is)."""
        with self._guard:
            if not self.is_set():
                self._callbacks.append(fn)
                return
        fn()


class ThreadGroup:
    """Threads started together and joined together; see the module docstring."""

    def __init__(self, name: str, stop: StopToken | None = None) -> None:
        self.name = name
        self.stop = stop
        self.errors: list[BaseException] = []
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()

    def spawn(
        self, fn: Callable[..., Any], *args: Any, name: str | None = None
    ) -> threading.Thread:
        """Start ``fn(*args)`` in a new (daemon) thread of this group."""

        def body() -> None:
            try:
                fn(*args)
            except BaseException as exc:  # kept for join(); the thread itself ends quietly
                with self._lock:
                    self.errors.append(exc)
                if self.stop is not None:
                    self.stop.stop(f"{self.name}: {type(exc).__name__}: {exc}")

        t = threading.Thread(target=body, name=name or f"{self.name}-{len(self._threads)}",
                             daemon=True)  # fmt: skip
        with self._lock:
            self._threads.append(t)
        t.start()
        return t

    @property
    def alive(self) -> list[threading.Thread]:
        with self._lock:
            return [t for t in self._threads if t.is_alive()]

    def join(self, timeout_s: float | None = None) -> None:
        """Wait for every thread (threads spawned meanwhile too), each at most ``timeout_s``
        wall seconds; then re-raise the first error any of them raised."""
        while True:
            pending = [t for t in self.alive if t is not threading.current_thread()]
            if not pending:
                break
            for t in pending:
                t.join(timeout_s)
            if timeout_s is not None and any(t.is_alive() for t in pending):
                break  # a thread that will not end within its deadline: do not hang for it
        with self._lock:
            first = self.errors[0] if self.errors else None
        if first is not None:
            raise first

    def __enter__(self) -> ThreadGroup:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc is None:
            self.join()
            return
        with contextlib.suppress(BaseException):  # the body's own exception is the one to see
            self.join()
