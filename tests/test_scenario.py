"""Scenario loading: every bad field is one line naming the field and the value; CLI exit 2."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from planner.scenario import DEFAULT_LEVELS_M, ScenarioError, load_scenario, parse_scenario

pytestmark = pytest.mark.core

EXAMPLES = Path(__file__).resolve().parent.parent / "planner" / "examples"

GOOD: dict[str, Any] = {
    "name": "t",
    "base": {"x": 0.0, "y": 0.0},
    "origin": {"lat": 39.9929, "lon": 116.3964, "alt": 45.0},
    "fleet": {"size": 2, "recharge_s": 30, "battery_pct": 90},
    "model": {"half_angle_deg": 30, "levels": {"2": [1.5, 3.0]}, "reserve_pct": 15},
    "users": [
        {"id": "u1", "x": 1.0, "y": 2.0, "level": 1, "duration_s": 60},
        {"id": "u2", "x": 1.5, "y": 2.0, "level": 2, "duration_s": 90.5},
    ],
}


def _with(path: str, value: Any) -> dict[str, Any]:
    """GOOD with the field at dotted ``path`` (list indices as numbers) set to ``value``."""
    data = copy.deepcopy(GOOD)
    keys = path.split(".")
    node: Any = data
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return data


def test_good_scenario_round_trips_every_field() -> None:
    sc = parse_scenario(GOOD, source="good.json")
    assert sc.name == "t"
    assert [u.id for u in sc.users] == ["u1", "u2"]
    assert sc.users[1].duration_s == 90.5
    assert sc.fleet.size == 2 and sc.fleet.recharge_s == 30 and sc.fleet.battery_pct == 90
    assert sc.model.levels_m[2] == (1.5, 3.0)
    assert sc.model.levels_m[1] == DEFAULT_LEVELS_M[1]  # partial override keeps the others
    assert sc.model.reserve_pct == 15
    assert sc.origin.lat_deg == 39.9929


def test_defaults_when_optional_keys_are_absent() -> None:
    sc = parse_scenario({"users": GOOD["users"]}, source="scene.json")
    assert sc.name == "scene"
    assert sc.fleet.size is None and sc.fleet.recharge_s == 60.0
    assert sc.model.half_angle_deg == 30.0 and sc.model.reserve_pct == 10.0
    assert sc.model.speed_mps == 1.0 and sc.model.energy.battery_j == 15048.0


BAD = [
    # (field path, bad value, words the message must contain)
    ("colour", "red", ["colour", "unknown key"]),
    ("users.0.height", 2, ["users[0].height", "unknown key"]),
    ("model.gamma", 1, ["model.gamma", "unknown key"]),
    ("users.0.x", float("nan"), ["users[0].x", "nan"]),
    ("users.1.y", float("inf"), ["users[1].y", "inf"]),
    ("users.0.level", 4, ["users[0].level", "4"]),
    ("users.0.level", 0, ["users[0].level", "0"]),
    ("users.0.level", 1.5, ["users[0].level", "1.5"]),
    ("users.0.level", "1", ["users[0].level", "'1'"]),
    ("users.1.duration_s", -5, ["users[1].duration_s", "-5"]),
    ("users.1.duration_s", 0, ["users[1].duration_s", "0"]),
    ("users.1.id", "u1", ["users", "duplicate", "'u1'"]),
    ("users.0.id", 7, ["users[0].id", "7"]),
    ("users.0.x", "3", ["users[0].x", "'3'"]),
    ("users.0.x", True, ["users[0].x", "True"]),
    ("users", [], ["users", "no users"]),
    ("users", "all", ["users", "'all'"]),
    ("fleet.size", 0, ["fleet.size", "0"]),
    ("fleet.size", 2.5, ["fleet.size", "2.5"]),
    ("fleet.recharge_s", -1, ["fleet.recharge_s", "-1"]),
    ("fleet.battery_pct", 120, ["fleet.battery_pct", "120"]),
    ("model.half_angle_deg", 95, ["model.half_angle_deg", "95"]),
    ("model.reserve_pct", -3, ["model.reserve_pct", "-3"]),
    ("model.speed_mps", 8, ["model.speed_mps", "8"]),
    ("model.levels", {"4": [1, 2]}, ["model.levels.4", "unknown key"]),
    ("model.levels", {"1": [2.0, 1.0]}, ["model.levels.1", "h_lo"]),
    ("model.levels", {"1": [0.8, 12.0]}, ["model.levels.1[1]", "12"]),
    ("origin.lat", 95.0, ["origin.lat", "95"]),
    ("base.x", None, ["base.x", "None"]),
]


@pytest.mark.parametrize(("path", "value", "words"), BAD, ids=[f"{p}={v!r}" for p, v, _ in BAD])
def test_bad_field_is_named_with_its_value(path: str, value: Any, words: list[str]) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_with(path, value), source="bad.json")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("bad.json: ")
    for word in words:
        assert word in message, message


def test_missing_users_and_missing_user_field() -> None:
    data = copy.deepcopy(GOOD)
    del data["users"]
    with pytest.raises(ScenarioError, match="users: missing"):
        parse_scenario(data)
    data = copy.deepcopy(GOOD)
    del data["users"][1]["level"]
    with pytest.raises(ScenarioError, match=r"users\[1\]\.level: missing"):
        parse_scenario(data)


def test_json_nan_literal_in_file_is_rejected(tmp_path: Path) -> None:
    text = json.dumps(GOOD).replace('"x": 1.0', '"x": NaN', 1)
    path = tmp_path / "nan.json"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=r"users\[0\]\.x: nan is not a finite number"):
        load_scenario(path)


def test_invalid_json_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{\n "users": [\n  {"id": "a",}\n ]\n}\n')
    with pytest.raises(ScenarioError, match=r"broken.json: line 3: invalid JSON"):
        load_scenario(path)


def test_users_from_csv_file_and_users_csv_key(tmp_path: Path) -> None:
    csv_path = tmp_path / "people.csv"
    csv_path.write_text("id,x,y,level,duration_s\np1,1,2,1,60\np2,1.5,2.5,3,30.5\n")
    sc = load_scenario(csv_path)
    assert sc.name == "people"
    assert [(u.id, u.x_m, u.level, u.duration_s) for u in sc.users] == [
        ("p1", 1.0, 1, 60.0),
        ("p2", 1.5, 3, 30.5),
    ]
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"name": "with-csv", "users_csv": "people.csv"}))
    assert load_scenario(scene).users == sc.users


@pytest.mark.parametrize(
    ("body", "words"),
    [
        ("id,x,y,level\np1,1,2,1\n", ["header", "id,x,y,level"]),
        ("id,x,y,level,duration_s\np1,1,2,5,60\n", ["line 2", "level", "5"]),
        ("id,x,y,level,duration_s\np1,1,2,1,60\np2,abc,2,1,60\n", ["line 3", "x", "'abc'"]),
        ("id,x,y,level,duration_s\np1,1,2,1,60\np1,1,2,1,60\n", ["duplicate", "'p1'"]),
        ("id,x,y,level,duration_s\np1,1,2,1,-60\n", ["line 2", "duration_s", "-60"]),
        ("id,x,y,level,duration_s\np1,1,2,1\n", ["line 2", "4 columns"]),
        ("id,x,y,level,duration_s\n", ["users", "no users"]),
    ],
)
def test_bad_csv_names_line_and_value(tmp_path: Path, body: str, words: list[str]) -> None:
    path = tmp_path / "u.csv"
    path.write_text(body)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    for word in words:
        assert word in str(info.value), str(info.value)


def test_bundled_examples_all_load() -> None:
    names = sorted(p.name for p in EXAMPLES.glob("*.json"))
    assert {"dense.json", "sparse-wide-same-level.json", "sparse-two-groups.json"} <= set(names)
    for path in EXAMPLES.glob("*.json"):
        assert load_scenario(path).users


def _skylamp(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )


@pytest.mark.parametrize(
    ("path", "value", "words"),
    [
        ("users.0.level", 7, ["users[0].level", "7"]),
        ("users.1.duration_s", -1, ["users[1].duration_s", "-1"]),
        ("wind", 3, ["wind", "unknown key"]),
    ],
)
def test_cli_bad_scenario_is_one_line_exit_2(
    tmp_path: Path, path: str, value: Any, words: list[str]
) -> None:
    scene = tmp_path / "bad.json"
    scene.write_text(json.dumps(_with(path, value)))
    result = _skylamp("plan", str(scene), "-o", str(tmp_path / "out"), "--no-figures")
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for word in words:
        assert word in lines[0]
    assert not (tmp_path / "out" / "plan.json").exists()


def test_cli_missing_file_is_one_line_exit_2(tmp_path: Path) -> None:
    result = _skylamp("plan", str(tmp_path / "nope.json"))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert "nope.json: file: not found" in result.stderr
