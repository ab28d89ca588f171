"""What a vehicle says of its own health: SYS_STATUS bits, heartbeat state, mission state (pure).

The station reads a lost Tello from these bits (``docs/bridge.md``): while the Tello link is
down the gyro, accel, barometer, optical flow and GPS are reported present, enabled and
unhealthy, and the heartbeat says ``MAV_STATE_CRITICAL``.
"""

from __future__ import annotations

from bridge.mavlink_dialect import mavlink
from bridge.telemetry import ON_BOARD, SENSORS

__all__ = ["health_bits", "mission_state", "system_status"]

m = mavlink
LINK_SENSORS = ON_BOARD  # what is on the drone: nothing of it is heard while the link is down


def health_bits(
    *,
    link_ok: bool,
    armable: bool,
    fence_breached: bool,
    battery_low: bool,
    baro_reading: bool = True,
) -> int:
    """SYS_STATUS ``onboard_control_sensors_health``: every sensor, minus what is wrong
    (``docs/mavlink-vehicle.md#health``)."""
    healthy = SENSORS
    if not link_ok:
        healthy &= ~LINK_SENSORS
    if not baro_reading:  # a state without the barometer's reading
        healthy &= ~m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    if not armable:
        healthy &= ~m.MAV_SYS_STATUS_PREARM_CHECK
    if fence_breached:  # what MAVProxy prints as "fence breach"
        healthy &= ~m.MAV_SYS_STATUS_GEOFENCE
    if battery_low:
        healthy &= ~m.MAV_SYS_STATUS_SENSOR_BATTERY
    return int(healthy)


def system_status(*, link_ok: bool, battery_low: bool, landed: bool) -> int:
    """The heartbeat's ``system_status``."""
    if not link_ok or battery_low:
        return int(m.MAV_STATE_CRITICAL)
    return int(m.MAV_STATE_STANDBY if landed else m.MAV_STATE_ACTIVE)


def mission_state(*, has_items: bool, complete: bool, flying_it: bool, started: bool) -> int:
    """MISSION_CURRENT's ``mission_state``."""
    if not has_items:
        return int(m.MISSION_STATE_NO_MISSION)
    if complete:
        return int(m.MISSION_STATE_COMPLETE)
    if started:
        return int(m.MISSION_STATE_ACTIVE if flying_it else m.MISSION_STATE_PAUSED)
    return int(m.MISSION_STATE_NOT_STARTED)
