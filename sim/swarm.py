"""Start N SITL Tellos in this process: the Python API behind ``skylamp sim``, tests and demo.

>>> with Swarm.start(SwarmConfig(n=3, port=0, speed=20.0)) as swarm:   # doctest: +SKIP
...     d = swarm.drones[0]
...     d.serial, d.address, d.model.height_m, d.record, d.trace

Drone *i* binds ``first_ip + i`` (``127.0.0.11``, ``.12``, …) on the command port; ``port=0``
gives each an OS-assigned port so concurrent test runs never collide. Addresses outside
127.0.0.0/8 are refused: SITL traffic never leaves loopback.

Per-drone variety is seeded by ``seed``: the 14-character serial, the battery's capacity and
the drone's power draw (each ≈ N(1, ``spread``), clipped to ±3σ), the Wi-Fi SNR and the
barometer base. The same seed gives the same swarm every run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import ipaddress
import random
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from planner.clock import Clock, ScaledClock
from planner.energy import TELLO_TT, EnergyModel
from planner.errors import SkylampError
from planner.scenario import pad_grid
from planner.tello import COMMAND_PORT, SERIAL_LENGTH, STATE_PORT
from sim.bodies import Bodies
from sim.faults import FaultLink, FaultPlan
from sim.field import FieldConfig, FieldScene
from sim.server import SimDrone, SimServer
from sim.tello import SimTello

__all__ = [
    "DroneSpec",
    "SimDrone",
    "Swarm",
    "SwarmConfig",
    "booted_model",
    "build_drones",
    "drone_serial",
]

_LOOPBACK = ipaddress.ip_network("127.0.0.0/8")
_SERIAL_ALPHABET = "0123456789ABCDEFGHJKLMNPQRSTUVWXYZ"


@dataclass(frozen=True)
class SwarmConfig:
    """How many drones, where, how fast time runs, and what goes wrong.

    ``battery_pct``: one value for all, or one per drone. ``faults``: one plan for all, or a
    sequence with one plan (or None) per drone; a plan's ``battery_pct`` overrides
    ``battery_pct``. ``home``: per-drone start ``(x_m, y_m)``, each drone's launch pad (default
    the scenario's default pad grid, 1 m apart from the base at (0, 0): two drones never start
    in one place, which :mod:`sim.bodies` would count as a collision).
    ``speed`` is used only when :meth:`Swarm.start` creates the clock. ``trace_limit`` bounds
    memory for long runs by keeping each trace in a ring buffer (a ``deque``: copy it with
    ``list()`` before iterating while the swarm runs); by default traces are plain lists.
    """

    n: int = 1
    first_ip: str = "127.0.0.11"
    port: int = COMMAND_PORT
    state_port: int = STATE_PORT
    speed: float = 1.0
    seed: int = 0
    battery_pct: tuple[float, ...] | None = None
    faults: FaultPlan | tuple[FaultPlan | None, ...] | None = None
    hardware: str = "RMTT"
    speaks_re: bool | None = None  # the "Re" framing; None: as the hardware does (RMTT yes)
    spread: float = 0.03
    home: tuple[tuple[float, float], ...] | None = None
    energy: EnergyModel = TELLO_TT
    trace_limit: int | None = None  # keep only the last N samples (long-running `skylamp sim`)
    # Field realism (sim/field.py): move and heading error, drift, VPS, heat, mission pads,
    # seeded from ``seed`` and shared by the swarm's drones (their lamps light each other's
    # floor). None: every drone flies exactly (what unit tests need).
    field: FieldConfig | None = None

    def addresses(self) -> list[str]:
        """The drones' IPs, validated to stay inside 127.0.0.0/8."""
        try:
            first = ipaddress.ip_address(self.first_ip)
        except ValueError:
            raise SkylampError(f"first_ip: not an IPv4 address: {self.first_ip!r}") from None
        if first not in _LOOPBACK:
            raise SkylampError(
                f"first_ip: {self.first_ip} is not a loopback address (SITL stays in 127.0.0.0/8)"
            )
        if self.n < 1:
            raise SkylampError(f"drones: need at least 1, got {self.n}")
        last = first + (self.n - 1)
        if last not in _LOOPBACK or last == _LOOPBACK.broadcast_address:
            raise SkylampError(f"drones: {self.n} drones from {first} run past 127.255.255.254")
        return [str(first + i) for i in range(self.n)]


def drone_serial(seed: int, index: int) -> str:
    """A stable 14-character serial in the style of a Tello EDU's (``0TQDG…``)."""
    digest = hashlib.sha256(f"skylamp-sitl:{seed}:{index}".encode()).digest()
    tail = "".join(_SERIAL_ALPHABET[b % len(_SERIAL_ALPHABET)] for b in digest)
    return ("0TQDG" + tail)[:SERIAL_LENGTH]


def _per_drone(values: Sequence[float] | None, n: int, name: str) -> list[float | None]:
    if values is None:
        return [None] * n
    given: list[float | None] = list(values)
    if len(given) == 1:
        return given * n
    if len(given) != n:
        raise SkylampError(f"{name}: {len(given)} values for {n} drones (give 1 or {n})")
    for v in values:
        if not 0.0 <= v <= 100.0:
            raise SkylampError(f"{name}: {v!r} is not a percentage 0..100")
    return given


class Swarm:
    """Running SITL drones; stop with :meth:`stop` or by leaving the ``with`` block."""

    def __init__(self, config: SwarmConfig, clock: Clock, server: SimServer) -> None:
        self.config = config
        self.clock = clock
        self._server = server

    @property
    def drones(self) -> list[SimDrone]:
        return self._server.drones

    @classmethod
    def start(cls, config: SwarmConfig, clock: Clock | None = None) -> Swarm:
        """Bind every drone and start the I/O thread; raises SkylampError on a bad config."""
        clock = clock if clock is not None else ScaledClock(config.speed)
        drones = build_drones(config, clock.now())
        server = SimServer(clock)
        try:
            for d in drones:
                try:
                    server.add(d.index, d.serial, d.address, d.model, d.link)
                except OSError as exc:
                    raise SkylampError(
                        f"cannot bind {d.address[0]}:{config.port}: {exc.strerror}"
                    ) from None
            server.start()
        except BaseException:
            server.stop()
            raise
        return cls(config, clock, server)

    def stop(self) -> None:
        """Stop serving, join the I/O thread and close every socket (idempotent)."""
        self._server.stop()

    def __enter__(self) -> Swarm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def bodies(self) -> Bodies:
        """Collisions and downwash between the drones (:mod:`sim.bodies`)."""
        return self._server.bodies

    @property
    def server(self) -> SimServer:
        """The I/O loop (its ``lag_counts`` say how late timers were served)."""
        return self._server

    @property
    def error(self) -> BaseException | None:
        """The exception that killed the I/O thread, if one did."""
        return self._server.error

    @property
    def scene(self) -> FieldScene | None:
        """The site the drones share when field realism is on (its ``floor_lux_now`` may be
        changed while the swarm runs: the lights fail)."""
        return self.drones[0].model.scene if self.drones else None

    def faulted(self) -> list[SimDrone]:
        """Drones whose model faulted (each went silent alone; ``d.record.fault`` says why)."""
        return [d for d in self.drones if d.model.fault is not None]

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Wait (simulated ``timeout_s``) until ``predicate()`` is true; re-checked after every
        datagram and timer the swarm handles. Returns the predicate's final value."""
        return self._server.wait_for(predicate, timeout_s)


@dataclass(frozen=True)
class DroneSpec:
    """One drone of a swarm before it is bound: where it listens, its model and fault link."""

    index: int
    serial: str
    address: tuple[str, int]
    model: SimTello
    link: FaultLink


def build_drones(config: SwarmConfig, now_s: float) -> list[DroneSpec]:
    """The seeded models of every drone of ``config`` (validated; SkylampError if bad), for the
    UDP swarm and the lockstep one alike."""
    ips, batteries, plans, homes = _drone_inputs(config)
    scene = None
    if config.field is not None:
        scene = FieldScene(dataclasses.replace(config.field, seed=config.seed))
    out = []
    for i, ip in enumerate(ips):
        model = _model(config, i, batteries[i], plans[i], homes[i], scene, now_s)
        out.append(DroneSpec(i, model.serial, (ip, config.port), model, FaultLink(plans[i], i)))
    return out


def booted_model(
    config: SwarmConfig, index: int, now_s: float, scene: FieldScene | None
) -> SimTello:
    """Drone ``index`` of ``config`` as it comes up at ``now_s`` after the crew switched it on
    (docs/tello-field.md#power-on): the same seeded drone :func:`build_drones` makes (serial,
    capacity, power, pad, battery, fault plan), its clock, state grid and idle drain starting
    at ``now_s``, sharing the swarm's field ``scene``."""
    _, batteries, plans, homes = _drone_inputs(config)
    return _model(config, index, batteries[index], plans[index], homes[index], scene, now_s)


def _drone_inputs(
    config: SwarmConfig,
) -> tuple[list[str], list[float | None], list[FaultPlan | None], Sequence[tuple[float, float]]]:
    ips = config.addresses()
    if not 0 <= config.port <= 65535 or not 1 <= config.state_port <= 65535:
        raise SkylampError(f"port: {config.port}/{config.state_port} is not a UDP port")
    batteries = _per_drone(config.battery_pct, config.n, "battery")
    if isinstance(config.faults, tuple):
        if len(config.faults) != config.n:
            raise SkylampError(f"faults: {len(config.faults)} plans for {config.n} drones")
        plans: list[FaultPlan | None] = list(config.faults)
    else:
        plans = [config.faults] * config.n
    if config.home is not None and len(config.home) != config.n:
        raise SkylampError(f"home: {len(config.home)} positions for {config.n} drones")
    homes = config.home if config.home is not None else pad_grid((0.0, 0.0), config.n)
    return ips, batteries, plans, homes


def _model(
    config: SwarmConfig,
    i: int,
    battery: float | None,
    plan: FaultPlan | None,
    home: tuple[float, float],
    scene: FieldScene | None,
    now_s: float,
) -> SimTello:
    rng = random.Random(f"drone:{config.seed}:{i}")
    capacity = config.energy.battery_j * _spread(rng, config.spread)
    power = _spread(rng, config.spread)
    if plan is not None and plan.battery_pct is not None:
        battery = plan.battery_pct
    x, y = home
    return SimTello(
        drone_serial(config.seed, i),
        now_s=now_s,
        battery_pct=100.0 if battery is None else float(battery),
        capacity_j=capacity,
        power_factor=power,
        energy=config.energy,
        hardware=config.hardware,
        state_port=config.state_port,
        x_m=x,
        y_m=y,
        imu_error_on_motion=plan.imu_error_on_motion if plan else None,
        crash_at_s=plan.model_crash_at_s if plan else None,
        wifi_snr=rng.randint(80, 95),
        baro_base_m=round(rng.uniform(40.0, 60.0), 2),
        state_phase_s=rng.uniform(0.0, 0.1),
        trace=None if config.trace_limit is None else deque(maxlen=config.trace_limit),
        speaks_re=config.speaks_re,
        scene=scene,
    )


def _spread(rng: random.Random, sigma: float) -> float:
    # Always draw, so a spread of 0 leaves the rest of the drone's seeded values unchanged.
    z = min(3.0, max(-3.0, rng.gauss(0.0, 1.0)))
    return 1.0 + max(0.0, sigma) * z
