"""Issue #19: a scenario cannot write outside out/, overwrite a plan without --force, or make
the planner read (and echo) a file outside its folder."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from planner.errors import SkylampError
from planner.scenario import load_scenario, safe_file_name

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parents[1]
USERS = [{"id": "u1", "x": 3.0, "y": 4.0, "level": 1, "duration_s": 60}]


def skylamp(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args], cwd=cwd, capture_output=True, text=True,
        timeout=120, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )  # fmt: skip


@pytest.mark.parametrize("name", ["/some/dir", "../x", "..", ".", "a/b/c", "~/.ssh", "..\\..\\w"])
def test_a_scenario_name_becomes_one_safe_file_name(name: str) -> None:
    safe = safe_file_name(name)
    assert "/" not in safe and "\\" not in safe and not safe.startswith(".")
    assert safe not in ("", ".", "..")


def test_plan_with_a_hostile_name_writes_under_out_only(tmp_path: Path) -> None:
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "plan.json").write_text("precious\n")
    work = tmp_path / "work"
    work.mkdir()
    for name in (str(victim), "../x", "..", "a/b/c"):
        scene = work / "scene.json"
        scene.write_text(json.dumps({"name": name, "users": USERS}))
        result = skylamp(work, "plan", str(scene), "--no-figures")
        assert result.returncode == 0, result.stderr
    assert (victim / "plan.json").read_text() == "precious\n"
    assert not (tmp_path / "x").exists() and not (work / "a").exists()
    written = sorted(p.name for p in (work / "out").iterdir())
    assert all("/" not in n and not n.startswith(".") for n in written), written
    assert all((work / "out" / n / "plan.json").exists() for n in written)


def test_plan_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"name": "s", "users": USERS}))
    assert skylamp(tmp_path, "plan", str(scene), "--no-figures").returncode == 0
    (tmp_path / "out" / "s" / "plan.json").write_text("edited by hand\n")
    again = skylamp(tmp_path, "plan", str(scene), "--no-figures")
    assert again.returncode == 2 and "Traceback" not in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1 and "--force" in again.stderr
    assert (tmp_path / "out" / "s" / "plan.json").read_text() == "edited by hand\n"
    forced = skylamp(tmp_path, "plan", str(scene), "--no-figures", "--force")
    assert forced.returncode == 0, forced.stderr
    assert json.loads((tmp_path / "out" / "s" / "plan.json").read_text())["scenario"] == "s"


@pytest.mark.parametrize("ref", ["../secret.csv", "/etc/hostname", "link.csv"])
def test_users_csv_outside_the_scenario_folder_is_refused_without_echo(
    tmp_path: Path, ref: str
) -> None:
    secret = tmp_path / "secret.csv"
    secret.write_text("TOPSECRET-LINE,1,2\n")
    folder = tmp_path / "scene"
    folder.mkdir()
    (folder / "link.csv").symlink_to(secret)
    scene = folder / "s.json"
    scene.write_text(json.dumps({"name": "s", "users_csv": ref}))
    with pytest.raises(SkylampError, match="outside the scenario's folder") as err:
        load_scenario(scene)
    assert "TOPSECRET" not in str(err.value)
    result = skylamp(tmp_path, "plan", str(scene), "--no-figures")
    assert result.returncode == 2 and "TOPSECRET" not in result.stderr + result.stdout
    assert len(result.stderr.strip().splitlines()) == 1


def test_users_csv_beside_the_scenario_still_loads(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "people.csv").write_text("id,x,y,level,duration_s\np,1,2,1,60\n")
    scene = tmp_path / "s.json"
    scene.write_text(json.dumps({"name": "s", "users_csv": "sub/people.csv"}))
    assert [u.id for u in load_scenario(scene).users] == ["p"]


def test_fly_refuses_a_log_folder_that_holds_a_flight(tmp_path: Path) -> None:
    log = tmp_path / "log"
    log.mkdir()
    (log / "flight.jsonl").write_text('{"kind":"old"}\n')
    flight = tmp_path / "f.txt"
    flight.write_text("scan 1\n1=A\n1>takeoff\n1>land\n")
    result = skylamp(tmp_path, "fly", str(flight), "--sim", "1", "--log", str(log), "--plain")
    assert result.returncode == 2 and "--force" in result.stderr, result.stderr
    assert (log / "flight.jsonl").read_text() == '{"kind":"old"}\n'
