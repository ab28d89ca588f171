"""What a vehicle streams: PX4-quadrotor telemetry built from a snapshot, and its schedule.

Pure builders (:func:`build`) turn a :class:`Snapshot` of one vehicle into pymavlink messages;
:class:`Streams` decides which are due. Everything is stamped in *simulated* time
(``time_boot_ms``/``time_usec`` count from the vehicle's boot on the shared clock), so a
``.tlog`` of a SITL run replays at the drones' pace (``docs/bridge.md#time``).

Rates are per message in simulated Hz (defaults :data:`DEFAULT_RATES_HZ`,
``docs/mavlink-vehicle.md#checklist``), changed by ``SET_MESSAGE_INTERVAL`` (interval µs; −1 stops,
0 restores the default). Under an accelerated clock a 10 Hz stream would be 200 Hz of wall traffic
at speed 20, so each stream is also capped at ``max_wall_hz`` of wall time; the heartbeat keeps its
1 Hz simulated rate (so at speed ≥ 1 it always beats the 3 s GCS link timeouts).

Battery voltage: the Tello reports only ``bat`` in %. The voltage is an estimate for a 1S
LiHV cell: linear from 3.50 V at 0 % to 4.35 V at 100 % (``voltage_mv``). ``charge_state``
is OK above reserve + 10 %, LOW above the reserve, CRITICAL at or below it, EMERGENCY at or
below 5 %.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from operator import attrgetter
from types import MappingProxyType
from typing import NamedTuple

from bridge.mavlink_dialect import mavlink

__all__ = [
    "CAPABILITIES",
    "DEFAULT_RATES_HZ",
    "ON_BOARD",
    "SENSORS",
    "Snapshot",
    "Streams",
    "Untimed",
    "build",
    "heartbeat",
    "voltage_mv",
]

m = mavlink
CAPABILITIES = (
    m.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    # Geofence and rally uploads are stored and used (bridge/geofence.py): QGC fetches them
    # at connect only when these are set.
    | m.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | m.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # 1.15.0 official-type
# What a Tello has, as SYS_STATUS sensor bits (docs/mavlink-vehicle.md#health): its IMU
# (gyro, accelerometer), barometer (the state's ``baro``) and downward vision positioning
# (optical flow over the floor, with the ``tof`` range); the GPS bit stands for the bridge's
# global position (dead reckoning from a surveyed home, its bound in GPS_RAW_INT), without
# which no client takes the position; the battery; and the bridge's own checks. No
# magnetometer (the SDK exposes none) and no RC receiver.
SENSORS = (
    m.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | m.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW
    | m.MAV_SYS_STATUS_SENSOR_GPS
    | m.MAV_SYS_STATUS_SENSOR_BATTERY
    | m.MAV_SYS_STATUS_PREARM_CHECK
    | m.MAV_SYS_STATUS_GEOFENCE
)
# Sensors on the drone: unhealthy while the Tello link is down (nothing heard from them).
ON_BOARD = (
    m.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | m.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW
    | m.MAV_SYS_STATUS_SENSOR_GPS
)

TOF_MIN_CM, TOF_MAX_CM = 10, 800  # the state's ``tof``: 10 on the ground; above ~8 m no echo
MIN_INTERVAL_US = 20_000.0  # 50 Hz: the fastest any stream may be asked for (issue 19)
# A heartbeat says nothing new faster than this; PX4 sends 1 Hz.
HEARTBEAT_MAX_HZ = 2.0
# What all of one vehicle's streams together may be asked for (simulated Hz): the defaults
# sum to under 30, so a peer can speed streams up, but no peer can make one vehicle send
# more than this (plus the 0.1 Hz each stream keeps), however many intervals it sets.
TOTAL_MAX_HZ = 100.0
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 1.0,
    "GLOBAL_POSITION_INT": 5.0,
    "GPS_RAW_INT": 1.0,
    "ATTITUDE": 10.0,
    "LOCAL_POSITION_NED": 5.0,
    "HOME_POSITION": 0.5,
    "EXTENDED_SYS_STATE": 1.0,
    "MISSION_CURRENT": 1.0,
    "VFR_HUD": 2.0,
    "ALTITUDE": 2.0,
    "DISTANCE_SENSOR": 2.0,
    # Off until asked for (SET_MESSAGE_INTERVAL; MAVSDK's set_rate_attitude_quaternion): the
    # same attitude as ATTITUDE, which every client reads already.
    "ATTITUDE_QUATERNION": 0.0,
}
# Sent only when asked for (REQUEST_MESSAGE): the version, and the local frame's origin
# (home), which MAVSDK's telemetry.get_gps_global_origin() requests.
ON_REQUEST = ("AUTOPILOT_VERSION", "GPS_GLOBAL_ORIGIN")
# Messages that REQUEST_MESSAGE / SET_MESSAGE_INTERVAL may name (built on demand too).
MESSAGE_IDS: dict[int, str] = {
    getattr(m, f"MAVLINK_MSG_ID_{name}"): name for name in (*DEFAULT_RATES_HZ, *ON_REQUEST)
}


_NO_EXTRA: Mapping[str, float] = MappingProxyType({})


class Snapshot(NamedTuple):
    """One vehicle as telemetry sees it (local metres ENU from home, degrees, percent).

    A named tuple, not a frozen dataclass: one is built at every telemetry tick of every
    vehicle, and a frozen dataclass's ``__init__`` (one ``object.__setattr__`` per field) was
    most of that tick's cost."""

    sysid: int
    boot_s: float  # simulated time of the vehicle's boot
    armed: bool
    custom_mode: int
    system_status: int
    landed_state: int
    east_m: float
    north_m: float
    up_m: float
    vel_enu_mps: tuple[float, float, float]
    yaw_deg: float
    pitch_deg: float
    roll_deg: float
    battery_pct: float | None
    reserve_pct: float
    healthy: int  # SYS_STATUS health bits
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float
    lat_deg: float
    lon_deg: float
    mission_seq: int
    mission_total: int
    mission_state: int
    uid: int
    extra: Mapping[str, float] = _NO_EXTRA
    h_acc_m: float = 0.0  # the position estimate's horizontal uncertainty (bridge.estimate)
    tof_m: float | None = None  # the downward time-of-flight range (state ``tof``), if fresh


def quaternion(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple[float, ...]:
    """The attitude as a unit quaternion (w, x, y, z), body to NED, yaw-pitch-roll order."""
    r, p, y = (math.radians(a) / 2 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr = math.cos(r), math.sin(r)
    cp, sp = math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def voltage_mv(battery_pct: float | None) -> int:
    """Estimated cell voltage (see module docstring); 65535 = unknown."""
    if battery_pct is None:
        return 65535
    pct = max(0.0, min(100.0, battery_pct))
    return round(3500 + 850 * pct / 100)


def charge_state(battery_pct: float | None, reserve_pct: float) -> int:
    if battery_pct is None:
        return m.MAV_BATTERY_CHARGE_STATE_UNDEFINED
    if battery_pct <= 5:
        return m.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    if battery_pct <= reserve_pct:
        return m.MAV_BATTERY_CHARGE_STATE_CRITICAL
    if battery_pct <= reserve_pct + 10:
        return m.MAV_BATTERY_CHARGE_STATE_LOW
    return m.MAV_BATTERY_CHARGE_STATE_OK


def heartbeat(armed: bool, custom_mode: int, status: int) -> mavlink.MAVLink_message:
    """The HEARTBEAT (no snapshot needed: a tick with only the heartbeat due builds none)."""
    base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED * armed)
    return m.MAVLink_heartbeat_message(
        m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, base, custom_mode, status, 3
    )


def build(name: str, s: Snapshot, now_s: float) -> mavlink.MAVLink_message:
    """The message ``name`` for snapshot ``s`` at simulated time ``now_s``."""
    # The most frequent first, and each works out only the values it carries.
    if name == "HEARTBEAT":
        return heartbeat(s.armed, s.custom_mode, s.system_status)
    if name == "EXTENDED_SYS_STATE":
        return m.MAVLink_extended_sys_state_message(m.MAV_VTOL_STATE_UNDEFINED, s.landed_state)
    if name == "MISSION_CURRENT":
        return m.MAVLink_mission_current_message(s.mission_seq, s.mission_total, s.mission_state)
    if name == "SYS_STATUS":
        pct = -1 if s.battery_pct is None else round(s.battery_pct)
        mv = voltage_mv(s.battery_pct)
        return m.MAVLink_sys_status_message(
            SENSORS, SENSORS, s.healthy, 0, mv, -1, pct, 0, 0, 0, 0, 0, 0
        )
    boot_ms = max(0, int((now_s - s.boot_s) * 1000)) & 0xFFFFFFFF
    ve, vn, vu = s.vel_enu_mps
    if name == "LOCAL_POSITION_NED":
        return m.MAVLink_local_position_ned_message(
            boot_ms, s.north_m, s.east_m, -s.up_m, vn, ve, -vu
        )
    lat, lon = round(s.lat_deg * 1e7), round(s.lon_deg * 1e7)
    alt_mm = round((s.home_alt_m + s.up_m) * 1000)
    hdg = round((s.yaw_deg % 360.0) * 100) % 36000
    if name == "GLOBAL_POSITION_INT":
        return m.MAVLink_global_position_int_message(
            boot_ms, lat, lon, alt_mm, round(s.up_m * 1000),
            round(vn * 100), round(ve * 100), round(-vu * 100), hdg,
        )  # fmt: skip
    usec = max(0, int((now_s - s.boot_s) * 1e6))
    if name == "BATTERY_STATUS":
        pct = -1 if s.battery_pct is None else round(s.battery_pct)
        cells = [voltage_mv(s.battery_pct)] + [65535] * 9
        return m.MAVLink_battery_status_message(
            0, m.MAV_BATTERY_FUNCTION_ALL, m.MAV_BATTERY_TYPE_LIPO, 32767, cells, -1, -1, -1,
            pct, 0, charge_state(s.battery_pct, s.reserve_pct),
        )  # fmt: skip
    if name == "GPS_RAW_INT":
        speed = round(math.hypot(ve, vn) * 100)
        cog = round(math.degrees(math.atan2(ve, vn)) % 360 * 100) if speed else 65535
        # eph (HDOP x 100) and h_acc (mm) from the dead-reckoning bound, so a GCS shows how
        # far to trust the position (1 m of uncertainty reads as HDOP 1.0).
        h_acc_mm = min(2**32 - 1, round(s.h_acc_m * 1000))
        eph = min(65534, max(1, round(s.h_acc_m * 100)))
        return m.MAVLink_gps_raw_int_message(
            usec, m.GPS_FIX_TYPE_3D_FIX, lat, lon, alt_mm, eph, 100, speed, cog, 10,
            h_acc=h_acc_mm,
        )  # fmt: skip
    if name == "ATTITUDE":
        yaw = math.radians((s.yaw_deg + 180.0) % 360.0 - 180.0)
        return m.MAVLink_attitude_message(
            boot_ms, math.radians(s.roll_deg), math.radians(s.pitch_deg), yaw, 0.0, 0.0, 0.0
        )
    if name == "ATTITUDE_QUATERNION":
        q = quaternion(s.roll_deg, s.pitch_deg, s.yaw_deg)
        return m.MAVLink_attitude_quaternion_message(boot_ms, *q, 0.0, 0.0, 0.0)
    if name == "HOME_POSITION":
        return m.MAVLink_home_position_message(
            round(s.home_lat_deg * 1e7), round(s.home_lon_deg * 1e7), round(s.home_alt_m * 1000),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, usec,
        )  # fmt: skip
    if name == "VFR_HUD":
        gs = math.hypot(ve, vn)
        return m.MAVLink_vfr_hud_message(
            gs, gs, hdg // 100, 50 if s.landed_state == 2 else 0, s.home_alt_m + s.up_m, vu
        )
    if name == "ALTITUDE":
        amsl = s.home_alt_m + s.up_m
        # No terrain model: terrain and clearance only from the downward range, else NaN.
        clear = s.tof_m if s.tof_m is not None else math.nan
        terrain = amsl - clear if s.tof_m is not None else math.nan
        return m.MAVLink_altitude_message(usec, amsl, amsl, s.up_m, s.up_m, terrain, clear)
    if name == "DISTANCE_SENSOR":
        # The Tello's downward ToF: the SDK reports 10 cm on the ground and when out of range.
        cur = TOF_MAX_CM if s.tof_m is None else max(TOF_MIN_CM, round(s.tof_m * 100))
        return m.MAVLink_distance_sensor_message(
            boot_ms, TOF_MIN_CM, TOF_MAX_CM, min(cur, TOF_MAX_CM),
            m.MAV_DISTANCE_SENSOR_LASER, 0, m.MAV_SENSOR_ROTATION_PITCH_270, 255,
        )  # fmt: skip
    if name == "GPS_GLOBAL_ORIGIN":
        return m.MAVLink_gps_global_origin_message(
            round(s.home_lat_deg * 1e7), round(s.home_lon_deg * 1e7),
            round(s.home_alt_m * 1000), usec,
        )  # fmt: skip
    if name == "AUTOPILOT_VERSION":
        return m.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
            0x2CA3, 0x7E11, s.uid,
        )  # fmt: skip
    raise KeyError(name)


# The streamed messages that carry no time stamp, and the snapshot fields each is built from.
_UNTIMED: dict[str, Callable[[Snapshot], object]] = {
    "HEARTBEAT": attrgetter("armed", "custom_mode", "system_status"),
    "EXTENDED_SYS_STATE": attrgetter("landed_state"),
    "MISSION_CURRENT": attrgetter("mission_seq", "mission_total", "mission_state"),
    "SYS_STATUS": attrgetter("healthy", "battery_pct"),
}


class Untimed:
    """One vehicle's last message of each untimed stream, sent again while the fields it is
    built from are the same: a landed vehicle says the same ones all run, and pymavlink packs
    a message afresh at every send (sequence, ids and CRC), so the bytes are a new one's."""

    __slots__ = ("_last",)

    def __init__(self) -> None:
        self._last: dict[str, tuple[object, mavlink.MAVLink_message]] = {}

    def build(self, name: str, s: Snapshot, now_s: float) -> mavlink.MAVLink_message:
        """:func:`build`'s message for ``name``, the last one again where nothing changed."""
        fields = _UNTIMED.get(name)
        if fields is None:
            return build(name, s, now_s)
        key = fields(s)
        last = self._last.get(name)
        if last is not None and last[0] == key:
            return last[1]
        msg = build(name, s, now_s)
        self._last[name] = (key, msg)
        return msg


class Streams:
    """When each stream of one vehicle is next due, in simulated seconds.

    :meth:`due` is asked at every tick of every vehicle and usually finds nothing: the
    periods are worked out once per rate change and the earliest due time is kept, so that
    answer costs one comparison."""

    def __init__(self, clock_speed: float = 1.0, max_wall_hz: float = 20.0) -> None:
        self.rates_hz = dict(DEFAULT_RATES_HZ)
        self._min_period_s = clock_speed / max_wall_hz
        self._next: dict[str, float] = {}
        self._periods: list[tuple[str, float]] | None = None  # streaming ones, in rates order
        self._earliest: float | None = None  # min(self._next), once every stream has a time

    def period_s(self, name: str) -> float | None:
        rate = self.rates_hz.get(name, 0.0)
        if rate <= 0:
            return None
        period = 1.0 / rate
        return period if name == "HEARTBEAT" else max(period, self._min_period_s)

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics; False for a message the vehicle does not stream."""
        name = MESSAGE_IDS.get(msg_id)
        if name is None or name in ON_REQUEST or not math.isfinite(interval_us):
            return False  # a NaN interval once became a NaN period: no heartbeat at all
        before = self.period_s(name)
        if interval_us == 0:
            self.rates_hz[name] = DEFAULT_RATES_HZ[name]
        elif interval_us < 0:
            if name == "HEARTBEAT":
                return False  # a GCS that stops the heartbeat loses the vehicle
            self.rates_hz[name] = 0.0
        else:
            rate = 1e6 / max(interval_us, MIN_INTERVAL_US)
            if name == "HEARTBEAT":
                rate = min(rate, HEARTBEAT_MAX_HZ)
            others = sum(r for n, r in self.rates_hz.items() if n != name and r > 0)
            # Clamped, as PX4 clamps to what it can serve; a floor keeps the stream alive.
            self.rates_hz[name] = max(min(rate, TOTAL_MAX_HZ - others), min(rate, 0.1))
        at, after = self._next.pop(name, None), self.period_s(name)
        if at is not None and before is not None and after is not None:
            # A stream that goes on keeps its phase: the next one goes out a new period after
            # the last (as PX4's streams do), so a station that asks for the rate already
            # served changes nothing on the wire. A stopped one starts again at once.
            self._next[name] = at if after == before else at - before + after
        self._periods = self._earliest = None
        return True

    def due(self, now_s: float) -> list[str]:
        earliest = self._earliest
        if earliest is not None and now_s < earliest:
            return []
        periods = self._periods
        if periods is None:
            periods = self._periods = [
                (name, period)
                for name in self.rates_hz
                if (period := self.period_s(name)) is not None
            ]
        out = []
        nxt = self._next
        earliest = math.inf
        for name, period in periods:
            at = nxt.get(name)
            if at is None or now_s >= at:
                out.append(name)
                # Keep the phase, and far behind (a stall, a rate raised: a station waking an
                # idle vehicle) one message now and the next on the same grid: no bursts.
                if at is None:
                    base = now_s
                elif now_s - at < period:
                    base = at
                else:
                    base = at + (now_s - at) // period * period
                at = nxt[name] = base + period
            if at < earliest:
                earliest = at
        # (min(self._next): after this loop it holds a time for every streaming name and for
        # no other, since set_interval drops a stream it stops.)
        self._earliest = earliest if periods else None
        return out

    def next_due_s(self, name: str | None = None) -> float | None:
        """When the earliest stream (or stream ``name``) is next due; None: not yet timed
        (the next :meth:`due` starts it at once)."""
        if name is not None:
            return self._next.get(name)
        if self._earliest is None:
            return min(self._next.values(), default=None)
        return self._earliest
