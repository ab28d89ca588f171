"""A drone on its way out holds on its layer before its descent at its hold point while a way
home crosses that column, judged against both paths as their telemetry shows them now
(docs/separation.md#the-hand-over). The way home was checked against the relief once, as its
exit went; the relief's own link then lost its climb for 4.9 s and it descended through the
layer the way home flew past the column on (fuzz three-stations seed 525: 0.91 m apart,
0.51 m in height).

Sans-I/O: a dispatcher fed telemetry along two hand-made paths. Seed 525 itself passes on
main since a framed motion that never started goes again after 0.5 s (its lost climb no
longer lags 4.9 s: docs/tello-link.md#a-framed-motion-that-never-started), so its lockstep
replay no longer fails without the hold; the lag after the exit's check that the hold
answers can still come of late or lost replies."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.link.mavlink_ids import Px4Mode
from gcs.link.telemetry import LandedState, VehicleTelemetry
from gcs.run.dispatch import (
    Action,
    DispatchConfig,
    Dispatcher,
    Duty,
    DutyState,
    HoldDescent,
    Resume,
    SendHome,
    StationGeom,
)
from gcs.run.dispatch_events import DutyEvent
from planner.deconflict import SortieGeometry, Track, Waypoint, sortie_track
from planner.mission import SortieSeq

pytestmark = pytest.mark.core

# Station A with its hold point 1.5 m south of it; the relief r flies out from its pad at the
# origin on the 5.2 m layer. The drone x going home from station B flies the 3.4 m layer
# west along y = 3.5 m, over A's hold point, at 1 m/s: above it at 14 s.
HOLD = (0.0, 3.5)
PADS = {1: (-3.0, 3.5), 2: (0.0, 0.0)}


def _station(sid: str, xy: tuple[float, float], hold: tuple[float, float]) -> StationGeom:
    return StationGeom(sid, xy[0], xy[1], 1.6, 0.0, 300.0, reach_s=15.0, home_s=15.0,
                       outbound_j=500.0, inbound_j=500.0, light_w=20.0,
                       outbound_phases=((15.0, 500.0),), hold_xy_m=hold,
                       exit_xy_m=(xy[0], xy[1] + 1.5))  # fmt: skip


def _scene(x_layer_m: float) -> tuple[Dispatcher, Duty, Duty, list[DutyEvent]]:
    geom = SortieGeometry(pad=PADS[2], station=(0.0, 5.0), altitude_m=1.6, hold=HOLD,
                          exit=(0.0, 6.5), layer_m=5.2)  # fmt: skip
    r = Duty("A#2", "A", 2, 0.0, 200.0, state=DutyState.LAUNCHED, vehicle=2, launched_at_s=0.0,
             layer_m=5.2, gated=True, geometry=geom, track_hold_s=30.0, track_light_s=60.0,
             track=sortie_track("A#2", geom, 1.0, 0.0, 30.0, 60.0))  # fmt: skip
    way_home = Track("B#1", (Waypoint(5.0, 3.0, 3.5, 1.6), Waypoint(8.0, 3.0, 3.5, x_layer_m),
                             Waypoint(11.0, 3.0, 3.5, x_layer_m),
                             Waypoint(17.0, -3.0, 3.5, x_layer_m),
                             Waypoint(25.0, -3.0, 3.5, 0.0)))  # fmt: skip
    x = Duty("B#1", "B", 1, -100.0, 5.0, state=DutyState.RETURNING, vehicle=1,
             launched_at_s=-100.0, layer_m=x_layer_m, home_ordered=True, exit_sent=True,
             was_airborne=True, track=way_home)  # fmt: skip
    cfg = DispatchConfig(battery_j=40_000.0, reserve_pct=20.0, handover_s=5.0, pads=PADS,
                         layers_m=(3.4, 5.2), speed_mps=1.0)  # fmt: skip
    events: list[DutyEvent] = []
    disp = Dispatcher([_station("A", (0.0, 5.0), HOLD), _station("B", (3.0, 2.0), (4.5, 2.0))],
                      [x, r], [1, 2], cfg, on_event=events.append)  # fmt: skip
    return disp, r, x, events


def _put(v: VehicleTelemetry, at: tuple[float, float, float], t: float) -> None:
    px, py = PADS[v.sysid]
    v.east_m, v.north_m, v.up_m = at[0] - px, at[1] - py, at[2]
    v.landed_state, v.armed, v.last_heartbeat_s = LandedState.IN_AIR, True, t


def _fly(x_layer_m: float) -> tuple[list[tuple[float, Action]], Duty, list[DutyEvent]]:
    """Tick every 0.5 s from 4 s to 30 s: x flies its way home as planned; r climbed late and
    flies its level leg from 9 s to 12.5 s, then descends unless held (Hold: it hovers above
    its hold point until told to fly on)."""
    disp, r, x, events = _scene(x_layer_m)
    tel = {s: VehicleTelemetry(sysid=s, first_seen_s=0.0, last_heartbeat_s=0.0) for s in PADS}
    tel[2].mode, tel[1].mode = Px4Mode.MISSION, Px4Mode.MISSION
    assert x.track is not None
    acts: list[tuple[float, Action]] = []
    descend_from: float | None = None
    for i in range(53):
        t = 4.0 + 0.5 * i
        xs = x.track.sample(np.array([t]))[0]
        _put(tel[1], (float(xs[0]), float(xs[1]), float(xs[2])), t)
        v = tel[2]
        if t < 9.0:
            v.mission_seq = SortieSeq.TAKEOFF
            _put(v, (*PADS[2], 5.2), t)
        elif t < 12.5:
            v.mission_seq = SortieSeq.TO_HOLD
            f = (t - 9.0) / 3.5
            _put(v, (HOLD[0], HOLD[1] * f, 5.2), t)
        elif any(isinstance(a, HoldDescent) for _, a in acts) and not any(
            isinstance(a, Resume) for _, a in acts
        ):
            v.mode = Px4Mode.HOLD
            _put(v, (*HOLD, 5.2), t)
        else:
            v.mode = Px4Mode.MISSION
            descend_from = t if descend_from is None else descend_from
            v.mission_seq = SortieSeq.DOWN_AT_HOLD
            _put(v, (*HOLD, max(1.6, 5.2 - (t - descend_from))), t)
        acts += [(t, a) for a in disp.tick(t, tel, t)]
    return acts, r, events


def test_a_relief_holds_above_its_hold_point_while_a_way_home_crosses_its_column() -> None:
    acts, r, events = _fly(3.4)
    holds = [t for t, a in acts if isinstance(a, HoldDescent) and a.duty is r]
    resumes = [t for t, a in acts if isinstance(a, Resume) and a.duty is r]
    # Held on its level leg, before the descent that would have met x at 14 s on 3.4 m.
    assert holds and 9.0 <= holds[0] < 12.5, acts
    assert len(holds) == 1 and len(resumes) == 1, acts
    # On once x is past the column (out of the planning rule's 1.25 m of it from 15.25 s),
    # judged with 1 s of timing error: the descent starts as it is told.
    assert 15.25 <= resumes[0] <= 16.5, acts
    # A drone held in Hold by the station is not one that dropped its mission.
    assert r.state is not DutyState.RETURNING
    assert not any(isinstance(a, SendHome) for _, a in acts)
    assert not any(e.kind == "sortie_aborted" for e in events)
    assert r.held_out_s is None and not r.resuming  # seen back in its mission


def test_a_relief_on_the_layer_the_way_home_flies_does_not_hold_in_its_way() -> None:
    acts, _, _ = _fly(5.2)
    assert not any(isinstance(a, HoldDescent) for _, a in acts), acts
