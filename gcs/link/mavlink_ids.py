"""The station's MAVLink identity and PX4's flight-mode encoding, shared by every core.

Importing this module sets ``MAVLINK20`` before pymavlink is loaded, so every ``gcs`` module
that takes ``mavlink`` from here speaks MAVLink 2.
"""

from __future__ import annotations

import enum
import os
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

# pymavlink picks its wire protocol when mavutil is imported: MAVLink 2 only if this is set.
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink

from bridge.modes import custom_mode  # noqa: E402

# PX4's custom_mode word for a (main, sub) mode pair: the bridge's own encoding, not a copy.
px4_custom_mode = custom_mode

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190, as QGC
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1


class Px4Mode(enum.StrEnum):
    """The PX4 flight modes the station names (equal to their lower-case name strings)."""

    MANUAL = "manual"
    ALTCTL = "altctl"
    POSCTL = "posctl"
    READY = "ready"
    TAKEOFF = "takeoff"
    HOLD = "hold"
    MISSION = "mission"
    RTL = "rtl"
    LAND = "land"
    OFFBOARD = "offboard"
    STABILIZED = "stabilized"


# PX4 custom_mode = main << 16 | sub << 24 (docs/mavlink-vehicle.md#identity).
PX4_MODES: dict[Px4Mode, tuple[int, int]] = {
    Px4Mode.MANUAL: (1, 0),
    Px4Mode.ALTCTL: (2, 0),
    Px4Mode.POSCTL: (3, 0),
    Px4Mode.READY: (4, 1),
    Px4Mode.TAKEOFF: (4, 2),
    Px4Mode.HOLD: (4, 3),
    Px4Mode.MISSION: (4, 4),
    Px4Mode.RTL: (4, 5),
    Px4Mode.LAND: (4, 6),
    Px4Mode.OFFBOARD: (6, 0),
    Px4Mode.STABILIZED: (7, 0),
}


# The same table by (main, sub): a main mode other than AUTO (4) has the one sub mode 0, so a
# word names a mode exactly when its (main, sub) pair is the mode's own. Every heartbeat is
# read through it (some 4,800 a three-station seed).
_PX4_MODE_OF: Mapping[tuple[int, int], Px4Mode] = MappingProxyType(
    {pair: name for name, pair in PX4_MODES.items()}
)


def px4_mode_name(custom_mode: int) -> Px4Mode | str:
    """The mode of a PX4 ``custom_mode`` word, or ``unknown(<value>)``."""
    name = _PX4_MODE_OF.get(((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF))
    return name if name is not None else f"unknown({custom_mode})"


def target_is_us(msg: Any, own_sysid: int) -> bool:
    """Whether ``msg`` is addressed to us: its ``target_system`` is ours or broadcast (0)."""
    target = getattr(msg, "target_system", 0)
    return target in (0, own_sysid)
