"""`skylamp sim` as a process: prints drones then `ready`, serves, stops cleanly on a signal."""

from __future__ import annotations

import os
import selectors
import signal
import socket
import subprocess
import sys
import time

import pytest

from tests.loopback import LoopbackBlock
from tests.procs import reaped

pytestmark = pytest.mark.loopback

CLI = [sys.executable, "-m", "gcs.cli", "sim"]


def _read_until_ready(proc: subprocess.Popen[bytes], timeout_s: float = 20.0) -> list[str]:
    """Lines up to `ready`, read straight from the pipe (no buffer hiding lines from select)."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    buf = b""
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not sel.select(deadline - time.monotonic()):
                break
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            buf += chunk
            lines = buf.decode().splitlines()
            if "ready" in lines:
                return lines
    raise AssertionError(f"no 'ready' line; got {buf!r}")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sim_serves_until_a_signal(sig: signal.Signals, loopback: LoopbackBlock) -> None:
    args = ["--drones", "3", "--first-ip", loopback.ip(91), "--port", "0", "--speed", "20",
            "--battery", "100,30,55", "--seed", "4"]  # fmt: skip
    proc = subprocess.Popen(CLI + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    with reaped(proc):
        lines = _read_until_ready(proc)
        assert lines[-1] == "ready" and len(lines) == 4
        drones = []
        for line in lines[:3]:
            serial, addr = line.split()
            ip, port = addr.rsplit(":", 1)
            assert len(serial) == 14
            drones.append((serial, (ip, int(port))))
        assert [a[0] for _, a in drones] == [loopback.ip(91), loopback.ip(92), loopback.ip(93)]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            s.settimeout(10.0)
            for (serial, drone_addr), battery in zip(drones, ("100", "30", "55"), strict=True):
                for text, want in (("command", "ok"), ("sn?", serial), ("battery?", battery)):
                    s.sendto(text.encode(), drone_addr)
                    data, src = s.recvfrom(2048)
                    assert (data.decode(), src) == (want, drone_addr)
        proc.send_signal(sig)
        assert proc.wait(timeout=20) == 0


def test_sim_reports_a_faulted_drone_on_stderr_and_serves_the_others(
    loopback: LoopbackBlock,
) -> None:
    args = ["--drones", "2", "--first-ip", loopback.ip(95), "--port", "0", "--speed", "20",
            "--crash-at", "1"]  # fmt: skip
    proc = subprocess.Popen(CLI + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    with reaped(proc):
        lines = _read_until_ready(proc)
        addrs = []
        for line in lines[:2]:
            ip, port = line.split()[1].rsplit(":", 1)
            addrs.append((ip, int(port)))
        assert proc.stderr is not None
        err = proc.stderr.readline().decode()  # drone 1's model raises at sim time 1 s
        assert "drone 1" in err and "faulted" in err and "injected model fault" in err
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            s.settimeout(10.0)
            s.sendto(b"command", addrs[1])
            assert s.recvfrom(2048) == (b"ok", addrs[1])
            s.sendto(b"command", addrs[0])
            s.settimeout(1.0)
            with pytest.raises(TimeoutError):
                s.recvfrom(2048)
        assert proc.poll() is None  # the process goes on
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--first-ip", "192.168.10.1"], "not a loopback address"),
        (["--drones", "2", "--battery", "1,2,3"], "battery"),
        (["--loss", "1.5"], "fraction"),
        (["--speed", "0"], "speed"),
    ],
)
def test_sim_rejects_bad_input_in_one_line(args: list[str], message: str) -> None:
    proc = subprocess.run(CLI + args, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert message in err and len(err.splitlines()) == 1
    assert "Traceback" not in proc.stderr
