"""Parameter protocol core: stable indices, read by name/index, set with range checks."""

from __future__ import annotations

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.params import PARAMS, ParamTable
from tests.bridge_helpers import from_gcs

pytestmark = pytest.mark.core


def name(msg) -> str:
    return msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()


def test_list_has_stable_indices_and_constant_count() -> None:
    t = ParamTable(sysid=3)
    outs, changed = t.handle(from_gcs(m.MAVLink_param_request_list_message(3, 0)))
    assert changed is None and len(outs) == len(PARAMS)
    assert [o.msg.param_index for o in outs] == list(range(len(PARAMS)))
    assert {o.msg.param_count for o in outs} == {len(PARAMS)}
    assert [name(o.msg) for o in outs] == [p.name for p in PARAMS]
    assert outs[0].msg.param_value == 3.0  # SYSID_THISMAV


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
    outs, changed = t.handle(from_gcs(m.MAVLink_param_set_message(1, 1, b"BAT_RESERVE_PCT", 35, 6)))
    assert changed == "BAT_RESERVE_PCT" and t["BAT_RESERVE_PCT"] == 35
    assert not outs[0].reply and outs[0].msg.param_value == 35  # broadcast
    outs, changed = t.handle(
        from_gcs(m.MAVLink_param_set_message(1, 1, b"GF_MAX_HOR_DIST", 9e9, 9))
    )
    assert changed is None and outs[0].msg.param_value == 30.0  # unchanged value answered
    outs, changed = t.handle(from_gcs(m.MAVLink_param_set_message(1, 1, b"SYSID_THISMAV", 7, 6)))
    assert changed is None and outs[0].msg.param_value == 1.0  # read-only
    assert t.handle(from_gcs(m.MAVLink_param_set_message(1, 1, b"NOPE", 1, 9))) == ([], None)
