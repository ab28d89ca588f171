"""QGroundControl mission files: ``.plan`` (QGC plan JSON) and ``.waypoints`` (QGC WPL 110).

Both hold exactly the items of :func:`planner.mission.mission_items`, so a file loaded in QGC
or MAVProxy (``wp load``) flies what ``skylamp run`` uploads.

- ``.plan``: QGC's JSON (``fileType`` "Plan", ``version`` 1; mission ``version`` 2,
  ``firmwareType`` 12 = PX4, ``vehicleType`` 2 = quadrotor, ``plannedHomePosition`` = the
  drone's pad [lat, lon, alt AMSL]); each item a ``SimpleItem`` with its 7 params.
- ``.waypoints``: tab-separated ``QGC WPL 110``. Line 0 is the home position (frame 0
  GLOBAL, absolute altitude, current = 1), as ArduPilot and MAVProxy expect; the mission
  items follow from seq 1. A PX4-identity vehicle (the bridge) tolerates that home-like item.

Naming in ``DIR/missions/``: ``uav<N>.plan``/``uav<N>.waypoints`` for a drone's first sortie,
``uav<N>-sortie<K>.plan``/``.waypoints`` for its K-th (K ≥ 2, in takeoff order).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from planner.mission import (
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MissionItem,
    mission_items,
)
from planner.plan import Plan

__all__ = ["mission_file_stem", "plan_document", "waypoints_text", "write_missions"]

QGC_FIRMWARE_PX4 = 12
QGC_VEHICLE_QUADROTOR = 2
ALTITUDE_MODE_RELATIVE = 1


def mission_file_stem(uav: int, sortie: int = 0) -> str:
    """``uav3`` for a first sortie, ``uav3-sortie2`` for the second (``sortie`` is 0-based)."""
    return f"uav{uav}" if sortie == 0 else f"uav{uav}-sortie{sortie + 1}"


def _home(plan: Plan, uav: int) -> tuple[float, float, float]:
    """The drone's pad: where it takes off and lands (the vehicle's home)."""
    px, py = plan.pad(uav)
    return plan.geo(px, py, 0.0)


def _qgc_item(item: MissionItem) -> dict[str, Any]:
    params = [
        item.param1,
        item.param2,
        item.param3,
        item.param4,
        item.x_lat,
        item.y_lon,
        item.z_alt,
    ]
    out: dict[str, Any] = {}
    if item.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT:
        out.update(
            {
                "AMSLAltAboveTerrain": None,
                "Altitude": item.z_alt,
                "AltitudeMode": ALTITUDE_MODE_RELATIVE,
            }
        )
    out.update(
        {
            "autoContinue": bool(item.autocontinue),
            "command": item.command,
            "doJumpId": item.seq + 1,
            "frame": item.frame,
            "params": params,
            "type": "SimpleItem",
        }
    )
    return out


def plan_document(plan: Plan, uav: int, sortie: int = 0) -> dict[str, Any]:
    """The QGC ``.plan`` JSON object of one sortie."""
    items = mission_items(plan, uav, sortie)
    speed = plan.scenario.model.speed_mps
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": speed,
            "firmwareType": QGC_FIRMWARE_PX4,
            "globalPlanAltitudeMode": ALTITUDE_MODE_RELATIVE,
            "hoverSpeed": speed,
            "items": [_qgc_item(it) for it in items],
            "plannedHomePosition": list(_home(plan, uav)),
            "vehicleType": QGC_VEHICLE_QUADROTOR,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def _wpl_line(
    seq: int,
    current: int,
    frame: int,
    command: int,
    params: tuple[float, ...],
    pos: tuple[float, float, float],
    autocontinue: int,
) -> str:
    p = "\t".join(f"{v:.6f}" for v in params)
    return (
        f"{seq}\t{current}\t{frame}\t{command}\t{p}\t{pos[0]:.8f}\t{pos[1]:.8f}\t{pos[2]:.6f}"
        f"\t{autocontinue}"
    )


def waypoints_text(plan: Plan, uav: int, sortie: int = 0) -> str:
    """The QGC WPL 110 text of one sortie: home on line 0, then the mission items."""
    lines = ["QGC WPL 110"]
    lines.append(
        _wpl_line(
            0, 1, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), _home(plan, uav), 1
        )
    )
    for it in mission_items(plan, uav, sortie):
        lines.append(
            _wpl_line(
                it.seq + 1,
                0,
                it.frame,
                it.command,
                (it.param1, it.param2, it.param3, it.param4),
                (it.x_lat, it.y_lon, it.z_alt),
                it.autocontinue,
            )
        )
    return "\n".join(lines) + "\n"


def write_missions(plan: Plan, out_dir: str | Path) -> list[Path]:
    """Write ``.plan`` and ``.waypoints`` for every sortie of every drone into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for uav in plan.uavs:
        for k in range(len(plan.sorties_of(uav))):
            stem = mission_file_stem(uav, k)
            p = out / f"{stem}.plan"
            p.write_text(json.dumps(plan_document(plan, uav, k), indent=4) + "\n")
            w = out / f"{stem}.waypoints"
            w.write_text(waypoints_text(plan, uav, k))
            written += [p, w]
    return written
