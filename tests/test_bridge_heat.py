"""The bridge keeps a grounded Tello cool: the field SITL heats up on the ground and switches
itself off after about 4 minutes unless it gets ``motoron`` (docs/tello-field.md).

Real parts on loopback: a field-realism SITL drone, the Tello transport and the MAVLink bridge
(no GCS needed: the vehicle's own tick decides). Judged from the SITL's truth.
"""

from __future__ import annotations

import pytest

from bridge.server import Bridge, BridgeConfig
from bridge.transport import TelloTransport
from bridge.vehicle import COOL_AT_C
from planner.clock import sim_clock
from sim.field import FieldConfig
from sim.swarm import Swarm, SwarmConfig
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback


def test_a_grounded_tello_gets_motoron_before_it_overheats(loopback: LoopbackBlock) -> None:
    clock = sim_clock(50.0)
    with (
        TelloTransport(local_ip="127.0.0.1", command_port=0, state_port=0, clock=clock) as tp,
        Swarm.start(
            SwarmConfig(n=2, first_ip=loopback.ip(11), port=0, state_port=tp.state_port,
                        field=FieldConfig()),
            clock=clock,
        ) as swarm,
    ):  # fmt: skip
        kept, left = swarm.drones  # only the first is behind the bridge
        cfg = BridgeConfig(tellos=[kept.address], mavlink_urls=["udpin:127.0.0.1:0"])
        with Bridge(cfg, clock=clock, transport=tp) as bridge:
            # The drone no one talks to is never switched on; a station's `command` starts
            # its clock: the one behind the bridge would be off 240 s later without motoron.
            assert swarm.wait_for(lambda: kept.model.motor_on, 300.0)
            t_on = kept.record.received("command")[0].time_s
            assert swarm.wait_for(lambda: swarm.clock.now() > t_on + 300.0, 300.0)
            assert not left.model.switched_on and left.model.powered
            assert kept.model.powered and kept.model.motor_on
            sent = [c for c in kept.record.received("motoron")]
            assert len(sent) == 1 and sent[0].reply == "ok"
            # Sent when temph reached the threshold: (70 - 40) C at 56 C per 240 s, ~129 s in.
            heat_c_s = FieldConfig().heat_c_s
            on_s = kept.record.received("command")[0].time_s  # switched on by the bridge
            due_s = on_s + (COOL_AT_C - FieldConfig().ambient_c) / heat_c_s
            assert due_s - 1.0 <= sent[0].time_s <= due_s + 3.0
            assert kept.model.temp_c < COOL_AT_C
            assert bridge.errors == 0, bridge.last_error
