"""The live view of a run: a dashboard frame of the orchestrator's vehicles, duties and events."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from gcs.run.dispatch import Duty, DutyState

if TYPE_CHECKING:
    from gcs.run.orchestrator import Orchestrator

_EVENT_TEXT = {
    "launch": "launch {duty} on vehicle {vehicle} → {station} ({light_s:.0f} s light, "
    "battery {battery_pct}%)",
    "on_station": "{duty}: vehicle {vehicle} on station {station}",
    "left_station": "{duty}: vehicle {vehicle} left {station} at {battery_pct}%",
    "landed": "{duty}: vehicle {vehicle} landed at {battery_pct}%",
    "early_leave_forecast": "{duty}: vehicle {vehicle} must leave at {must_leave_s} s "
    "(planned {planned_off_s} s, k={k})",
    "relief_early": "relief {duty} launches early at {launch_s} s (planned {planned_launch_s} s)",
    "duty_added": "new duty {duty} for {station}: {reason}",
    "vehicle_lost": "vehicle {vehicle} LOST ({duty})",
    "left_early": "{duty}: vehicle {vehicle} left {station} early: replacing it",
    "sortie_aborted": "{duty}: vehicle {vehicle} dropped its mission ({mode}): replacing it",
    "overrun": "run overran: landing everyone",
    "send_home": "vehicle {vehicle} ordered home: {why}",
    "home_by_mission": "{duty}: vehicle {vehicle} on its way home by its mission",
    "no_free_vehicle": "{duty}: no free vehicle",
    "fleet_short": "FLEET SHORT: no battery left for {duties} ({stations}, {short_s} s of light)",
    "station_unservable": "{station} UNSERVABLE: {sorties} sorties dropped their mission "
    "({mode}); its users stay dark {dark_s} s",
    "upload_failed": "{duty}: upload to {vehicle} failed: {reason}",
    "reallocated": "fleet re-allocated: {assignments} (dark {dark_user_s} user-s, station by "
    "station {station_by_station_user_s})",
    "switch_on": "switch on drone {vehicle}: it flies {station} #{sortie} at {launch_s} s",
    "switch_off": "switch off drone {vehicle}: landed for good ({battery_pct}%)",
}
_EVENT_LEVEL = {
    "fleet_short": "error",
    "station_unservable": "error",
    "vehicle_lost": "error",
    "left_early": "error",
    "sortie_aborted": "error",
    "overrun": "error",
    "upload_failed": "error",
    "early_leave_forecast": "warn",
    "relief_early": "warn",
    "duty_added": "warn",
    "no_free_vehicle": "warn",
    "reallocated": "warn",
}


def stations_lit(duties: Iterable[Duty]) -> int:
    """Stations with a drone on them: once each however many duties overlap there (a
    hand-over has two)."""
    return len({d.station_id for d in duties if d.state is DutyState.ON_STATION})


def run_frame(orch: Orchestrator, title: str, events: Any = None) -> Any:
    """A ``gcs.views.dashboard.DashboardFrame`` of the run right now."""
    from gcs.link.telemetry import DASHBOARD_STREAMS_HZ
    from gcs.views.dashboard import DashboardFrame, EventLine
    from gcs.views.telemetry_view import drone_views

    link = orch.link
    # The map's position and the heading come from a stream only a view reads: shown, it is
    # asked for (from the next message of each vehicle on; until then they show blank).
    link.ask_streams(DASHBOARD_STREAMS_HZ)
    now_s = orch.run_s() if orch.dispatcher is not None else 0.0
    phases: dict[int, str] = {}
    left: dict[int, float] = {}
    labels: dict[int, str] = {}
    disp = orch.dispatcher
    if disp is not None:
        for d in disp.duties:
            if d.vehicle is None:
                continue
            labels[d.vehicle] = d.id
            if d.state is DutyState.ON_STATION:
                phases[d.vehicle] = "lighting"
                left[d.vehicle] = max(0.0, d.off_at_s - now_s)
            elif d.state is DutyState.LOST:
                phases[d.vehicle] = "lost"
    for sysid in orch.switched_off:  # silent because the crew has it off: not a loss
        phases.setdefault(sysid, "off")
    # After the run the bridge stops and its heartbeats with it: silence then is not loss (the
    # run's own losses are in its duties, above).
    lost_after_s = math.inf if disp is not None and disp.finished else 5.0
    views = drone_views(link.vehicles(), link.clock.now(), phases=phases, lighting_left_s=left,
                        labels=labels, lost_after_s=lost_after_s)  # fmt: skip
    lines = []
    for ev in list(getattr(events, "events", ()))[-40:]:
        fmt = _EVENT_TEXT.get(ev["event"])
        if fmt is None:
            continue
        try:
            text = fmt.format(**ev)
        except (KeyError, ValueError):
            text = ev["event"]
        lines.append(EventLine(ev["t_s"], text, _EVENT_LEVEL.get(ev["event"], "info")))
    totals: dict[str, str] = {}
    if disp is not None:
        lit = stations_lit(disp.duties)
        flown = sum(1 for d in disp.duties if d.launched_at_s is not None)
        totals = {
            "stations lit": f"{lit}/{len(disp.stations)}",
            "sorties": f"{flown}/{len(disp.duties)}",
            "lost": str(len(disp.lost)),
        }
        light = _light_total(orch, [k for k, ph in phases.items() if ph == "lighting"])
        if light:
            totals["light"] = light
    return DashboardFrame(title, now_s, views, lines, totals, id_columns=("duty", "mode"))


def _light_total(orch: Orchestrator, lighting: list[int]) -> str:
    """Users at their lux target right now, from where the station believes each lighting
    vehicle is (its telemetry), and the least-lit user."""
    from planner.geo import geo_to_enu
    from planner.illuminance import Source, illuminance_lx

    sc = orch.plan.scenario
    vehicles = orch.link.vehicles()
    bx, by = sc.base
    sources = []
    for sysid in lighting:
        v = vehicles.get(sysid)
        if v is None or v.lat_deg is None or v.lon_deg is None or v.relative_alt_m is None:
            continue
        east, north, _ = geo_to_enu(sc.origin, v.lat_deg, v.lon_deg)
        sources.append(Source(bx + east, by + north, v.relative_alt_m))
    if not sources:
        return ""
    got = {u.id: illuminance_lx(sc.model.lamp, sources, u.x_m, u.y_m) for u in sc.users}
    met = sum(1 for u in sc.users if got[u.id] >= sc.model.target_lx(u))
    worst = min(sc.users, key=lambda u: got[u.id] / sc.model.target_lx(u))
    return (
        f"{met}/{len(sc.users)} users at target; least {worst.id} "
        f"{got[worst.id]:.1f}/{sc.model.target_lx(worst):g} lx"
    )
