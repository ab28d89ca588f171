"""A mission item on the wire: :class:`planner.mission.MissionItem` to and from MISSION_ITEM_INT.

The one conversion both ends use: the station's upload (:mod:`gcs.link.mission_upload`) sends
planner items with :func:`item_int_message`, and the bridge's mission store
(:mod:`bridge.mission`) keeps what arrives as :func:`item_from_message` gives it, then sends it
back on download with :func:`item_int_message` again, unchanged. The deprecated float
MISSION_ITEM (degrees, not degE7) is read as the MISSION_ITEM_INT it stands for: its position
rounded to the integer units MISSION_ITEM_INT would carry.
"""

from __future__ import annotations

from dataclasses import replace

from bridge.mavlink_dialect import mavlink
from planner.mission import MissionItem, wire_scale

__all__ = ["item_from_message", "item_int_message"]


def item_int_message(
    item: MissionItem, target_system: int, target_component: int
) -> mavlink.MAVLink_mission_item_int_message:
    """``item`` as a MISSION_ITEM_INT addressed to ``(target_system, target_component)``."""
    x, y = item.wire_xy
    return mavlink.MAVLink_mission_item_int_message(
        target_system, target_component, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4, x, y,
        item.z_alt, item.mission_type,
    )  # fmt: skip


def item_from_message(msg: mavlink.MAVLink_message) -> MissionItem:
    """The item a MISSION_ITEM_INT (or a legacy MISSION_ITEM with finite x/y) carries."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        scale = wire_scale(msg.frame)
        x, y = round(x * scale), round(y * scale)
    item = MissionItem.from_wire(
        frame=msg.frame, x=int(x), y=int(y), z_alt=msg.z, command=msg.command,
        param1=msg.param1, param2=msg.param2, param3=msg.param3, param4=msg.param4,
        seq=msg.seq, current=msg.current, autocontinue=msg.autocontinue,
    )  # fmt: skip
    mission_type = getattr(msg, "mission_type", None)
    return item if mission_type is None else replace(item, mission_type=mission_type)
