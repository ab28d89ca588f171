"""The latest known state of every vehicle on the link, from its broadcasts (sans-I/O).

:class:`TelemetryCache` keeps the latest state of each vehicle (sysid) from its broadcasts:
heartbeat (mode, armed, system status), battery, position, landed state, mission progress.
It is fed every received message with a clock value; it never reads a clock or a socket.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from gcs.link.mavlink_ids import AUTOPILOT_COMPID, Px4Mode, mavlink, px4_mode_name


class LandedState(enum.StrEnum):
    """EXTENDED_SYS_STATE's landed state (equal to its lower-case name strings)."""

    UNDEFINED = "undefined"
    ON_GROUND = "on_ground"
    IN_AIR = "in_air"
    TAKEOFF = "takeoff"
    LANDING = "landing"


LANDED_STATES = {
    mavlink.MAV_LANDED_STATE_UNDEFINED: LandedState.UNDEFINED,
    mavlink.MAV_LANDED_STATE_ON_GROUND: LandedState.ON_GROUND,
    mavlink.MAV_LANDED_STATE_IN_AIR: LandedState.IN_AIR,
    mavlink.MAV_LANDED_STATE_TAKEOFF: LandedState.TAKEOFF,
    mavlink.MAV_LANDED_STATE_LANDING: LandedState.LANDING,
}
_OFF_THE_GROUND = (LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING)


@dataclass
class VehicleTelemetry:
    """The latest known state of one vehicle (one sysid), as its broadcasts told it."""

    sysid: int
    first_seen_s: float
    last_heartbeat_s: float = -math.inf
    custom_mode: int = 0
    mode: Px4Mode | str = "unknown"
    armed: bool = False
    system_status: int = mavlink.MAV_STATE_UNINIT
    autopilot: int = 0
    battery_pct: float | None = None
    battery_at_s: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    relative_alt_m: float | None = None
    east_m: float | None = None
    north_m: float | None = None
    up_m: float | None = None
    yaw_deg: float | None = None
    landed_state: LandedState = LandedState.UNDEFINED
    mission_seq: int | None = None
    mission_total: int | None = None
    mission_state: int | None = None
    reached_seq: int | None = None
    reached: list[int] = field(default_factory=list)
    last_text: str | None = None
    texts: list[tuple[float, int, str]] = field(default_factory=list)
    # The vehicle's SYS_STATUS says its inertial sensors are present and enabled but not
    # healthy: it cannot fly on them (the bridge clears them while its Tello is silent).
    link_lost: bool = False

    def copy(self) -> VehicleTelemetry:
        """A shallow copy, as ``copy.copy`` makes it (at a tenth of its cost: the dispatcher
        takes a snapshot of every vehicle at every tick): a copy of the attribute dict given
        to a new instance, not its items put one by one into the new instance's own."""
        new = object.__new__(type(self))
        new.__dict__ = self.__dict__.copy()
        return new

    @property
    def flying(self) -> bool:
        """Off the ground by its landed state, or armed (a vehicle arms just before takeoff)."""
        return self.landed_state in _OFF_THE_GROUND or self.armed

    def heartbeat_age_s(self, now_s: float) -> float:
        return now_s - self.last_heartbeat_s

    @property
    def critical(self) -> bool:
        return self.system_status in (
            mavlink.MAV_STATE_CRITICAL,
            mavlink.MAV_STATE_EMERGENCY,
            mavlink.MAV_STATE_FLIGHT_TERMINATION,
        )


# What a vehicle flies on; SYS_STATUS health without them is a vehicle that has lost its
# aircraft. Read from the health bits, not from text: a STATUSTEXT is for people, and the
# bridge's "GCS link lost" mentions a lost link too.
AIRCRAFT_SENSORS = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL

_GCS_TYPES = {
    mavlink.MAV_TYPE_GCS,
    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    mavlink.MAV_TYPE_GIMBAL,
    mavlink.MAV_TYPE_ADSB,
}


# What the station asks every vehicle to stream, once when it first hears it, with
# SET_MESSAGE_INTERVAL (as QGC and MAVSDK set the rates of what they show): each stream the
# station decides on at the rate it needs (Hz), every other default stream off. The heartbeat
# is left at the vehicle's own 1 Hz (it is the link's liveness). BATTERY_STATUS is the
# battery the dispatcher's forecast reads (SYS_STATUS's copy only until the first one comes):
# with it off, the held-plan scene three-stations-45pct-fleet11 went dark at every seed
# (tests/test_plan_holds.py). LOCAL_POSITION_NED is the dispatcher's position
# (docs/simulation.md#cost).
STREAM_RATES_HZ: Mapping[str, float] = MappingProxyType({
    "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 1.0,
    "LOCAL_POSITION_NED": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "MISSION_CURRENT": 1.0,
})  # fmt: skip
# What a dashboard shows besides: the map's latitude, longitude and height and the heading.
# Asked for by the view that shows them (:meth:`gcs.link.mavlink_gcs.GcsLink.ask_streams`),
# off otherwise: nothing that decides reads it, and a run nobody watches (fuzz, regress)
# packed and parsed 3,700 of them a three-station seed (13 % of its MAVLink messages).
DASHBOARD_STREAMS_HZ: Mapping[str, float] = MappingProxyType({"GLOBAL_POSITION_INT": 1.0})
# A vehicle standing on the ground, disarmed, with no transaction of the station's open for
# IDLE_AFTER_S, is asked for the streams above at IDLE_RATE_HZ, and at their own rates again
# the moment the station opens a transaction with it (a mission, a command, a parameter) or
# it shows itself armed or off the ground: most of a run's drones stand on their pads most of
# the run (spares, reliefs before their launch, drones back from their sortie), and what the
# station reads of them (the battery, the landed state, the pad position) moves slowly there.
# docs/simulation.md#cost has what it saves and what it moves.
IDLE_RATE_HZ = 0.1
IDLE_AFTER_S = 10.0
UNREAD_STREAMS = (
    "GPS_RAW_INT",
    "ATTITUDE",
    "HOME_POSITION",
    "VFR_HUD",
    "ALTITUDE",
    "DISTANCE_SENSOR",
)


def stream_requests(rates: Mapping[str, float] = STREAM_RATES_HZ) -> list[tuple[str, float]]:
    """``(message, interval µs)`` for each SET_MESSAGE_INTERVAL the station sends a vehicle
    when it first hears it: each of ``rates`` on, every other stream off (−1)."""
    off = [name for name in (*DASHBOARD_STREAMS_HZ, *UNREAD_STREAMS) if name not in rates]
    return [(name, 1e6 / hz) for name, hz in rates.items()] + [(name, -1.0) for name in off]


class TelemetryCache:
    """Per-sysid vehicle state, fed with every received message (sans-I/O)."""

    def __init__(self, *, max_texts: int = 50) -> None:
        self.vehicles: dict[int, VehicleTelemetry] = {}
        self._max_texts = max_texts

    def on_message(self, msg: Any, now_s: float) -> VehicleTelemetry | None:
        """Update from ``msg``; returns the vehicle it concerned (None if not a vehicle's)."""
        kind = msg.get_type()
        sysid = msg.get_srcSystem()
        v: VehicleTelemetry | None
        if kind == "HEARTBEAT":
            # Vehicles are the autopilot component of a non-GCS type (QGC's rule).
            if msg.get_srcComponent() != AUTOPILOT_COMPID or msg.type in _GCS_TYPES:
                return None
            v = self.vehicles.get(sysid)
            if v is None:
                v = self._vehicle(sysid, now_s)
            v.last_heartbeat_s = now_s
            v.custom_mode = int(msg.custom_mode)
            v.autopilot = int(msg.autopilot)
            v.mode = (
                px4_mode_name(v.custom_mode)
                if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                else "unknown"
            )
            v.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            v.system_status = int(msg.system_status)
            return v
        v = self.vehicles.get(sysid)
        if v is None or msg.get_srcComponent() != AUTOPILOT_COMPID:
            return None
        if kind == "BATTERY_STATUS":
            if msg.battery_remaining >= 0:
                v.battery_pct = float(msg.battery_remaining)
                v.battery_at_s = now_s
        elif kind == "SYS_STATUS":
            if msg.battery_remaining >= 0 and v.battery_at_s is None:
                v.battery_pct = float(msg.battery_remaining)
            watched = (
                AIRCRAFT_SENSORS
                & msg.onboard_control_sensors_present
                & msg.onboard_control_sensors_enabled
            )
            v.link_lost = bool(watched & ~msg.onboard_control_sensors_health)
        elif kind == "GLOBAL_POSITION_INT":
            v.lat_deg = msg.lat / 1e7
            v.lon_deg = msg.lon / 1e7
            v.relative_alt_m = msg.relative_alt / 1000.0
            if msg.hdg != 65535:
                v.yaw_deg = msg.hdg / 100.0
        elif kind == "LOCAL_POSITION_NED":
            v.north_m, v.east_m, v.up_m = float(msg.x), float(msg.y), -float(msg.z)
        elif kind == "EXTENDED_SYS_STATE":
            v.landed_state = LANDED_STATES.get(msg.landed_state, LandedState.UNDEFINED)
        elif kind == "MISSION_CURRENT":
            v.mission_seq = int(msg.seq)
            v.mission_total = int(getattr(msg, "total", 0)) or None
            v.mission_state = int(getattr(msg, "mission_state", 0)) or None
        elif kind == "MISSION_ITEM_REACHED":
            v.reached_seq = int(msg.seq)
            v.reached.append(int(msg.seq))
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            text = text.rstrip("\x00")
            v.last_text = text
            v.texts.append((now_s, int(msg.severity), text))
            del v.texts[: -self._max_texts]
        else:
            return None
        return v

    def _vehicle(self, sysid: int, now_s: float) -> VehicleTelemetry:
        v = self.vehicles.get(sysid)
        if v is None:
            v = VehicleTelemetry(sysid=sysid, first_seen_s=now_s)
            self.vehicles[sysid] = v
        return v
