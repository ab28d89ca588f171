"""How a parameter value travels in the float field of PARAM_VALUE / PARAM_SET (PX4 style).

PX4 and its clients (MAVProxy, MAVSDK, QGroundControl's PX4 path) put an integer parameter's
bytes into the 4-byte float field unchanged ("bytewise",
``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``); ArduPilot converts the number instead
("C-cast"). A vehicle that claims PX4 must encode bytewise, or a client reads 10 as
1092616192 and writes 15 as a denormal float that casts to 0
(docs/bridge.md#parameters-as-px4-sends-them).
"""

from __future__ import annotations

import math
import struct

from bridge.mavlink_dialect import mavlink

__all__ = ["INT_FORMATS", "decode", "encode"]

# The struct format of each integer MAVLink parameter type, little-endian as on the wire;
# 64-bit types cannot travel in the 4-byte field and are absent.
INT_FORMATS: dict[int, str] = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<B",
    mavlink.MAV_PARAM_TYPE_INT8: "<b",
    mavlink.MAV_PARAM_TYPE_UINT16: "<H",
    mavlink.MAV_PARAM_TYPE_INT16: "<h",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I",
    mavlink.MAV_PARAM_TYPE_INT32: "<i",
}


def encode(value: float, ptype: int) -> float:
    """The float to put on the wire for ``value`` of MAVLink type ``ptype``."""
    fmt = INT_FORMATS.get(ptype)
    if fmt is None:
        return float(value)
    raw = struct.pack(fmt, int(value)).ljust(4, b"\x00")
    return float(struct.unpack("<f", raw)[0])


def decode(wire: float, ptype: int) -> float | None:
    """The value a wire float carries for type ``ptype``; None when it carries none (NaN, inf)."""
    fmt = INT_FORMATS.get(ptype)
    if fmt is None:
        return float(wire) if math.isfinite(wire) else None
    try:
        raw = struct.pack("<f", wire)
    except OverflowError:
        return None
    size = struct.calcsize(fmt)
    return float(struct.unpack(fmt, raw[:size])[0])
