"""A small, real parameter table per vehicle, served over the MAVLink parameter protocol.

Theory of operation
-------------------
QGroundControl only considers a vehicle ready once at least one parameter arrived from
component 1 (``docs/mavlink-vehicle.md#parameters``), and MAVSDK reads ``MIS_TAKEOFF_ALT``
before a PX4-style takeoff. So every vehicle exposes the fixed table :data:`PARAMS`, with
stable indices (the tuple order), a constant count, PX4 names where PX4 has one, and values
that change what the bridge does (see each spec's ``doc``).

Values travel as PX4 sends them (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``,
:mod:`bridge.param_codec`): an INT32 parameter's bytes fill the float field unchanged. A
``PARAM_SET`` is read by the parameter's own type (as PX4 copies the bytes) and applied only
when the value it carries is exactly representable and in range: nothing is rounded or
clamped. Every ``PARAM_SET`` of a known name is answered by a ``PARAM_VALUE`` for every link,
with the new value or, refused, the unchanged one (and a reason for a STATUSTEXT). Unknown
names get no answer, as the spec says.

The core is sans-I/O: :meth:`ParamTable.handle` takes a decoded pymavlink message and returns
``(outs, changed_name_or_None)``; the vehicle acts on a change (e.g. ``LAMP_ON``).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass

from bridge import param_codec
from bridge.mavlink_dialect import Out, mavlink
from planner.errors import SkylampError
from planner.scenario import GEOFENCE_HEIGHT_M, GEOFENCE_RADIUS_M  # the planner checks these too
from planner.tello import SPEED_MAX_CM_S as SPEED_MAX

__all__ = ["PARAMS", "ParamSpec", "ParamTable"]

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (≤ 16 chars), default, MAVLink type, inclusive range, meaning."""

    name: str
    default: float
    ptype: int
    lo: float
    hi: float
    doc: str
    read_only: bool = False
    # Where only some values in lo..hi mean something here (PX4 numbers a choice the bridge
    # does not offer): those values, else () for the whole range.
    choices: tuple[float, ...] = ()


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("SYSID_THISMAV", 1, INT32, 1, 254, "this vehicle's system id", read_only=True),
    ParamSpec("MIS_TAKEOFF_ALT", 1.2, REAL32, 0.5, 8.0, "takeoff height [m] when none given"),
    ParamSpec("MPC_XY_CRUISE", 0.5, REAL32, 0.1, 1.0, "cruise speed of mission legs [m/s]"),
    # 0: fly home at the height the drone is at, as the planner's return leg assumes.
    ParamSpec("RTL_RETURN_ALT", 0.0, REAL32, 0.0, 8.0, "lowest height flown home in RTL [m]"),
    # A last resort: the planner's relief (plan reserve_pct, 10 by default) returns drones by
    # forecast first; this catches one whose battery runs down faster than forecast.
    ParamSpec("BAT_RESERVE_PCT", 10, INT32, 0, 90, "battery % that triggers RTL then land"),
    ParamSpec("COM_DL_LOSS_T", 10.0, REAL32, 1.0, 300.0, "GCS heartbeat loss timeout [wall s]"),
    ParamSpec("NAV_DLL_ACT", 2, INT32, 0, 3, "GCS loss: 0 none, 1 hold, 2 hold then RTL, 3 land"),
    ParamSpec(
        "GF_MAX_HOR_DIST", GEOFENCE_RADIUS_M, REAL32, 1.0, 500.0, "geofence radius from home [m]"
    ),
    ParamSpec(
        "GF_MAX_VER_DIST", GEOFENCE_HEIGHT_M, REAL32, 0.5, 30.0, "geofence height above home [m]"
    ),
    # PX4's numbering: 0 none, 1 warn, 2 hold, 3 return (4 terminate and 5 land not offered).
    ParamSpec("GF_ACTION", 2, INT32, 0, 3, "geofence breach: 0 none, 1 warn, 2 hold, 3 return"),
    # PX4's numbering: 0 home or the nearest rally point, whichever is nearer; 3 the nearest
    # rally point if there is one, else home (1 and 2, a mission's landing, not offered).
    ParamSpec("RTL_TYPE", 0, INT32, 0, 3, "return: 0 nearest, 3 rally first", choices=(0, 3)),
    ParamSpec("MIS_SKIP_HOME", 1, INT32, 0, 1, "1: a home-like item 0 is kept but not flown"),
    # A mission pad at home: `mon` after SDK mode, and an RTL re-centres over the pad it sees
    # (`go 0 0 h speed mN`, docs/tello-field.md#mission-pads) before it lands.
    ParamSpec("PAD_HOME", 0, INT32, 0, 1, "1: a mission pad lies at home; land on it"),
    ParamSpec("LAMP_ON", 0, INT32, 0, 1, "lamp (TT EXT led) on: setting it switches the lamp"),
    ParamSpec("LAMP_LEVEL", 255, INT32, 1, 255, "lamp brightness when on (EXT led r=g=b)"),
    # PX4's defaults (0.5 s, 1 s): the last stick or setpoint keeps flying until then.
    ParamSpec("COM_RC_LOSS_T", 0.5, REAL32, 0.1, 35.0, "joystick loss: Hold after [wall s]"),
    ParamSpec("COM_OF_LOSS_T", 1.0, REAL32, 0.1, 60.0, "offboard loss: Hold after [wall s]"),
    # What QGC's PX4 support reads, with what a Tello is (docs/mavlink-vehicle.md#parameters).
    # PX4's own name for the system id (SYSID_THISMAV above is ArduPilot's).
    ParamSpec("MAV_SYS_ID", 1, INT32, 1, 254, "this vehicle's system id (PX4)", read_only=True),
    # No RC receiver: the only manual input is MANUAL_CONTROL (QGC's joystick), PX4's 1.
    ParamSpec("COM_RC_IN_MODE", 1, INT32, 1, 1, "1: joystick only (no RC)", read_only=True),
    # The SDK's fastest `speed` (100 cm/s): QGC's speed limits for a multirotor.
    ParamSpec("MPC_XY_VEL_MAX", SPEED_MAX / 100, REAL32, 1, 1, "fastest [m/s]", read_only=True),
)

_INDEX = {spec.name: i for i, spec in enumerate(PARAMS)}


def _param_id(raw: str | bytes) -> str:
    text = raw.decode(errors="replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.split("\x00", 1)[0]


class ParamError(SkylampError):
    """A ``--param NAME=VALUE`` the vehicle does not have, or a value outside its range."""


class ParamTable:
    """One vehicle's parameter values; answers PARAM_REQUEST_LIST / _READ and PARAM_SET."""

    def __init__(self, sysid: int, overrides: Mapping[str, float] | None = None) -> None:
        self._values = [float(spec.default) for spec in PARAMS]
        # Counts the values set: a reader that derives from them (the vehicle's mission
        # limits, at every tick) redoes its work only when this moved.
        self.version = 0
        self._values[_INDEX["SYSID_THISMAV"]] = float(sysid)
        self._values[_INDEX["MAV_SYS_ID"]] = float(sysid)
        for name, value in (overrides or {}).items():
            if name not in _INDEX:
                known = ", ".join(spec.name for spec in PARAMS)
                raise ParamError(f"unknown parameter {name} (known: {known})")
            why = self.refusal(name, float(value), force=True)
            if why is not None:
                raise ParamError(f"parameter {why}")

    def __getitem__(self, name: str) -> float:
        return self._values[_INDEX[name]]

    def set(self, name: str, value: float) -> bool:
        """Set from inside the bridge (e.g. the lamp command updates ``LAMP_ON``)."""
        return self._set(name, value, force=False)

    def _set(self, name: str, value: float, *, force: bool) -> bool:
        return self.refusal(name, value, force=force) is None

    def refusal(self, name: str, value: float | None, *, force: bool = False) -> str | None:
        """Set ``name`` to ``value``, or say why not (nothing is rounded or clamped)."""
        i = _INDEX[name]
        spec = PARAMS[i]
        if spec.read_only and not force:
            return f"{name} is read-only"
        if value is None or not math.isfinite(value):
            return f"{name}: not a number"
        if spec.ptype == INT32 and value != int(value):
            return f"{name} is an integer, {value:g} is not"
        if spec.ptype == REAL32:
            # Stored as the float32 the wire carries, so the echo equals what was sent.
            value = float(struct.unpack("<f", struct.pack("<f", value))[0])
        if not spec.lo <= value <= spec.hi:
            shown = f"{int(value)}" if spec.ptype == INT32 else f"{value:g}"
            return f"{name}={shown} is outside {spec.lo:g}..{spec.hi:g}"
        if spec.choices and value not in spec.choices:
            offered = ", ".join(f"{c:g}" for c in spec.choices)
            return f"{name}={value:g} is not offered (only {offered})"
        self._values[i] = float(value)
        self.version += 1
        return None

    def value_message(self, index: int) -> mavlink.MAVLink_param_value_message:
        spec = PARAMS[index]
        wire = param_codec.encode(self._values[index], spec.ptype)
        return mavlink.MAVLink_param_value_message(
            spec.name.encode(), wire, spec.ptype, len(PARAMS), index
        )

    def handle(self, msg: mavlink.MAVLink_message) -> tuple[list[Out], str | None]:
        """Answer one parameter-protocol message; also say which parameter changed, if any."""
        outs, changed, _ = self.handle_why(msg)
        return outs, changed

    def handle_why(self, msg: mavlink.MAVLink_message) -> tuple[list[Out], str | None, str | None]:
        """:meth:`handle`, and the reason a ``PARAM_SET`` was refused (for a STATUSTEXT)."""
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            return [Out(self.value_message(i), reply=True) for i in range(len(PARAMS))], None, None
        if kind == "PARAM_REQUEST_READ":
            index = msg.param_index
            if index < 0:
                index = _INDEX.get(_param_id(msg.param_id), -1)
            if not 0 <= index < len(PARAMS):
                return [], None, None  # unknown (incl. PX4's "_HASH_CHECK"): no answer, per spec
            return [Out(self.value_message(index), reply=True)], None, None
        if kind == "PARAM_SET":
            name = _param_id(msg.param_id)
            if name not in _INDEX:
                return [], None, None
            spec = PARAMS[_INDEX[name]]
            before = self[name]
            # Read by the parameter's own type, whatever param_type says: a REAL32-encoded 15.0
            # sent for an INT32 is the integer 1097859072, out of range and refused.
            why = self.refusal(name, param_codec.decode(float(msg.param_value), spec.ptype))
            changed = why is None and self[name] != before
            # Broadcast: every GCS keeps its copy of the table in step.
            return [Out(self.value_message(_INDEX[name]))], name if changed else None, why
        return [], None, None
