"""What a vehicle will do next, as frozen tasks, and the pure functions that plan them.

:class:`bridge.vehicle.Vehicle` keeps a queue of tasks and runs them one at a time while no SDK
command occupies the drone. Entering a mode or reaching a mission item replaces or extends the
queue with what these functions return; they read a :class:`Situation` (the few facts planning
depends on) and change nothing. Targets are local metres from home (east, north, up), ``None``
where the current value stays.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from bridge.mavlink_dialect import mavlink
from bridge.mission import MissionStep, Orbit
from bridge.modes import Mode
from bridge.translate import Leg
from planner.records import Frozen

__all__ = [
    "Arcs",
    "Circle",
    "Do",
    "EnterMode",
    "Fly",
    "FlyLeg",
    "Hover",
    "HoverUntil",
    "Lamp",
    "Reached",
    "Recentre",
    "SetSpeed",
    "Situation",
    "Task",
    "Turn",
    "item_tasks",
    "mode_tasks",
    "rtl_tasks",
]

Target = tuple[float | None, float | None, float | None]

m = mavlink
FLYING_ITEMS = {  # items that need the drone in the air (a landed, disarmed vehicle stops)
    m.MAV_CMD_NAV_TAKEOFF,
    m.MAV_CMD_NAV_WAYPOINT,
    m.MAV_CMD_NAV_LOITER_TIME,
    m.MAV_CMD_NAV_LOITER_UNLIM,
    m.MAV_CMD_NAV_LOITER_TURNS,
}


class Do(enum.Enum):
    """The tasks that carry no data."""

    TAKE_OFF = "take off"  # ``takeoff``, if still on the ground when the task starts
    LAND = "land"  # ``land``, if in the air when the task starts
    STAY = "stay"  # hover until something else replaces the queue (NAV_LOITER_UNLIM)
    NEXT_ITEM = "next item"  # plan the current mission item (:func:`item_tasks`)


class Fly(Frozen):
    """Fly to ``target``: becomes :class:`FlyLeg` tasks planned from the estimate then."""

    target: Target


class Turn(Frozen):
    """Turn to ``yaw_deg`` (clockwise from north): becomes :class:`FlyLeg` turns."""

    yaw_deg: float


class Circle(Frozen):
    """LOITER_TURNS: fly to the circle round ``centre`` (None: round where the drone is) at
    ``up_m``, then round it; becomes :class:`Fly` and :class:`Arcs` when it starts."""

    centre: tuple[float, float] | None
    orbit: Orbit
    up_m: float | None


class Arcs(Frozen):
    """Round the circle from where the drone is (on it): ``curve`` legs planned then."""

    centre: tuple[float, float]
    orbit: Orbit


class FlyLeg(Frozen):
    """One SDK motion command."""

    leg: Leg


class Hover(Frozen):
    """Hover ``duration_s`` simulated seconds: becomes :class:`HoverUntil` when it starts."""

    duration_s: float


class HoverUntil(Frozen):
    until_s: float


class Lamp(Frozen):
    on: bool


class SetSpeed(Frozen):
    speed_mps: float


class Reached(Frozen):
    """Mission item ``seq`` is done: MISSION_ITEM_REACHED, then the next is current."""

    seq: int


class EnterMode(Frozen):
    mode: Mode


class Recentre(Frozen):
    """Over a mission pad (``mid``; None: whichever is seen, PAD_HOME without a pad map):
    ``go 0 0 h speed mN`` to the pad below, cancelling the drift before a landing. Seeing
    another known pad instead, the estimate takes its fix and the drone flies over ``mid``
    and looks again; seeing none, it looks at the next point of :data:`PAD_SEARCH_M` around
    where the pad should be (``look``: how many it has looked at). Above or below the pad
    camera's window by the descent's own error (``lowered``: already brought back once), it
    first comes back into it."""

    mid: int | None
    look: int = 0
    lowered: bool = False


Task = (
    Do
    | Fly
    | Turn
    | Circle
    | Arcs
    | FlyLeg
    | Hover
    | HoverUntil
    | Lamp
    | SetSpeed
    | Reached
    | EnterMode
    | Recentre
)


# Where a landing looks for its pad: inside the pad camera's window (PAD_WINDOW_M) even after
# the descent's ±6 % from the highest layer (7.6 m: 0.39-1.21 m; from 1.0 m a descent of
# 4 m or more ended above the window and the pad was never seen: field SITL, seen at seeds of
# three regression scenes); its footprint there is ~0.73 m wide.
PAD_SEEK_ALT_M = 0.8
PAD_WINDOW_M = (0.3, 1.2)  # the pad camera sees a pad from these heights (Mission Pad guide)
PAD_SEEN_BELOW_M = 1.15  # at or below this the pad camera already sees the pad
PAD_MATCH_M = 0.3  # a landing point this close to a known pad lands on that pad
# Where to look for a pad not in view (east, north of where it should be), in a ring whose
# neighbours are ~0.35 m apart: the camera sees about ±0.37 m at PAD_SEEK_ALT_M, so the ring
# finds a pad up to ~0.8 m off in any direction, beyond the estimate's usual error after a
# sortie. Not found, the drone lands back where the pad should be (the best guess left).
PAD_SEARCH_M = ((0.45, 0.0), (0.4, 0.4), (0.0, 0.45), (-0.4, 0.4), (-0.45, 0.0), (-0.4, -0.4),
                (0.0, -0.45), (0.4, -0.4))  # fmt: skip


@dataclass(frozen=True)
class Situation:
    """What task planning reads of the vehicle when it plans."""

    landed: bool
    airborne: bool  # up and done taking off
    armed: bool
    up_m: float  # estimated height above home
    takeoff_alt_m: float  # MIS_TAKEOFF_ALT
    return_alt_m: float  # RTL_RETURN_ALT
    fence_height_m: float  # GF_MAX_VER_DIST
    pad_home: bool = False  # PAD_HOME
    # Where a return lands: home, or the rally point nearer (east, north of home).
    return_m: tuple[float, float] = (0.0, 0.0)
    # Mission pads whose place is known: (number, east, north of home).
    pads: tuple[tuple[int, float, float], ...] = ()


def pad_near(s: Situation, at_m: tuple[float, float]) -> int | None:
    """The known pad within PAD_MATCH_M of ``at_m`` (the nearest), or None."""
    best = min(s.pads, key=lambda p: math.dist(p[1:], at_m), default=None)
    return best[0] if best is not None and math.dist(best[1:], at_m) <= PAD_MATCH_M else None


def _onto_pad(s: Situation, at_m: tuple[float, float], up_m: float, mid: int | None) -> list[Task]:
    """Down into the pad camera's window only from above it (a smaller step is flown out
    past the SDK's 20 cm dead band and back: more motion, not less), re-centre, land."""
    seek: list[Task] = [Fly((*at_m, PAD_SEEK_ALT_M))] if up_m > PAD_SEEN_BELOW_M else []
    return [*seek, Recentre(mid), Do.LAND]


def rtl_tasks(s: Situation) -> list[Task]:
    """Climb to the return height if lower (never above the fence), fly home (or to the
    nearer rally point), land; with a pad at home, first down into the pad camera's window
    and re-centre over the pad."""
    alt = min(max(s.up_m, s.return_alt_m), s.fence_height_m)
    home: list[Task] = [Fly((None, None, alt)), Fly((*s.return_m, alt))]
    mid = pad_near(s, s.return_m)
    if mid is not None or (s.pad_home and s.return_m == (0.0, 0.0)):
        return [*home, *_onto_pad(s, s.return_m, alt, mid)]
    return [*home, Do.LAND]


def _airborne(s: Situation) -> list[Task]:
    """An implicit takeoff for a flying item planned on the ground."""
    return [Do.TAKE_OFF, Fly((None, None, s.takeoff_alt_m))] if s.landed else []


def mode_tasks(mode: Mode, s: Situation, takeoff_alt_m: float | None = None) -> list[Task]:
    """The tasks entering ``mode`` plans (HOLD: none)."""
    if mode is Mode.TAKEOFF:
        up = Fly((None, None, takeoff_alt_m or s.takeoff_alt_m))
        if s.landed and s.armed:
            return [Do.TAKE_OFF, up, EnterMode(Mode.HOLD)]
        return [up, EnterMode(Mode.HOLD)] if s.airborne else []
    if mode is Mode.MISSION:
        return [Do.NEXT_ITEM] if (s.armed or not s.landed) else []
    if mode is Mode.RTL:
        return [] if s.landed else rtl_tasks(s)
    if mode is Mode.LAND:
        return [] if s.landed else [Do.LAND]
    return []


def item_tasks(step: MissionStep, s: Situation) -> list[Task]:
    """The tasks of one mission item, ending with :class:`Reached` and :data:`Do.NEXT_ITEM`
    (or ``[]``: a landed, disarmed vehicle does not fly on)."""
    seq, cmd = step.seq, step.command
    done: list[Task] = [Reached(seq), Do.NEXT_ITEM]
    if step.home or step.skipped:
        return done
    if not s.armed and s.landed and cmd in FLYING_ITEMS:
        return []  # landed and disarmed by an earlier item: the mission stops here
    turn: list[Task] = [] if step.yaw_deg is None else [Turn(step.yaw_deg)]
    if cmd == m.MAV_CMD_NAV_TAKEOFF:
        alt = step.target_m[2] or s.takeoff_alt_m
        climb: list[Task] = [Do.TAKE_OFF] if s.landed else []
        return [*climb, Fly((None, None, alt)), *turn, *done]
    if cmd in (m.MAV_CMD_NAV_WAYPOINT, m.MAV_CMD_NAV_LOITER_TIME):
        hover: list[Task] = [Hover(step.hold_s)] if step.hold_s > 0 else []
        return [*_airborne(s), Fly(step.target_m), *turn, *hover, *done]
    if cmd == m.MAV_CMD_NAV_LOITER_TURNS and step.orbit is not None:
        e, n, up = step.target_m
        centre = None if e is None or n is None else (e, n)
        return [*_airborne(s), Circle(centre, step.orbit, up), *done]
    if cmd == m.MAV_CMD_NAV_LOITER_UNLIM:
        return [*_airborne(s), Fly(step.target_m), Reached(seq), Do.STAY]
    if cmd == m.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return done if s.landed else [*rtl_tasks(s), *done]
    if cmd == m.MAV_CMD_NAV_LAND:
        e, n, _ = step.target_m
        if s.landed:
            return done
        if e is None or n is None:
            return [Do.LAND, *done]
        mid = pad_near(s, (e, n))
        if mid is not None:  # a landing on a known pad: re-centre over it first
            return [Fly((e, n, None)), *_onto_pad(s, (e, n), s.up_m, mid), *done]
        return [Fly((e, n, None)), Do.LAND, *done]
    if cmd in (m.MAV_CMD_NAV_DELAY, m.MAV_CMD_CONDITION_DELAY):
        # Where it is, lamp untouched; the hover's keep-alives feed the 15 s watchdog.
        return [Hover(step.hold_s), *done] if step.hold_s > 0 else done
    if cmd == m.MAV_CMD_CONDITION_YAW:
        return [*turn, *done] if not s.landed else done
    if cmd == m.MAV_CMD_DO_CHANGE_ALTITUDE:
        return done if s.landed else [Fly(step.target_m), *done]
    if cmd == m.MAV_CMD_DO_CHANGE_SPEED:
        return [SetSpeed(step.speed_mps), *done] if step.speed_mps else done
    if step.lamp_on is not None:
        return [Lamp(step.lamp_on), *done]
    return done
