"""Physical legs to Tello SDK strings: the one translator the flight text and the bridge share.

A leg is a displacement in the drone's body frame in whole centimetres: forward (x), left (y),
up (z), as ``go x y z speed`` takes it (``docs/tello-sdk.md``). :func:`moves` turns it into
SDK commands the drone accepts, each checked with :func:`planner.tello.parse_command`:

* **Reached.** A leg within ``reached_cm`` on every axis is not flown: the drone is already
  there. The flight text passes 0, since it flies open loop from the plan's exact offsets
  and nothing corrects a leg left out later. The bridge passes its mission acceptance radius
  (10 cm, :data:`planner.mission.ACCEPT_RADIUS_M`), since it plans each leg from a position
  estimate that wobbles by a few centimetres: re-flying that noise would be two 30 cm moves
  for nothing.
* **Dead band.** A leg the SDK refuses as too short (``go`` with every axis within ±20 cm,
  ``up``/``down`` under 20 cm) is flown out past the minimum and back, so the drone ends on
  the target to the centimetre: ``go (x ± 30) y z`` then ``go ∓30 0 0``; ``up (d + 20)`` then
  ``down 20`` for a short climb, ``up 20`` then ``down (d + 20)`` for a short descent (never
  below the target).
* **Range.** A longer leg is cut into equal pieces within ±500 cm per axis; the pieces are
  the differences of cumulatively rounded points, so they add up to the leg exactly.

A leg with no horizontal part is ``up``/``down``; any other is ``go`` carrying its climb.

* **Height witness** (plain firmware only, ``witness_cm``): a level ``go`` is the one motion
  whose ``ok`` a plain Tello can lose with nothing in its state to show whether it ran (no
  x/y; a state gap can hide its whole travel, ``docs/tello-link.md#the-height-witness``).
  Each such ``go`` is given a climb of at least ``witness_cm`` (up from the leg's height,
  the next level piece back down to it), so the height after it, however late it is read,
  says whether it flew. ``restore`` ends the leg at its own height with an ``up``/``down``;
  otherwise the next leg, planned from the measured height, takes the offset back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planner.tello import (
    GO_DEADBAND_CM,
    GO_MAX_CM,
    MOVE_MAX_CM,
    MOVE_MIN_CM,
    SPEED_MAX_CM_S,
    SPEED_MIN_CM_S,
    parse_command,
)

__all__ = [
    "DEADBAND_OVERSHOOT_CM",
    "WITNESS_CM",
    "Move",
    "lamp_command",
    "moves",
    "speed_cm_s",
]

DEADBAND_OVERSHOOT_CM = 30  # beyond the 20 cm minimum, with margin, on the way out and back
# A plain-firmware level `go` climbs at least this much: the SDK's smallest climb (`up 20`),
# which the transport already judges by the height (2.5x its 8 cm hover noise). Up, never
# into the layer below; 0.2 m stays inside the 0.25 m the separation plan keeps for a flown
# path's error (planner.deconflict.PLAN_RULE).
WITNESS_CM = 20


@dataclass(frozen=True)
class Move:
    """One SDK command and the body-frame displacement it flies (cm forward, left, up)."""

    text: str
    body_cm: tuple[int, int, int]


def speed_cm_s(speed_mps: float) -> int:
    """A speed in m/s as the SDK's 10–100 cm/s."""
    return max(SPEED_MIN_CM_S, min(SPEED_MAX_CM_S, round(speed_mps * 100)))


def lamp_command(on: bool, level: int = 255) -> str:
    """The RoboMaster TT top LED as a white lamp: ``EXT led r g b``."""
    v = max(0, min(255, int(level))) if on else 0
    return f"EXT led {v} {v} {v}"


def _pieces(total: tuple[int, ...], limit: int) -> list[tuple[int, ...]]:
    n = max(1, math.ceil(max(abs(v) for v in total) / limit))
    out, prev = [], (0,) * len(total)
    for i in range(1, n + 1):
        point = tuple(round(v * i / n) for v in total)
        out.append(tuple(p - q for p, q in zip(point, prev, strict=True)))
        prev = point
    return out


def _vertical(z: int) -> list[Move]:
    if abs(z) < MOVE_MIN_CM:
        if z > 0:
            return [Move(f"up {z + MOVE_MIN_CM}", (0, 0, z + MOVE_MIN_CM)),
                    Move(f"down {MOVE_MIN_CM}", (0, 0, -MOVE_MIN_CM))]  # fmt: skip
        return [Move(f"up {MOVE_MIN_CM}", (0, 0, MOVE_MIN_CM)),
                Move(f"down {MOVE_MIN_CM - z}", (0, 0, z - MOVE_MIN_CM))]  # fmt: skip
    return [
        Move(f"{'up' if dz > 0 else 'down'} {abs(dz)}", (0, 0, dz))
        for (dz,) in _pieces((z,), MOVE_MAX_CM)
    ]


def _level(x: int, y: int, z: int, speed: int) -> list[Move]:
    if all(abs(v) <= GO_DEADBAND_CM for v in (x, y, z)):
        s = DEADBAND_OVERSHOOT_CM if x >= 0 else -DEADBAND_OVERSHOOT_CM
        return [Move(f"go {x + s} {y} {z} {speed}", (x + s, y, z)),
                Move(f"go {-s} 0 0 {speed}", (-s, 0, 0))]  # fmt: skip
    return [
        Move(f"go {dx} {dy} {dz} {speed}", (dx, dy, dz))
        for dx, dy, dz in _pieces((x, y, z), GO_MAX_CM)
    ]


def _is_level_go(m: Move, witness_cm: int) -> bool:
    return m.text.startswith("go ") and abs(m.body_cm[2]) < witness_cm


def _witnessed(out: list[Move], witness_cm: int, speed: int, restore: bool) -> list[Move]:
    """Each level ``go`` of ``out`` with a height change of at least ``witness_cm`` (negative:
    down first), alternating away from the leg's heights and back; the sum is unchanged but
    for the offset the last one leaves (taken back by an ``up``/``down`` with ``restore``)."""
    level = [m for m in out if _is_level_go(m, abs(witness_cm))]
    if not witness_cm or not level:
        return out
    # |z ± lift| >= |witness| for every level piece: the witness survives the piece's own z.
    lift = abs(witness_cm) + max(abs(m.body_cm[2]) for m in level)
    sign = 1 if witness_cm > 0 else -1
    offset, res = 0, []
    for m in out:
        if m not in level:
            res.append(m)
            continue
        step = sign * lift if offset == 0 else -offset
        x, y, z = m.body_cm
        offset += step
        res.append(Move(f"go {x} {y} {z + step} {speed}", (x, y, z + step)))
    if restore and offset:
        res += _vertical(-offset)
    return res


def moves(
    forward_cm: int,
    left_cm: int,
    up_cm: int,
    speed: int,
    *,
    reached_cm: int = 0,
    witness_cm: int = 0,
    restore: bool = False,
) -> list[Move]:
    """The SDK commands that fly a body-frame leg (``speed`` in cm/s for ``go``);
    ``witness_cm`` (plain firmware) gives each level ``go`` a height witness."""
    x, y, z = forward_cm, left_cm, up_cm
    if all(abs(v) <= reached_cm for v in (x, y, z)):
        return []
    out = _vertical(z) if x == 0 and y == 0 else _level(x, y, z, speed)
    out = _witnessed(out, witness_cm, speed, restore)
    for m in out:
        parse_command(m.text)  # never hand the drone a string it would refuse
    return out
