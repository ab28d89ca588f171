"""Faults a SITL Tello can be given: lossy Wi-Fi, late and doubled replies, a lost link, a weak
battery, an IMU that refuses a move. Seeded, so a failing run can be replayed exactly.

A :class:`FaultPlan` is plain data (frozen); a swarm takes one for every drone or one per drone.
:class:`FaultLink` is the sans-I/O part the server consults for each datagram. Each direction
(commands in, replies out, state out) draws from its own generator, seeded from the plan's seed
and the drone's index, so the number of state packets (which depends on timing) never shifts
which command or reply is dropped: the same client script against the same plan loses the same
datagrams every run.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, replace

from planner.errors import SkylampError

__all__ = ["GARBAGE_REPLY", "TAKEOFF_OK_GAP_S", "FaultLink", "FaultPlan", "OutDecision"]

# What DJITelloPy #181 shows as the first reply of a fresh connection; the real bytes vary.
GARBAGE_REPLY = bytes([0xCC, 0x18, 0x01, 0xB9, 0x88, 0x56, 0x00, 0xE2, 0x07])
TAKEOFF_OK_GAP_S = 1.0  # unsourced: how long after the first the second takeoff `ok` comes


@dataclass(frozen=True)
class FaultPlan:
    """What goes wrong, per drone or for all. Rates are fractions 0..1; times simulated seconds.

    ``link_loss_at_s`` is a clock time (``clock.now()``, which a swarm's own clock starts at 0)
    from which the drone neither hears nor answers anything, until ``link_restore_at_s`` if
    given (a Wi-Fi link lost and restored; without it the drone is gone for good, and with
    ``link_loss_at_s`` at or before the start it never answers at all). ``state_gaps`` are
    ``(start_s, duration_s)`` windows of clock time in which no state packet goes out (the
    stream stalls while commands and replies still flow). ``reorder_reply`` holds that
    fraction of replies back by an extra uniform(0, ``reorder_s``) so a later reply overtakes
    it; it draws from its own generator, so adding it never shifts the other faults' draws.
    ``battery_pct`` starts the drone
    on a weak battery. ``imu_error_on_motion`` makes the k-th motion command (1-based, counting
    every motion the drone would have run, takeoff included) answer ``error No valid imu``
    without moving. ``model_crash_at_s`` makes the drone's *model* raise from that clock time
    on, standing in for a bug in the SITL: the drone faults alone and goes silent.
    """

    seed: int = 0
    drop_command: float = 0.0  # datagrams to the drone lost before it sees them
    drop_reply: float = 0.0  # replies lost on the way back
    drop_state: float = 0.0  # state packets lost
    delay_reply: float = 0.0  # fraction of replies held back by delay_s
    delay_s: float = 0.0
    duplicate_reply: float = 0.0  # fraction of replies sent twice
    link_loss_at_s: float | None = None
    link_restore_at_s: float | None = None
    state_gaps: tuple[tuple[float, float], ...] = ()
    reorder_reply: float = 0.0
    reorder_s: float = 0.0
    battery_pct: float | None = None
    imu_error_on_motion: int | None = None
    # Abnormal replies stations meet on hardware (docs/tello-link.md):
    takeoff_ok_twice: bool = False  # every `takeoff` answered `ok`, and again TAKEOFF_OK_GAP_S on
    garbage_first_reply: bool = False  # the drone's first reply is bytes 0xcc..., not its text
    shift_after_loss: bool = False  # from the first lost reply on, each reply is the one before
    model_crash_at_s: float | None = None  # the drone's model raises from then (a SITL bug)

    def __post_init__(self) -> None:
        rates = ("drop_command", "drop_reply", "drop_state", "delay_reply", "duplicate_reply",
                 "reorder_reply")  # fmt: skip
        for name in rates:
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise SkylampError(f"fault {name} must be a fraction 0..1, got {value!r}")
        for name in ("delay_s", "reorder_s"):
            if not getattr(self, name) >= 0:
                raise SkylampError(f"fault {name} must be >= 0, got {getattr(self, name)!r}")
        if self.link_restore_at_s is not None and (
            self.link_loss_at_s is None or not self.link_restore_at_s > self.link_loss_at_s
        ):
            raise SkylampError(
                f"fault link_restore_at_s {self.link_restore_at_s!r} needs a link_loss_at_s "
                "before it"
            )
        for gap in self.state_gaps:
            if len(gap) != 2 or not gap[1] >= 0:
                raise SkylampError(f"fault state_gaps: {gap!r} is not (start_s, duration_s >= 0)")
        if self.battery_pct is not None and not 0.0 <= self.battery_pct <= 100.0:
            raise SkylampError(f"fault battery_pct must be 0..100, got {self.battery_pct!r}")
        if self.imu_error_on_motion is not None and self.imu_error_on_motion < 1:
            raise SkylampError(
                f"fault imu_error_on_motion must be >= 1, got {self.imu_error_on_motion!r}"
            )

    @classmethod
    def lossy(cls, loss: float, seed: int = 0) -> FaultPlan:
        """The same loss rate in every direction (what ``skylamp sim --loss P`` gives)."""
        return cls(seed=seed, drop_command=loss, drop_reply=loss, drop_state=loss)

    def with_(self, **changes: object) -> FaultPlan:
        """A copy with some fields changed."""
        return replace(self, **changes)  # type: ignore[arg-type]


@dataclass(frozen=True)
class OutDecision:
    """What happens to one reply: each delay in the tuple is one copy put on the wire then."""

    delays_s: tuple[float, ...]  # empty: dropped

    @property
    def dropped(self) -> bool:
        return not self.delays_s


class FaultLink:
    """The seeded decisions of one drone's plan; no sockets, no clock of its own.

    ``plan`` may be replaced while the swarm runs (``d.link.plan = d.link.plan.with_(...)``)
    to inject a fault at a moment a test chooses; the generators carry on unchanged.
    """

    def __init__(self, plan: FaultPlan | None, drone_index: int) -> None:
        self.plan = plan or FaultPlan()  # (the setter below: state_always)
        base = f"{self.plan.seed}:{drone_index}"
        self._rng_in = random.Random(f"in:{base}")
        self._rng_reply = random.Random(f"reply:{base}")
        self._rng_state = random.Random(f"state:{base}")
        self._rng_reorder = random.Random(f"reorder:{base}")

    @property
    def plan(self) -> FaultPlan:
        return self._plan

    @plan.setter
    def plan(self, plan: FaultPlan) -> None:
        self._plan = plan
        # No link loss, no state gap, no state loss: every state packet goes out and
        # send_state draws nothing, so a caller may skip asking (most drones of a run).
        self.state_always = (
            plan.link_loss_at_s is None and not plan.state_gaps and not plan.drop_state
        )

    def link_up(self, now_s: float) -> bool:
        at = self._plan.link_loss_at_s
        back = self._plan.link_restore_at_s
        return at is None or now_s < at or (back is not None and now_s >= back)

    def deliver_command(self, now_s: float) -> bool:
        """Whether a datagram arriving now reaches the drone."""
        if not self.link_up(now_s):
            return False
        p = self._plan.drop_command
        return not (p and self._rng_in.random() < p)

    def send_state(self, now_s: float) -> bool:
        """Whether a state packet produced now goes out (True whenever ``state_always``)."""
        plan = self._plan
        at = plan.link_loss_at_s  # not link_up(now_s), written out: this runs per state packet
        if at is not None and now_s >= at:
            back = plan.link_restore_at_s
            if back is None or now_s < back:
                return False
        for a, d in plan.state_gaps:  # a loop, not any(): this runs for every state packet
            if a <= now_s < a + d:
                return False
        p = plan.drop_state
        return not (p and self._rng_state.random() < p)

    def reply(self, now_s: float) -> OutDecision:
        """Whether and when a reply produced now goes out (delays relative to now)."""
        plan = self._plan
        rng = self._rng_reply
        if not self.link_up(now_s):
            return OutDecision(())
        # Draw every number every time so one fault's rate never shifts another's sequence.
        drop = rng.random() < plan.drop_reply
        delay = plan.delay_s if rng.random() < plan.delay_reply else 0.0
        dup = rng.random() < plan.duplicate_reply
        if drop:
            return OutDecision(())
        if plan.reorder_reply and self._rng_reorder.random() < plan.reorder_reply:
            delay += self._rng_reorder.uniform(0.0, plan.reorder_s)
        return OutDecision((delay, delay) if dup else (delay,))
