"""Drones have bodies in the SITL: collisions and downwash between the drones of one swarm.

A drone's own model (:mod:`sim.tello`) knows nothing of the others; :class:`Bodies` sees all
of them. :class:`sim.server.SimCore` calls :meth:`Bodies.after_tick` each time a drone's model
has advanced (at least at the 10 Hz state rate), with every drone of the swarm, so the check
compares poses at most one state period old (0.1 s: 0.1 m at the SDK's top speed).

- **Collision**: two flying drones closer than ``collision_m`` (0.3 m: two 0.1 m frames with
  their propellers) both stop their motors and fall (:meth:`sim.tello.SimTello.crash`); the
  contact is recorded.
- **Downwash**: a hovering drone within ``wash_radius_m`` horizontally of a drone above it and
  at most ``wash_depth_m`` below it sinks at ``wash_sink_mps`` (down to ``wash_max_m`` below
  where it was put; its vision positioning holds it from there), recorded once per stretch.

The figures and their sources are in ``docs/separation.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["BodyRules", "Bodies", "Contact"]

_CULL_SLACK_M = 1e-6  # far above hypot's rounding, far below any distance that matters


@dataclass(frozen=True)
class BodyRules:
    collision_m: float = 0.3
    wash_radius_m: float = 0.5
    wash_depth_m: float = 1.5
    wash_sink_mps: float = 0.3
    wash_max_m: float = 0.4


@dataclass(frozen=True)
class Contact:
    """A recorded collision or downwash: when, which drones (``a`` above for downwash)."""

    t_s: float
    kind: str  # "collision" or "downwash"
    a: str
    b: str
    horizontal_m: float
    vertical_m: float


@dataclass
class Bodies:
    """The swarm-level physics: fed every drone's model after each drone's tick."""

    rules: BodyRules = BodyRules()
    contacts: list[Contact] = field(default_factory=list)
    _washed: dict[str, float] = field(default_factory=dict)  # serial -> sink so far (m)
    _last_s: dict[str, float] = field(default_factory=dict)
    # The cull's reach and the rules it was worked out for (rules may be replaced).
    _reach_m: float = field(default=0.0, init=False, repr=False, compare=False)
    _reach_of: BodyRules | None = field(default=None, init=False, repr=False, compare=False)

    def washing(self, serial: str) -> bool:
        """Whether drone ``serial`` is in a downwash stretch (sinking or held below)."""
        return serial in self._washed

    @property
    def collisions(self) -> list[Contact]:
        return [c for c in self.contacts if c.kind == "collision"]

    def after_tick(
        self, serial: str, model: Any, others: Sequence[tuple[str, Any]], now: float
    ) -> None:
        """Judge drone ``serial`` (its ``model`` just advanced to ``now``) against the rest."""
        if not model.flying:
            self._washed.pop(serial, None)
            return
        r = self.rules
        last_s = self._last_s
        dt = now - last_s.get(serial, now)
        if not dt > 0.0:  # max(0.0, dt) without the call (this runs per flying tick)
            dt = 0.0
        last_s[serial] = now
        washed = False
        x, y, h = model.x_m, model.y_m, model.height_m
        # A pair further apart than this on one axis can neither touch nor wash (the exact
        # tests below decide every pair nearer than that, so the answers are the same);
        # worked out once per rules object.
        if r is self._reach_of:
            reach = self._reach_m
        else:
            reach = r.collision_m if r.collision_m > r.wash_radius_m else r.wash_radius_m
            reach += _CULL_SLACK_M
            self._reach_m, self._reach_of = reach, r
        minus_reach = -reach
        for other_serial, other in others:
            ox = other.x_m
            if not minus_reach < x - ox < reach or other_serial == serial or not other.flying:
                continue
            oy = other.y_m
            if not minus_reach < y - oy < reach:
                continue
            dh = math.hypot(x - ox, y - oy)
            dz = other.height_m - h
            if math.hypot(dh, dz) < r.collision_m:
                self.contacts.append(Contact(now, "collision", serial, other_serial, dh, abs(dz)))
                model.crash(now, f"collision with {other_serial}")
                other.crash(now, f"collision with {serial}")
                return
            if dh < r.wash_radius_m and 0.0 < dz <= r.wash_depth_m:
                washed = True
                if serial not in self._washed:
                    self._washed[serial] = 0.0
                    self.contacts.append(Contact(now, "downwash", other_serial, serial, dh, dz))
        if not washed:
            self._washed.pop(serial, None)
            return
        sunk = self._washed.get(serial, 0.0)
        step = min(r.wash_sink_mps * dt, r.wash_max_m - sunk)
        if step > 0 and model.sink(step):
            self._washed[serial] = sunk + step
