"""Issue #17: every wrong input on the command line is one line, exit 2, nothing started."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.loopback import LoopbackBlock
from tests.procs import skylamp

pytestmark = pytest.mark.loopback

DENSE = "planner/examples/dense.json"


def _skylamp(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return skylamp(*args, timeout_s=timeout)


def _refused(result: subprocess.CompletedProcess[str], needle: str) -> None:
    assert result.returncode == 2, result.stdout[-500:] + result.stderr[-500:]
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert needle in lines[0]
    assert "ready" not in result.stdout and "run folder" not in result.stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("run", DENSE, "--speed", "0"), "argument --speed: must be > 0"),
        (("run", DENSE, "--speed", "-5"), "argument --speed: must be > 0"),
        (("demo", "--speed", "0"), "argument --speed: must be > 0"),
        (("demo", "--exact", "--field"), "--exact and --field contradict each other"),
        (("regress", "tests/regress", "--exact", "--field"), "--exact and --field contradict"),
        (("run", DENSE, "--speed", "nan"), "not a finite number"),
        (("run", DENSE, "--sim", "0"), "argument --sim: must be 1..100, got 0"),
        (("run", DENSE, "--mavlink", "bogus:thing"), "'bogus:thing': not a MAVLink URL"),
        (("dash", "--mavlink", "udpin:127.0.0.1:abc"), "port 'abc' is not a number"),
        (("sim", "--drones", "0"), "argument --drones: must be 1..200"),
        (("fly", "x.txt", "--loss", "1.5"), "argument --loss: must be between 0 and 1"),
        (("dash", "--duration", "0"), "argument --duration: must be > 0"),
        (("bridge", "--tello", "127.0.0.11", "--param", "NOPE=1"), "unknown parameter NOPE ("),
        (
            ("bridge", "--tello", "127.0.0.11", "--param", "BAT_RESERVE_PCT=500"),
            "BAT_RESERVE_PCT=500 is outside 0..90",
        ),
    ],
)
def test_bad_argument_is_one_line_exit_2(args: tuple[str, ...], needle: str) -> None:
    _refused(_skylamp(*args), needle)


def test_unknown_parameter_message_has_balanced_quotes() -> None:
    err = _skylamp("bridge", "--tello", "127.0.0.11", "--param", "NOPE=1").stderr
    assert err.count("'") % 2 == 0


def _held_like_pymavlink(block: LoopbackBlock) -> socket.socket:
    """A UDP socket bound the way pymavlink binds ``udpin:`` (SO_REUSEADDR), on a free port."""
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    held.bind((block.station, 0))
    return held


def test_dash_on_a_port_in_use_says_so(loopback: LoopbackBlock) -> None:
    with _held_like_pymavlink(loopback) as held:
        port = held.getsockname()[1]
        url = f"udpin:{loopback.station}:{port}"
        _refused(_skylamp("dash", "--mavlink", url, "--duration", "1"), "already in use")


def test_second_bridge_on_a_taken_port_is_refused_before_ready(loopback: LoopbackBlock) -> None:
    with _held_like_pymavlink(loopback) as held:
        port = held.getsockname()[1]
        url = f"udpin:{loopback.station}:{port}"
        result = _skylamp("bridge", "--tello", loopback.ip(11), "--mavlink", url)
        _refused(result, f"port {port} is already in use")


def test_bridge_says_when_its_tello_never_answers(loopback: LoopbackBlock) -> None:
    """Nothing listens at the Tello's address: the console says so, by name, after ready."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind((loopback.station, 0))
        url = f"udpout:{loopback.station}:{gcs.getsockname()[1]}"
        proc = subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", "bridge", "--tello", f"{loopback.ip(11)}:8889",
             "--local-ip", loopback.station, "--state-port", "0", "--mavlink", url],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            assert proc.stdout is not None
            seen = []
            for line in proc.stdout:  # the console's own lines, read as they come
                seen.append(line.strip())
                if "does not answer" in line:
                    break
            assert "ready" in seen
            assert any(
                f"system 1: Tello {loopback.ip(11)}:8889 does not answer" in s for s in seen
            ), seen
        finally:
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=15)


def test_plan_warns_of_the_fence_and_says_who_decided_each_component(tmp_path: Path) -> None:
    scene = tmp_path / "far.json"
    scene.write_text(json.dumps({"name": "far", "users": [
        {"id": "far", "x": 35.0, "y": 5.0, "level": 1, "duration_s": 30},
        {"id": "near", "x": 3.0, "y": 1.0, "level": 2, "duration_s": 30}]}))  # fmt: skip
    done = _skylamp("plan", str(scene), "-o", str(tmp_path / "out"), "--no-figures")
    assert done.returncode == 0, done.stderr
    out = " ".join(done.stdout.split())  # rich wraps at 80 columns when piped
    assert "is 34.9 m from the base, beyond the bridge's geofence (GF_MAX_HOR_DIST 30 m)" in out
    assert "--param GF_MAX_HOR_DIST=36" in out
    assert "components decided by: one disc 2" in out
    assert done.stderr == ""  # piped: no progress bar
