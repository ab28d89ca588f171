"""What the embedded SITL recorded of a run: the verdict judged from it, its per-drone traces
and command records written to the run folder, and its counters."""

from __future__ import annotations

import dataclasses
import json
import math
import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from gcs.run.dispatch import landing_floor_pct
from gcs.run.orchestrator import RunResult

if TYPE_CHECKING:
    from pathlib import Path

    from gcs.sitl.embedded import EmbeddedStack
    from gcs.sitl.verdict import DroneEvidence, LandingModel, MotionTotals, Swap, UserNeed, Verdict
    from planner.mission import MissionItem
    from planner.plan import Plan


def user_needs(plan: Plan) -> list[UserNeed]:
    from gcs.sitl.verdict import UserNeed
    from planner.scenario import LightModel

    model = plan.scenario.model
    lux = model.light is LightModel.LUX
    return [
        UserNeed(
            u.id,
            u.x_m,
            u.y_m,
            *model.user_range_m(u),
            u.duration_s,
            target_lx=model.target_lx(u) if lux else None,
        )  # fmt: skip
        for u in plan.scenario.users
    ]


def mission_route(
    plan: Plan, items: Sequence[MissionItem], pad_xy_m: tuple[float, float]
) -> list[tuple[float, float, float]]:
    """The points (scene metres, height above the base) a mission flies through, from a drone
    on the ground at ``pad_xy_m``: the takeoff's own climb, each positional item, the return
    to launch at the height it is flown, the landing."""
    from planner.geo import geo_to_enu
    from planner.mission import (
        MAV_CMD_NAV_LAND,
        MAV_CMD_NAV_LOITER_TIME,
        MAV_CMD_NAV_LOITER_UNLIM,
        MAV_CMD_NAV_RETURN_TO_LAUNCH,
        MAV_CMD_NAV_TAKEOFF,
        MAV_CMD_NAV_WAYPOINT,
    )
    from planner.tello import TAKEOFF_HEIGHT_M

    bx, by = plan.scenario.base
    px, py = pad_xy_m
    points = [(px, py, 0.0)]

    def scene_xy(item: MissionItem) -> tuple[float, float]:
        e, n, _ = geo_to_enu(plan.scenario.origin, item.x_lat, item.y_lon)
        return e + bx, n + by

    for item in items:
        x, y, h = points[-1]
        if item.command == MAV_CMD_NAV_TAKEOFF:
            points += [(px, py, TAKEOFF_HEIGHT_M), (px, py, item.z_alt)]
        elif item.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME,
                              MAV_CMD_NAV_LOITER_UNLIM):  # fmt: skip
            points.append((*scene_xy(item), item.z_alt))
        elif item.command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            points.append((px, py, h))
        elif item.command == MAV_CMD_NAV_LAND:
            where = scene_xy(item) if item.x_lat or item.y_lon else (x, y)
            points += [(*where, h), (*where, 0.0)]
    return points


def motion_budgets(
    plan: Plan, result: RunResult, drones: Sequence[DroneEvidence]
) -> dict[str, MotionTotals]:
    """What each drone's launched duties need it to fly (:func:`gcs.sitl.verdict.route_motion`),
    keyed like the evidence (``drone<sysid>``)."""
    from gcs.run.dispatch import duty_mission
    from gcs.sitl.verdict import MotionTotals, route_motion
    from planner.legs import WITNESS_CM

    # Plain firmware flies each level leg with a height witness (docs/tello-link.md).
    witness = 0 if plan.scenario.fleet.firmware.speaks_re else WITNESS_CM

    pads = {}
    for d in drones:
        x0, y0 = (d.trace[0].x_m, d.trace[0].y_m) if d.trace else (0.0, 0.0)
        pads[d.name] = (x0 + d.scene_offset_m[0], y0 + d.scene_offset_m[1])
    out: dict[str, MotionTotals] = {d.name: MotionTotals() for d in drones}
    for duty in result.duties:
        if duty.vehicle is None or duty.launched_at_s is None:
            continue
        name = f"drone{duty.vehicle}"
        pad = pads.get(name, plan.scenario.base)
        items = duty_mission(plan, duty.station_id, duty.light_s, pad_xy_m=pad,
                             layer_m=duty.layer_m or None, gated=duty.gated)  # fmt: skip
        route = mission_route(plan, items, pad)
        # Each leg may end in a climb correction under the SDK's 20 cm (flown as up 20+d,
        # down 20): a separated path has several vertical legs, each allowed that 0.4 m.
        legs = sum(1 for a, b in zip(route, route[1:], strict=False) if a[2] != b[2])
        slack = MotionTotals(0.0, 0.4 * legs, 0.0)
        out[name] = out.get(name, MotionTotals()) + route_motion(route, (), witness) + slack
    return out


def swaps_of(plan: Plan, result: RunResult) -> list[Swap]:
    """Every hand-over of the run: a duty on station at a station that had one before it,
    at the moment it got there (SITL time), with the station's users."""
    from gcs.sitl.verdict import Swap

    users = {st.id: st.users for st in plan.stations}
    out = []
    first: dict[str, float] = {}
    for d in sorted(result.duties, key=lambda x: x.on_station_at_s or math.inf):
        if d.on_station_at_s is None:
            continue
        if d.station_id in first:
            out.append(Swap(d.station_id, d.id, result.t0_s + d.on_station_at_s,
                            tuple(users.get(d.station_id, ()))))  # fmt: skip
        else:
            first[d.station_id] = d.on_station_at_s
    return out


def landing_model(stack: EmbeddedStack) -> LandingModel | None:
    """The landing tolerance of a field-realism SITL (its error model and mission pads);
    None for the exact SITL."""
    from gcs.sitl.verdict import LandingModel
    from sim.field import with_site

    setup = getattr(stack, "setup", None)
    field = None if setup is None else with_site(setup.field, setup.site)
    if field is None:
        return None
    return LandingModel(
        move_error_frac=field.move_error_frac,
        heading_error_deg=field.heading_error_deg,
        hover_drift_m_s=field.hover_drift_cm_min / 6000.0,
        pads_m=tuple((pad.x_m, pad.y_m) for pad in field.pads),
    )


def judge_embedded(
    plan: Plan,
    stack: EmbeddedStack,
    result: RunResult,
    *,
    gap_tolerance_s: float,
    allow_not_home: tuple[str, ...] = (),
) -> Verdict:
    from gcs.sitl.verdict import judge

    model = plan.scenario.model
    drones = stack.evidence(scene_offset_m=plan.scenario.base)
    judged = [d for d in drones if d.name not in allow_not_home]
    verdict = judge(
        user_needs(plan),
        drones,
        tan_alpha=model.tan_alpha,
        reserve_pct=landing_floor_pct(plan),
        gap_tolerance_s=gap_tolerance_s,
        start_s=result.t0_s - 1.0,
        motion_budgets=motion_budgets(plan, result, drones),
        contacts=list(getattr(getattr(stack.swarm, "bodies", None), "contacts", ())),
        swaps=swaps_of(plan, result),
        lamp=model.lamp,
        landing=landing_model(stack),
    )
    if allow_not_home:
        # Lost drones land where the link died: judge "landed at base" on the others only.
        home = judge([], judged, tan_alpha=model.tan_alpha, reserve_pct=landing_floor_pct(plan),
                     start_s=result.t0_s - 1.0)  # fmt: skip
        checks = tuple(
            next(c for c in home.checks if c.name == "landed at base")
            if c.name == "landed at base"
            else c
            for c in verdict.checks
        )
        verdict = dataclasses.replace(verdict, checks=checks)
    return verdict


TRACE_HEADER = "time_s,x_m,y_m,height_m,yaw_deg,battery_pct,flying,lamp_on\n"
STREAM_PERIOD_S = 0.5  # wall seconds between appends while flying (what a kill -9 can lose)
VERDICT_INPUTS = "verdict_inputs.json"


_TRACE_ROW = "%.2f,%.3f,%.3f,%.3f,%.1f,%.2f,%d,%d\n"  # one sample's line, as TRACE_HEADER
_TRACE_POSE = "%.3f,%.3f,%.3f,%.1f,"  # x_m, y_m, height_m, yaw_deg
_TRACE_FLAGS = ",%d,%d\n"  # flying, lamp_on
_TRACE_REST = "%.2f,%s%.2f%s"  # time_s, the pose's cells, battery_pct, the flags' cells


def _trace_rows(rows: Sequence[Any]) -> str:
    """The CSV lines of ``rows`` (each as ``_TRACE_ROW`` formats it; %d writes a flag as 1 or 0,
    as ``int()`` does).

    This runs for every 10 Hz sample of every drone (some 40,000 a three-station seed), and
    formatting the floats is its whole cost. A drone on its pad or hovering keeps its pose:
    the SITL appends the very same float objects sample after sample (nine samples in ten of
    a three-station seed), so a pose made of the previous sample's objects (``is``, not
    ``==``: 0.0 and -0.0 are equal and print apart) reuses its cells, as do the flags, and
    only the time and the battery are formatted."""
    out: list[str] = []
    add = out.append
    x = y = h = yaw = flying = lamp = None
    pose = flags = ""
    for r in rows:
        if not (r[1] is x and r[2] is y and r[3] is h and r[4] is yaw):
            x, y, h, yaw = r[1], r[2], r[3], r[4]
            pose = _TRACE_POSE % (x, y, h, yaw)
        if not (r[6] is flying and r[7] is lamp):
            flying, lamp = r[6], r[7]
            flags = _TRACE_FLAGS % (flying, lamp)
        add(_TRACE_REST % (r[0], pose, r[5], flags))
    return "".join(out)


_RECORD_LINE = ('{"index": %s, "time_s": %s, "text": %s, "kind": %s, "delivered": %s, '
                '"executed": %s, "reply": %s}\n')  # fmt: skip
_REPLY_LINE = '{"time_s": %s, "command_index": %s, "dropped": %s}\n'
_JSON_STRING = json.encoder.encode_basestring_ascii  # what json.dumps writes for a str
_JSON_WORDS = {None: "null", True: "true", False: "false"}


def _json(v: Any) -> str:
    """``json.dumps(v)`` for one field of a record line, without a dict and an encoder per
    line (some 2,500 lines a three-station seed): a str, an int, a finite float, a flag or
    None as json writes them; anything else through json.dumps itself."""
    t = type(v)
    if t is str:
        return _JSON_STRING(v)
    if t is bool or v is None:
        return _JSON_WORDS[v]
    if t is int:
        return int.__repr__(v)
    if t is float and math.isfinite(v):
        return float.__repr__(v)
    return json.dumps(v)


def _record_line(c: Any) -> str:
    """One command's line, as ``json.dumps`` of its fields' dict writes it."""
    return _RECORD_LINE % (_json(c.index), _json(round(c.time_s, 3)), _json(c.text),
                           _json(c.kind), _json(c.delivered), _json(c.executed),
                           _json(c.reply))  # fmt: skip


def _reply_line(r: Any) -> str:
    return _REPLY_LINE % (_json(round(r.time_s, 3)), _json(r.command_index), _json(r.dropped))


def live_evidence(stack: EmbeddedStack) -> Callable[[], list[DroneEvidence]]:
    """What :class:`EvidenceStream` reads of ``stack`` (entered): each SITL drone's own trace
    and record lists, which the SITL goes on appending to, named as ``stack.evidence()``
    names them. The stream takes only what is new from them; ``stack.evidence()`` copies
    every list whole, which at one append every 12.5 simulated s copied a three-station
    seed's 40,000 trace samples some 30 times over."""
    from gcs.sitl.verdict import DroneEvidence

    def read() -> list[DroneEvidence]:
        assert stack.swarm is not None, "enter the stack first"
        out = []
        for i, d in enumerate(stack.swarm.drones):
            rec: Any = d.record
            out.append(DroneEvidence(f"drone{i + 1}", d.trace, getattr(rec, "commands", rec),
                                     getattr(rec, "replies", ())))  # fmt: skip
        return out

    return read


class EvidenceStream:
    """The SITL's record and trace appended to ``folder`` as the run goes (every
    STREAM_PERIOD_S of wall time, flushed), so a run killed with -9 keeps its evidence up to
    the last append: ``<drone>_trace.csv``, ``<drone>_record.jsonl``, ``<drone>_replies.jsonl``.

    A command's line is written once the SITL has taken it in (its ``executed`` and
    ``delivered`` are known on arrival); its reply may be missing from a killed run's last
    lines. Use as a context manager around the flight; ``close`` writes the rest.
    """

    def __init__(self, folder: Path, evidence: Any, *, thread: bool = True) -> None:
        """``thread=False`` (the lockstep path) starts no wall-clock thread: the owner calls
        :meth:`flush` at simulated instants, so what each append holds is the same every run."""
        self.folder = folder
        self._evidence = evidence  # () -> list[DroneEvidence-like] with live lists
        self._threaded = thread
        self._done: dict[str, tuple[int, int, int]] = {}
        self._files: dict[str, tuple[Any, Any, Any]] = {}
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> EvidenceStream:
        self.folder.mkdir(parents=True, exist_ok=True)
        self.flush()
        if self._threaded:
            self._thread = threading.Thread(target=self._run, name="evidence", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        while not self._stop.wait(STREAM_PERIOD_S):
            self.flush()

    def flush(self) -> None:
        """Append what the SITL recorded since the last call, and flush the files."""
        with self._lock:
            for d in self._evidence():
                files = self._files.get(d.name)
                if files is None:
                    trace = open(self.folder / f"{d.name}_trace.csv", "w", encoding="utf-8")  # noqa: SIM115
                    trace.write(TRACE_HEADER)
                    record = open(self.folder / f"{d.name}_record.jsonl", "w", encoding="utf-8")  # noqa: SIM115
                    replies = open(self.folder / f"{d.name}_replies.jsonl", "w", encoding="utf-8")  # noqa: SIM115
                    files = self._files[d.name] = (trace, record, replies)
                n_trace, n_record, n_replies = self._done.get(d.name, (0, 0, 0))
                # Only what is new (one slice each: the SITL thread may append meanwhile);
                # copying the whole run's lists every flush grew with the run's square.
                trace_rows = list(d.trace[n_trace:])
                commands = list(d.record[n_record:])
                reply_rows = list(d.replies[n_replies:])
                files[0].write(_trace_rows(trace_rows))
                files[1].writelines(_record_line(c) for c in commands)
                files[2].writelines(_reply_line(r) for r in reply_rows)
                for f in files:
                    f.flush()
                self._done[d.name] = (n_trace + len(trace_rows), n_record + len(commands),
                                      n_replies + len(reply_rows))  # fmt: skip

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
        self.flush()
        with self._lock:
            for files in self._files.values():
                for f in files:
                    f.close()
            self._files.clear()


def write_verdict_inputs(folder: Path, plan: Plan, gap_tolerance_s: float) -> Path:
    """What :func:`recompute_verdict` needs besides the SITL evidence, written when the run
    starts (so a killed run can still be judged from its folder)."""
    import dataclasses as dc

    from planner.scenario import LightModel

    model = plan.scenario.model
    data = {
        "users": [dc.asdict(u) for u in user_needs(plan)],
        "tan_alpha": model.tan_alpha,
        "reserve_pct": landing_floor_pct(plan),
        "gap_tolerance_s": gap_tolerance_s,
        "scene_offset_m": list(plan.scenario.base),
        "lamp": dc.asdict(model.lamp) if model.light is LightModel.LUX else None,
    }
    path = folder / VERDICT_INPUTS
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    return path


def read_sitl_evidence(folder: Path, scene_offset_m: tuple[float, float]) -> list[DroneEvidence]:
    """The evidence :class:`EvidenceStream` left in ``folder`` (whole or cut by a kill)."""
    from types import SimpleNamespace

    from gcs.sitl.verdict import DroneEvidence
    from sim.record import TraceSample

    out = []
    for trace_path in sorted(folder.glob("*_trace.csv")):
        name = trace_path.name.removesuffix("_trace.csv")
        trace = []
        for line in trace_path.read_text(encoding="utf-8").splitlines()[1:]:
            cells = line.split(",")
            if len(cells) != 8:
                continue  # a line cut by the kill
            try:
                t_s, x_m, y_m, h_m, yaw_deg, battery_pct = (float(v) for v in cells[:6])
                trace.append(TraceSample(t_s, x_m, y_m, h_m, yaw_deg, battery_pct,
                                         cells[6] == "1", cells[7] == "1"))  # fmt: skip
            except ValueError:
                continue

        def rows(path: Path) -> list[dict[str, Any]]:
            got = []
            if path.exists():
                for line in path.read_text(encoding="utf-8").splitlines():
                    try:
                        got.append(json.loads(line))
                    except json.JSONDecodeError:
                        continue  # cut by the kill
            return got

        record = [SimpleNamespace(**r) for r in rows(folder / f"{name}_record.jsonl")]
        replies = [SimpleNamespace(**r) for r in rows(folder / f"{name}_replies.jsonl")]
        out.append(DroneEvidence(name, trace, record, replies, scene_offset_m))
    return out


def recompute_verdict(run_dir: Path) -> Verdict:
    """Judge a run again from its folder alone: ``verdict_inputs.json`` and ``sitl/``. The
    motion-budget check needs the run's duties and is left out here."""
    from gcs.sitl.verdict import UserNeed, judge
    from planner.errors import SkylampError
    from planner.illuminance import Lamp

    path = run_dir / VERDICT_INPUTS
    if not path.is_file() or not (run_dir / "sitl").is_dir():
        raise SkylampError(f"{run_dir}: not a simulated run folder ({VERDICT_INPUTS}, sitl/)")
    data = json.loads(path.read_text(encoding="utf-8"))
    offset = (float(data["scene_offset_m"][0]), float(data["scene_offset_m"][1]))
    drones = read_sitl_evidence(run_dir / "sitl", offset)
    start_s = -math.inf
    events = run_dir / "events.jsonl"
    if events.exists():
        for line in events.read_text(encoding="utf-8").splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if "clock_t0_s" in rec:
                start_s = float(rec["clock_t0_s"]) - 1.0
                break
    lamp = Lamp(**data["lamp"]) if data.get("lamp") else None
    return judge([UserNeed(**u) for u in data["users"]], drones, tan_alpha=data["tan_alpha"],
                 reserve_pct=data["reserve_pct"], gap_tolerance_s=data["gap_tolerance_s"],
                 start_s=start_s, lamp=lamp)  # fmt: skip


def sitl_stats(stack: EmbeddedStack) -> dict[str, Any]:
    """What the SITL saw per drone: datagrams received, lost by faults, motions run."""
    out: dict[str, Any] = {}
    for d in stack.evidence():
        out[d.name] = {
            "commands": len(d.record),
            "commands_dropped": sum(1 for c in d.record if not c.delivered),
            "replies_dropped": sum(1 for r in d.replies if r.dropped),
            "motions": sum(1 for c in d.record if c.executed),
        }
    return out


def sitl_track_samples(
    stack: EmbeddedStack, base: tuple[float, float], t0_s: float, period_s: float = 0.5
) -> dict[str, list[Any]]:
    """The SITL's own pose traces (with lamp and flying), in run seconds, thinned."""
    from gcs.run.rundir import TrackSample

    out: dict[str, list[Any]] = {}
    for i, d in enumerate(stack.evidence()):
        rows: list[Any] = []
        last = -math.inf
        for t in d.trace:
            if t.time_s < t0_s - 1.0 or t.time_s - last < period_s:
                continue
            last = t.time_s
            rows.append(TrackSample(t.time_s - t0_s, t.x_m + base[0], t.y_m + base[1],
                                    t.height_m, t.battery_pct, t.lamp_on, t.flying))  # fmt: skip
        out[f"vehicle{i + 1}"] = rows
    return out
