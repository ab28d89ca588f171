"""Parameter protocol core: stable indices, read by name/index, set with range checks, and
PX4's bytewise integer encoding (the encoding AUTOPILOT_VERSION claims)."""

from __future__ import annotations

import struct

import pytest

from bridge import param_codec
from bridge.mavlink_dialect import mavlink as m
from bridge.params import PARAMS, ParamTable
from bridge.telemetry import CAPABILITIES
from planner.errors import SkylampError
from tests.bridge_helpers import from_gcs

pytestmark = pytest.mark.core


def name(msg) -> str:
    return msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()


def value(msg) -> float | None:
    return param_codec.decode(msg.param_value, msg.param_type)


def int_set(name: str, v: int) -> m.MAVLink_param_set_message:
    wire = param_codec.encode(v, m.MAV_PARAM_TYPE_INT32)
    return from_gcs(m.MAVLink_param_set_message(1, 1, name.encode(), wire, m.MAV_PARAM_TYPE_INT32))


def test_list_has_stable_indices_and_constant_count() -> None:
    t = ParamTable(sysid=3)
    outs, changed = t.handle(from_gcs(m.MAVLink_param_request_list_message(3, 0)))
    assert changed is None and len(outs) == len(PARAMS)
    assert [o.msg.param_index for o in outs] == list(range(len(PARAMS)))
    assert {o.msg.param_count for o in outs} == {len(PARAMS)}
    assert [name(o.msg) for o in outs] == [p.name for p in PARAMS]
    assert value(outs[0].msg) == 3.0  # SYSID_THISMAV


def test_read_by_name_and_index_and_unknown_is_silent() -> None:
    t = ParamTable(sysid=1)
    (o,) = t.handle(from_gcs(m.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1)))[0]
    assert name(o.msg) == "MIS_TAKEOFF_ALT" and o.msg.param_value == t["MIS_TAKEOFF_ALT"]
    (o,) = t.handle(from_gcs(m.MAVLink_param_request_read_message(1, 1, b"", 2)))[0]
    assert o.msg.param_index == 2
    assert t.handle(from_gcs(m.MAVLink_param_request_read_message(1, 1, b"_HASH_CHECK", -1))) == (
        [],
        None,
    )


def test_set_changes_value_clamps_nothing_and_refuses_out_of_range() -> None:
    t = ParamTable(sysid=1)
    outs, changed = t.handle(int_set("BAT_RESERVE_PCT", 35))
    assert changed == "BAT_RESERVE_PCT" and t["BAT_RESERVE_PCT"] == 35
    assert not outs[0].reply and value(outs[0].msg) == 35  # broadcast
    outs, changed = t.handle(
        from_gcs(m.MAVLink_param_set_message(1, 1, b"GF_MAX_HOR_DIST", 9e9, 9))
    )
    assert changed is None and outs[0].msg.param_value == 30.0  # unchanged value answered
    outs, changed = t.handle(int_set("SYSID_THISMAV", 7))
    assert changed is None and value(outs[0].msg) == 1.0  # read-only
    assert t.handle(from_gcs(m.MAVLink_param_set_message(1, 1, b"NOPE", 1, 9))) == ([], None)


def test_integers_travel_bytewise_as_the_capability_bits_say() -> None:
    assert CAPABILITIES & m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert not CAPABILITIES & m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    t = ParamTable(sysid=1)
    (o,) = t.handle(from_gcs(m.MAVLink_param_request_read_message(1, 1, b"BAT_RESERVE_PCT", -1)))[0]
    # The float field holds the int32's bytes: 10 is the denormal 1.4e-44, not 10.0.
    assert o.msg.param_value != 10.0 and value(o.msg) == 10
    for v in (0, 1, 15, 90):
        outs, _, why = t.handle_why(int_set("BAT_RESERVE_PCT", v))
        assert why is None and t["BAT_RESERVE_PCT"] == v and value(outs[0].msg) == v


def test_a_set_that_does_not_round_trip_is_refused_not_coerced() -> None:
    t = ParamTable(sysid=1)
    # A C-cast 15.0 read as the int32 it carries is 1097859072: refused, value kept, echoed.
    outs, changed, why = t.handle_why(
        from_gcs(m.MAVLink_param_set_message(1, 1, b"BAT_RESERVE_PCT", 15.0, 6))
    )
    assert changed is None and t["BAT_RESERVE_PCT"] == 10 and value(outs[0].msg) == 10
    assert why is not None and "outside 0..90" in why
    for bad in (float("nan"), float("inf")):
        outs, changed, why = t.handle_why(
            from_gcs(m.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", bad, 9))
        )
        assert changed is None and why is not None and value(outs[0].msg) == pytest.approx(0.5)
    # A REAL32 is kept as the float32 that travelled, so the echo equals what was sent.
    outs, changed, why = t.handle_why(
        from_gcs(m.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", 0.7, 9))
    )
    assert why is None and changed == "MPC_XY_CRUISE"
    assert t["MPC_XY_CRUISE"] == struct.unpack("<f", struct.pack("<f", 0.7))[0] != 0.7
    # Built-in overrides are checked the same way: 15.5 is no integer.
    with pytest.raises(SkylampError, match="BAT_RESERVE_PCT is an integer"):
        ParamTable(sysid=1, overrides={"BAT_RESERVE_PCT": 15.5})


def test_statustext_over_50_characters_is_chunked_with_one_id() -> None:
    from bridge.mavlink_dialect import statustext_chunks

    def txt(msg) -> str:
        return msg.text if isinstance(msg.text, str) else msg.text.decode()

    (short,) = statustext_chunks(4, "x" * 50, 9)
    assert (short.id, short.chunk_seq, txt(short)) == (0, 0, "x" * 50)
    text = "".join(chr(ord("a") + i % 26) for i in range(120))
    parts = statustext_chunks(4, text, 9)
    assert [(p.id, p.chunk_seq) for p in parts] == [(9, 0), (9, 1), (9, 2)]
    assert "".join(txt(p) for p in parts) == text
    # A multiple of 50 ends with an empty chunk, the receiver's end marker.
    assert [len(txt(p)) for p in statustext_chunks(4, "y" * 100, 3)] == [50, 50, 0]
