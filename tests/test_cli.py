"""The command line's contract: every command has --help; user errors are one line, exit 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from gcs.cli import COMMANDS

pytestmark = pytest.mark.core


def _skylamp(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args], capture_output=True, text=True, timeout=60
    )


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help(command: str) -> None:
    result = _skylamp(command, "--help")
    assert result.returncode == 0, result.stderr
    assert "usage: skylamp" in result.stdout


def test_unknown_command_is_one_line_exit_2() -> None:
    result = _skylamp("no-such-command")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
