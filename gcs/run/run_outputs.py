"""What a finished run writes beside its event log: ``summary.json``'s content and the
figures (from the SITL's own traces, or from the station's telemetry)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gcs.run.dispatch import landing_floor_pct
from gcs.run.orchestrator import RunResult

if TYPE_CHECKING:
    from gcs.run.rundir import RunDir
    from gcs.sitl.verdict import Verdict
    from planner.plan import Plan


def run_summary(
    plan: Plan, result: RunResult, verdict: Verdict | None, latency: float | None
) -> dict[str, Any]:
    asked = sum(u.duration_s for u in plan.scenario.users)
    landing = {
        f"vehicle{d.vehicle}": d.battery_end_pct
        for d in result.duties
        if d.vehicle is not None and d.landed_at_s is not None
    }
    out: dict[str, Any] = {
        "scenario": plan.scenario.name,
        "stations": len(plan.stations),
        "users": len(plan.scenario.users),
        "sorties_planned": sum(len(st.sorties) for st in plan.stations),
        "sorties_flown": result.sorties_flown,
        "vehicles": result.vehicles,
        "lost": result.lost,
        "interrupted": result.interrupted,
        "light_asked_min": round(asked / 60.0, 2),
        "battery_at_landing_pct": landing,
        "duration_s": round(result.end_s, 1),
        "first_takeoff_latency_s": None if latency is None else round(latency, 4),
        "duties": [
            {
                "id": d.id,
                "station": d.station_id,
                "vehicle": d.vehicle,
                "state": d.state.value,
                "reason": d.reason,
                "launched_s": None if d.launched_at_s is None else round(d.launched_at_s, 1),
                "on_station_s": None if d.on_station_at_s is None else round(d.on_station_at_s, 1),
                "landed_s": None if d.landed_at_s is None else round(d.landed_at_s, 1),
                "battery_start_pct": d.battery_start_pct,
                "battery_end_pct": d.battery_end_pct,
                "k": round(d.k, 3),
            }
            for d in result.duties
        ],
    }
    if verdict is not None:
        out["passed"] = verdict.passed
        out["users_lit"] = verdict.users_lit
        out["light_delivered_min"] = round(verdict.light_delivered_s / 60.0, 2)
        out["failures"] = verdict.failures()
        from planner.scenario import LightModel

        model = plan.scenario.model
        out["lux"] = (
            {
                u.id: {
                    "target_lx": round(model.target_lx(plan.scenario.user(u.id)), 4),
                    "min_lx": None if u.lux_min is None else round(u.lux_min, 3),
                    "median_lx": None if u.lux_median is None else round(u.lux_median, 3),
                }
                for u in verdict.users
                if u.lux_min is not None or u.first_lit_s is None
            }
            if model.light is LightModel.LUX
            else {}
        )
    return out


def write_run_figures(
    plan: Plan, run_dir: RunDir, result: RunResult, sitl_tracks: dict[str, list[Any]] | None = None
) -> None:
    """The run's figures; from the SITL's own traces when it was a simulated run (lamp and
    all), else from the MAVLink telemetry the station recorded."""
    from gcs.run.rundir import StationView, TrackSample, UserView, write_figures

    bx, by = plan.scenario.base
    stations = [
        StationView(
            st.id,
            st.center[0],
            st.center[1],
            st.altitude_m,
            st.radius_m,
            st.level,
            st.light_from_s,
            st.light_until_s,
        )  # fmt: skip
        for st in plan.stations
    ]
    users = [UserView(u.id, u.x_m, u.y_m, u.level) for u in plan.scenario.users]
    tracks = sitl_tracks or {
        f"vehicle{s}": [TrackSample(t, e + bx, n + by, u, b) for t, e, n, u, b in rows]
        for s, rows in result.samples.items()
    }
    sa_trace = None
    if plan.stations and plan.stations[0].sa.trace:
        sa_trace = [(row[0], row[2]) for row in plan.stations[0].sa.trace]
    truth = read_sitl_tracks(run_dir.path, (bx, by))
    if truth is not None:  # a simulated run: how far the station's estimate was from it
        from gcs.views.estimate_figure import drift_series, write_estimate_figure

        series = drift_series(result.samples, truth)
        write_estimate_figure(run_dir.figures_dir, series, plan.scenario.site.floor_lux)
        # The least distance between airborne drones over time, judged as the verdict does.
        from gcs.sitl.sitl_evidence import read_sitl_evidence
        from gcs.sitl.verdict import separation
        from gcs.views.separation_figure import write_separation_figure

        drones = read_sitl_evidence(run_dir.path / "sitl", (bx, by))
        t0_s = run_clock_t0_s(run_dir.path) or 0.0
        write_separation_figure(run_dir.figures_dir, separation(drones), t0_s)
    write_figures(
        run_dir.figures_dir,
        battery_tracks=truth,
        stations=stations,
        users=users,
        tracks=tracks,
        base_xy_m=(bx, by),
        tan_alpha=plan.scenario.model.tan_alpha,
        sa_trace=sa_trace,
        reserve_pct=landing_floor_pct(plan),
    )


def run_clock_t0_s(run_path: Path) -> float | None:
    """The shared clock's value when the run started (``events.jsonl``), if logged."""
    events = run_path / "events.jsonl"
    if not events.is_file():
        return None
    for line in events.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and "clock_t0_s" in rec:
            return float(rec["clock_t0_s"])
    return None


def read_sitl_tracks(run_path: Path, base: tuple[float, float]) -> dict[str, list[Any]] | None:
    """Every row of the run folder's ``sitl/drone<N>_trace.csv`` (the SITL's 10 Hz truth) as
    ``vehicle<N>`` tracks in run seconds; None when the run had no SITL (a real fleet)."""
    from gcs.run.rundir import TrackSample
    from gcs.sitl.sitl_evidence import read_sitl_evidence

    folder = run_path / "sitl"
    if not folder.is_dir():
        return None
    t0_s = run_clock_t0_s(run_path) or 0.0
    out: dict[str, list[Any]] = {}
    for d in read_sitl_evidence(folder, (0.0, 0.0)):
        rows = [TrackSample(t.time_s - t0_s, t.x_m + base[0], t.y_m + base[1], t.height_m,
                            t.battery_pct, t.lamp_on, t.flying)
                for t in d.trace if t.time_s >= t0_s - 1.0]  # fmt: skip
        out["vehicle" + d.name.removeprefix("drone")] = rows
    return out or None
