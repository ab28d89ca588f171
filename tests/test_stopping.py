"""The stop token and the thread group every realtime edge and command share."""

from __future__ import annotations

import threading

import pytest

from planner.stopping import StopToken, ThreadGroup

pytestmark = pytest.mark.core


def test_the_first_reason_wins_and_callbacks_run_once() -> None:
    token = StopToken()
    heard: list[str] = []
    token.on_stop(lambda: heard.append("runner"))
    assert not token.wait(0)
    token.stop("SIGINT received")
    token.stop("SIGTERM received")
    token.set()  # an Event's set() is a stop too
    assert token.is_set() and token.reason == "SIGINT received" and heard == ["runner"]
    token.on_stop(lambda: heard.append("late"))  # registered after: called at once
    assert heard == ["runner", "late"]


def test_a_group_joins_every_thread_and_raises_the_first_error() -> None:
    release = threading.Event()
    done: list[int] = []
    group = ThreadGroup("t")

    def slow(k: int) -> None:
        release.wait(10)
        done.append(k)

    def fails() -> None:
        raise ValueError("lander lost its drone")

    for k in range(3):
        group.spawn(slow, k)
    group.spawn(fails)
    release.set()
    with pytest.raises(ValueError, match="lander lost its drone"):
        group.join(timeout_s=10)
    assert sorted(done) == [0, 1, 2] and not group.alive  # all joined before the raise


def test_a_failing_thread_stops_the_rest_through_the_token() -> None:
    token = StopToken()
    group = ThreadGroup("edge", stop=token)
    group.spawn(lambda: token.wait(10))  # a loop that runs until told to stop
    group.spawn(lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        group.join(timeout_s=10)
    assert token.is_set() and token.reason.startswith("edge: ZeroDivisionError")


def test_exiting_a_failed_block_keeps_the_blocks_own_error() -> None:
    with pytest.raises(KeyError), ThreadGroup("t") as group:
        group.spawn(lambda: 1 / 0)
        raise KeyError("the body's")
