"""The SDK 2.0 state string a Tello EDU / RoboMaster TT pushes at 10 Hz.

The format and its sources: ``docs/tello-sdk.md#state-string``.

Formatted as real EDU firmware sends it with mission pads off: the ``mid:-1;x:0;y:0;z:0;
mpry:0,0,0;`` prefix, ``vgy:`` *with* its colon (the PDF's ``vgy%d`` is a typo), two-decimal
floats for ``baro`` and ``agx/agy/agz``, a trailing ``\\r\\n``. See :mod:`sim.tello` for what
each value means in the SITL (units and frames).
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["StateValues", "format_state", "parse_state"]

INT_FIELDS = (
    "mid", "x", "y", "z", "pitch", "roll", "yaw", "vgx", "vgy", "vgz", "templ", "temph", "tof",
    "h", "bat", "time",
)  # fmt: skip
FLOAT_FIELDS = ("baro", "agx", "agy", "agz")


class StateValues(NamedTuple):
    """The numbers of one state packet, already in the drone's units."""

    pitch: int
    roll: int
    yaw: int
    vgx: int
    vgy: int
    vgz: int
    templ: int
    temph: int
    tof: int
    h: int
    bat: int
    baro: float
    time: int
    agx: float
    agy: float
    agz: float
    mid: int = -1  # mission pad seen (SDK sentinels: sim.tello._pad_state)
    x: int = 0
    y: int = 0
    z: int = 0


def format_state(v: StateValues) -> str:
    """The state datagram text, exactly as the drone lays it out."""
    return (
        f"mid:{v.mid};x:{v.x};y:{v.y};z:{v.z};mpry:0,0,0;"
        f"pitch:{v.pitch};roll:{v.roll};yaw:{v.yaw};"
        f"vgx:{v.vgx};vgy:{v.vgy};vgz:{v.vgz};"
        f"templ:{v.templ};temph:{v.temph};tof:{v.tof};h:{v.h};bat:{v.bat};"
        f"baro:{v.baro:.2f};time:{v.time};"
        f"agx:{v.agx:.2f};agy:{v.agy:.2f};agz:{v.agz:.2f};\r\n"
    )


def parse_state(text: str) -> dict[str, int | float | tuple[int, ...] | str]:
    """Generic ``key:value;`` parse (ints, floats, ``mpry`` as a tuple, unknown keys as text)."""
    out: dict[str, int | float | tuple[int, ...] | str] = {}
    for part in text.strip().strip("\x00").split(";"):
        if ":" not in part:
            continue
        key, value = part.split(":", 1)
        key = key.strip()
        if key in INT_FIELDS:
            out[key] = int(value)
        elif key in FLOAT_FIELDS:
            out[key] = float(value)
        elif key == "mpry":
            out[key] = tuple(int(v) for v in value.split(","))
        else:
            out[key] = value
    return out
