"""Test-session setup shared by every test module: MAVLink 2, loopback blocks, leaked threads.

**MAVLink 2.** skylamp speaks MAVLink 2 only (docs/mavlink-vehicle.md). pymavlink picks its
dialect when mavutil is first imported, but mavwp asks the environment at call time: the
variable is set before any test module imports pymavlink, so test order cannot mix the two.

**Loopback blocks.** A test that binds SITL drones or a station asks for :func:`loopback` (or
:func:`module_loopback` in a module-scoped fixture) and gets a /24 of 127.0.0.0/8 that no other
test of this run uses, so no file keeps its own block by hand and no two files can share one.
Blocks start at ``127.64.0.0/24``; ``127.0.0.x`` (the SITL's and the station's defaults) is
never handed out. Under pytest-xdist (the README's test command runs two workers) each worker
draws from its own range of 32 × 256 blocks (``127.64+32k.0.0`` for worker ``gwk``), so two
processes never bind the same address either.

**Leaked threads.** Every test is checked after its teardown: a thread it started that is still
running after a bounded join fails it — if the thread is non-daemon (it would keep the
interpreter alive) or skylamp's own (its target or class lives in ``planner``, ``sim``,
``bridge``, ``gcs`` or the tests). A library's daemon helper thread (a gRPC or asyncio worker)
is not the test's business. Product code joins its threads on ``close()``, so a survivor is a
missing ``close()`` or a stop that does not reach the thread, as trio's rule puts it: no task
outlives the scope that started it.

**Markers** (registered in ``pyproject.toml``, set per file with ``pytestmark``): ``core`` for
tests that open no socket (pure functions, sans-I/O cores, a CLI run that only plans),
``loopback`` for tests on real sockets on 127.0.0.0/8 (the SITL, the bridge, the station),
``peer`` (with ``loopback``) for tests that drive a real third-party client (djitellopy,
MAVProxy, MAVSDK). ``pytest -m core`` is the quick loop; ``-m "not peer"`` skips the heavy
clients.
"""

from __future__ import annotations

import itertools
import os
import threading
from collections.abc import Iterator

import pytest

from tests.loopback import LoopbackBlock
from tests.threads import leaked_threads

os.environ["MAVLINK20"] = "1"

THREAD_JOIN_BUDGET_S = 5.0  # wall seconds a test's threads get to finish after its teardown
_FIRST_BLOCK = 64 * 256  # 127.64.0.0/24: far from 127.0.0.x and from any address a test types
_WORKER_BLOCKS = 32 * 256  # blocks per xdist worker: 127.64-95 for gw0, 127.96-127 for gw1, ...


class _BlockAllocator:
    """Hands out consecutive /24 blocks, one per request, for the whole test session."""

    def __init__(self, worker: int = 0) -> None:
        self._first = _FIRST_BLOCK + worker * _WORKER_BLOCKS
        self._next = itertools.count(self._first)
        self._lock = threading.Lock()

    def allocate(self) -> LoopbackBlock:
        with self._lock:
            n = next(self._next)
        a, b = divmod(n, 256)
        if n >= self._first + _WORKER_BLOCKS or a > 254:
            raise RuntimeError("out of loopback blocks")
        return LoopbackBlock(f"127.{a}.{b}")


def _xdist_worker() -> int:
    """This process's xdist worker number (``gw3`` -> 3); 0 without xdist."""
    name = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    worker = int(name.removeprefix("gw"))
    if _FIRST_BLOCK + (worker + 1) * _WORKER_BLOCKS > 255 * 256:
        raise RuntimeError(f"{worker + 1} xdist workers: more than the loopback ranges hold")
    return worker


@pytest.fixture(scope="session")
def _loopback_blocks() -> _BlockAllocator:
    return _BlockAllocator(_xdist_worker())


@pytest.fixture
def loopback(_loopback_blocks: _BlockAllocator) -> LoopbackBlock:
    """A loopback /24 no other test of this run uses."""
    return _loopback_blocks.allocate()


@pytest.fixture(scope="module")
def module_loopback(_loopback_blocks: _BlockAllocator) -> LoopbackBlock:
    """A loopback /24 for a module-scoped fixture (shared by that module's tests only)."""
    return _loopback_blocks.allocate()


@pytest.fixture(autouse=True)
def _no_leaked_threads() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    leaked = leaked_threads(before, THREAD_JOIN_BUDGET_S)
    if leaked:
        names = ", ".join(f"{t.name!r} (daemon={t.daemon})" for t in leaked)
        pytest.fail(
            f"test left {len(leaked)} thread(s) running {THREAD_JOIN_BUDGET_S:g} s after its "
            f"teardown: {names}",
            pytrace=False,
        )
