"""End-to-end benchmark: request-to-first-takeoff latency and light delivered per wall second.

Run: ``python bench/e2e.py [--quick]``. Every figure comes from this one run on this machine.

1. **Latency** for 10, 100 and 1,000 users (a crowd in three groups a few metres across, so
   three stations): from reading the scenario to the first takeoff command sent over MAVLink
   (``MISSION_START`` acknowledged after arming), flown on the embedded SITL + bridge. The
   phases are reported apart: planning; starting the embedded SITL + bridge (absent with a
   real bridge); MAVLink discovery (heartbeats at 1 Hz simulated, plus telemetry and the
   battery failsafe parameter); connected → first takeoff (preflight upload of every
   station's mission, then upload + arm + start of the first). The target (< 1 s at 1,000
   users) is on the station's own work: planning plus connected → first takeoff.
2. **Throughput** of the regression suite (``tests/regress``): simulated user-minutes of light
   delivered per wall second, the suite's total wall time, and pass count.
3. **Leave-time forecast** (issue 16, ``--leave-only`` for this part alone): one lockstep
   flight of ``tests/holds/three-stations-45pct-fleet11.json`` (11 drones at 45 %, reliefs,
   the SITL's spread, seed 0). 30, 60 and 120 s after each launch the dispatcher's forecast
   of when the drone must leave (``Duty.must_leave_s``, at the drain estimate's 95 % bound)
   is compared with the truth: the same threshold reached by the SITL's own charge and drain
   factor (from its trace: the hover's exact slope against the model's). Error = forecast −
   truth (negative: the forecast leaves early, by design of the bound).
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import time
from pathlib import Path

sys.path[0] = str(Path(__file__).resolve().parents[1])

from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from gcs.run.pipeline import RunOptions, fly_scenario  # noqa: E402
from gcs.sitl.regress import load_suite, run_case  # noqa: E402

GROUPS = ((3.0, 3.0, 1), (-4.0, 5.0, 2), (6.0, -3.0, 3))


def crowd(n: int, seed: int = 0) -> dict:  # type: ignore[type-arg]
    rng = random.Random(seed)
    users = []
    for i in range(n):
        gx, gy, level = GROUPS[i % len(GROUPS)]
        spread = {1: 0.4, 2: 0.8, 3: 1.2}[level]
        users.append({"id": f"u{i}", "x": round(gx + rng.uniform(-spread, spread), 3),
                      "y": round(gy + rng.uniform(-spread, spread), 3), "level": level,
                      "duration_s": 30})  # fmt: skip
    return {"name": f"crowd-{n}", "users": users}


def latency_rows(sizes: list[int], speed: float) -> list[dict]:  # type: ignore[type-arg]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            scene = Path(tmp) / f"crowd-{n}.json"
            scene.write_text(json.dumps(crowd(n)))
            opts = RunOptions(runs_dir=tmp, speed=speed, figures=False)
            report = fly_scenario(str(scene), opts)
            t = report.timings
            station = t["plan_s"] + t.get("connected_to_takeoff_s", float("nan"))
            rows.append({"users": n, "stations": len(report.plan.stations),
                         "total_s": report.latency_s, "station_s": station, **t,
                         "passed": report.verdict.passed if report.verdict else None})  # fmt: skip
    return rows


def throughput(suite: Path) -> dict:  # type: ignore[type-arg]
    cases = load_suite(suite)
    t0 = time.perf_counter()
    light = 0.0
    passed = 0
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            r = run_case(case, Path(tmp))
            light += r.light_delivered_s
            passed += r.passed
    wall = time.perf_counter() - t0
    return {"cases": len(cases), "passed": passed, "wall_s": wall,
            "light_min": light / 60.0, "light_min_per_wall_s": light / 60.0 / wall}  # fmt: skip


HOLD_SCENE = (
    Path(__file__).resolve().parents[1] / "tests" / "holds" / "three-stations-45pct-fleet11.json"
)
MARKS_S = (30.0, 60.0, 120.0)


def leave_forecast_errors(scene: Path = HOLD_SCENE, seed: int = 0) -> dict[float, list[float]]:
    """Forecast − true leave time (s) per mark, over the flight's sorties that reached it."""
    captured: list[tuple[int, float, float, float]] = []  # vehicle, mark, run s, forecast
    seen: set[tuple[str, float]] = set()
    orch_ref: dict[str, object] = {}

    def on_tick(orch: object) -> None:
        orch_ref["o"] = orch
        disp = getattr(orch, "dispatcher", None)
        if disp is None:
            return
        now = orch.run_s()  # type: ignore[attr-defined]
        for d in disp.duties:
            if d.launched_at_s is None or d.must_leave_s is None or d.vehicle is None:
                continue
            if d.state.value not in ("outbound", "on_station"):
                continue
            for mark in MARKS_S:
                if now - d.launched_at_s >= mark and (d.id, mark) not in seen:
                    seen.add((d.id, mark))
                    captured.append((d.vehicle, mark, now, d.must_leave_s))

    with tempfile.TemporaryDirectory() as tmp:
        report = fly_scenario(str(scene), RunOptions(runs_dir=tmp, sim_seed=seed, figures=False,
                                                     solver="exact", on_tick=on_tick))  # fmt: skip
    orch = orch_ref["o"]
    disp = orch.dispatcher  # type: ignore[attr-defined]
    cfg = disp.config
    t0 = report.result.t0_s
    pct_per_j = 100.0 / cfg.battery_j
    errors: dict[float, list[float]] = {m: [] for m in MARKS_S}
    for vehicle, mark, now, forecast in captured:
        idx = disp.vehicles.index(vehicle)
        trace = [s for s in report.evidence[idx].trace]
        duty = next(d for d in disp.duties if d.vehicle == vehicle and d.launched_at_s is not None
                    and d.launched_at_s <= now)  # fmt: skip
        st = disp.stations[duty.station_id]
        hover = [s for s in trace if s.lamp_on and s.flying]
        if len(hover) < 20:
            continue
        a, b = hover[5], hover[-5]
        rate = st.light_w * pct_per_j
        k_true = (a.battery_pct - b.battery_pct) / (b.time_s - a.time_s) / rate
        at = min(trace, key=lambda s: abs(s.time_s - t0 - now))
        flown = now - duty.launched_at_s
        out_left_s = max(0.0, st.reach_s - flown)
        out_left = k_true * max(0.0, disp._expected_drain_pct(st, st.reach_s)
                                - disp._expected_drain_pct(st, flown))  # fmt: skip
        threshold = cfg.reserve_pct + cfg.margin_pct + k_true * st.inbound_j * pct_per_j
        truth = now + out_left_s + max(0.0, at.battery_pct - out_left - threshold) / (k_true * rate)
        errors[mark].append(forecast - truth)
    return errors


def _pct(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(round(q * (len(v) - 1))))]


def print_leave_forecast(console: Console) -> None:
    table = Table(title="leave-time forecast error (forecast − truth, s), one run",
                  title_justify="left")  # fmt: skip
    for col in ("into sortie", "sorties", "median", "median |e|", "p95 |e|"):
        table.add_column(col, justify="right")
    for mark, errs in leave_forecast_errors().items():
        if not errs:
            table.add_row(f"{mark:.0f} s", "0", "-", "-", "-")
            continue
        absd = [abs(e) for e in errs]
        table.add_row(f"{mark:.0f} s", str(len(errs)), f"{_pct(errs, 0.5):+.1f}",
                      f"{_pct(absd, 0.5):.1f}", f"{_pct(absd, 0.95):.1f}")  # fmt: skip
    console.print(table)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="latency only for 10 and 100 users")
    ap.add_argument("--speed", type=float, default=40.0, help="SITL clock speed (default 40)")
    ap.add_argument("--no-suite", action="store_true", help="skip the throughput part")
    ap.add_argument("--leave-only", action="store_true", help="only the leave-time forecast")
    args = ap.parse_args()
    console = Console(width=max(120, Console().width))
    if args.leave_only:
        print_leave_forecast(console)
        return 0
    sizes = [10, 100] if args.quick else [10, 100, 1000]
    table = Table(title="request → first takeoff (wall seconds)", title_justify="left")
    for col in ("users", "stations", "plan", "start SITL+bridge", "discovery",
                "connected→takeoff", "station total", "end to end", "verdict"):  # fmt: skip
        table.add_column(col, justify="right")
    for r in latency_rows(sizes, args.speed):
        table.add_row(
            str(r["users"]), str(r["stations"]), f"{r['plan_s']:.3f}",
            f"{r['start_vehicles_s']:.3f}", f"{r['connect_s']:.3f}",
            f"{r['connected_to_takeoff_s']:.3f}", f"{r['station_s']:.3f}",
            f"{r['total_s']:.3f}", "pass" if r["passed"] else "FAIL",
        )  # fmt: skip
    console.print(table)
    console.print("target: station total (plan + connected→takeoff) < 1 s at 1,000 users")
    if not args.no_suite:
        t = throughput(Path(__file__).resolve().parents[1] / "tests" / "regress")
        console.print(
            f"regression suite: {t['passed']}/{t['cases']} passed in {t['wall_s']:.1f} s wall; "
            f"{t['light_min']:.1f} simulated user-minutes of light delivered = "
            f"{t['light_min_per_wall_s']:.2f} user-minutes per wall second"
        )
    print_leave_forecast(console)
    return 0


if __name__ == "__main__":
    sys.exit(main())
