"""The station's lockstep receive path against the long way round.

``GcsLink.step`` reads every frame waiting at once (``GcsEndpointConn.recv_all``) and takes a
vehicle's stream message with nothing else to do without ``_handle``'s calls
(``GcsLink._receive``, the ``.tlog`` written once per run of such frames). The same seeded
stack is flown twice, once that way and once with every frame through ``recv_msg`` and
``_handle``, through first-heard vehicles, idle rates, a parameter and a command that wake
vehicles, and the station's heartbeats: the ``.tlog`` (every frame received and sent, with its
stamp), the cache, the idle and asked sets and the SITL's records must be the same.
docs/simulation.md#cost."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest

from gcs.link.command_tx import arm_command
from gcs.link.mavlink_gcs import GcsLink
from gcs.link.mavlink_ids import PX4_MODES, px4_mode_name
from gcs.sitl.lockstep import GcsEndpointConn, LockstepStack

pytestmark = pytest.mark.core


def _fly(tlog: Path) -> tuple[dict[str, Any], int]:
    """A three-vehicle stack for 60 simulated s; what the station ends with, and how many
    times ``_handle`` ran."""
    calls = 0
    long_way = GcsLink._handle

    def counted(self: GcsLink, msg: Any, now: float) -> None:
        nonlocal calls
        calls += 1
        long_way(self, msg, now)

    GcsLink._handle = counted  # type: ignore[method-assign]
    try:
        with LockstepStack(3, speed=25.0, seed=3) as stack:
            link = stack.gcs_link(tlog_path=tlog)
            stack.loop.run_until(None, 25.0)  # heard, asked, idle after 10 s
            param = link.set_param(2, "BAT_RESERVE_PCT", 20.0)  # wakes vehicle 2
            stack.loop.run_until(lambda: param.done(), 5.0)
            stack.loop.run_until(None, 3.0)
            armed = link.command(3, arm_command())  # vehicle 3, a transaction open
            stack.loop.run_until(lambda: armed.done(), 5.0)
            stack.loop.run_until(None, 25.0)  # idle again
            assert param.result() is not None and armed.done()
            records = [(d.record.commands, d.trace) for d in stack.swarm.drones]  # type: ignore[union-attr]
            state = {
                "vehicles": {k: v.__dict__ for k, v in link.telemetry.vehicles.items()},
                "received": link.messages_received,
                "idle": sorted(link._idle),
                "asked": {k: sorted(v) for k, v in link._asked.items()},
                "records": repr(records),
            }
    finally:
        GcsLink._handle = long_way  # type: ignore[method-assign]
    state["tlog"] = tlog.read_bytes()
    return state, calls


def test_the_quick_receive_path_keeps_every_frame_and_state_of_the_long_way(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    quick, quick_calls = _fly(tmp_path / "quick.tlog")
    with monkeypatch.context() as m:
        m.delattr(GcsEndpointConn, "recv_all")  # every frame through recv_msg and _handle
        slow, slow_calls = _fly(tmp_path / "slow.tlog")
    assert quick["idle"] and quick["received"] > 500  # the idle rates were reached
    assert set(quick) == set(slow)
    for key in quick:
        assert quick[key] == slow[key], key
    # The shortcut took most frames: the long way ran once per frame (and once a step).
    assert slow_calls > quick["received"]
    assert quick_calls < slow_calls - quick["received"] // 2


def test_a_mode_word_is_named_as_the_mode_table_says() -> None:
    """``px4_mode_name`` looks the (main, sub) pair up; the long way is the table's own rule
    (a main mode other than AUTO matches with sub mode 0 only)."""

    def long_way(word: int) -> object:
        main, sub = (word >> 16) & 0xFF, (word >> 24) & 0xFF
        for name, (m, s) in PX4_MODES.items():
            if m == main and (s == sub or (main != 4 and sub == 0)):
                return name
        return f"unknown({word})"

    for main, sub in itertools.product(range(256), range(256)):
        word = (sub << 24) | (main << 16) | (main * sub) & 0xFFFF  # the low bits play no part
        assert px4_mode_name(word) == long_way(word), hex(word)


def test_a_vehicle_snapshot_is_the_copy_copy_makes_and_its_own() -> None:
    """``VehicleTelemetry.copy`` (every vehicle at every dispatcher tick) against
    ``copy.copy``: the same fields, the same objects in them, and setting one leaves the
    original as it was."""
    import copy

    from gcs.link.telemetry import LandedState, VehicleTelemetry

    v = VehicleTelemetry(sysid=4, first_seen_s=1.5, battery_pct=-0.0, east_m=2.0,
                         landed_state=LandedState.IN_AIR, reached=[1, 2])  # fmt: skip
    snap, long_way = v.copy(), copy.copy(v)
    assert type(snap) is VehicleTelemetry and snap == long_way == v
    assert snap.__dict__ == long_way.__dict__ and snap.__dict__ is not v.__dict__
    assert all(snap.__dict__[k] is v.__dict__[k] for k in v.__dict__)  # shallow, as copy.copy
    snap.battery_pct = 50.0
    assert v.battery_pct == 0.0 and str(v.battery_pct) == "-0.0"
