"""PX4's flight modes as one Tello vehicle offers them (the ``custom_mode`` word).

PX4 packs a mode into ``custom_mode`` as ``main << 16 | sub << 24``; every mode a Tello can
fly is in AUTO (main mode 4). The command table (:mod:`bridge.commands`) and the vehicle
(:mod:`bridge.vehicle`) both speak in :class:`Mode`, so it lives below both.
"""

from __future__ import annotations

import enum

__all__ = ["Mode", "custom_mode"]


def custom_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode encoding (``docs/mavlink-vehicle.md#identity``)."""
    return (main << 16) | (sub << 24)


class Mode(enum.IntEnum):
    READY = custom_mode(4, 1)
    TAKEOFF = custom_mode(4, 2)
    HOLD = custom_mode(4, 3)
    MISSION = custom_mode(4, 4)
    RTL = custom_mode(4, 5)
    LAND = custom_mode(4, 6)
