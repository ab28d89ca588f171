"""A real Tello client no one here wrote (djitellopy 2.5.0) flies the SITL.

djitellopy keeps its sockets and threads in module globals and binds the wildcard address on
``Tello.CONTROL_UDP_PORT``/``STATE_UDP_PORT``; so the flight runs in a child process (its
threads die with it), the class ports are set to free ports before the first instance, the
SITL drone listens on an OS-assigned command port, and the instance's ``address`` is pointed
at it (``docs/sitl.md#addresses-and-ports``).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

from tests.loopback import LoopbackBlock

pytestmark = [pytest.mark.loopback, pytest.mark.peer]

FLIGHT = textwrap.dedent(
    """
    import json, logging, socket, sys
    from djitellopy import Tello
    from sim.swarm import Swarm, SwarmConfig

    def free_port():
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("", 0))
            return s.getsockname()[1]

    Tello.LOGGER.setLevel(logging.WARNING)
    Tello.CONTROL_UDP_PORT = free_port()
    Tello.STATE_UDP_PORT = free_port()
    # djitellopy's timeouts are wall seconds; a modest speed-up keeps them meaningful.
    cfg = SwarmConfig(n=1, first_ip=sys.argv[1], port=0, state_port=Tello.STATE_UDP_PORT,
                      speed=3.0)
    out = {}
    with Swarm.start(cfg) as swarm:
        d = swarm.drones[0]
        tello = Tello(host=d.address[0])
        tello.address = d.address
        tello.connect()
        out["battery"] = tello.get_battery()
        out["serial"] = tello.query_serial_number() == d.serial
        tello.takeoff()
        swarm.wait_for(lambda: tello.get_height() == 80, 5.0)
        out["height_takeoff"] = tello.get_height()
        tello.move_forward(100)
        tello.rotate_clockwise(90)
        swarm.wait_for(lambda: tello.get_yaw() == 90, 5.0)
        out["yaw"] = tello.get_yaw()
        tello.go_xyz_speed(100, 0, 50, 50)
        swarm.wait_for(lambda: tello.get_height() == 130, 5.0)
        out["height_go"] = tello.get_height()
        out["pose"] = [d.model.x_m, d.model.y_m, d.model.height_m, d.model.yaw_deg]
        tello.land()
        swarm.wait_for(lambda: tello.get_height() == 0, 5.0)
        out["height_landed"] = tello.get_height()
        out["flying"] = d.model.flying
        out["motions"] = [c.text for c in d.record.motions()]
    print("RESULT " + json.dumps(out))
    """
)


def test_djitellopy_flies_the_sitl(loopback: LoopbackBlock) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", FLIGHT, loopback.ip(11)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
    out = json.loads(line.removeprefix("RESULT "))
    assert out["battery"] == 100
    assert out["serial"] is True
    assert out["height_takeoff"] == 80
    assert out["yaw"] == 90
    assert out["height_go"] == 130
    x, y, h, yaw = out["pose"]
    assert (round(x, 6), round(y, 6), round(h, 6), yaw) == (1.0, 1.0, 1.3, 90.0)
    assert out["height_landed"] == 0 and out["flying"] is False
    assert out["motions"] == ["takeoff", "forward 100", "cw 90", "go 100 0 50 50", "land"]
