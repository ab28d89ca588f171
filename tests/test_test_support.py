"""The test suite's own helpers: the leaked-thread check and the loopback blocks."""

from __future__ import annotations

import re
import socket
import threading
from pathlib import Path

import pytest

from tests.loopback import LoopbackBlock
from tests.threads import is_ours, leaked_threads

pytestmark = pytest.mark.core


def _wait_for(event: threading.Event) -> None:
    event.wait()


def test_a_running_non_daemon_thread_is_reported_and_a_finished_one_is_not() -> None:
    before = set(threading.enumerate())
    release = threading.Event()
    worker = threading.Thread(target=release.wait, name="lingering")  # not ours, non-daemon
    worker.start()
    try:
        assert leaked_threads(before, 0.0) == [worker]
    finally:
        release.set()
    assert leaked_threads(before, 30.0) == []  # it ends within the bounded join
    assert not worker.is_alive()


def test_a_daemon_thread_counts_only_if_it_runs_skylamp_code() -> None:
    before = set(threading.enumerate())
    release = threading.Event()
    library = threading.Thread(target=release.wait, daemon=True)  # target in `threading`
    ours = threading.Thread(target=_wait_for, args=(release,), daemon=True)  # this module's
    library.start()
    ours.start()
    try:
        assert not is_ours(library) and is_ours(ours)
        assert leaked_threads(before, 0.0) == [ours]
    finally:
        release.set()
        library.join()
        ours.join()


def test_each_test_gets_its_own_block(
    loopback: LoopbackBlock, module_loopback: LoopbackBlock
) -> None:
    assert loopback.prefix != module_loopback.prefix
    for block in (loopback, module_loopback):
        assert block.prefix.startswith("127.") and not block.prefix.startswith("127.0.0")
        assert block.ip(11) in block and "127.0.0.11" not in block
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((loopback.ip(11), 0))
        assert s.getsockname()[0] == loopback.ip(11)
    with pytest.raises(ValueError, match="1..254"):
        loopback.ip(255)


TESTS = Path(__file__).resolve().parent
_TYPED_BLOCK = re.compile(r"127\.0\.(?!0\.)\d{1,3}\.\d{1,3}")  # 127.0.0.x are the defaults


def test_every_test_module_is_marked_core_or_loopback() -> None:
    unmarked = [
        p.name
        for p in sorted(TESTS.glob("test_*.py"))
        if not re.search(r"^pytestmark = .*pytest\.mark\.(core|loopback)", p.read_text(), re.M)
    ]
    assert not unmarked, f"set pytestmark (core, loopback, peer) in {unmarked}"


def test_no_test_module_keeps_a_loopback_block_by_hand() -> None:
    typed = [
        f"{p.name}:{n}"
        for p in sorted(TESTS.glob("*.py"))
        if p.name != Path(__file__).name
        for n, line in enumerate(p.read_text().splitlines(), 1)
        if _TYPED_BLOCK.search(line) and "nothing is bound" not in line
    ]
    assert not typed, f"take addresses from the loopback fixture instead: {typed}"
