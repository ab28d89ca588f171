"""What the dispatcher works out once instead of every tick gives what the direct computation
gives, to the bit, as the duty's inputs move (docs/simulation.md#cost).

Sans-I/O: two dispatchers over a real plan fed the same telemetry, one working every value
out afresh at every tick."""

from __future__ import annotations

import pytest

from gcs.link.mavlink_ids import Px4Mode
from gcs.link.telemetry import LandedState
from gcs.run.dispatch import Dispatcher, DutyState, Launch, StationGeom
from planner.plan import Plan
from tests.test_dispatch_relief import _heard, _landed
from tests.test_handover_timing import _paths_dispatcher, plan  # noqa: F401 (fixture)

pytestmark = pytest.mark.core  # sans-I/O: no socket


class _Afresh(Dispatcher):
    """The dispatcher as it was: the drop at the end of the way out worked out every tick."""

    def _reach_drop_pct(self, d, st: StationGeom, reach_s: float) -> float:  # type: ignore[no-untyped-def]
        launched = d.launched_at_s
        assert launched is not None
        return self._expected_drain_pct(st, max(0.0, (launched + reach_s) - launched), d)


def test_the_forecast_with_its_reach_drop_worked_out_once_is_the_direct_one_to_the_bit(
    plan: Plan,  # noqa: F811
) -> None:
    fleet = (1, 2, 3)
    memo = _paths_dispatcher(plan, fleet)
    base = _paths_dispatcher(plan, fleet)
    afresh = _Afresh(list(base.stations.values()), base.duties, fleet, base.config)
    tels = {id(x): {s: _landed(s) for s in fleet} for x in (memo, afresh)}
    duties = {}
    for disp in (memo, afresh):
        (launch,) = disp.tick(0.0, tels[id(disp)], 0.0)
        assert isinstance(launch, Launch) and launch.duty.profile is not None
        v = tels[id(disp)][launch.vehicle]
        v.landed_state, v.armed, v.mode, v.mission_seq = (
            LandedState.IN_AIR, True, Px4Mode.MISSION, 1,
        )  # fmt: skip
        v.up_m, v.battery_pct = 2.0, 99.0
        duties[id(disp)] = launch.duty
    d, e = duties[id(memo)], duties[id(afresh)]
    seen = set()
    for i in range(1, 400):
        t = 0.5 * i + 0.25
        if i == 150:  # its expected hold moves (a retime), then its launch time (a catch-up)
            d.track_hold_s = e.track_hold_s = d.track_hold_s + 3.7
        if i == 250:
            d.launched_at_s = e.launched_at_s = 0.3
        for disp in (memo, afresh):
            tel = tels[id(disp)]
            tel[duties[id(disp)].vehicle].battery_pct = 99.0 - 0.05 * i  # type: ignore[index]
            _heard(tel, t)
            disp.tick(t, tel, t)
        assert d.state is e.state and d.state in (DutyState.OUTBOUND, DutyState.HOLDING)
        assert d.must_leave_s is not None
        assert d.must_leave_s == e.must_leave_s and d.off_at_s == e.off_at_s
        assert (d.k, d.k_sigma) == (e.k, e.k_sigma)
        got = memo._reach_drop[d.id]
        seen.add(got[:4])
        assert got[4] == afresh._reach_drop_pct(e, memo.stations[d.station_id], got[1])
    assert len(seen) == 3  # worked out again each time an input moved, and only then
