"""The SDK strings a vehicle has asked for and not yet had answered (sans-I/O).

A :class:`~bridge.vehicle.Vehicle` never talks to its Tello itself: it asks this book for an
SDK string (:meth:`SdkBook.ask`), the I/O edge takes the requests (:meth:`SdkBook.take`) and
hands each reply back by its token, and the vehicle looks up what the reply answers
(:meth:`SdkBook.answer`). At most one *main* request (one that occupies the drone: a move, a
takeoff, a landing) is outstanding at a time; side requests (``command``, the lamp, ``rc``)
are not counted against it.
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass, field

from bridge.translate import Leg

__all__ = ["MOVING", "Pending", "SdkBook", "SdkKind", "SdkRequest"]


class SdkKind(enum.Enum):
    """Why an SDK string was sent: what its reply means to the vehicle."""

    # Hashed by identity, in C (members are singletons, equal only to themselves): Enum's own
    # __hash__ is a Python call, and this one is hashed whenever a vehicle asks whether a
    # request in flight moves the drone (MOVING).
    __hash__ = object.__hash__

    LEG = "leg"
    TAKEOFF = "takeoff"
    LAND = "land"
    LAMP = "lamp"
    KEEPALIVE = "keepalive"
    COMMAND = "command"  # enter SDK mode
    RECENTRE = "recentre"  # `go x y h speed mN`: flown by a mission pad in view
    EMERGENCY = "emergency"
    RC = "rc"  # sticks or an offboard velocity (no reply)
    STOP = "stop"  # leaving rc flight: hover here


# A request of these kinds moves the drone (or stops it): nothing else moves it meanwhile.
MOVING = frozenset(
    {SdkKind.LEG, SdkKind.TAKEOFF, SdkKind.LAND, SdkKind.RECENTRE, SdkKind.STOP, SdkKind.EMERGENCY}
)


@dataclass(frozen=True)
class SdkRequest:
    """An SDK string for the transport; its reply comes back to :meth:`Vehicle.on_reply`."""

    token: int
    text: str


@dataclass(frozen=True)
class Pending:
    """What an outstanding request was for."""

    kind: SdkKind
    text: str
    leg: Leg | None = None
    ack_to: tuple[int, int, int] | None = None  # (sysid, compid, command) for a final ACK
    lamp_on: bool = False
    main: bool = True  # occupies the one-command-in-flight slot
    # RECENTRE: where the pad-guided move puts the drone (east, north of home).
    at_m: tuple[float, float] | None = None


@dataclass
class SdkBook:
    """Outstanding requests by token, the ones not yet taken by the edge, and a short log."""

    log: deque[str] = field(default_factory=lambda: deque(maxlen=2000))
    _pending: dict[int, Pending] = field(default_factory=dict)
    _out: list[SdkRequest] = field(default_factory=list)
    _token: int = 0

    def ask(self, pending: Pending) -> None:
        self._token += 1
        self._pending[self._token] = pending
        self._out.append(SdkRequest(self._token, pending.text))
        self.log.append(pending.text)

    def take(self) -> list[SdkRequest]:
        """The requests asked for since the last take, oldest first."""
        out, self._out = self._out, []
        return out

    def answer(self, token: int) -> Pending | None:
        """What the reply to ``token`` answers (None: unknown, or answered already)."""
        return self._pending.pop(token, None)

    @property
    def idle(self) -> bool:
        return not self._pending

    @property
    def main_busy(self) -> bool:
        if not self._pending:  # (most asks: nothing in flight, no generator to build)
            return False
        return any(p.main for p in self._pending.values())

    @property
    def moving(self) -> bool:
        if not self._pending:  # (most asks: nothing in flight, no generator to build)
            return False
        return any(p.kind in MOVING for p in self._pending.values())

    @property
    def turning(self) -> bool:
        if not self._pending:  # (most asks: nothing in flight, no generator to build)
            return False
        return any(p.leg is not None and p.leg.yaw_delta_deg for p in self._pending.values())
