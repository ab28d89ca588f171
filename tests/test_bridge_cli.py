"""`skylamp bridge` as a user runs it: a subprocess in front of an in-test SITL."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys

import pytest

from planner.clock import sim_clock
from sim.swarm import Swarm, SwarmConfig
from tests.bridge_helpers import Gcs
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback

# Ports are OS-picked (the state port is chosen before either side starts, because the SITL
# must know where to stream).


def free_udp_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def test_cli_bridge_serves_vehicles_until_sigint(loopback: LoopbackBlock) -> None:
    clock = sim_clock(5.0)
    state_port = free_udp_port(loopback.station)
    with (
        Swarm.start(SwarmConfig(n=2, first_ip=loopback.ip(11), port=0, state_port=state_port,
                                speed=5.0), clock=clock) as swarm,
        Gcs() as gcs,
    ):  # fmt: skip
        args = [sys.executable, "-m", "gcs.cli", "bridge", "--speed", "5",
                "--local-ip", loopback.station, "--state-port", str(state_port),
                "--mavlink", gcs.url_for_bridge,
                "--param", "MPC_XY_CRUISE=0.7", "--home", "40.0,116.0,50"]  # fmt: skip
        for ip, port in (d.address for d in swarm.drones):
            args += ["--tello", f"{ip}:{port}"]
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert proc.stdout is not None
            lines = []
            for line in proc.stdout:
                lines.append(line.strip())
                if line.strip() == "ready":
                    break
            assert lines[:2] == [f"system {k + 1}: Tello {d.address[0]}:{d.address[1]}"
                                 for k, d in enumerate(swarm.drones)]  # fmt: skip
            for sysid in (1, 2):
                hb = gcs.wait("HEARTBEAT", sysid=sysid, timeout_s=20)
                assert hb.autopilot == 12
            home = gcs.wait("HOME_POSITION", sysid=2, timeout_s=20)
            assert home.latitude == 400000000 and home.altitude == 50000
            gcs.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
            pv = gcs.wait("PARAM_VALUE", lambda p: p.param_id == "MPC_XY_CRUISE", 1)
            assert abs(pv.param_value - 0.7) < 1e-6
            # The Tellos were put in SDK mode and stream their state to the bridge.
            assert swarm.wait_for(lambda: all(d.record.received("command") for d in swarm.drones),
                                  10)  # fmt: skip
        finally:
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err


def test_cli_bridge_bad_input_is_one_line_exit_2(loopback: LoopbackBlock) -> None:
    tello = loopback.ip(21)
    for bad in (["--tello", tello, "--home", "1,2"],
                ["--tello", tello, "--param", "NOPE=1", "--local-ip", loopback.station],
                ["--tello", f"{tello}:x"]):  # fmt: skip
        proc = subprocess.run([sys.executable, "-m", "gcs.cli", "bridge", *bad],
                              capture_output=True, text=True, timeout=30)  # fmt: skip
        assert proc.returncode == 2, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
