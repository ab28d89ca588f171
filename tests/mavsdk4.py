"""Run a MAVSDK-Python 4.x client (``tests/mavsdk4_client.py``) in a child process.

MAVSDK-Python 3.17 (gRPC, the `test` extra) and 4.x (the native binding) are both the package
``mavsdk``; one interpreter can import only one. 4.x is installed into its own directory
(``tests/peers_mavsdk4.txt``: ``pip install --target .peers/mavsdk4``, part of the README's
test command), or wherever ``SKYLAMP_MAVSDK4`` points, and the client runs with that
directory first on ``PYTHONPATH``. The child prints one JSON object on its last line of
stdout; a client that fails exits non-zero with its traceback on stderr.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CLIENT = Path(__file__).resolve().parent / "mavsdk4_client.py"
INSTALL = "pip install -q --target .peers/mavsdk4 -r tests/peers_mavsdk4.txt"


def mavsdk4_dir() -> Path:
    """Where MAVSDK 4.x is installed; a missing install fails the test with the command."""
    where = Path(os.environ.get("SKYLAMP_MAVSDK4", ROOT / ".peers" / "mavsdk4"))
    if not (where / "mavsdk" / "__init__.py").is_file():
        raise AssertionError(f"MAVSDK-Python 4.x not installed in {where}: run `{INSTALL}`")
    return where


def run_client(scenario: str, url: str, timeout_s: float = 90.0, **args: Any) -> dict[str, Any]:
    """Run ``scenario`` of the 4.x client against ``url``; its JSON result."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(mavsdk4_dir()), str(ROOT)]))
    cmd = [sys.executable, str(CLIENT), scenario, url, json.dumps(args)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout_s)
    if proc.returncode != 0:
        raise AssertionError(f"mavsdk 4.x {scenario} failed ({proc.returncode}):\n{proc.stderr}")
    lines = proc.stdout.strip().splitlines()
    result: dict[str, Any] = json.loads(lines[-1])
    return result
