"""Output files: flight.txt (DJI swarm grammar), QGC .plan / .waypoints, figures, goldens.

Golden files live in ``tests/golden/golden-scene/`` and are the outputs of
``tests/golden/golden-scene.json``. After an intended change to the writers, regenerate them
with::

    SKYLAMP_REGEN_GOLDEN=1 pytest tests/test_outputs.py -k golden

and review the diff before committing.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import replace
from pathlib import Path

import pytest
from pymavlink import mavutil, mavwp

from gcs.tello.flight_text import Command, parse_flight_text
from planner import mission as mi
from planner.build import build_plan
from planner.flight_text import climb_commands, flight_lines, go_commands
from planner.geo import enu_to_geo, geo_to_enu
from planner.mission import mission_items
from planner.outputs import write_outputs
from planner.plan import Plan
from planner.qgc import plan_document, waypoints_text
from planner.scenario import Firmware, Origin, load_scenario
from planner.tello import (
    AUTO_LAND_SILENCE_S,
    TAKEOFF_HEIGHT_M,
    SdkSyntaxError,
    body_to_world_m,
    parse_command,
)
from tests.procs import skylamp

pytestmark = pytest.mark.core

HERE = Path(__file__).resolve().parent
GOLDEN_SCENE = HERE / "golden" / "golden-scene.json"
GOLDEN_DIR = HERE / "golden" / "golden-scene"
EXAMPLES = HERE.parent / "planner" / "examples"
DIRECTIVES = ("scan", "battery_check", "correct_ip", "sync", "delay")


@pytest.fixture(scope="module")
def golden_plan() -> Plan:
    return build_plan(load_scenario(GOLDEN_SCENE))


def _golden_files(out: Path) -> list[Path]:
    return sorted([out / "flight.txt", *(out / "missions").iterdir()])


def test_golden_flight_text_and_missions(golden_plan: Plan, tmp_path: Path) -> None:
    write_outputs(golden_plan, tmp_path, figures=False)
    produced = _golden_files(tmp_path)
    if os.environ.get("SKYLAMP_REGEN_GOLDEN"):
        (GOLDEN_DIR / "missions").mkdir(parents=True, exist_ok=True)
        for old in (GOLDEN_DIR / "missions").iterdir():
            old.unlink()
        for p in produced:
            rel = p.relative_to(tmp_path)
            (GOLDEN_DIR / rel).write_text(p.read_text())
    expected = _golden_files(GOLDEN_DIR)
    assert [p.relative_to(tmp_path) for p in produced] == [
        p.relative_to(GOLDEN_DIR) for p in expected
    ]
    for p, e in zip(produced, expected, strict=True):
        assert p.read_text() == e.read_text(), f"{p.name} differs from its golden file"
    # A drone that flies twice gets one file per sortie.
    twice = _flies_twice(golden_plan)
    assert (tmp_path / "missions" / f"uav{twice}-sortie2.waypoints").is_file()


def _flies_twice(plan: Plan) -> int:
    return next(u for u in plan.uavs if len(plan.sorties_of(u)) >= 2)


def _parse_line(line: str) -> tuple[str, str]:
    """Classify a flight-text line the way DJI's script does; raise if it is not valid."""
    if line.startswith("//"):
        return "comment", line
    word = line.split()[0] if line.split() else ""
    if word in DIRECTIVES:
        if word != "correct_ip":
            float(line.split()[1])
        return "directive", line
    if ">" in line:
        head, rest = line.split(">", 1)
        assert head.isdigit(), line
        rest = rest.removeprefix("Re ")  # DJI's duplicate-safe framing (EDU/TT fleets)
        parse_command(rest)  # raises SdkSyntaxError on anything the drone would refuse
        return head, rest
    head, rest = line.split("=", 1)
    assert head.isdigit() and rest == f"SERIAL_UAV{head}", line
    return "binding", line


@pytest.mark.parametrize("name", ["relief-demo.json", "sparse-two-groups.json", "dense.json"])
def test_every_flight_line_is_sdk_valid_or_a_directive(name: str) -> None:
    plan = build_plan(load_scenario(EXAMPLES / name))
    lines = flight_lines(plan)
    kinds = [_parse_line(line) for line in lines]
    body = [line for line in lines if not line.startswith("//")]
    assert body[0] == f"scan {plan.uavs_required}"
    assert body[1].startswith("battery_check ")
    assert 10 < int(body[1].split()[1]) < plan.scenario.model.min_landing_pct
    assert body[2] == "correct_ip"
    assert body[3 : 3 + plan.uavs_required] == [f"{u}=SERIAL_UAV{u}" for u in plan.uavs]
    assert body[-1].startswith("sync ")
    assert sum(1 for k, rest in kinds if rest == "takeoff") == sum(
        len(st.sorties) for st in plan.stations
    )
    no_lamp = flight_lines(plan, lamp=False)
    assert not any("EXT" in line for line in no_lamp)
    assert any("EXT led 255 255 255" in line for line in lines)


def test_flight_text_is_framed_for_firmware_that_speaks_re_and_plain_otherwise() -> None:
    scenario = load_scenario(EXAMPLES / "dense.json")
    commands = [ln for ln in flight_lines(build_plan(scenario)) if ln[0].isdigit() and ">" in ln]
    assert all(ln.split(">", 1)[1].startswith("Re ") for ln in commands if "command" not in ln)
    assert "1>Re takeoff" in commands and "1>Re land" in commands
    plain = replace(scenario, fleet=replace(scenario.fleet, firmware=Firmware.PLAIN))
    plain_commands = [ln for ln in flight_lines(build_plan(plain)) if ln[0].isdigit()]
    assert "1>takeoff" in plain_commands and not any(">Re " in ln for ln in plain_commands)
    parsed = parse_flight_text("\n".join(flight_lines(build_plan(scenario))))
    moves = [d for d in parsed.directives if isinstance(d, Command)]
    assert all(d.framed for d in moves if d.text != "command")


def _replay(plan: Plan, lines: list[str]) -> dict[int, list[dict[str, float]]]:
    """Fly the script in the mind: script time per block, each drone's pose per command.

    Returns per drone the events (script time, x, y, z, lamp) at takeoff, lamp on, lamp off
    and land; also checks the keep-alive bound on the way.
    """
    t = 0.0
    pose: dict[int, list[float]] = {}
    last_cmd: dict[int, float] = {}
    airborne: set[int] = set()
    events: dict[int, list[dict[str, float]]] = {u: [] for u in plan.uavs}
    bx, by = plan.scenario.base
    for line in lines:
        if line.startswith("//") or "=" in line and ">" not in line:
            continue
        word = line.split()[0]
        if word == "delay":
            t += float(line.split()[1])
            continue
        if word == "sync":
            t += 1.0 + float(line.split()[1])  # DJI: sleep 1 s, then wait up to T
            continue
        if word in DIRECTIVES:
            continue
        head, cmd = line.split(">", 1)
        cmd = cmd.removeprefix("Re ")
        uav = int(head)
        if uav in airborne:
            assert t - last_cmd[uav] < AUTO_LAND_SILENCE_S - 2.0, (uav, t, line)
        last_cmd[uav] = t
        parts = cmd.split()
        if parts[0] == "takeoff":
            pose[uav] = [*plan.pad(uav), TAKEOFF_HEIGHT_M]
            airborne.add(uav)
            events[uav].append({"t": t, "kind": 0.0})
        elif parts[0] in ("up", "down"):
            pose[uav][2] += (1 if parts[0] == "up" else -1) * int(parts[1]) / 100.0
        elif parts[0] == "go":
            east, north = body_to_world_m(int(parts[1]) / 100.0, int(parts[2]) / 100.0, 0.0)
            pose[uav][0] += east
            pose[uav][1] += north
            pose[uav][2] += int(parts[3]) / 100.0
            x, y, z = pose[uav]
            events[uav].append({"t": t, "kind": 4.0, "x": x, "y": y, "z": z})
        elif cmd.startswith("EXT led"):
            on = parts[2] != "0"
            x, y, z = pose[uav]
            events[uav].append({"t": t, "kind": 1.0 if on else 2.0, "x": x, "y": y, "z": z})
        elif parts[0] == "land":
            x, y, _ = pose[uav]
            events[uav].append({"t": t, "kind": 3.0, "x": x, "y": y})
            airborne.discard(uav)
    return events


@pytest.mark.parametrize(
    "name", ["relief-demo.json", "sparse-two-groups.json", "sparse-wide-same-level.json"]
)
def test_flight_text_flies_the_plan(name: str) -> None:
    plan = build_plan(load_scenario(EXAMPLES / name))
    events = _replay(plan, flight_lines(plan))
    for uav in plan.uavs:
        flights = plan.sorties_of(uav)
        ev = [e for e in events[uav] if e["kind"] != 4.0]
        assert len(ev) == 4 * len(flights)
        for k, (station, so) in enumerate(flights):
            takeoff, lamp_on, lamp_off, land = ev[4 * k : 4 * k + 4]
            fl = plan.flight(station.id, station.sorties.index(so))
            # Blocks are queued at the planned times (syncs only ever make a drone later).
            assert takeoff["t"] == pytest.approx(fl.takeoff_s, abs=0.02) or (
                takeoff["t"] > fl.takeoff_s
            )
            assert lamp_off["t"] >= fl.off_station_s - 0.02
            # The lamp goes on at the hold point beside the station and off at the exit
            # point (to the SDK's 1 cm), at the station's height; in between the drone is
            # at the station itself.
            for e, where in ((lamp_on, fl.geometry.hold), (lamp_off, fl.geometry.exit)):
                assert math.hypot(e["x"] - where[0], e["y"] - where[1]) < 0.01
                assert e["z"] == pytest.approx(station.altitude_m, abs=0.006)
            moves = [e for e in events[uav] if lamp_on["t"] <= e["t"] <= lamp_off["t"]]
            assert any(
                e["kind"] == 4.0
                and math.hypot(e["x"] - station.center[0], e["y"] - station.center[1]) < 0.01
                for e in moves
            )
            pad = plan.pad(uav)
            assert math.hypot(land["x"] - pad[0], land["y"] - pad[1]) < 1e-9


def test_handover_waits_for_the_relief_with_sync() -> None:
    plan = build_plan(load_scenario(EXAMPLES / "relief-demo.json"))
    lines = flight_lines(plan)
    relieved = [st for st in plan.stations if len(st.sorties) > 1]
    assert relieved
    for st in relieved:
        for so in st.sorties[:-1]:
            i = next(k for k, line in enumerate(lines) if f"UAV {so.uav} leaves {st.id}" in line)
            before = [line for line in lines[:i] if not line.endswith(">command")]
            assert before[-1].startswith("sync "), lines[i - 4 : i + 1]


@pytest.mark.parametrize(
    ("forward", "left"),
    [
        (0, 0),
        (5, 0),
        (-12, 19),
        (20, 20),
        (21, 0),
        (0, -21),
        (500, 0),
        (501, -3),
        (1234, -987),
        (-3000, 45),
    ],
)
def test_go_legs_sum_to_the_offset_and_are_valid(forward: int, left: int) -> None:
    cmds = go_commands(forward, left, 100)
    for c in cmds:
        parse_command(c)
    assert sum(int(c.split()[1]) for c in cmds) == forward
    assert sum(int(c.split()[2]) for c in cmds) == left


@pytest.mark.parametrize("dz", [0, 1, 19, 20, -5, -19, 80, 500, 501, 1210, -700])
def test_climb_moves_sum_to_the_height_change_and_are_valid(dz: int) -> None:
    cmds = climb_commands(dz)
    for c in cmds:
        parse_command(c)
    assert sum((1 if c.startswith("up") else -1) * int(c.split()[1]) for c in cmds) == dz


def test_sdk_limits_are_really_enforced_by_the_checker() -> None:
    with pytest.raises(SdkSyntaxError):
        parse_command("go 10 10 0 100")  # the dead band go_commands avoids
    with pytest.raises(SdkSyntaxError):
        parse_command("up 10")


def test_waypoints_file_is_real_qgc_wpl(golden_plan: Plan, tmp_path: Path) -> None:
    write_outputs(golden_plan, tmp_path, figures=False)
    origin = golden_plan.scenario.origin
    for uav in golden_plan.uavs:
        for k, (station, so) in enumerate(golden_plan.sorties_of(uav)):
            stem = f"uav{uav}" if k == 0 else f"uav{uav}-sortie{k + 1}"
            loader = mavwp.MAVWPLoader()
            n = loader.load(str(tmp_path / "missions" / f"{stem}.waypoints"))
            items = mission_items(golden_plan, uav, k)
            assert n == len(items) + 1  # home on line 0
            home = loader.wp(0)
            assert (home.frame, home.command, home.current) == (0, 16, 1)
            pad_lat, _, _ = golden_plan.geo(*golden_plan.pad(uav))
            assert home.x == pytest.approx(pad_lat) and home.z == origin.alt_m
            cmds = [loader.wp(i).command for i in range(1, n)]
            m = mavutil.mavlink
            wp_, relay = m.MAV_CMD_NAV_WAYPOINT, m.MAV_CMD_DO_SET_RELAY
            assert cmds == [
                m.MAV_CMD_NAV_TAKEOFF,
                m.MAV_CMD_DO_CHANGE_SPEED,
                wp_,  # above the hold point
                wp_,  # down beside the station
                relay,
                m.MAV_CMD_NAV_LOITER_TIME,  # hold
                wp_,  # in to the station
                m.MAV_CMD_NAV_LOITER_TIME,  # light
                wp_,  # exit lane
                relay,
                wp_,  # up to the layer
                wp_,  # above the pad
                m.MAV_CMD_NAV_LAND,
            ]
            wp = loader.wp(1 + mi.SortieSeq.MOVE_IN)
            assert wp.frame == m.MAV_FRAME_GLOBAL_RELATIVE_ALT
            # MAVWPLoader stores MISSION_ITEM (float32 lat/lon): compare at its precision.
            e, nn, _ = geo_to_enu(origin, wp.x, wp.y)
            assert math.hypot(e - station.center[0], nn - station.center[1]) < 0.5
            assert wp.z == pytest.approx(station.altitude_m, abs=1e-5)
            fl = golden_plan.flight(station.id, station.sorties.index(so))
            assert loader.wp(1 + mi.SortieSeq.LOITER).param1 == pytest.approx(fl.light_s, abs=0.05)


def test_mission_items_positions_and_constants(golden_plan: Plan) -> None:
    m = mavutil.mavlink
    assert (mi.MAV_FRAME_MISSION, mi.MAV_FRAME_GLOBAL_RELATIVE_ALT) == (
        m.MAV_FRAME_MISSION,
        m.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    )
    assert mi.MAV_CMD_NAV_LOITER_TIME == m.MAV_CMD_NAV_LOITER_TIME
    assert mi.MAV_CMD_DO_SET_RELAY == m.MAV_CMD_DO_SET_RELAY
    assert mi.MAV_CMD_DO_CHANGE_SPEED == m.MAV_CMD_DO_CHANGE_SPEED
    station, so = golden_plan.sorties_of(2)[0]
    items = mission_items(golden_plan, 2)
    assert [it.seq for it in items] == list(range(len(items)))
    assert items[0].current == 1 and all(it.current == 0 for it in items[1:])
    fl = golden_plan.flight(station.id, station.sorties.index(so))
    wp = items[mi.SortieSeq.MOVE_IN]
    e, n, _ = geo_to_enu(golden_plan.scenario.origin, wp.x_lat, wp.y_lon)
    assert math.hypot(e - station.center[0], n - station.center[1]) < 1e-6
    assert wp.z_alt == pytest.approx(station.altitude_m)
    assert items[0].z_alt == pytest.approx(fl.geometry.layer_m)  # takeoff to the layer
    hold = items[mi.SortieSeq.HOLD]
    e, n, _ = geo_to_enu(golden_plan.scenario.origin, hold.x_lat, hold.y_lon)
    assert math.hypot(e - fl.geometry.hold[0], n - fl.geometry.hold[1]) < 1e-6
    assert math.dist(fl.geometry.hold, station.center) >= 1.5 - 1e-6  # the issue's ≥ 1.5 m
    assert items[mi.SortieSeq.LOITER].param1 == pytest.approx(fl.light_s, abs=0.05)
    land = items[-1]
    e, n, _ = geo_to_enu(golden_plan.scenario.origin, land.x_lat, land.y_lon)
    assert math.hypot(e - fl.geometry.pad[0], n - fl.geometry.pad[1]) < 1e-6
    with pytest.raises(mi.MissionError, match="uav: 9"):
        mission_items(golden_plan, 9)
    with pytest.raises(mi.MissionError, match="sortie: 5"):
        mission_items(golden_plan, 2, 5)


def test_qgc_plan_document_matches_the_items(golden_plan: Plan) -> None:
    twice = _flies_twice(golden_plan)
    doc = plan_document(golden_plan, twice, 1)
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    mission = doc["mission"]
    assert mission["version"] == 2 and mission["firmwareType"] == 12
    assert mission["plannedHomePosition"] == pytest.approx(
        list(golden_plan.geo(*golden_plan.pad(twice)))
    )
    items = mission_items(golden_plan, twice, 1)
    assert len(mission["items"]) == len(items)
    for js, it in zip(mission["items"], items, strict=True):
        assert js["type"] == "SimpleItem" and js["command"] == it.command
        assert js["frame"] == it.frame
        assert js["params"] == [
            it.param1,
            it.param2,
            it.param3,
            it.param4,
            it.x_lat,
            it.y_lon,
            it.z_alt,
        ]
    nav = [js for js in mission["items"] if js["command"] in (16, 19, 21, 22)]
    assert all(js["frame"] == 3 for js in nav)
    json.dumps(doc, allow_nan=False)
    assert waypoints_text(golden_plan, twice, 1).startswith("QGC WPL 110\n0\t1\t0\t16\t")


A_WGS84 = 6378137.0
E2_WGS84 = 6.69437999014e-3


def _exact_enu(o: Origin, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    """Geodetic → ECEF → ENU at the origin: the exact local tangent plane."""

    def ecef(la: float, lo: float, h: float) -> tuple[float, float, float]:
        p, lam = math.radians(la), math.radians(lo)
        n = A_WGS84 / math.sqrt(1 - E2_WGS84 * math.sin(p) ** 2)
        return (
            (n + h) * math.cos(p) * math.cos(lam),
            (n + h) * math.cos(p) * math.sin(lam),
            (n * (1 - E2_WGS84) + h) * math.sin(p),
        )

    x0, x = ecef(o.lat_deg, o.lon_deg, o.alt_m), ecef(lat, lon, alt)
    dx, dy, dz = (a - b for a, b in zip(x, x0, strict=True))
    p, lam = math.radians(o.lat_deg), math.radians(o.lon_deg)
    e = -math.sin(lam) * dx + math.cos(lam) * dy
    n = -math.sin(p) * math.cos(lam) * dx - math.sin(p) * math.sin(lam) * dy + math.cos(p) * dz
    u = math.cos(p) * math.cos(lam) * dx + math.cos(p) * math.sin(lam) * dy + math.sin(p) * dz
    return e, n, u


@pytest.mark.parametrize(("distance_m", "bound_m"), [(20.0, 1e-4), (100.0, 1e-3), (1000.0, 0.1)])
def test_geo_is_within_its_documented_accuracy(distance_m: float, bound_m: float) -> None:
    origin = Origin(39.9929, 116.3964, 45.0)
    for k in range(12):
        a = 2 * math.pi * k / 12
        east, north = distance_m * math.cos(a), distance_m * math.sin(a)
        lat, lon, alt = enu_to_geo(origin, east, north, 1.5)
        assert alt == 46.5
        e, n, _ = _exact_enu(origin, lat, lon, alt)
        assert math.hypot(e - east, n - north) < bound_m
        back = geo_to_enu(origin, lat, lon, alt)
        assert back == pytest.approx((east, north, 1.5), abs=1e-9)


def test_cli_writes_every_output(tmp_path: Path) -> None:
    out = tmp_path / "plan"
    result = skylamp(
        "plan", str(EXAMPLES / "sparse-two-groups.json"), "-o", str(out), timeout_s=180
    )
    assert result.returncode == 0, result.stderr
    assert "stations 2" in result.stdout and "SA gap" in result.stdout
    data = json.loads((out / "plan.json").read_text())
    assert data["scenario"] == "sparse-two-groups" and len(data["stations"]) == 2
    assert (out / "flight.txt").is_file()
    for uav in range(1, data["uavs_required"] + 1):
        assert (out / "missions" / f"uav{uav}.plan").is_file()
        assert (out / "missions" / f"uav{uav}.waypoints").is_file()
    for fig in ("sa_convergence", "service_map_2d", "service_map_3d", "battery"):
        png = out / "figures" / f"{fig}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_no_figures_and_fleet_warning(tmp_path: Path) -> None:
    scene = json.loads((EXAMPLES / "relief-demo.json").read_text())
    scene["fleet"]["size"] = 2
    path = tmp_path / "short.json"
    path.write_text(json.dumps(scene))
    out = tmp_path / "o"
    result = skylamp("plan", str(path), "-o", str(out), "--no-figures", timeout_s=180)
    assert result.returncode == 0, result.stderr
    assert "fleet too small" in result.stdout
    assert not (out / "figures").exists()
    assert json.loads((out / "plan.json").read_text())["fleet"]["sufficient"] is False


def test_origin_is_the_base_when_the_base_is_not_at_zero() -> None:
    from planner.scenario import parse_scenario

    raw = json.loads((EXAMPLES / "sparse-two-groups.json").read_text())
    raw["base"] = {"x": 5.0, "y": -2.0}
    plan = build_plan(parse_scenario(raw))
    origin = plan.scenario.origin
    doc = plan_document(plan, 1)
    assert doc["mission"]["plannedHomePosition"] == [origin.lat_deg, origin.lon_deg, origin.alt_m]
    station, _ = plan.sorties_of(1)[0]
    items = mission_items(plan, 1)
    takeoff, wp = items[0], items[mi.SortieSeq.MOVE_IN]
    assert (takeoff.x_lat, takeoff.y_lon) == (origin.lat_deg, origin.lon_deg)  # pad 1: the base
    e, n, _ = geo_to_enu(origin, wp.x_lat, wp.y_lon)
    assert e == pytest.approx(station.center[0] - 5.0) and n == pytest.approx(
        station.center[1] + 2.0
    )
    events = _replay(plan, flight_lines(plan))
    lamp_on = [e for e in events[1] if e["kind"] == 1.0][0]
    hold = plan.flight(station.id, 0).geometry.hold
    assert math.hypot(lamp_on["x"] - hold[0], lamp_on["y"] - hold[1]) < 0.01


def test_cli_unwritable_output_is_one_line_exit_2(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    result = skylamp("plan", str(EXAMPLES / "dense.json"), "-o", str(blocker), "--no-figures")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "a-file" in result.stderr


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.json")), ids=lambda p: p.name)
def test_skylamp_fly_parses_every_bundled_flight_text(path: Path) -> None:
    from gcs.tello.flight_text import parse_flight_text

    plan = build_plan(load_scenario(path))
    text = "\n".join(flight_lines(plan)) + "\n"
    parsed = parse_flight_text(text, source=f"{path.stem}/flight.txt")
    hints = sorted((h.uav, h.station, h.on_station_s) for h in parsed.hints)
    expected = sorted(
        (so.uav, st.id, round(so.on_station_s, 2)) for st in plan.stations for so in st.sorties
    )
    assert hints == expected


def test_flight_text_with_slow_speed_high_levels_and_offset_base() -> None:
    from planner.scenario import parse_scenario

    raw = {
        "name": "odd",
        "base": {"x": -3.0, "y": 2.0},
        "model": {"speed_mps": 0.35, "levels": {"3": [5.5, 7.0]}},
        "users": [
            {"id": "a", "x": 9.0, "y": -7.5, "level": 3, "duration_s": 30},
            {"id": "b", "x": 11.5, "y": -6.0, "level": 3, "duration_s": 30},
            {"id": "c", "x": -3.1, "y": 2.05, "level": 1, "duration_s": 20},  # above the base
        ],
    }
    plan = build_plan(parse_scenario(raw))
    lines = flight_lines(plan)
    for line in lines:
        _parse_line(line)
    assert any(line.endswith(" 35") and ">Re go " in line for line in lines)  # 35 cm/s legs
    assert any(">Re up " in line for line in lines)
    events = _replay(plan, lines)
    for uav in plan.uavs:
        for k, (station, so) in enumerate(plan.sorties_of(uav)):
            lamp_on = [e for e in events[uav] if e["kind"] == 1.0][k]
            hold = plan.flight(station.id, station.sorties.index(so)).geometry.hold
            assert math.hypot(lamp_on["x"] - hold[0], lamp_on["y"] - hold[1]) < 0.01
            assert lamp_on["z"] == pytest.approx(station.altitude_m, abs=0.006)
