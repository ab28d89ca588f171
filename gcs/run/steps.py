"""A run written once, carried out by a blocking edge or by the lockstep loop.

The orchestrator's procedure (connect, preflight, the tick loop, a launch's upload → arm →
start) is sequential: it waits for vehicles, for a transaction's outcome, for the next tick.
It is written as a generator that *yields what it waits for* instead of waiting:

- :class:`Await` a future (the value sent back is its result),
- :class:`Until` a predicate holds or ``timeout_s`` simulated seconds pass (sent back: whether
  it held),
- :class:`Pause` for ``duration_s`` (``interruptible``: ends early when the stop event is set).

:func:`run_blocking` carries one out on the realtime path (threads and sockets: it blocks on
the future, the link's condition, the clock); :class:`StepsTask` is the same generator as a
lockstep component (:mod:`sim.lockstep.loop`), resumed when what it waits for is there. The
decisions are the generator's alone, so both paths take the same ones.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Generator
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from planner.clock import Clock

__all__ = ["Await", "Pause", "Steps", "StepsTask", "Until", "run_blocking"]

T = TypeVar("T")


@dataclass(frozen=True)
class Await:
    future: Future[Any]


@dataclass(frozen=True)
class Until:
    predicate: Callable[[], bool]
    timeout_s: float


@dataclass(frozen=True)
class Pause:
    duration_s: float
    interruptible: bool = False


Wait = Await | Until | Pause
Steps = Generator[Wait, Any, T]


def run_blocking(
    steps: Steps[T],
    clock: Clock,
    wait_for: Callable[[Callable[[], bool], float], bool],
    stop: threading.Event,
) -> T:
    """Carry ``steps`` out in this thread, blocking on each wait. An exception raised while
    waiting (Ctrl-C) is thrown into the generator, so its own cleanup runs."""
    value: Any = None
    while True:
        try:
            req = steps.send(value)
        except StopIteration as done:
            return done.value  # type: ignore[no-any-return]
        try:
            if isinstance(req, Await):
                value = req.future.result()
            elif isinstance(req, Until):
                value = wait_for(req.predicate, req.timeout_s)
            elif req.interruptible:
                value = clock.wait(stop, req.duration_s)
            else:
                clock.sleep(req.duration_s)
                value = None
        except BaseException as exc:
            try:
                steps.throw(exc)
            except StopIteration as done:
                return done.value  # type: ignore[no-any-return]
            raise  # the generator yielded again after an exception: not supported


class StepsTask(Generic[T]):
    """``steps`` as a lockstep component: due when what it waits for is there."""

    def __init__(self, steps: Steps[T], clock: Clock, stop: threading.Event) -> None:
        self._steps = steps
        self._clock = clock
        self._stop = stop
        self.done = False
        self.result: T | None = None
        self._req: Wait | None = None
        self._until_s = math.inf
        self._ready = False  # the awaited future is done
        self._resume(None)

    def _resume(self, value: Any) -> None:
        try:
            req = self._steps.send(value)
        except StopIteration as done:
            self.done, self.result, self._req = True, done.value, None
            return
        self._req = req
        self._ready = False
        now = self._clock.now()
        if isinstance(req, Await):
            req.future.add_done_callback(self._set_ready)  # runs at once if already done
        if isinstance(req, Until):
            self._until_s = now + req.timeout_s
        elif isinstance(req, Pause):
            self._until_s = now + req.duration_s
        else:
            self._until_s = math.inf

    def _set_ready(self, _future: Future[Any]) -> None:
        self._ready = True

    def next_deadline_s(self) -> float:
        # The loop asks at every instant; a run waits on its tick's Pause almost all along,
        # so that is looked at first (the three kinds are distinct classes: same answers).
        req = self._req
        if isinstance(req, Pause):
            if req.interruptible and self._stop.is_set():
                return -math.inf
            return self._until_s
        if req is None:
            return math.inf
        if isinstance(req, Await):
            return -math.inf if self._ready else math.inf
        return -math.inf if req.predicate() else self._until_s

    def step(self, now_s: float) -> None:
        req = self._req
        if isinstance(req, Await):
            if req.future.done():
                self._resume(req.future.result())
        elif isinstance(req, Until):
            held = req.predicate()
            if held or now_s >= self._until_s:
                self._resume(held)
        elif isinstance(req, Pause):
            stopped = req.interruptible and self._stop.is_set()
            if stopped or now_s >= self._until_s:
                self._resume(stopped)
