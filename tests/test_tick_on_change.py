"""The station's ticks on the lockstep path: a tick whose inputs are the last one's and whose
deadlines are not due is skipped, and what it would still have done (a run of equal battery
readings carried on, a drone's expected path moved on as it falls behind) is done the same way
(docs/station.md#when-the-station-ticks).

Sans-I/O: two dispatchers over a real plan fed the same telemetry, one ticked every 0.5 s,
one only when the telemetry changed or :meth:`Dispatcher.wake_s` was due. Then the whole
stack on the lockstep path: the same records with and without the skipping, and fewer ticks."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from gcs.link.mavlink_ids import Px4Mode
from gcs.link.telemetry import LandedState, VehicleTelemetry
from gcs.run.dispatch import DECIDED_ON, Dispatcher, DutyState, Launch
from gcs.run.orchestrator import Orchestrator
from planner.plan import Plan
from tests.test_dispatch_relief import _heard, _landed
from tests.test_handover_timing import _paths_dispatcher, plan  # noqa: F401 (fixture)
from tests.test_lockstep_stack import _fly

pytestmark = pytest.mark.core  # no socket: sans-I/O, then the lockstep path


def _inputs(tel: dict[int, VehicleTelemetry], now_s: float, lost_after_s: float) -> list[Any]:
    return [(s, DECIDED_ON(v), now_s - v.last_heartbeat_s > lost_after_s) for s, v in tel.items()]


def _state(disp: Dispatcher) -> list[Any]:
    return [
        (
            d.id,
            d.state,
            d.vehicle,
            tuple(d.readings),
            d.track_lag_s,
            d.track,
            d.must_leave_s,
            d.off_at_s,
            d.launch_at_s,
            d.k,
            d.k_sigma,
            d.home_ordered,
        )
        for d in disp.duties
    ]


def test_a_dispatcher_ticked_only_when_it_can_act_decides_as_one_ticked_every_period(
    plan: Plan,  # noqa: F811
) -> None:
    fleet = (1, 2, 3)
    every = _paths_dispatcher(plan, fleet)
    quiet = _paths_dispatcher(plan, fleet)
    tel = {s: _landed(s) for s in fleet}
    snap = {s: v.copy() for s, v in tel.items()}
    (launch,) = every.tick(0.0, snap, 0.0)
    assert quiet.tick(0.0, {s: v.copy() for s, v in tel.items()}, 0.0) == [launch]
    assert isinstance(launch, Launch)
    lost_after = quiet.config.lost_after_s
    seen, wake, skipped = _inputs(tel, 0.0, lost_after), quiet.wake_s(0.0), 0
    v = tel[launch.vehicle]
    for i in range(1, 160):
        t = 0.5 * i
        if i % 2 == 0:  # a message a second: heartbeat, battery, position
            _heard(tel, t)
            v.landed_state, v.armed, v.mode, v.mission_seq = (
                LandedState.IN_AIR, True, Px4Mode.MISSION, 1,
            )  # fmt: skip
            v.battery_pct = 99.0 - math.floor(t / 4.5)
            # Slow off its pad (lost replies hold its climb back): its path falls behind, and
            # only the ticks between two positions show by how much.
            v.up_m = min(2.0, 0.05 * t)
        assert every.tick(t, {s: x.copy() for s, x in tel.items()}, t) == []
        now_in = _inputs(tel, t, lost_after)
        if now_in == seen and t < wake:
            quiet.quiet_tick(t)
            skipped += 1
        else:
            assert quiet.tick(t, {s: x.copy() for s, x in tel.items()}, t) == []
            seen, wake = now_in, quiet.wake_s(t)
            assert _state(quiet) == _state(every)
    assert _state(quiet) == _state(every)
    d = quiet.duties[[x.id for x in quiet.duties].index(launch.duty.id)]
    assert d.state is DutyState.OUTBOUND and d.track_lag_s > 0.0 and len(d.readings) > 3
    assert skipped > 50  # most ticks: the telemetry changes once a second


def test_the_dispatcher_wakes_for_a_launch_and_keeps_ticking_while_one_is_held(
    plan: Plan,  # noqa: F811
) -> None:
    disp = _paths_dispatcher(plan, (1, 2, 3))
    first = min(d.launch_at_s for d in disp.duties)
    assert disp.wake_s(first - 10.0) == first
    tel = {s: _landed(s) for s in (1, 2, 3)}
    for v in tel.values():
        v.battery_pct = 1.0  # no drone can fly it: the launch waits, due
    assert disp.tick(first, tel, first) == []
    assert disp.wake_s(first) <= first  # due and held: every tick looks again


def test_a_lockstep_run_skips_its_quiet_ticks_and_records_what_ticking_every_period_does(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    counts: dict[str, int] = {"tick": 0, "quiet": 0}
    tick, quiet_tick = Dispatcher.tick, Dispatcher.quiet_tick

    def counted(self: Dispatcher, *a: Any) -> Any:
        counts["tick"] += 1
        return tick(self, *a)

    def counted_quiet(self: Dispatcher, now_s: float) -> None:
        counts["quiet"] += 1
        quiet_tick(self, now_s)

    monkeypatch.setattr(Dispatcher, "tick", counted)
    monkeypatch.setattr(Dispatcher, "quiet_tick", counted_quiet)
    skipping, _ = _fly(tmp_path / "skipping", 0)
    ticks, quiets = counts["tick"], counts["quiet"]
    counts.update(tick=0, quiet=0)
    monkeypatch.setattr(Orchestrator, "_quiet", lambda *a: False)
    every, _ = _fly(tmp_path / "every", 0)
    assert skipping == every  # events.jsonl, the .tlog, the SITL records: byte for byte
    assert counts == {"tick": ticks + quiets, "quiet": 0}
    assert quiets > ticks / 4


class _FullFollows(Dispatcher):
    """The dispatcher as it was: every lit duty followed in full at every tick."""

    def _lit_inputs(self, *a: Any) -> None:  # type: ignore[override]
        return None


def test_a_lit_drone_whose_telemetry_is_unchanged_is_followed_quietly_to_the_same_decisions(
    plan: Plan,  # noqa: F811
) -> None:
    fleet = (1, 2, 3)
    base = _paths_dispatcher(plan, fleet)
    full = _FullFollows(list(base.stations.values()), base.duties, fleet, base.config)
    quiet = _paths_dispatcher(plan, fleet)
    events: dict[int, list[Any]] = {id(full): [], id(quiet): []}
    follows = {id(full): 0, id(quiet): 0}
    for disp in (full, quiet):
        disp._on_event = events[id(disp)].append
        follow = disp._follow

        def counted(*a: Any, _f: Any = follow, _k: int = id(disp)) -> Any:
            follows[_k] += 1
            return _f(*a)

        disp._follow = counted  # type: ignore[method-assign,assignment]
    tel = {s: _landed(s) for s in fleet}
    for x in tel.values():
        x.battery_pct = 99.0
    (launch,) = full.tick(0.0, {s: v.copy() for s, v in tel.items()}, 0.0)
    assert quiet.tick(0.0, {s: v.copy() for s, v in tel.items()}, 0.0) == [launch]
    st = quiet.stations[launch.duty.station_id]
    pad = quiet.config.pads[launch.vehicle]
    v = tel[launch.vehicle]
    v.landed_state, v.armed, v.mode = LandedState.IN_AIR, True, Px4Mode.MISSION
    v.east_m, v.north_m, v.up_m = st.x_m - pad[0], st.y_m - pad[1], st.altitude_m
    homes = 0
    for i in range(1, 400):
        t = 0.5 * i
        if i % 2 == 0:
            _heard(tel, t)
            v.mission_seq = 9
            # Draining fast: the forecast brings the off time forward, then sends it home.
            v.battery_pct = 99.0 - math.floor(t / 1.2)
        acts = [disp.tick(t, {s: x.copy() for s, x in tel.items()}, t) for disp in (full, quiet)]
        assert acts[0] == acts[1]
        homes += sum(1 for a in acts[0] if type(a).__name__ == "SendHome")
        # Everything but the stored must-leave time (the last full follow's in a quiet one).
        assert [x[:6] + x[7:] for x in _state(full)] == [x[:6] + x[7:] for x in _state(quiet)]
    assert events[id(full)] == events[id(quiet)]
    kinds = {e.kind for e in events[id(full)]}
    assert {"on_station", "early_leave_forecast"} <= kinds and homes >= 1
    # Its lit ticks between two readings (and the relief's, lit later): followed quietly.
    assert follows[id(full)] - follows[id(quiet)] > 50
