"""What a vehicle reads from its Tello's state stream of what the drone did on its own (sans-I/O).

Three watchers, each fed the simulated time and what the state shows, each answering what the
vehicle should conclude; the vehicle applies it (phase, mode, what it says):

- :class:`TakeoffConfirm`: a ``takeoff`` answered "Not joystick" (an earlier copy is climbing)
  is up once the state shows it hovering at height, and failed if it never leaves the ground.
- :class:`AutoLandWatch`: a Tello lands by itself (15 s of SDK silence, a flat battery); the
  state then shows ``h`` = 0 for :data:`AUTO_LANDED_S` while the vehicle thinks it airborne.
- :class:`HeatWatch`: a Tello powered on the ground heats up and switches itself off after
  about 4 min; ``motoron`` idles its props and cools it (``docs/tello-field.md#battery-and-heat``),
  asked once per stay on the ground when ``temph`` reaches :data:`COOL_AT_C`.
- :class:`JumpAnswer`: a station's mission jump in the air, answered once the state shows its
  first motion under way (the vehicle's ``_check_jump``).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import TypeGuard

from planner.tello import TAKEOFF_DURATION_S

__all__ = [
    "AUTO_LANDED_S",
    "COOL_AT_C",
    "AutoLandWatch",
    "HeatWatch",
    "JumpAnswer",
    "TakeoffConfirm",
    "Takeoff",
]

AUTO_LANDED_S = 3.0  # simulated seconds at h = 0 while "airborne" and idle: it landed itself
# temph at which a grounded Tello gets `motoron` (it shuts down near 96 C after ~4 min on the
# ground, docs/tello-field.md#battery-and-heat; 70 C leaves it well over a minute of margin).
COOL_AT_C = 70.0
CONFIRM_HEIGHT_CM = 50  # a takeoff hovering at least this high is up
CONFIRM_AFTER_S = 1.0  # ... seen no earlier than this after the "Not joystick"


class Takeoff(enum.Enum):
    """What the state stream says of an unconfirmed takeoff."""

    UP = "up"
    FAILED = "failed"


@dataclass
class TakeoffConfirm:
    """An unconfirmed takeoff, from its "Not joystick" answer until the state settles it."""

    since_s: float | None = None  # when the takeoff was answered "Not joystick"; None: none

    @property
    def waiting(self) -> bool:
        return self.since_s is not None

    def start(self, sim_s: float) -> None:
        self.since_s = sim_s

    def update(
        self, sim_s: float, height_cm: float | None, climb_dm_s: float | None
    ) -> Takeoff | None:
        """Fed while the vehicle is taking off and no command is in flight."""
        since = self.since_s
        if since is None:
            return None
        if (
            height_cm is not None
            and height_cm >= CONFIRM_HEIGHT_CM
            and climb_dm_s == 0
            and sim_s - since >= CONFIRM_AFTER_S
        ):
            self.since_s = None
            return Takeoff.UP
        if sim_s - since > 2 * TAKEOFF_DURATION_S + 5:
            self.since_s = None
            return Takeoff.FAILED
        return None


@dataclass
class AutoLandWatch:
    """How long the state has shown the drone on the ground while the vehicle flies it."""

    since_s: float | None = None

    def update(self, sim_s: float, watching: bool, height_cm: float | None) -> bool:
        """True once the drone has been down :data:`AUTO_LANDED_S`. ``watching``: airborne,
        no command in flight and a fresh state."""
        if not watching or height_cm is None or height_cm > 0:
            self.since_s = None
            return False
        if self.since_s is None:
            self.since_s = sim_s
        elif sim_s - self.since_s >= AUTO_LANDED_S:
            self.since_s = None
            return True
        return False


@dataclass
class HeatWatch:
    """``motoron`` once per stay on the ground, when the Tello runs hot."""

    cooling: bool = False  # `motoron` sent during this stay on the ground

    def update(self, landed: bool, free: bool, temph_c: object) -> float | None:
        """The temperature to report when ``motoron`` is due now, else None. ``free``: no
        command in flight and a fresh state (a takeoff ends the stay)."""
        if not landed:
            self.cooling = False
            return None
        if self.cooling or not free:
            return None
        if self.hot(temph_c):
            self.cooling = True
            return float(temph_c)
        return None

    @staticmethod
    def hot(temph_c: object) -> TypeGuard[int | float]:
        """A reading at which ``motoron`` is due (on the ground, not yet sent this stay)."""
        return isinstance(temph_c, int | float) and temph_c >= COOL_AT_C


@dataclass
class JumpAnswer:
    """A mission jump answered IN_PROGRESS whose final ACK goes to ``ack_to`` (sysid, compid,
    command) once its first motion is seen under way: ``motion_s`` is when that motion (or
    its re-send) went to the Tello, ``flew`` that it answered ``ok``; ``poll_s`` is when the
    vehicle looks at the state again."""

    ack_to: tuple[int, int, int]
    poll_s: float
    motion_s: float | None = None
    flew: bool = False
