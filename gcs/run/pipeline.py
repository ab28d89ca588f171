"""The whole run: plan → connect → fly → judge → report (``skylamp run``/``demo``/``regress``).

:func:`fly_scenario` plans a scenario, starts the embedded SITL + bridge (or uses a given
MAVLink link), flies it with :class:`~gcs.run.orchestrator.Orchestrator`, and writes the run
folder: event log, ``.tlog``, ``summary.json``, the SITL's own evidence and verdict
(``gcs.sitl.sitl_evidence``) and the figures (``gcs.run.run_outputs``).
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from gcs.link.mavlink_gcs import GcsLink
from gcs.run.orchestrator import Orchestrator, RunError, RunResult
from gcs.run.run_outputs import run_summary, write_run_figures
from gcs.sitl.sitl_evidence import (
    STREAM_PERIOD_S,
    EvidenceStream,
    judge_embedded,
    live_evidence,
    sitl_stats,
    sitl_track_samples,
    write_verdict_inputs,
)
from gcs.views.html_report import write_html_report
from planner.errors import SkylampError
from planner.power_on import SwitchOn, power_on_schedule

if TYPE_CHECKING:
    from gcs.run.rundir import RunDir
    from gcs.sitl.verdict import Verdict
    from planner.plan import Plan

__all__ = [
    "RunOptions",
    "RunReport",
    "check_servable",
    "default_sim_drones",
    "fly_scenario",
    "power_on_mode",
]


@dataclass
class RunOptions:
    """Everything ``skylamp run``/``demo``/``regress`` decide about one run."""

    runs_dir: str = "runs"
    mavlink_url: str | None = None  # None: the embedded SITL + bridge
    sim_drones: int | None = None  # embedded: drones to start (default: one per sortie)
    speed: float = 20.0
    seed: int = 0
    solver: str = "sa"
    sim_seed: int = 0
    battery_pct: tuple[float, ...] | None = None
    faults: Any = None  # FaultPlan or a tuple of them (embedded only)
    vehicles_timeout_s: float = 20.0
    gap_tolerance_s: float = 2.0
    allow_not_home: tuple[str, ...] = ()
    figures: bool = True
    on_tick: Callable[[Orchestrator], None] | None = None
    on_link: Callable[[GcsLink], None] | None = None
    stop_event: threading.Event | None = None  # the CLI's StopToken: set, the run lands
    # Embedded runs: lockstep (one thread, virtual clock, byte-identical replays) unless
    # realtime (today's threads and loopback sockets under a scaled clock).
    realtime: bool = False
    clock_start_s: float = 0.0  # lockstep: the virtual clock's start (random offsets, #18)
    network: Any = None  # lockstep: a sim.lockstep.network.LinkProfile for the Wi-Fi links
    pace: float | None = None  # lockstep: hold back to this many sim s per wall s (watching)
    # Embedded: the SITL's field realism (a sim.field.FieldConfig; the scene's site.floor_lux
    # and site.pads go into it); None flies exactly.
    field: Any = None
    plan: Any = None  # a planner.model.Plan of this scenario, built once for many runs
    # The planner's files of ``plan`` (:func:`plan_files`), rendered once for its many runs;
    # used only with ``plan`` (None: rendered for this run).
    plan_files: Mapping[str, bytes] | None = None
    on_warning: Callable[[str], None] | None = None  # each preflight warning, before takeoff
    confidence: float = 0.95  # the plan's (planner.confidence) and the dispatcher's forecast
    reallocate: bool = True  # fleet short: re-allocate across stations (gcs.run.reallocate)
    # When the drones are switched on (planner.power_on.SwitchOn; docs/tello-field.md#power-on):
    # "start" all at the start; "plan" each relief at its plan power-on time, cued by the
    # station and, on the lockstep SITL, switched on by its crew.
    power_on: str = "start"


@dataclass
class RunReport:
    run_dir: RunDir
    plan: Plan
    result: RunResult
    verdict: Verdict | None  # for embedded runs, None otherwise
    summary: dict[str, Any]
    latency_s: float | None  # scenario read → first takeoff command sent (wall)
    timings: dict[str, float] = field(default_factory=dict)  # wall seconds per phase
    evidence: list[Any] = field(default_factory=list)  # SITL runs: gcs.sitl.verdict.DroneEvidence
    warnings: list[str] = field(default_factory=list)  # planner.preflight, before takeoff


def _site_from_base(scenario: Any) -> Any:
    """The scene's site with its pads in metres from the base (where the SITL drones start)."""
    import dataclasses

    bx, by = scenario.base
    pads = tuple((mid, x - bx, y - by) for mid, x, y in scenario.site.pads)
    return dataclasses.replace(scenario.site, pads=pads)


def default_sim_drones(plan: Plan) -> int:
    """The SITL cannot swap batteries: every planned sortie gets its own drone, plus two
    spares for early reliefs (the measured drain runs above the model's, and the separated
    paths climb to a transit layer: docs/separation.md#energy) or a lost drone's
    replacement."""
    return max(plan.uavs_required, sum(len(st.sorties) for st in plan.stations)) + 2


def refusal_line(plan: Plan) -> str:
    """The one line that refuses a plan whose margin is negative at its confidence."""
    size = plan.scenario.fleet.size
    worst = min(plan.stations, key=lambda s: s.margin_s)
    return (
        f"fleet.size {size}: cannot keep every station lit at {plan.drain.confidence:g} "
        f"confidence (drain ×{plan.drain.factor:.3f}: {plan.dark_s:.0f} s dark, station "
        f"{worst.id} margin {worst.margin_s:.0f} s); add drones, charge them or shorten durations"
    )


def check_servable(plan: Plan) -> None:
    """Refuse (nothing flown) a plan with dark time at its confidence: the fleet cannot keep
    everyone lit."""
    if not plan.fully_lit:
        raise RunError(refusal_line(plan))


def fly_scenario(scenario_path: Any, options: RunOptions) -> RunReport:
    """Plan ``scenario_path``, fly it (embedded or on ``options.mavlink_url``), write the run
    folder and, for simulated runs, judge it from the SITL's record."""
    import time
    from pathlib import Path

    from gcs.run.rundir import RunDir
    from planner.build import build_plan
    from planner.clock import ScaledClock
    from planner.outputs import write_outputs
    from planner.scenario import load_scenario, parse_scenario

    t_read = time.perf_counter()
    if options.plan is not None:
        plan = options.plan  # planned once for many runs of one scene (fuzz seeds)
        scenario = plan.scenario
    else:
        if isinstance(scenario_path, dict):
            source = str(scenario_path.get("name", "scene"))
            scenario = parse_scenario(scenario_path, source=source)
        else:
            scenario = _load_run_scenario(Path(scenario_path), load_scenario, parse_scenario)
        plan = build_plan(
            scenario, solver=options.solver, seed=options.seed, confidence=options.confidence
        )
    t_planned = time.perf_counter()
    check_servable(plan)
    from planner.preflight import field_warnings, pad_warnings

    warnings = field_warnings(scenario, plan) + pad_warnings(scenario, plan)
    for w in warnings:
        if options.on_warning is not None:
            options.on_warning(w)
    run_dir = RunDir.create(Path(options.runs_dir), scenario.name)
    if options.plan is not None and options.plan_files is not None:
        _write_plan_files(run_dir.path, options.plan_files)
    else:
        write_outputs(plan, run_dir.path, figures=False)

    stack_cm: Any = contextlib.nullcontext(None)
    lockstep = options.mavlink_url is None and not options.realtime
    switch_on = power_on_mode(options.power_on)
    schedule = power_on_schedule(plan) if switch_on is SwitchOn.PLAN else ()
    if options.mavlink_url is None:
        from gcs.sitl.embedded import EmbeddedStack
        from gcs.sitl.lockstep import LockstepStack

        n = options.sim_drones or default_sim_drones(plan)
        battery = options.battery_pct
        if battery is None:
            battery = (scenario.fleet.battery_pct,) * n  # the charge the plan assumed
        common: dict[str, Any] = dict(
            speed=options.speed,
            seed=options.sim_seed,
            battery_pct=battery,
            faults=options.faults,
            field=options.field,
            site=_site_from_base(scenario),
            origin=scenario.origin,
            # Each SITL drone stands on its pad (the SITL's frame has the base at 0, 0).
            pads_m=tuple(
                (x - scenario.base[0], y - scenario.base[1]) for x, y in scenario.pads_for(n)
            ),
            # The fleet's firmware: "plain" drones refuse the "Re" framing (docs/tello-link.md).
            speaks_re=scenario.fleet.firmware.speaks_re,
        )
        site_pads = _site_from_base(scenario).pads
        if site_pads:
            # The bridge knows where the scene's mission pads lie: each drone fixes its
            # position over one and re-centres on its own before landing on it.
            from planner.geo import enu_to_geo

            pads = tuple(
                (mid, *enu_to_geo(scenario.origin, x, y, 0.0)[:2]) for mid, x, y in site_pads
            )
            common["bridge_options"] = {"pads": pads}
        if lockstep:
            # The crew leaves each relief off until the station's cue (sysid k is drone k-1);
            # the realtime SITL has every drone on (its cue is then a no-op).
            stack_cm = LockstepStack(
                n,
                clock_start_s=options.clock_start_s,
                network=options.network,
                pace=options.pace,
                off=frozenset(p.uav - 1 for p in schedule if not p.first_wave and p.uav <= n),
                **common,
            )
        else:
            stack_cm = EmbeddedStack(n, **common)
    evidence_cm: Any = contextlib.nullcontext(None)
    with contextlib.ExitStack() as exits:
        stack = exits.enter_context(stack_cm)
        if stack is not None:
            # Evidence kept as the run goes: a kill -9 leaves a folder that can be judged.
            write_verdict_inputs(run_dir.path, plan, options.gap_tolerance_s)
            evidence_cm = EvidenceStream(run_dir.path / "sitl", live_evidence(stack),
                                         thread=not lockstep)  # fmt: skip
            if lockstep:
                # Appended every STREAM_PERIOD_S of wall at the nominal speed, in simulated
                # time: a wall-clock thread would cut the record at a different command
                # each run.
                stack.every(STREAM_PERIOD_S * stack.clock.speed, evidence_cm.flush)
        exits.enter_context(evidence_cm)
        clock = stack.clock if stack is not None else ScaledClock(options.speed)
        url = stack.gcs_url if stack is not None else options.mavlink_url
        assert url is not None  # no --mavlink means an embedded stack
        from gcs.run.rundir import EventLog

        t0_holder: list[float] = [clock.now()]
        wall_s: Any = None
        if lockstep:
            from gcs.sitl.lockstep import LOCKSTEP_EPOCH_S

            epoch0 = LOCKSTEP_EPOCH_S
            wall_s = lambda: epoch0 + clock.now()  # noqa: E731
        else:
            epoch0 = time.time() - clock.now()
        events = EventLog(run_dir.events_path, lambda: clock.now() - t0_holder[0], wall_s)
        events.emit("plan", scenario=scenario.name, stations=len(plan.stations),
                    uavs_required=plan.uavs_required, url=url, speed=clock.speed)  # fmt: skip
        for w in warnings:
            events.emit("preflight_warning", text=w)
        try:
            link_cm = (
                stack.gcs_link(tlog_path=run_dir.tlog_path, epoch0_s=epoch0)
                if lockstep
                else GcsLink(url, clock, tlog_path=run_dir.tlog_path, epoch0_s=epoch0)
            )
            with link_cm as link:
                if options.on_link is not None:
                    options.on_link(link)
                orch = Orchestrator(
                    plan, link, events=events, vehicles_timeout_s=options.vehicles_timeout_s,
                    on_tick=options.on_tick,
                    expect_vehicles=stack.n if stack is not None else None,
                    stop=options.stop_event, reallocate=options.reallocate,
                    power_on=schedule,
                    crew=(lambda sysid: stack.switch_on(sysid - 1)) if lockstep else None,
                    crew_off=(lambda sysid: stack.switch_off(sysid - 1)) if lockstep else None,
                    tick_on_change=lockstep,
                )  # fmt: skip
                t_link = time.perf_counter()
                if lockstep:
                    vehicles = stack.run(orch.connect_steps(), orch._stop)
                    t_connected = time.perf_counter()
                    result = stack.run(orch.run_steps(vehicles), orch._stop)
                else:
                    vehicles = orch.connect()
                    t_connected = time.perf_counter()
                    result = orch.run_connected(vehicles)
        finally:
            events.close()
        verdict = None
        sitl: dict[str, Any] | None = None
        sitl_tracks: dict[str, list[Any]] | None = None
        if stack is not None:
            if options.figures:  # the tracks are the figures' alone (fuzz draws none)
                sitl_tracks = sitl_track_samples(stack, plan.scenario.base, result.t0_s)
            verdict = judge_embedded(
                plan,
                stack,
                result,
                gap_tolerance_s=options.gap_tolerance_s,
                allow_not_home=options.allow_not_home,
            )
            sitl = sitl_stats(stack)
            # The in-process bridge counts exceptions it survived: a run that went wrong
            # because of one says so.
            errors = int(getattr(stack.bridge, "_errors", 0) or 0)
            if errors:
                sitl["bridge_errors"] = errors
                sitl["bridge_last_error"] = str(getattr(stack.bridge, "_last_error", ""))
            exits.close()  # the evidence stream writes its last lines
    latency = None
    if result.first_takeoff_wall_s is not None:
        latency = result.first_takeoff_wall_s - t_read
    summary = run_summary(plan, result, verdict, latency)
    if sitl is not None:
        summary["sitl"] = sitl
    run_dir.write_json("summary.json", summary)
    if verdict is not None:
        run_dir.write_json("verdict.json", verdict.as_dict())
    if options.figures:
        write_run_figures(plan, run_dir, result, sitl_tracks)
    write_html_report(run_dir.path)  # last: it shows what the folder holds
    timings = {"plan_s": t_planned - t_read, "start_vehicles_s": t_link - t_planned,
               "connect_s": t_connected - t_link}  # fmt: skip
    if result.first_takeoff_wall_s is not None:
        timings["connected_to_takeoff_s"] = result.first_takeoff_wall_s - t_connected
    evidence = stack.evidence() if stack is not None else []
    return RunReport(run_dir, plan, result, verdict, summary, latency, timings, evidence, warnings)


def plan_files(plan: Plan) -> dict[str, bytes]:
    """The files a run folder gets of its plan (``planner.outputs.write_outputs`` without
    figures: plan.json, flight.txt, missions/), by path inside the folder. They depend on
    the plan alone: a batch of seeds of one plan renders them once (some 11 ms of CPU a
    three-station run) and each run writes the bytes."""
    import tempfile
    from pathlib import Path

    from planner.outputs import write_outputs

    with tempfile.TemporaryDirectory(prefix="skylamp-plan-") as tmp:
        root = Path(tmp)
        write_outputs(plan, root, figures=False)
        return {
            p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*"))
            if p.is_file()
        }


def _write_plan_files(folder: Any, files: Mapping[str, bytes]) -> None:
    try:
        for rel, data in files.items():
            path = folder / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
    except OSError as exc:  # as write_outputs words it
        where = exc.filename if exc.filename else str(folder)
        # write_outputs' wording and error kind (planner.plan.PlanError is a SkylampError)
        raise SkylampError(f"-o {str(folder)!r}: cannot write {where} ({exc.strerror})") from None


def power_on_mode(text: str) -> SwitchOn:
    """The run option ``power_on`` ("start" or "plan"); SkylampError naming the choices."""
    try:
        return SwitchOn(text)
    except ValueError:
        choices = ", ".join(m.value for m in SwitchOn)
        raise SkylampError(f"power_on: {text!r} is not one of {choices}") from None


def _load_run_scenario(path: Any, load: Any, parse: Any) -> Any:
    """A scenario file; a regression-suite file's ``expect`` block (``gcs.sitl.regress``) is set
    aside, so ``skylamp run tests/regress/X.json`` flies that case as planned."""
    if path.suffix.lower() == ".json" and path.is_file():
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            return load(path)  # the planner words the error
        if isinstance(data, dict) and "expect" in data:
            data.pop("expect")
            data.setdefault("name", path.stem)
            return parse(data, source=str(path), base_dir=path.parent)
    return load(path)
