"""Which threads a test left behind (used by the leaked-thread check in ``conftest.py``)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable

OWN_PACKAGES = frozenset({"planner", "sim", "bridge", "gcs", "tests", "bench", "conftest"})


def is_ours(thread: threading.Thread) -> bool:
    """Whether skylamp's code (product or tests) runs in ``thread``: its target or its class."""
    target = getattr(thread, "_target", None)  # CPython keeps it until run() returns
    modules = (getattr(target, "__module__", None), type(thread).__module__)
    for module in modules:
        top = (module or "").split(".")[0]
        if top in OWN_PACKAGES or top.startswith("test_"):
            return True
    return False


def leaked_threads(before: Iterable[threading.Thread], budget_s: float) -> list[threading.Thread]:
    """Threads started since ``before`` that still run after a join bounded by ``budget_s`` in
    all, counting only non-daemon ones (they keep the interpreter alive) and skylamp's own."""
    known = set(before)
    me = threading.current_thread()
    suspects = [
        t
        for t in threading.enumerate()
        if t not in known and t is not me and (not t.daemon or is_ours(t))
    ]
    deadline = time.monotonic() + budget_s
    for t in suspects:
        t.join(max(0.0, deadline - time.monotonic()))
    return [t for t in suspects if t.is_alive()]
