"""Issue #17: malformed scenarios and flight texts end in one clean line, never a traceback.

The named cases are the ones a user met; the generated batch (tests/malformed.py; hypothesis,
derandomized so CI sees the same inputs every run) covers the space around them. The script
``python -m tests.malformed --count 1000`` runs the issue-sized batch and prints its counts.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings

from gcs.tello.flight_text import FlightTextError, load_flight_text
from planner.build import build_plan
from planner.errors import SkylampError
from planner.scenario import ScenarioError, load_scenario
from tests.malformed import VALID_SCENE, flight_texts, judge_flight, judge_scenario, scenario_texts

pytestmark = pytest.mark.core


def _scene(**changes: Any) -> dict[str, Any]:
    scene = json.loads(json.dumps(VALID_SCENE))
    for dotted, value in changes.items():
        *head, last = dotted.split(".")
        node = scene
        for key in head:
            node = node[int(key)] if isinstance(node, list) else node[key]
        node[int(last) if isinstance(node, list) else last] = value
    return scene


def _refused(path: Path, needle: str) -> None:
    with pytest.raises(ScenarioError) as err:
        build_plan(load_scenario(path))
    text = str(err.value)
    assert "\n" not in text and needle in text, text


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"users.0.duration_s": 1e9}, "users[0].duration_s: 1000000000.0 must be ≤ 86400"),
        ({"users.0.duration_s": 1e300}, "must be ≤ 86400"),
        ({"users.0.x": 1e300}, "users[0].x: 1e+300 m is beyond ±100,000 m"),
        ({"users.0.x": -1e300}, "beyond ±100,000 m"),
        ({"name": "bad\x00name"}, "name: 'bad\\x00name' contains a control character"),
        ({"model.battery_j": 1e308}, "model.battery_j: 1e+308 must be ≤ 1e+06"),
        (
            {"users.0.x": 10**400},
            "users[0].x: 1000000000000000000000000000000000000... is too large",
        ),
        ({"fleet.size": 10**6}, "fleet.size: 1000000 is not a whole number 1..10,000"),
    ],
)
def test_named_bad_values_are_one_line(
    tmp_path: Path, changes: dict[str, Any], needle: str
) -> None:
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(_scene(**changes)))
    _refused(path, needle)


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (b"\xff\xd8\xff\xe0 not json", "not UTF-8 text (byte 0)"),
        (json.dumps(VALID_SCENE).encode("utf-16"), "users"),  # UTF-16 with its BOM is read
        (b"[" * 100_000 + b"]" * 100_000, "JSON nested too deep"),
        (json.dumps(VALID_SCENE).replace("60", "1" * 5000, 1).encode(), "invalid JSON"),
    ],
)
def test_bad_files_are_one_line(tmp_path: Path, data: bytes, needle: str) -> None:
    path = tmp_path / "scene.json"
    path.write_bytes(data)
    try:
        build_plan(load_scenario(path))
    except SkylampError as exc:
        assert "\n" not in str(exc) and needle in str(exc), str(exc)
    else:
        assert needle == "users"  # the UTF-16 file is a valid scene


def test_csv_field_over_the_csv_limit_and_an_endless_file(tmp_path: Path) -> None:
    big = tmp_path / "big.csv"
    big.write_text("id,x,y,level,duration_s\n" + '"' + "a" * 200_000 + '",1,1,1,60\n')
    with pytest.raises(ScenarioError, match="not a CSV file"):
        load_scenario(big)
    huge = tmp_path / "huge.csv"
    with open(huge, "wb") as f:
        f.truncate(17 * 1024 * 1024)  # sparse: 17 MB of zeros, a stand-in for an endless file
    with pytest.raises(ScenarioError, match="larger than 16 MB"):
        load_scenario(huge)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("scan 1\n1=AAA\n1>²takeoff\n", "SDK command"),
        ("scan 1\n²>takeoff\n", "drone number '²' is not a number"),
        ("scan 1\n1=AAA\n// UAV 1 -> S1 on station 1.2.3-4 s at 1 m\n1.2.3\n", "unknown directive"),
        ("scan 1000000\n", "a swarm is 1..200 drones"),
        ("scan 1\ndelay 1e9\n", "at most 3600 s"),
        ("scan 1\n1=AAA\n1>" + "x" * 5000 + "\n", "longer than 4096 characters"),
    ],
)
def test_named_bad_flight_texts_are_one_line(tmp_path: Path, text: str, needle: str) -> None:
    path = tmp_path / "flight.txt"
    path.write_text(text)
    with pytest.raises(FlightTextError) as err:
        load_flight_text(path)
    assert "\n" not in str(err.value) and needle in str(err.value), str(err.value)


def test_flight_text_not_utf8_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "flight.txt"
    path.write_bytes(b"\xabscan 1\n")
    with pytest.raises(FlightTextError, match="not UTF-8 text"):
        load_flight_text(path)


_GENERATED = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                      suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip


@_GENERATED
@given(scenario_texts())
def test_generated_scenarios_are_planned_or_refused(tmp_path: Path, data: bytes) -> None:
    assert judge_scenario(data, tmp_path) in ("accepted", "refused")


@_GENERATED
@given(flight_texts())
def test_generated_flight_texts_are_parsed_or_refused(tmp_path: Path, data: bytes) -> None:
    assert judge_flight(data, tmp_path) in ("accepted", "refused")
