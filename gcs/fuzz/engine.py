"""Run one scene under one seed's faults and judge it from the SITL's truth; run many.

Theory of operation
-------------------
A :class:`FuzzScene` is a regression case (:mod:`gcs.sitl.regress`: a scenario with an ``expect``
block) plus what fuzzing needs to know of its plan (how many drones fly first sorties, how
long the scene lasts, how long a relief takes to reach a station), read once. For each seed,
:func:`run_seed` draws the schedule (:mod:`gcs.fuzz.schedule`), works out what the station can
be expected to do under it (:func:`expectations`), flies the scene with the faults on the
SITL (``gcs.run.pipeline.fly_scenario``: the deterministic harness where it exists) and turns
every failed check of the SITL-judged verdict (:mod:`gcs.sitl.verdict`: users lit, battery
reserve, landed at base, no move twice by record and by physics, and any check added there
later, such as separation) into a :class:`Violation`, plus the invariants only fuzz knows:
a drone that never answers is never launched, and a run that crashes or refuses is a failure.

What the station can be expected to do (the faults it cannot be blamed for):

* a link fault (loss, delay, duplicate, reorder, state gap) takes nothing away: every check
  holds at the scene's own tolerances;
* a drone that never answers, a weak pack, and a link lost for longer than the Tello's
  auto-land silence take a drone away. While no more are taken than the scene's ``spares``,
  every user must still be lit; beyond that, light is not judged (everything else is);
* a link lost and restored may leave its users dark until the station notices and a relief
  arrives: their gap tolerance grows by the outage, the loss detection time and the longest
  reach of a station; a drone whose link was down longer than the auto-land silence may
  land where it was (exempt from "landed at base").

Seeds run in worker processes (``jobs``); each run owns its folders and, on the
deterministic path, no sockets or threads, so any number can run side by side.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import gc
import json
import shutil
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gcs.fuzz.schedule import (
    FaultKind,
    FaultSchedule,
    draw_schedule,
    fault_plans,
    long_outages,
    profile_named,
    silent_drones,
)
from gcs.fuzz.shrink import shrink
from planner.errors import SkylampError
from planner.tello import AUTO_LAND_SILENCE_S

if TYPE_CHECKING:
    from gcs.sitl.regress import Case

__all__ = [
    "Expectations",
    "FuzzScene",
    "SeedResult",
    "Violation",
    "expectations",
    "load_scene",
    "replay_command",
    "run_batch",
    "run_schedule",
    "run_seed",
    "with_firmware",
]

RUN_COMPLETED = "run completed"
SILENT_NOT_LAUNCHED = "silent drone never launched"
USERS_LIT = "users lit"
LANDED = "landed at base"


@dataclass(frozen=True)
class FuzzScene:
    """A scene to fuzz: its regression case (file, name, scenario, expectations) and the plan
    facts fuzz needs."""

    case: Case
    drones: int  # SITL drones the run starts
    flying: int  # drones the plan flies (per-drone faults land on them)
    duration_s: float  # the plan's last landing
    max_reach_s: float  # the longest takeoff → on-station of any station
    handover_s: float
    plan: Any = field(default=None, compare=False, repr=False)  # planned once, flown per seed
    # The run folder's files of ``plan`` (gcs.run.pipeline.plan_files), rendered once with it.
    plan_files: Any = field(default=None, compare=False, repr=False)

    @property
    def path(self) -> str:
        return str(self.case.path)

    @property
    def name(self) -> str:
        return self.case.name

    @property
    def scenario(self) -> dict[str, Any]:
        return self.case.scenario

    @property
    def expect(self) -> dict[str, Any]:
        return self.case.expect

    @property
    def spares(self) -> int:
        return int(self.expect.get("spares", 1))

    @property
    def gap_tolerance_s(self) -> float:
        return float(self.expect.get("gap_tolerance_s", 2.0))

    @property
    def speed(self) -> float:
        return float(self.expect.get("speed", 25.0))


def load_scene(path: str | Path) -> FuzzScene:
    """Read a scene (a regression case JSON) and plan it once; SkylampError if it cannot."""
    from gcs.run.pipeline import check_servable, default_sim_drones, plan_files
    from gcs.sitl.regress import load_case
    from planner.build import build_plan
    from planner.scenario import parse_scenario

    p = Path(path)
    case = load_case(p)
    if "error" in case.expect:
        raise SkylampError(f"{p}: a scene that must be refused cannot be fuzzed")
    scenario = parse_scenario(dict(case.scenario), source=str(p), base_dir=p.parent)
    plan = build_plan(scenario, solver="sa", seed=0)
    check_servable(plan)
    drones = int(case.expect.get("drones") or default_sim_drones(plan))
    flying = max(1, min(drones, sum(len(st.sorties) for st in plan.stations)))
    reach = max((st.profile.reach_s for st in plan.stations), default=0.0)
    return FuzzScene(case, drones, flying, plan.end_s, reach, scenario.model.handover_s, plan,
                     plan_files(plan))  # fmt: skip


@dataclass(frozen=True)
class Violation:
    """One invariant a run broke, and how."""

    invariant: str
    detail: str

    def line(self) -> str:
        return f"{self.invariant}: {self.detail}"


@dataclass(frozen=True)
class Expectations:
    """What the station can be held to under one schedule (see the module docstring)."""

    gap_tolerance_s: float
    must_light: bool
    exempt_home: tuple[int, ...]  # sysids that may land where they are
    silent: tuple[int, ...]  # sysids that never answer
    taken: tuple[int, ...]  # sysids the faults take away


def lost_after_s(speed: float) -> float:
    """How long the dispatcher waits before it calls a silent vehicle lost (run seconds),
    as :class:`gcs.run.orchestrator.Orchestrator` sets it."""
    return max(5.0, 1.0 * speed)


def expectations(scene: FuzzScene, schedule: FaultSchedule) -> Expectations:
    silent = silent_drones(schedule)
    gone = long_outages(schedule, AUTO_LAND_SILENCE_S)
    weak = {f.drone for f in schedule.of_kind(FaultKind.WEAK_PACK) if f.drone is not None}
    taken = silent | gone | weak
    gap = scene.gap_tolerance_s
    outages = schedule.of_kind(FaultKind.LINK_OUTAGE)
    if outages:
        longest = max(f.duration_s for f in outages)
        gap += longest + lost_after_s(scene.speed) + scene.max_reach_s + scene.handover_s
    return Expectations(
        gap_tolerance_s=gap,
        must_light=len(taken) <= scene.spares,
        exempt_home=tuple(sorted(gone)),
        silent=tuple(sorted(silent)),
        taken=tuple(sorted(taken)),
    )


@dataclass(frozen=True)
class SeedResult:
    """The outcome of one scene under one schedule."""

    scene: str  # the scene's path, as given
    seed: int
    schedule: FaultSchedule
    kept: tuple[int, ...] | None  # fault indices kept (None: all drawn)
    violations: tuple[Violation, ...]
    wall_s: float
    sim_s: float = 0.0
    run_dir: str | None = None
    shrunk: SeedResult | None = None
    shrink_runs: int = 0
    kept_all: int = 0  # faults drawn before shrinking

    @property
    def passed(self) -> bool:
        return not self.violations

    @property
    def first(self) -> Violation | None:
        return self.violations[0] if self.violations else None


def with_firmware(scene: FuzzScene, firmware: str) -> FuzzScene:
    """``scene`` with its fleet's firmware set (``"edu"``: the SITL drones speak the "Re"
    framing; ``"plain"``: they refuse it, and the transport falls back to plausibility)."""
    from planner.scenario import Firmware

    try:
        fw = Firmware(firmware)
    except ValueError:
        names = ", ".join(f.value for f in Firmware)
        raise SkylampError(f"--firmware: {firmware!r} is not a firmware ({names})") from None
    from gcs.run.pipeline import plan_files

    fleet = dict(scene.scenario.get("fleet", {}), firmware=fw.value)
    plan = scene.plan
    files = None
    if plan is not None:
        sc = plan.scenario
        sc = dataclasses.replace(sc, fleet=dataclasses.replace(sc.fleet, firmware=fw))
        plan = dataclasses.replace(plan, scenario=sc)
        files = plan_files(plan)  # plan.json and flight.txt say the firmware
    case = dataclasses.replace(scene.case, scenario={**scene.scenario, "fleet": fleet})
    return dataclasses.replace(scene, case=case, plan=plan, plan_files=files)


def replay_command(
    scene: str,
    seed: int,
    profile: str,
    kept: Sequence[int] | None = None,
    firmware: str | None = None,
) -> str:
    """The exact command that replays one seed (with only the ``kept`` faults)."""
    cmd = f"skylamp fuzz {scene} --profile {profile} --seed-start {seed} --seeds 1"
    if firmware is not None:
        cmd += f" --firmware {firmware}"
    if kept is not None:
        cmd += " --faults " + (",".join(map(str, kept)) if kept else "none")
    return cmd


def _run_options(**fields: Any) -> Any:
    """RunOptions with the fields this tree has (the deterministic harness adds some)."""
    from gcs.run.pipeline import RunOptions

    known = {f.name for f in dataclasses.fields(RunOptions)}
    return RunOptions(**{k: v for k, v in fields.items() if k in known})


def _has_option(name: str) -> bool:
    from gcs.run.pipeline import RunOptions

    return name in {f.name for f in dataclasses.fields(RunOptions)}


def _violations(report: Any, scene: FuzzScene, exp: Expectations) -> list[Violation]:
    out: list[Violation] = []
    verdict = report.verdict
    if verdict is None:
        return [Violation(RUN_COMPLETED, "no verdict (not a simulated run?)")]
    for check in verdict.checks:
        if check.ok:
            continue
        if check.name == USERS_LIT and not exp.must_light:
            continue  # more drones taken away than the scene can spare
        out.append(Violation(check.name, check.detail))
    launched = sorted(
        {
            d.vehicle
            for d in report.result.duties
            if d.vehicle in exp.silent and d.launched_at_s is not None
        }  # fmt: skip
    )
    if launched:
        out.append(Violation(SILENT_NOT_LAUNCHED,
                             f"drone(s) {launched} never answered and were launched"))  # fmt: skip
    return out


def run_seed(
    scene: FuzzScene,
    seed: int,
    profile: str = "default",
    *,
    kept: Sequence[int] | None = None,
    runs_dir: str | Path | None = None,
    keep_runs: bool = False,
    stop: threading.Event | None = None,
) -> SeedResult:
    """Fly ``scene`` under seed ``seed``'s faults (only ``kept`` ones if given) and judge it.

    The run folder goes under ``runs_dir`` (a temporary folder by default) and is deleted
    unless the seed failed and ``keep_runs`` is set."""

    prof = profile_named(profile)
    schedule = draw_schedule(prof, seed, drones=scene.drones, flying=scene.flying,
                             duration_s=scene.duration_s)  # fmt: skip
    if kept is not None:
        schedule = schedule.keep(kept)
    r = run_schedule(scene, schedule, runs_dir=runs_dir, keep_runs=keep_runs, stop=stop)
    return dataclasses.replace(r, kept=None if kept is None else tuple(kept))


def run_schedule(
    scene: FuzzScene,
    schedule: FaultSchedule,
    *,
    runs_dir: str | Path | None = None,
    keep_runs: bool = False,
    stop: threading.Event | None = None,
) -> SeedResult:
    """Fly ``scene`` under exactly ``schedule`` and judge it (see :func:`run_seed`); ``stop``
    set mid-run lands the drones and ends it (the CLI's token)."""
    from gcs.run.pipeline import fly_scenario

    seed = schedule.seed
    exp = expectations(scene, schedule)
    case = scene.case
    clock0 = schedule.clock_start_s if _has_option("clock_start_s") else 0.0
    plans = fault_plans(schedule, scene.drones, base=case.faults(scene.drones),
                        clock_start_s=clock0)  # fmt: skip
    battery = scene.expect.get("battery_pct")
    lost = {int(k) for k in scene.expect.get("lost", ())} | set(exp.exempt_home)
    t0 = time.perf_counter()
    own_tmp = runs_dir is None
    base_dir = (
        Path(runs_dir) if runs_dir is not None else Path(tempfile.mkdtemp(prefix="skylamp-fuzz-"))
    )
    seed_dir = base_dir / f"{scene.name}-seed{seed}"
    opts = _run_options(
        runs_dir=str(seed_dir),
        sim_drones=scene.drones,
        speed=scene.speed,
        sim_seed=seed,
        battery_pct=tuple(battery) if battery is not None else None,
        faults=plans if any(p is not None for p in plans) else None,
        gap_tolerance_s=exp.gap_tolerance_s,
        allow_not_home=tuple(f"drone{k}" for k in sorted(lost)),
        figures=False,
        realtime=False,
        clock_start_s=clock0,
        stop_event=stop,
        plan=scene.plan,
        plan_files=scene.plan_files,
        power_on=str(scene.expect.get("power_on", "start")),
    )
    violations: list[Violation]
    sim_s = 0.0
    run_dir: str | None = None
    try:
        report = fly_scenario(dict(scene.scenario), opts)
        violations = _violations(report, scene, exp)
        sim_s = float(report.result.end_s)
        run_dir = str(report.run_dir.path)
    except SkylampError as exc:
        violations = [Violation(RUN_COMPLETED, f"refused: {exc}")]
    except Exception as exc:  # a crash is what fuzz is for: report it, go on
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else ""
        violations = [Violation(RUN_COMPLETED, f"crashed: {type(exc).__name__}: {exc}{where}")]
    wall = time.perf_counter() - t0
    if violations and keep_runs:
        pass
    elif own_tmp:
        shutil.rmtree(base_dir, ignore_errors=True)
        run_dir = None
    else:
        shutil.rmtree(seed_dir, ignore_errors=True)
        run_dir = None
    return SeedResult(scene.path, seed, schedule, None, tuple(violations), wall, sim_s, run_dir,
                      kept_all=len(schedule.faults))  # fmt: skip


# --- batches --------------------------------------------------------------------------------


@contextlib.contextmanager
def _shared_heap(on: bool) -> Iterator[None]:
    """While a batch runs, what every seed shares (the imports, the scenes and their plans)
    is moved out of the collector's sight (``gc.freeze``, once: forked workers inherit it),
    so a collection walks only what the seed made; restored when the batch ends."""
    if not on:
        yield
        return
    gc.collect()  # nothing already garbage is frozen
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


@contextlib.contextmanager
def _seed_heap(on: bool) -> Iterator[None]:
    """One seed with the automatic collector off, then one collection of what it left.

    A seed leaves some 57,000 objects in reference cycles (the stack's components and their
    callbacks); the collector's own schedule ran about 150 young and one full collection per
    seed over the whole heap (0.15 to 0.25 CPU s of a three-station seed), where one
    collection at the seed's end over what the seed made takes 0.03 to 0.05
    (docs/simulation.md#cost). Nothing a run decides depends on when garbage goes."""
    if not on:
        yield
        return
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.collect()
        if was:
            gc.enable()


@dataclass(frozen=True)
class _Job:
    scene: FuzzScene
    seed: int
    profile: str
    kept: tuple[int, ...] | None
    runs_dir: str | None
    keep_runs: bool
    own_gc: bool = False


def _run_job(job: _Job, stop: threading.Event | None = None) -> SeedResult:
    with _seed_heap(job.own_gc):
        return run_seed(job.scene, job.seed, job.profile, kept=job.kept,
                        runs_dir=job.runs_dir, keep_runs=job.keep_runs, stop=stop)  # fmt: skip


@dataclass
class BatchOptions:
    seeds: int = 100
    seed_start: int = 0
    profile: str = "default"
    jobs: int = 1
    kept: tuple[int, ...] | None = None
    runs_dir: str | None = None
    keep_runs: bool = False
    shrink: int = 3  # shrink at most this many failing seeds (0: none)
    shrink_runs: int = 40  # runs one shrink may spend
    on_result: Callable[[SeedResult], None] | None = None
    stop: threading.Event | None = None  # the CLI's token: no new seed starts once set
    # The batch owns the garbage collector (:func:`_seed_heap`): for a process that runs only
    # the batch (the CLI); a process that goes on after it (a test) keeps its own.
    own_gc: bool = False


def _results(
    jobs: Sequence[_Job], workers: int, stop: threading.Event | None
) -> Iterator[SeedResult]:
    """Each job's result in order; none starts after ``stop`` is set. In this process for
    one worker (the token also lands a run in the air), else in forked worker processes
    (which inherit the parent's imports and, in tests, its patches; the signals stay blocked
    in them, so a Ctrl-C lets each finish its seed while the rest are cancelled)."""
    if workers <= 1:
        for job in jobs:
            if stop is not None and stop.is_set():
                return
            yield _run_job(job, stop)
        return
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
        futures = [ex.submit(_run_job, j) for j in jobs]
        try:
            for fut in futures:
                while True:
                    if stop is not None and stop.is_set():
                        return
                    try:
                        result = fut.result(timeout=0.2)
                    except TimeoutError:
                        continue
                    break
                yield result
        finally:
            for fut in futures:
                fut.cancel()


def run_batch(scenes: Sequence[FuzzScene], options: BatchOptions) -> list[SeedResult]:
    """Every scene under seeds ``seed_start .. seed_start + seeds - 1``; failing seeds are
    then shrunk (:func:`gcs.fuzz.shrink.shrink`), the first ``options.shrink`` of them."""
    profile_named(options.profile)  # a bad name fails before anything flies
    with _shared_heap(options.own_gc):
        return _batch(scenes, options)


def _batch(scenes: Sequence[FuzzScene], options: BatchOptions) -> list[SeedResult]:
    o = options
    jobs = [
        _Job(sc, seed, o.profile, o.kept, o.runs_dir, o.keep_runs, o.own_gc)
        for sc in scenes
        for seed in range(options.seed_start, options.seed_start + options.seeds)
    ]
    results: list[SeedResult] = []
    for r in _results(jobs, options.jobs, options.stop):
        results.append(r)
        if options.on_result is not None:
            options.on_result(r)
    by_path = {sc.path: sc for sc in scenes}
    shrunk = 0
    for i, r in enumerate(results):
        if options.stop is not None and options.stop.is_set():
            break
        if r.passed or shrunk >= options.shrink or options.kept is not None:
            continue
        if len(r.schedule.faults) <= 1:
            continue
        shrunk += 1
        rerun = functools.partial(_rerun, own_gc=options.own_gc)
        results[i] = shrink(
            by_path[r.scene], r, options.profile, run=rerun, budget=options.shrink_runs
        )
    return results


def _rerun(
    scene: FuzzScene, seed: int, profile: str, kept: Sequence[int], *, own_gc: bool = False
) -> SeedResult:
    with _seed_heap(own_gc):
        return run_seed(scene, seed, profile, kept=kept)


def result_json(r: SeedResult, profile: str, firmware: str | None = None) -> str:
    """One seed as a JSON line: scene, seed, pass, violations, faults, wall, replay."""
    replay = replay_command(r.scene, r.seed, profile, r.kept, firmware)
    return json.dumps({
        "scene": r.scene, "seed": r.seed, "passed": r.passed,
        "violations": [v.line() for v in r.violations],
        "faults": r.schedule.describe(), "wall_s": round(r.wall_s, 3),
        "sim_s": round(r.sim_s, 1), "replay": replay,
    })  # fmt: skip
