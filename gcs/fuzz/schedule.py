"""Fault schedules: what goes wrong in one fuzz run, drawn from a seed by a named profile.

A :class:`FaultSchedule` is a tuple of discrete :class:`Fault` values (plain data, frozen),
each one thing that goes wrong — 23 % of replies lost on drone 2, a 4.1 s state gap on drone 1
at 80 s, drone 5 never answering — so a failing schedule can be shrunk by dropping faults one
at a time (:mod:`gcs.fuzz.shrink`) and replayed with only the ones kept. Removing a fault
never changes another: each fault's numbers are drawn when the schedule is drawn, and the
SITL's fault generators are seeded per drone from the schedule's seed, not from the list.

:func:`fault_plans` turns a schedule into the SITL's per-drone :class:`sim.faults.FaultPlan`,
on top of whatever the scene itself asks for. Times in a fault are seconds after the swarm
starts; ``clock_start_s`` is added (the deterministic harness may start its clock anywhere).

Profiles (:data:`PROFILES`) say which faults may be drawn and how hard; the bounds are the
issue's: loss up to 30 % each way, reply delays up to 3 s, duplicated and reordered replies,
state gaps up to 5 s, a link lost and restored, a weak pack, a drone that never answers.
"""

from __future__ import annotations

import enum
import random
from collections.abc import Sequence
from dataclasses import dataclass, field

from planner.errors import SkylampError
from sim.faults import FaultPlan

__all__ = [
    "PROFILES",
    "Fault",
    "FaultKind",
    "FaultSchedule",
    "Profile",
    "draw_schedule",
    "fault_plans",
    "long_outages",
    "profile_named",
    "silent_drones",
]

MAX_LOSS = 0.30
MAX_REPLY_DELAY_S = 3.0
MAX_STATE_GAP_S = 5.0


class FaultKind(enum.Enum):
    COMMAND_LOSS = "command loss"
    REPLY_LOSS = "reply loss"
    STATE_LOSS = "state loss"
    REPLY_DELAY = "reply delay"
    REPLY_DUPLICATE = "duplicate replies"
    REPLY_REORDER = "reordered replies"
    STATE_GAP = "state gap"
    LINK_OUTAGE = "link lost and restored"
    WEAK_PACK = "weak pack"
    SILENT_DRONE = "never answers"


# The faults that leave the drone able to fly its duty: the station must cope with them and
# still light everyone. The others take a drone (or part of its service) away.
LINK_NOISE = frozenset(
    {
        FaultKind.COMMAND_LOSS,
        FaultKind.REPLY_LOSS,
        FaultKind.STATE_LOSS,
        FaultKind.REPLY_DELAY,
        FaultKind.REPLY_DUPLICATE,
        FaultKind.REPLY_REORDER,
        FaultKind.STATE_GAP,
    }
)


@dataclass(frozen=True)
class Fault:
    """One thing that goes wrong. ``drone`` is 1-based (the MAVLink system id), None for
    every drone. Which numbers mean something depends on ``kind``: ``rate`` (a fraction),
    ``delay_s``, ``at_s`` and ``duration_s`` (seconds after the swarm starts),
    ``battery_pct``."""

    kind: FaultKind
    drone: int | None = None
    rate: float = 0.0
    delay_s: float = 0.0
    at_s: float = 0.0
    duration_s: float = 0.0
    battery_pct: float = 0.0

    def describe(self) -> str:
        who = "all drones" if self.drone is None else f"drone {self.drone}"
        k = self.kind
        if k in (FaultKind.COMMAND_LOSS, FaultKind.REPLY_LOSS, FaultKind.STATE_LOSS,
                 FaultKind.REPLY_DUPLICATE):  # fmt: skip
            what = f"{self.rate:.0%}"
        elif k in (FaultKind.REPLY_DELAY, FaultKind.REPLY_REORDER):
            what = f"{self.rate:.0%} by {self.delay_s:.1f}s"
        elif k in (FaultKind.STATE_GAP, FaultKind.LINK_OUTAGE):
            what = f"{self.duration_s:.1f}s at {self.at_s:.0f}s"
        elif k is FaultKind.WEAK_PACK:
            what = f"{self.battery_pct:.0f}%"
        else:
            what = ""
        return f"{k.value} {what} {who}".replace("  ", " ")


@dataclass(frozen=True)
class FaultSchedule:
    """The faults of one seed, and where the virtual clock starts."""

    seed: int
    profile: str
    faults: tuple[Fault, ...]
    clock_start_s: float = 0.0

    def keep(self, indices: Sequence[int]) -> FaultSchedule:
        """Only the faults at ``indices`` (positions in :attr:`faults`), order kept."""
        bad = [i for i in indices if not 0 <= i < len(self.faults)]
        if bad:
            raise SkylampError(
                f"--faults: {bad[0]} is not a fault of seed {self.seed} "
                f"(it has {len(self.faults)}: 0..{len(self.faults) - 1})"
            )
        wanted = sorted(set(indices))
        return FaultSchedule(self.seed, self.profile, tuple(self.faults[i] for i in wanted),
                             self.clock_start_s)  # fmt: skip

    def of_kind(self, *kinds: FaultKind) -> list[Fault]:
        return [f for f in self.faults if f.kind in kinds]

    def describe(self) -> str:
        return "; ".join(f.describe() for f in self.faults) or "no faults"


@dataclass(frozen=True)
class Profile:
    """Which faults a seed may draw, each with the chance it is drawn at all, and how hard
    (rates and times are drawn uniformly up to the maxima). ``flying`` is how many drones fly
    first sorties (per-drone faults mostly land on them); ``random_clock`` starts the
    deterministic clock at a random time (the issue-18 float hazards)."""

    name: str
    description: str
    chances: dict[FaultKind, float] = field(default_factory=dict)
    max_loss: float = MAX_LOSS
    max_delay_s: float = MAX_REPLY_DELAY_S
    max_gap_s: float = MAX_STATE_GAP_S
    max_outage_s: float = 20.0
    weak_pct: tuple[float, float] = (12.0, 35.0)
    random_clock: bool = True


def _all(p: float) -> dict[FaultKind, float]:
    return dict.fromkeys(FaultKind, p)


PROFILES: dict[str, Profile] = {
    p.name: p
    for p in (
        Profile(
            "default",
            "every fault kind, each drawn with its own chance, up to the issue's bounds",
            {
                FaultKind.COMMAND_LOSS: 0.5,
                FaultKind.REPLY_LOSS: 0.5,
                FaultKind.STATE_LOSS: 0.4,
                FaultKind.REPLY_DELAY: 0.5,
                FaultKind.REPLY_DUPLICATE: 0.4,
                FaultKind.REPLY_REORDER: 0.3,
                FaultKind.STATE_GAP: 0.5,
                FaultKind.LINK_OUTAGE: 0.2,
                FaultKind.WEAK_PACK: 0.2,
                FaultKind.SILENT_DRONE: 0.15,
            },
        ),
        Profile(
            "wifi",
            "a bad Wi-Fi link only (loss, delays, duplicates, reordering, state gaps): every "
            "drone can still fly, so every user must be lit",
            {k: 0.6 for k in LINK_NOISE},
        ),
        Profile(
            "harsh", "every link fault at once, at the issue's maxima", {k: 1.0 for k in LINK_NOISE}
        ),  # fmt: skip
        Profile(
            "fleet",
            "the fleet goes wrong (weak packs, a drone that never answers, a link lost and "
            "restored) over a clean link",
            {FaultKind.LINK_OUTAGE: 0.5, FaultKind.WEAK_PACK: 0.5, FaultKind.SILENT_DRONE: 0.5},
        ),
        Profile("none", "no faults: the scene itself must pass", {}, random_clock=False),
    )
}


def profile_named(name: str) -> Profile:
    try:
        return PROFILES[name]
    except KeyError:
        raise SkylampError(
            f"--profile: {name!r} is not a profile ({', '.join(PROFILES)})"
        ) from None


def draw_schedule(
    profile: Profile, seed: int, *, drones: int, flying: int, duration_s: float
) -> FaultSchedule:
    """The faults of ``seed`` under ``profile`` for a scene of ``drones`` SITL drones of
    which ``flying`` fly first sorties, lasting about ``duration_s`` simulated seconds.

    Every chance is drawn every time, in a fixed order, from one generator seeded by the
    profile and seed, so a seed always gives the same schedule."""
    rng = random.Random(f"skylamp-fuzz:{profile.name}:{seed}")
    harsh = all(profile.chances.get(k, 0.0) >= 1.0 for k in LINK_NOISE)
    faults: list[Fault] = []
    flying = max(1, min(flying, drones))
    horizon = max(30.0, duration_s)

    def who() -> int | None:
        return None if rng.random() < 0.5 else rng.randint(1, flying)

    def rate(top: float) -> float:
        return top if harsh else round(rng.uniform(0.02, top), 3)

    for kind in FaultKind:
        chance = profile.chances.get(kind, 0.0)
        drawn = rng.random() < chance
        # Draw the fault's numbers whether or not it is kept: a profile's chances never
        # shift another fault's numbers.
        target, r = who(), rate(profile.max_loss)
        delay = profile.max_delay_s if harsh else round(rng.uniform(0.2, profile.max_delay_s), 2)
        at = round(rng.uniform(15.0, horizon * 0.8), 1)
        gap = profile.max_gap_s if harsh else round(rng.uniform(0.5, profile.max_gap_s), 2)
        outage = round(rng.uniform(1.0, profile.max_outage_s), 1)
        weak = round(rng.uniform(*profile.weak_pct), 1)
        one = rng.randint(1, flying)
        if not drawn:
            continue
        if kind in (FaultKind.COMMAND_LOSS, FaultKind.REPLY_LOSS, FaultKind.STATE_LOSS,
                    FaultKind.REPLY_DUPLICATE):  # fmt: skip
            faults.append(Fault(kind, target, rate=r))
        elif kind in (FaultKind.REPLY_DELAY, FaultKind.REPLY_REORDER):
            faults.append(Fault(kind, target, rate=r, delay_s=delay))
        elif kind is FaultKind.STATE_GAP:
            # Up to three gaps, each on a flying drone at its own time.
            for k in range(1 + (rng.randint(0, 2) if not harsh else 2)):
                t = at if k == 0 else round(rng.uniform(15.0, horizon * 0.8), 1)
                faults.append(Fault(kind, rng.randint(1, flying), at_s=t, duration_s=gap))
        elif kind is FaultKind.LINK_OUTAGE:
            faults.append(Fault(kind, one, at_s=at, duration_s=outage))
        elif kind is FaultKind.WEAK_PACK:
            faults.append(Fault(kind, one, battery_pct=weak))
        elif kind is FaultKind.SILENT_DRONE:
            faults.append(Fault(kind, rng.randint(1, drones)))
    clock = round(rng.uniform(0.0, 1e6), 3) if profile.random_clock else 0.0
    return FaultSchedule(seed, profile.name, tuple(faults), clock)


def _combine(a: float, b: float) -> float:
    """Two independent losses of the same datagrams (one alone stays exactly itself)."""
    if not a or not b:
        return a or b
    return 1.0 - (1.0 - a) * (1.0 - b)


def fault_plans(
    schedule: FaultSchedule,
    drones: int,
    *,
    base: Sequence[FaultPlan | None] | None = None,
    clock_start_s: float = 0.0,
) -> tuple[FaultPlan | None, ...]:
    """One SITL fault plan per drone: the scene's own (``base``) with the schedule on top."""
    plans: list[FaultPlan] = []
    for i in range(drones):
        own = base[i] if base is not None and i < len(base) else None
        plans.append(own or FaultPlan(seed=schedule.seed))
    t0 = clock_start_s
    for f in schedule.faults:
        targets = range(drones) if f.drone is None else [f.drone - 1]
        for i in targets:
            if not 0 <= i < drones:
                continue
            p = plans[i]
            k = f.kind
            if k is FaultKind.COMMAND_LOSS:
                p = p.with_(drop_command=_combine(p.drop_command, f.rate))
            elif k is FaultKind.REPLY_LOSS:
                p = p.with_(drop_reply=_combine(p.drop_reply, f.rate))
            elif k is FaultKind.STATE_LOSS:
                p = p.with_(drop_state=_combine(p.drop_state, f.rate))
            elif k is FaultKind.REPLY_DUPLICATE:
                p = p.with_(duplicate_reply=_combine(p.duplicate_reply, f.rate))
            elif k is FaultKind.REPLY_DELAY:
                p = p.with_(delay_reply=_combine(p.delay_reply, f.rate),
                            delay_s=max(p.delay_s, f.delay_s))  # fmt: skip
            elif k is FaultKind.REPLY_REORDER:
                p = p.with_(reorder_reply=_combine(p.reorder_reply, f.rate),
                            reorder_s=max(p.reorder_s, f.delay_s))  # fmt: skip
            elif k is FaultKind.STATE_GAP:
                p = p.with_(state_gaps=(*p.state_gaps, (t0 + f.at_s, f.duration_s)))
            elif k is FaultKind.LINK_OUTAGE:
                if p.link_loss_at_s is None:
                    p = p.with_(link_loss_at_s=t0 + f.at_s,
                                link_restore_at_s=t0 + f.at_s + f.duration_s)  # fmt: skip
            elif k is FaultKind.WEAK_PACK:
                p = p.with_(battery_pct=f.battery_pct)
            elif k is FaultKind.SILENT_DRONE:
                # Silent from before the first datagram, for good.
                p = p.with_(link_loss_at_s=t0 - 1.0, link_restore_at_s=None)
            plans[i] = p
    empty = FaultPlan(seed=schedule.seed)
    out = tuple(None if p == empty else p for p in plans)
    return out


def silent_drones(schedule: FaultSchedule) -> set[int]:
    return {f.drone for f in schedule.of_kind(FaultKind.SILENT_DRONE) if f.drone is not None}


def long_outages(schedule: FaultSchedule, longer_than_s: float) -> set[int]:
    """Drones whose link is down long enough that the drone may land by itself."""
    return {
        f.drone
        for f in schedule.of_kind(FaultKind.LINK_OUTAGE)
        if f.drone is not None and f.duration_s > longer_than_s
    }
