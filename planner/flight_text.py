"""The plan as a flight text in DJI's swarm-script grammar (``docs/design.md#flight-text``).

Layout of a generated ``flight.txt``::

    scan N                 N = drones the plan uses
    battery_check P        P = half the reserve (see below)
    correct_ip
    1=SERIAL_UAV1          one placeholder binding per drone
    ...
    // t=0.00 s  UAV 1 -> S1 (sortie 1 of S1)
    1>speed 100
    1>takeoff              from the drone's own pad
    1>up 240               climb to its transit layer, split to 20–500 cm moves
    1>go 229 -301 0 100    level to above the station's hold point, split to the go limits
    1>down 240             down to the station height beside the station
    1>EXT led 255 255 255  lamp on (omit with lamp=False for a Tello EDU without TT board)
    1>go 115 -104 0 100    in to the station (a relief: at the swap, in its own block)
    delay 5                time passes in ≤ KEEPALIVE_S chunks ...
    1>command              ... each followed by a keep-alive to every drone in the air
    ...
    sync 5                 before a handover: let the relief's arrival finish
    1>go 115 -104 0 100    out by the exit lane (the relief moves in at the same time)
    1>EXT led 0 0 0
    1>up 240               up to the layer, level to above the pad, land on it
    1>go -459 405 0 100
    1>land

**Serial placeholders.** ``N=SERIAL_UAVN`` stands for drone N's 14-character serial. For real
drones replace each ``SERIAL_UAVN`` with the serial that drone answers to ``sn?`` (printed on
the box and by ``skylamp sim``); ``skylamp fly --sim N`` binds the placeholders to its SITL
drones' serials in scan order.

**Timing.** Relief timing is carried by the order of the blocks and the ``delay`` lines: the
main thread sleeps until the planned time of the next block, then queues that block; per
drone the commands then run in order, in parallel across drones. A drone hovering on station
gets a ``command`` (harmless, see below) after every ``delay`` chunk
of at most :data:`KEEPALIVE_S` s and after every ``sync``, so even DJI's own script, which
has no keep-alive, never lets it reach the 15 s auto-land. A ``sync`` (at most
:data:`HANDOVER_SYNC_S` s) comes before a drone leaves a station its relief is flying to, so
the relief's queued arrival has finished first; it cannot starve the keep-alive because
KEEPALIVE_S + 1 + HANDOVER_SYNC_S < 15.

**battery_check.** The grammar gates takeoff on it and lands a drone that drops below it in
flight, so it must lie under the planned landing charge (the Tello's 10 % auto-land level
plus the reserve): auto-land + half the reserve trips only when the forecast was wrong by
more than half the reserve, and still lands the drone before the Tello's own auto-land.

**Keep-alive command.** ``command`` (enter SDK mode): idempotent, answered ``ok`` in any
state, and certainly counted as input — SDK 3.0 says the watchdog ignores ``battery?``.

**Legs.** A drone takes off facing north and never turns: ``go x y z speed`` takes x forward
(= north), y left (= west). It climbs first, then flies level. Both legs go through the one
translator the bridge uses too (:func:`planner.legs.moves`) with nothing counted as reached:
split to ±500 cm per axis, and a leg inside the SDK's 20 cm minimum flown out past it and
back, so every station is reached to the centimetre. Every emitted line is checked with
:func:`planner.tello.parse_command`.

**Framing.** For a fleet whose firmware speaks DJI's "Re" sequence framing (``fleet.firmware``
"edu", the default: Tello EDU and RoboMaster TT) every command line but the keep-alive
``command`` is written ``N>Re cmd``, as DJI's grammar writes it: the drone runs each once
however many copies reach it (``docs/tello-link.md``). A "plain" fleet gets plain lines,
and each level ``go`` carries a 20 cm height witness (:func:`shaped_commands`): up, or down
on a lit leg, with the next leg taking it back (the descent, the climb, the landing) and an
``up 20`` after the move onto a station, so the lit hover is at its planned height
(``docs/tello-link.md#the-height-witness``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from planner.legs import WITNESS_CM, lamp_command, moves, speed_cm_s
from planner.paths import Flight
from planner.plan import Plan, Sortie, Station
from planner.tello import (
    AUTO_LAND_BATTERY_PCT,
    AUTO_LAND_SILENCE_S,
    SPEED_MIN_CM_S,
    TAKEOFF_HEIGHT_M,
    parse_command,
)

__all__ = [
    "HANDOVER_SYNC_S",
    "KEEPALIVE_COMMAND",
    "KEEPALIVE_S",
    "LAMP_OFF",
    "LAMP_ON",
    "WITNESS_FLOOR_CM",
    "Leg",
    "battery_check_pct",
    "climb_commands",
    "flight_lines",
    "go_commands",
    "serial_placeholder",
    "shaped_commands",
    "station_offset_cm",
    "write_flight_text",
]

KEEPALIVE_S = 5.0
HANDOVER_SYNC_S = 5.0
FINAL_SYNC_MARGIN_S = 15.0
KEEPALIVE_COMMAND = "command"
LAMP_ON = lamp_command(True)
LAMP_OFF = lamp_command(False)
_DJI_SYNC_SLEEP_S = 1.0  # DJI's sync sleeps 1 s before it starts waiting
assert KEEPALIVE_S + _DJI_SYNC_SLEEP_S + HANDOVER_SYNC_S < AUTO_LAND_SILENCE_S
_EPS_S = 1e-6
# A lit leg's height witness goes down while its target stays this high (as the bridge's
# bridge.vehicle.WITNESS_FLOOR_M): 20 cm lower lights the users under it more, not less.
WITNESS_FLOOR_CM = 50


def serial_placeholder(uav: int) -> str:
    return f"SERIAL_UAV{uav}"


def battery_check_pct(plan: Plan) -> int:
    return max(1, math.floor(AUTO_LAND_BATTERY_PCT + plan.scenario.model.reserve_pct / 2.0))


def go_commands(forward_cm: int, left_cm: int, speed: int) -> list[str]:
    """Level ``go`` legs for a body-frame offset, each within the SDK's ranges."""
    return [m.text for m in moves(forward_cm, left_cm, 0, speed)]


def climb_commands(dz_cm: int) -> list[str]:
    """``up``/``down`` moves for a height change, each 20–500 cm."""
    return [m.text for m in moves(0, 0, dz_cm, SPEED_MIN_CM_S)]


def station_offset_cm(plan: Plan, station: Station) -> tuple[int, int, int]:
    """Station relative to the base in whole cm: (east, north, up from takeoff height)."""
    bx, by = plan.scenario.base
    east = round((station.center[0] - bx) * 100.0)
    north = round((station.center[1] - by) * 100.0)
    up = round(station.altitude_m * 100.0) - round(TAKEOFF_HEIGHT_M * 100.0)
    return east, north, up


@dataclass(frozen=True)
class _Block:
    time_s: float
    order: int  # at equal times: departures (0), then moves in (1), then takeoffs (2)
    lines: tuple[str, ...]
    sync_first: bool = False


def _fmt_s(value: float) -> str:
    text = f"{value:.2f}".rstrip("0").rstrip(".")
    return text or "0"


def _cm(p: tuple[float, float]) -> tuple[int, int]:
    return round(p[0] * 100.0), round(p[1] * 100.0)


@dataclass(frozen=True)
class Leg:
    """A body-frame displacement in whole cm for a north-facing drone (forward = north, left =
    west, up); ``lit``: flown with the lamp on, over the people it lights."""

    forward_cm: int
    left_cm: int
    up_cm: int = 0
    lit: bool = False


def shaped_commands(
    steps: Sequence[Leg | str], speed: int, *, witness_cm: int = 0, height_cm: int = 0
) -> list[str]:
    """The SDK commands for ``steps`` (legs, and commands written as they are) from height
    ``height_cm``. ``witness_cm`` (plain firmware, ``docs/tello-link.md#the-height-witness``):
    each level ``go`` climbs it (a lit one goes down instead, above :data:`WITNESS_FLOOR_CM`),
    and the next leg takes the offset back: a vertical leg flies it with its own move, a
    level one as its own witness, ``land`` lands from it; whatever is left at the end is
    flown back (``up``/``down``), so the steps end where they were planned to."""
    out: list[str] = []
    offset = 0  # cm the drone is above the planned height
    for step in steps:
        if isinstance(step, str):
            out.append(step)
            offset = 0 if step == "land" else offset
            continue
        x, y, z = step.forward_cm, step.left_cm, step.up_cm
        height_cm += z
        witness = witness_cm if (x or y) else 0
        if step.lit and height_cm - witness >= WITNESS_FLOOR_CM:
            witness = -witness
        flown = moves(x, y, z - offset, speed, witness_cm=witness)
        out += [m.text for m in flown]
        offset += sum(m.body_cm[2] for m in flown) - z
    out += [m.text for m in moves(0, 0, -offset, SPEED_MIN_CM_S)]
    return out


def _leg(a: tuple[float, float], b: tuple[float, float], *, lit: bool = False) -> Leg:
    """The level leg from scene point ``a`` to ``b``, computed from whole-cm positions so that
    legs there and back cancel exactly."""
    (ax, ay), (bx, by) = _cm(a), _cm(b)
    return Leg(by - ay, -(bx - ax), 0, lit)


def _rise(from_m: float, to_m: float) -> Leg:
    return Leg(0, 0, round(to_m * 100.0) - round(from_m * 100.0))


def _shape(plan: Plan, steps: list[Leg | str], height_m: float) -> list[str]:
    witness = 0 if plan.scenario.fleet.firmware.speaks_re else WITNESS_CM
    speed = speed_cm_s(plan.scenario.model.speed_mps)
    return shaped_commands(steps, speed, witness_cm=witness, height_cm=round(height_m * 100.0))


def _outbound(plan: Plan, fl: Flight, lamp: bool) -> list[str]:
    g = fl.geometry
    speed = speed_cm_s(plan.scenario.model.speed_mps)
    steps: list[Leg | str] = [f"speed {speed}", "takeoff", _rise(TAKEOFF_HEIGHT_M, g.layer_m)]
    steps += [_leg(g.pad, g.hold), _rise(g.layer_m, g.altitude_m)]
    if lamp:
        steps.append(LAMP_ON)
    if fl.relieves is None:
        steps.append(_leg(g.hold, g.station, lit=True))
    return [f"{fl.uav}>{c}" for c in _shape(plan, steps, TAKEOFF_HEIGHT_M)]


def _move_in(plan: Plan, fl: Flight) -> list[str]:
    g = fl.geometry
    cmds = _shape(plan, [_leg(g.hold, g.station, lit=True)], g.altitude_m)
    return [f"{fl.uav}>{c}" for c in cmds]


def _inbound(plan: Plan, fl: Flight, lamp: bool) -> list[str]:
    g = fl.geometry
    steps: list[Leg | str] = [_leg(g.station, g.exit, lit=True)]
    if lamp:
        steps.append(LAMP_OFF)
    steps += [_rise(g.altitude_m, g.layer_m), _leg(g.exit, g.pad), "land"]
    return [f"{fl.uav}>{c}" for c in _shape(plan, steps, g.altitude_m)]


def _blocks(plan: Plan, lamp: bool) -> list[_Block]:
    blocks: list[_Block] = []
    for st in plan.stations:
        for k, so in enumerate(st.sorties):
            fl = plan.flight(st.id, k)
            head = (
                f"// t={fl.takeoff_s:.2f} s  UAV {so.uav} -> {st.id} (sortie {k + 1} of "
                f"{len(st.sorties)}) from its pad ({fl.geometry.pad[0]:g}, "
                f"{fl.geometry.pad[1]:g}) on the {fl.geometry.layer_m:g} m layer, on station "
                f"{so.on_station_s:.2f}-{fl.off_station_s:.2f} s at {st.altitude_m:.2f} m"
            )
            blocks.append(_Block(fl.takeoff_s, 2, (head, *_outbound(plan, fl, lamp))))
            if fl.relieves is not None:
                head = (
                    f"// t={fl.move_in_s:.2f} s  UAV {so.uav} moves in to {st.id} from its "
                    f"hold point as UAV {fl.relieves} leaves"
                )
                blocks.append(_Block(fl.move_in_s, 1, (head, *_move_in(plan, fl))))
            relieved = k + 1 < len(st.sorties)
            head = (
                f"// t={fl.off_station_s:.2f} s  UAV {so.uav} leaves {st.id} by its exit lane"
                + (f", relieved by UAV {st.sorties[k + 1].uav}" if relieved else "")
                + f"; lands {fl.land_s:.2f} s"
            )
            blocks.append(_Block(fl.off_station_s, 0, (head, *_inbound(plan, fl, lamp)), relieved))
    return sorted(blocks, key=lambda b: (b.time_s, b.order))


def _hovering(sorties: list[Sortie], t: float) -> list[int]:
    """Drones in the air and not yet sent home at time ``t`` (they need keep-alives)."""
    return sorted({s.uav for s in sorties if s.takeoff_s + _EPS_S < t < s.off_station_s - _EPS_S})


def flight_lines(plan: Plan, *, lamp: bool = True) -> list[str]:
    """Every line of the flight text, in order."""
    sorties = [so for st in plan.stations for so in st.sorties]
    uavs = plan.uavs
    lines = [
        f"// skylamp flight text for scene {plan.scenario.name!r}: {len(plan.stations)} "
        f"stations, {len(sorties)} sorties, {len(uavs)} drones",
        "// Replace each SERIAL_UAVn with drone n's `sn?` serial; `skylamp fly --sim N` binds",
        "// them to the SITL drones in scan order. Times are seconds from the first takeoff.",
        f"scan {len(uavs)}",
        f"battery_check {battery_check_pct(plan)}",
        "correct_ip",
        *(f"{u}={serial_placeholder(u)}" for u in uavs),
    ]
    pct = plan.scenario.fleet.battery_pct
    lines.insert(
        3,
        f"// On the SITL: skylamp fly flight.txt --sim {len(uavs)}"
        + (f" --battery {_fmt_s(pct)}" if pct < 100.0 else ""),
    )
    if any(len(plan.sorties_of(u)) > 1 for u in uavs):
        lines.insert(4, "// Some drones fly again after a battery swap; the SITL swaps none.")
    now = 0.0
    for block in _blocks(plan, lamp):
        while block.time_s - now > _EPS_S:
            step = min(KEEPALIVE_S, block.time_s - now)
            lines.append(f"delay {_fmt_s(step)}")
            now += step
            lines += [f"{u}>{KEEPALIVE_COMMAND}" for u in _hovering(sorties, now)]
        if block.sync_first:
            lines.append(f"sync {_fmt_s(HANDOVER_SYNC_S)}")
            lines += [f"{u}>{KEEPALIVE_COMMAND}" for u in _hovering(sorties, now)]
        lines += block.lines
    home = max((st.profile.home_s for st in plan.stations), default=0.0)
    lines.append(f"sync {math.ceil(home + FINAL_SYNC_MARGIN_S)}")
    if plan.scenario.fleet.firmware.speaks_re:
        lines = [_framed(line) for line in lines]
    for line in lines:
        _check(line)
    return lines


def _framed(line: str) -> str:
    """``N>cmd`` as ``N>Re cmd`` (the keep-alive ``command`` stays plain: it enters SDK mode,
    which a drone must be in before it reads a frame)."""
    head, sep, rest = line.partition(">")
    if not sep or line.startswith("//") or rest == KEEPALIVE_COMMAND:
        return line
    return f"{head}>Re {rest}"


_DIRECTIVES = ("scan ", "battery_check ", "sync ", "delay ")


def _check(line: str) -> None:
    """Every line is a comment, a grammar directive or ``N>`` + a valid SDK command."""
    if line.startswith("//") or line == "correct_ip":
        return
    if line.startswith(_DIRECTIVES):
        float(line.split()[1])
        return
    head, sep, rest = line.partition(">")
    if sep:
        int(head)
        parse_command(rest.removeprefix("Re "))
        return
    head, sep, rest = line.partition("=")
    if sep and head.isdigit() and rest:
        return
    raise ValueError(f"not a flight-text line: {line!r}")


def write_flight_text(plan: Plan, path: str | Path, *, lamp: bool = True) -> Path:
    p = Path(path)
    p.write_text("\n".join(flight_lines(plan, lamp=lamp)) + "\n")
    return p
