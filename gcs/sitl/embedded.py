"""The embedded default: SITL Tellos, the Tello transport and the MAVLink bridge in this process.

``skylamp run --sim N`` and ``skylamp demo`` fly without hardware: :class:`EmbeddedStack`
starts N simulated drones (:mod:`sim.swarm`), one :class:`~bridge.transport.TelloTransport`
for all of them and the MAVLink :class:`Bridge` that makes each a PX4-style vehicle (sysid
1..N), all on one shared :class:`~planner.clock.ScaledClock`. The station then talks to the bridge
over a real UDP MAVLink link on loopback, exactly as it would to a bridge in another process
or to any MAVLink vehicle: :attr:`EmbeddedStack.gcs_url` is the URL to connect to.

The bridge listens (``udpin:127.0.0.1:0``, an OS-assigned port P); the station sends to it
(``udpout:127.0.0.1:P``), so the bridge learns the station's address from its first
heartbeat.
Teardown (leaving the ``with`` block) closes the bridge, then the transport, then the swarm,
and joins every thread, even when the run failed.

After a run, :meth:`EmbeddedStack.evidence` hands the SITL's own record and trace of every
drone to :mod:`gcs.sitl.verdict`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Self

from gcs.sitl.verdict import DroneEvidence
from planner.clock import Clock, sim_clock
from planner.errors import SkylampError
from planner.geo import Origin
from planner.scenario import DEFAULT_ORIGIN, Site
from sim.faults import FaultPlan
from sim.field import FieldConfig, with_site
from sim.swarm import Swarm, SwarmConfig

__all__ = [
    "EmbeddedStack",
    "StackEdges",
    "field_realism",
    "free_udp_port",
    "SitlSetup",
    "swarm_evidence",
]


def field_realism() -> FieldConfig:
    """Every imperfection of a real Tello the SITL models, at its documented value
    (docs/sitl.md#field-realism): what ``skylamp run --sim N --field`` flies with."""
    return FieldConfig()


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port the OS says is free on ``host`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


@dataclass(frozen=True)
class SitlSetup:
    """The SITL side of an embedded stack, real-time or lockstep: the drones, their faults
    and field, where home is, and the bridge's extra options."""

    speed: float = 20.0
    seed: int = 0
    battery_pct: Sequence[float] | None = None
    faults: FaultPlan | Sequence[FaultPlan | None] | None = None
    field: FieldConfig | None = None
    site: Site | None = None
    origin: Origin = DEFAULT_ORIGIN
    first_ip: str = "127.0.0.11"
    bridge_options: Mapping[str, Any] | None = None
    # Each drone's pad (east/north of the base, metres): where it stands and its home.
    pads_m: tuple[tuple[float, float], ...] | None = None
    speaks_re: bool | None = None  # DJI's "Re" framing (None: as the hardware, RMTT yes)

    def swarm_config(self, n: int) -> SwarmConfig:
        """The drones; the state port is the transport's, filled in once it is bound."""
        faults = self.faults
        return SwarmConfig(
            n=n,
            first_ip=self.first_ip,
            port=0,
            state_port=8890,  # replaced by the transport's port when the stack starts
            speed=self.speed,
            seed=self.seed,
            battery_pct=None if self.battery_pct is None else tuple(self.battery_pct),
            faults=faults if faults is None or isinstance(faults, FaultPlan) else tuple(faults),
            field=with_site(self.field, self.site),
            home=self.pads_m,
            speaks_re=self.speaks_re,
        )


class StackEdges:
    """What every embedded stack does with its drones' setup and the parts it starts: an exit
    stack that closes them in reverse, on ``close()``, on leaving ``with``, or when starting
    them fails."""

    def __init__(self, n: int, setup: SitlSetup) -> None:
        if n < 1:
            raise SkylampError(f"--sim: need at least 1 drone, got {n}")
        self.n = n
        self.setup = setup
        self.origin = setup.origin
        self._config = setup.swarm_config(n)
        self._bridge_options = dict(setup.bridge_options or {})
        self._stack = contextlib.ExitStack()

    def _start(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        try:
            self._start()
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def close(self) -> None:
        self._stack.close()


def _bridge_api() -> tuple[Any, Any]:
    from bridge.server import Bridge, BridgeConfig

    return Bridge, BridgeConfig


class EmbeddedStack(StackEdges):
    """N SITL drones + transport + bridge on one clock; use as a context manager."""

    def __init__(
        self, n: int, *, clock: Clock | None = None, link: str = "udp", **sitl: Any
    ) -> None:
        """``sitl``: the fields of :class:`SitlSetup`."""
        if link not in ("udp", "tcp"):
            raise SkylampError(f"link: {link!r} is not udp or tcp")
        self._link = link
        super().__init__(n, SitlSetup(**sitl))
        self.clock = clock if clock is not None else sim_clock(self.setup.speed)
        self.swarm: Swarm | None = None
        self.transport: Any = None
        self.bridge: Any = None
        self.bridge_url = ""
        self.gcs_url = ""

    def _start(self) -> None:
        from bridge.transport import TelloTransport

        Bridge, BridgeConfig = _bridge_api()
        # The station binds 127.0.0.1 (docs/sitl.md#addresses-and-ports: a wildcard bind would
        # collide with the drones' binds) on OS-assigned ports; the SITL streams state to the state
        # port it is given, so the transport comes first.
        self.transport = self._stack.enter_context(
            TelloTransport(local_ip="127.0.0.1", command_port=0, state_port=0, clock=self.clock)
        )
        config = dataclasses.replace(self._config, state_port=self.transport.state_port)
        self.swarm = self._stack.enter_context(Swarm.start(config, clock=self.clock))
        self.bridge_url = f"{self._link}in:127.0.0.1:0"
        tellos = [d.address for d in self.swarm.drones]
        cfg = BridgeConfig(
            tellos=tellos,
            mavlink_urls=[self.bridge_url],
            home=(self.origin.lat_deg, self.origin.lon_deg, self.origin.alt_m),
            homes=pad_homes(self.origin, self.setup.pads_m),
            **self._bridge_options,
        )
        self.bridge = self._stack.enter_context(
            Bridge(cfg, clock=self.clock, transport=self.transport)
        )
        host, port = self.bridge.links[0].address
        self.gcs_url = f"udpout:{host}:{port}" if self._link == "udp" else f"tcp:{host}:{port}"

    def evidence(self, scene_offset_m: tuple[float, float] = (0.0, 0.0)) -> list[DroneEvidence]:
        """Each SITL drone's record and trace, named ``drone<sysid>``."""
        assert self.swarm is not None
        return swarm_evidence(self.swarm.drones, scene_offset_m)


def swarm_evidence(
    drones: Sequence[Any], scene_offset_m: tuple[float, float] = (0.0, 0.0)
) -> list[DroneEvidence]:
    """The record and trace of each SITL drone (``sim.server.SimDrone``), ``drone<k>``."""
    out = []
    for i, d in enumerate(drones):
        rec = d.record
        commands = list(getattr(rec, "commands", rec))
        replies = list(getattr(rec, "replies", ()))
        out.append(
            DroneEvidence(
                name=f"drone{i + 1}",
                trace=list(d.trace),
                record=commands,
                replies=replies,
                scene_offset_m=scene_offset_m,
            )
        )
    return out


def pad_homes(
    origin: Origin, pads_m: tuple[tuple[float, float], ...] | None
) -> tuple[tuple[float, float, float], ...] | None:
    """Each vehicle's home: the geodetic point of its pad (``pads_m`` east/north of the base,
    whose point is ``origin``), so its position estimate starts where it stands."""
    if pads_m is None:
        return None
    from planner.geo import enu_to_geo

    return tuple(enu_to_geo(origin, x, y, 0.0) for x, y in pads_m)
