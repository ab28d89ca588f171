"""`skylamp setup-ap`: DJI's station-mode step against a SITL drone on loopback."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sim.swarm import Swarm, SwarmConfig
from tests.loopback import LoopbackBlock
from tests.test_sim_udp import free_udp_port

pytestmark = pytest.mark.loopback

CLI = [sys.executable, "-m", "gcs.cli", "setup-ap"]


def test_setup_ap_joins_the_drone_to_the_network(loopback: LoopbackBlock) -> None:
    with Swarm.start(
        SwarmConfig(n=1, first_ip=loopback.ip(11), port=0, state_port=free_udp_port(), speed=5.0)
    ) as swarm:
        d = swarm.drones[0]
        assert d.model.joined_ssid is None and d.model.own_ssid.startswith("RMTT-")
        addr = f"{d.address[0]}:{d.address[1]}"
        proc = subprocess.run(CLI + ["skylamp-net", "secret-pass", "--drone", addr],
                              capture_output=True, text=True, timeout=60)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        assert "OK,drone will reboot in 3s" in proc.stdout and "skylamp-net" in proc.stdout
        assert swarm.wait_for(lambda: d.model.joined_ssid == "skylamp-net", 10.0)
        assert not d.model.sdk_mode  # rebooted: a new session must send `command` again
        assert [c.reply for c in d.record.received("ap skylamp-net secret-pass")] == [
            "OK,drone will reboot in 3s"
        ]


def test_setup_ap_refuses_bad_credentials_before_sending_anything(
    loopback: LoopbackBlock,
) -> None:
    for args, word in ((["my net", "secret-pass"], "SSID"), (["net", "short"], "password")):
        proc = subprocess.run(CLI + args + ["--drone", f"{loopback.ip(99)}:9"], capture_output=True,
                              text=True, timeout=60)  # fmt: skip
        assert proc.returncode == 2 and word in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
