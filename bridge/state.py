"""The Tello state string (UDP 8890, ~10 Hz) as a typed snapshot.

The drone sends ``key:value;`` pairs (``docs/tello-sdk.md#state-string``). The parser is generic:
every pair is kept, integers become ``int``, decimals ``float``, ``mpry`` a 3-tuple, anything
else stays text, so a firmware that adds a key loses nothing. It tolerates what the SDK PDFs
and real firmware disagree on: the documented ``vgy%d`` with no colon, spaces inside values
(``baro:% .2f; time:%d``), a trailing ``\\r\\n`` or NUL, and a pair that is not ``key:value``
at all (skipped rather than failing the whole packet: one bad field must not hide the battery).

Pure functions and a frozen dataclass; the transport stamps ``received_at_s`` from its clock.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

__all__ = ["StateValue", "TelloState", "parse_state"]

StateValue = int | float | str | tuple[int, ...]

# `vgy0` (the PDF's typo): a known key glued to its number.
_GLUED = re.compile(r"^([A-Za-z]+?)(-?\d+(?:\.\d+)?)$")
_INT = re.compile(r"^[+-]?\d+$")
_FLOAT = re.compile(r"^[+-]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?$")
_GLUABLE_KEYS = frozenset({"vgx", "vgy", "vgz", "pitch", "roll", "yaw", "h", "bat", "tof", "time"})


def _value(text: str) -> StateValue:
    text = text.replace(" ", "")
    if _INT.match(text):
        return int(text)
    if _FLOAT.match(text):
        return float(text)
    if "," in text:
        parts = text.split(",")
        if all(_INT.match(p) for p in parts):
            return tuple(int(p) for p in parts)
    return text


def _fields(text: str) -> dict[str, StateValue]:
    out: dict[str, StateValue] = {}
    for pair in text.split(";"):
        pair = pair.strip()
        if not pair:
            continue
        key, sep, raw = pair.partition(":")
        key = key.strip()
        if not sep:
            glued = _GLUED.match(pair.replace(" ", ""))
            if glued and glued.group(1) in _GLUABLE_KEYS:
                out[glued.group(1)] = _value(glued.group(2))
            continue
        if key:
            out[key] = _value(raw)
    return out


def _num(fields: Mapping[str, StateValue], key: str) -> float | None:
    value = fields.get(key)
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    return None


@dataclass(frozen=True)
class TelloState:
    """One state packet: every field as sent, plus the named ones the station reasons on.

    Named accessors return ``None`` when the drone did not send the field. Units are the
    SDK's: centimetres, degrees, percent, seconds of motor time.
    """

    fields: Mapping[str, StateValue] = field(default_factory=dict)
    received_at_s: float = 0.0

    def get(self, key: str) -> StateValue | None:
        return self.fields.get(key)

    @property
    def height_cm(self) -> float | None:
        return _num(self.fields, "h")

    @property
    def tof_cm(self) -> float | None:
        return _num(self.fields, "tof")

    @property
    def yaw_deg(self) -> float | None:
        return _num(self.fields, "yaw")

    @property
    def battery_pct(self) -> float | None:
        return _num(self.fields, "bat")

    @property
    def motor_time_s(self) -> float | None:
        return _num(self.fields, "time")

    @property
    def velocity(self) -> tuple[float, float, float] | None:
        """``(vgx, vgy, vgz)`` in the drone's units (the SDK does not state them)."""
        v = [_num(self.fields, k) for k in ("vgx", "vgy", "vgz")]
        if any(c is None for c in v):
            return None
        return (v[0], v[1], v[2])  # type: ignore[return-value]

    @property
    def pad_id(self) -> int | None:
        """Mission pad in view (``mid``); ``None`` when absent, negative when none is seen."""
        value = self.fields.get("mid")
        return value if isinstance(value, int) else None

    @property
    def pad_position_cm(self) -> tuple[float, float, float] | None:
        """``(x, y, z)`` relative to the pad in view, only when a pad is seen."""
        pad = self.pad_id
        if pad is None or pad < 0:
            return None
        xyz = [_num(self.fields, k) for k in ("x", "y", "z")]
        if any(c is None for c in xyz):
            return None
        return (xyz[0], xyz[1], xyz[2])  # type: ignore[return-value]

    @property
    def mpry(self) -> tuple[int, ...] | None:
        value = self.fields.get("mpry")
        return value if isinstance(value, tuple) else None


def parse_state(data: bytes | str, received_at_s: float = 0.0) -> TelloState:
    """Parse one state datagram; never raises on content (unreadable pairs are skipped)."""
    text = data.decode("ascii", errors="replace") if isinstance(data, bytes) else data
    text = text.replace("\x00", "").strip()
    return TelloState(MappingProxyType(_fields(text)), received_at_s)
