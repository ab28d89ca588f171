"""The loopback rig of the bridge's tests: a Tello transport, SITL drones sending it their state,
and a bridge over them."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from bridge.server import Bridge, BridgeConfig, LinkSpec
from bridge.transport import TelloTransport
from planner.clock import Clock
from planner.geo import Origin
from sim.swarm import Swarm, SwarmConfig

HOME = Origin(39.9929, 116.3964, 45.0)


@contextmanager
def sitl(
    clock: Clock, first_ip: str, n: int = 1, **swarm: Any
) -> Iterator[tuple[TelloTransport, Swarm]]:
    """A Tello transport on loopback and ``n`` SITL drones from ``first_ip`` on, on ``clock``."""
    with (
        TelloTransport(local_ip="127.0.0.1", command_port=0, state_port=0, clock=clock) as tp,
        Swarm.start(
            SwarmConfig(n=n, first_ip=first_ip, port=0, state_port=tp.state_port, **swarm),
            clock=clock,
        ) as drones,
    ):
        yield tp, drones


def bridge_over(
    clock: Clock,
    tp: TelloTransport,
    swarm: Swarm,
    urls: Sequence[str | LinkSpec],
    **config: Any,
) -> Bridge:
    """A bridge (not yet entered) for every drone of ``swarm``, in order, with home at HOME."""
    cfg = BridgeConfig(
        tellos=[d.address for d in swarm.drones],
        mavlink_urls=list(urls),
        home=(HOME.lat_deg, HOME.lon_deg, HOME.alt_m),
        **config,
    )
    return Bridge(cfg, clock=clock, transport=tp)
