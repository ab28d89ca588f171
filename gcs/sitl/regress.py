"""Scripted SITL regression: a folder of scenarios, each flown end to end and judged.

A suite is a folder of scenario JSON files (``docs/design.md#scenario``). Each may carry an
``expect`` block,
removed before the scenario is validated, that says how to run it and what must hold::

    "expect": {
      "speed": 25,                 the clock speed the stack is tuned for (default 25): wall
                                   pace with --realtime; on the lockstep path only the
                                   speed-scaled floors (telemetry caps, timeouts) use it
      "drones": 4,                 SITL drones (default: one per planned sortie)
      "seed": 1,                   SITL seed (per-drone battery/power spread, fault draws)
      "battery_pct": [100, 35],    per-drone starting battery (default: the fleet's)
      "faults": {"all": {...}, "2": {...}}   sim.faults.FaultPlan fields for every drone
                                   ("all") or drone N (1-based); link_loss_at_s counts from
                                   the swarm's start
      "gap_tolerance_s": 2,        longest dark gap a user may see
      "min_light_pct": 100,        light delivered / asked, at least (percent)
      "max_sorties": 6,            sorties flown, at most
      "max_wall_s": 60,            wall time of the case, at most
      "lost": [2],                 drones expected to be lost (exempt from "landed at base")
      "field": {...},              fly with the SITL's field realism: sim.field.FieldConfig
                                   fields ({} = all of it; the scene's site block adds its
                                   floor light and pads), seeded by "seed"
      "spares": 1,                 drones the scene can lose and still light everyone
                                   (``skylamp fuzz`` judges light only while no more
                                   than this many are taken away)
      "error": "fleet.size",       the run must refuse with a reason containing this text,
                                   and no drone may leave the ground
      "clock_start_s": 86400.5,    the lockstep clock's start (time arithmetic far from 0)
      "power_on": "plan",          when the drones are switched on: "start" (default, all
                                   at the start) or "plan" (each relief at its plan
                                   power-on time, docs/tello-field.md#power-on)
    }

The verdict of a case comes from :mod:`gcs.sitl.verdict` (the SITL's own record), then the
``expect`` limits. :func:`write_junit` writes one ``<testcase>`` per scenario.
"""

from __future__ import annotations

import json
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from planner.errors import SkylampError
from sim.faults import FaultPlan
from sim.field import FieldConfig

__all__ = [
    "Case",
    "CaseResult",
    "load_case",
    "load_suite",
    "reseeded",
    "run_case",
    "write_junit",
]

_EXPECT_KEYS = {
    "speed",
    "drones",
    "seed",
    "battery_pct",
    "faults",
    "gap_tolerance_s",
    "min_light_pct",
    "max_sorties",
    "max_wall_s",
    "lost",
    "error",
    "spares",
    "clock_start_s",
    "field",
    "power_on",
}
_FAULT_KEYS = set(FaultPlan.__dataclass_fields__)


class SuiteError(SkylampError):
    """A suite folder or an ``expect`` block that cannot be run."""


@dataclass(frozen=True)
class Case:
    """One scenario of a suite: its validated-later JSON and its expectations."""

    name: str
    path: Path
    scenario: dict[str, Any]
    expect: dict[str, Any]

    @property
    def speed(self) -> float:
        return float(self.expect.get("speed", 25.0))

    def faults(self, n: int) -> tuple[FaultPlan | None, ...] | None:
        spec = self.expect.get("faults")
        if not spec:
            return None
        seed = int(self.expect.get("seed", 0))
        base = dict(spec.get("all", {}))
        plans: list[FaultPlan | None] = []
        for i in range(n):
            fields = {**base, **spec.get(str(i + 1), {})}
            plans.append(FaultPlan(seed=seed, **fields) if fields else None)
        return tuple(plans)


@dataclass
class CaseResult:
    case: Case
    passed: bool
    failures: list[str]
    wall_s: float
    light_asked_s: float = 0.0
    light_delivered_s: float = 0.0
    sorties: int = 0
    run_dir: str | None = None
    error: str | None = None
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def light_pct(self) -> float:
        return 100.0 * self.light_delivered_s / self.light_asked_s if self.light_asked_s else 0.0


def _shifted(plan: FaultPlan, offset_s: float) -> FaultPlan:
    """The plan with its clock times (written from the run's start) moved to a clock that
    starts at ``offset_s``."""
    if not offset_s:
        return plan
    at = plan.link_loss_at_s
    back = plan.link_restore_at_s
    crash = plan.model_crash_at_s
    return plan.with_(
        link_loss_at_s=None if at is None else at + offset_s,
        link_restore_at_s=None if back is None else back + offset_s,
        model_crash_at_s=None if crash is None else crash + offset_s,
        state_gaps=tuple((start + offset_s, length) for start, length in plan.state_gaps),
    )


def load_case(path: Path) -> Case:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise SuiteError(f"{path}: cannot read scenario ({exc})") from None
    if not isinstance(data, dict):
        raise SuiteError(f"{path}: not a JSON object")
    expect = data.pop("expect", {}) or {}
    if not isinstance(expect, dict):
        raise SuiteError(f"{path}: expect: not an object")
    unknown = set(expect) - _EXPECT_KEYS
    if unknown:
        raise SuiteError(f"{path}: expect.{sorted(unknown)[0]}: unknown key")
    for key, plan in (expect.get("faults") or {}).items():
        bad = set(plan) - _FAULT_KEYS
        if bad:
            raise SuiteError(f"{path}: expect.faults.{key}.{sorted(bad)[0]}: unknown fault")
    data.setdefault("name", path.stem)
    return Case(path.stem, path, data, expect)


def load_suite(folder: Path) -> list[Case]:
    folder = Path(folder)
    if not folder.is_dir():
        raise SuiteError(f"{folder}: not a folder")
    files = sorted(folder.glob("*.json"))
    if not files:
        raise SuiteError(f"{folder}: no scenario *.json files")
    return [load_case(p) for p in files]


def reseeded(
    cases: Sequence[Case], seeds: Sequence[int] | None, *, field: bool = False
) -> list[Case]:
    """Each case once per seed (named ``case@seed``; None keeps each case's own), with the
    field realism forced on if ``field`` (a case's own ``expect.field`` is kept)."""
    out: list[Case] = []
    for case in cases:
        exp = dict(case.expect)
        if field:
            exp.setdefault("field", {})
        for seed in seeds or (None,):
            name = case.name if seed is None else f"{case.name}@{seed}"
            e = exp if seed is None else {**exp, "seed": seed}
            out.append(Case(name, case.path, case.scenario, e))
    return out


def _no_drone_flew(runs_dir: Path) -> bool:
    # A refused run never starts the SITL (it fails at planning or preflight); a run folder
    # with a started event would show it did. Checked from the event log if one was written.
    for events in runs_dir.glob("*/events.jsonl"):
        for line in events.read_text(encoding="utf-8").splitlines():
            if '"event": "started"' in line:
                return False
    return True


def run_case(
    case: Case,
    runs_dir: Path,
    *,
    on_tick: Callable[[Any], None] | None = None,
    realtime: bool = False,
    stop: threading.Event | None = None,
) -> CaseResult:
    """Fly one case on an embedded SITL and judge it: on the lockstep path (one thread, a
    virtual clock: the same outcome every run, as fast as the code goes) unless ``realtime``
    (threads and loopback sockets under a clock ``expect.speed`` times the wall's).
    ``stop``: the CLI's token; set, the case lands its drones and ends."""
    from gcs.run.pipeline import RunOptions, fly_scenario

    exp = case.expect
    t0 = time.perf_counter()
    case_dir = Path(runs_dir) / case.name
    opts = RunOptions(
        runs_dir=str(case_dir),
        sim_drones=exp.get("drones"),
        speed=case.speed,
        sim_seed=int(exp.get("seed", 0)),
        battery_pct=tuple(exp["battery_pct"]) if "battery_pct" in exp else None,
        gap_tolerance_s=float(exp.get("gap_tolerance_s", 2.0)),
        allow_not_home=tuple(f"drone{k}" for k in exp.get("lost", ())),
        figures=False,
        on_tick=on_tick,
        realtime=realtime,
        clock_start_s=float(exp.get("clock_start_s", 0.0)),
        stop_event=stop,
        power_on=str(exp.get("power_on", "start")),
    )
    if "faults" in exp:
        n = exp.get("drones")
        if n is None:
            raise SuiteError(f"{case.path}: expect.faults needs expect.drones")
        plans = case.faults(int(n))
        if plans is not None:
            offset = opts.clock_start_s
            opts.faults = tuple(None if p is None else _shifted(p, offset) for p in plans)
    if "field" in exp:
        spec = dict(exp["field"] or {})
        unknown = set(spec) - set(FieldConfig.__dataclass_fields__) - {"pads", "lamp"}
        if unknown or "pads" in spec or "lamp" in spec:
            bad = ", ".join(sorted(unknown | ({"pads", "lamp"} & set(spec))))
            raise SuiteError(f"{case.path}: expect.field: not a FieldConfig field: {bad}")
        opts.field = FieldConfig(**spec)
    try:
        report = fly_scenario(case.scenario, opts)
    except SkylampError as exc:
        wall = time.perf_counter() - t0
        want = exp.get("error")
        if want is not None and want in str(exc):
            ok = _no_drone_flew(case_dir)
            fails = [] if ok else ["a drone took off before the run was refused"]
            return CaseResult(case, ok, fails, wall, error=str(exc))
        return CaseResult(case, False, [f"run failed: {exc}"], wall, error=str(exc))
    wall = time.perf_counter() - t0
    v = report.verdict
    failures = list(v.failures()) if v is not None else ["no verdict"]
    if "error" in exp:
        failures.insert(0, f"expected the run to be refused ({exp['error']!r}); it flew")
    asked = v.light_asked_s if v else 0.0
    delivered = v.light_delivered_s if v else 0.0
    min_pct = float(exp.get("min_light_pct", 0.0))
    pct = 100.0 * delivered / asked if asked else 0.0
    if pct + 1e-6 < min_pct:
        failures.append(f"light {pct:.1f}% of asked < {min_pct:g}%")
    sorties = report.result.sorties_flown
    if "max_sorties" in exp and sorties > int(exp["max_sorties"]):
        failures.append(f"sorties {sorties} > {exp['max_sorties']}")
    if "max_wall_s" in exp and wall > float(exp["max_wall_s"]):
        failures.append(f"wall {wall:.1f}s > {exp['max_wall_s']}s")
    lost_expected = sorted(int(k) for k in exp.get("lost", ()))
    if lost_expected and report.result.lost != lost_expected:
        failures.append(f"lost vehicles {report.result.lost}, expected {lost_expected}")
    return CaseResult(
        case,
        not failures,
        failures,
        wall,
        light_asked_s=asked,
        light_delivered_s=delivered,
        sorties=sorties,
        run_dir=str(report.run_dir.path),
        details=report.summary,
    )


def write_junit(results: Sequence[CaseResult], path: Path, suite_name: str = "skylamp") -> Path:
    """JUnit XML: one testsuite, one testcase per scenario, a <failure> per failed case."""
    root = ET.Element(
        "testsuite",
        name=suite_name,
        tests=str(len(results)),
        failures=str(sum(1 for r in results if not r.passed)),
        errors="0",
        time=f"{sum(r.wall_s for r in results):.3f}",
    )
    for r in results:
        tc = ET.SubElement(
            root, "testcase", classname=f"{suite_name}.regress", name=r.case.name,
            time=f"{r.wall_s:.3f}",
        )  # fmt: skip
        if not r.passed:
            fail = ET.SubElement(tc, "failure", message="; ".join(r.failures)[:500])
            fail.text = "\n".join(r.failures)
        out = ET.SubElement(tc, "system-out")
        out.text = json.dumps(
            {
                "light_asked_s": round(r.light_asked_s, 1),
                "light_delivered_s": round(r.light_delivered_s, 1),
                "sorties": r.sorties,
                "run_dir": r.run_dir,
                "error": r.error,
            }
        )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path
