"""The state string parser against real and documented packets (docs/tello-sdk.md#state-string)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge.state import _FLOAT, _INT, MEMO_PAIRS, PairMemo, _value, parse_state

pytestmark = pytest.mark.core

EDU_SDK20 = (
    "mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:3;roll:-1;yaw:0;vgx:0;vgy:0;vgz:0;templ:50;temph:54;"
    "tof:10;h:0;bat:51;baro:147.94;time:0;agx:54.00;agy:28.00;agz:-1004.00;"
)
TELLO_SDK13 = (
    "pitch:1;roll:5;yaw:0;vgx:0;vgy:0;vgz:0;templ:43;temph:46;tof:10;h:0;bat:83;baro:150.12;"
    "time:0;agx:15.00;agy:-97.00;agz:-988.00;"
)


def test_real_edu_packet() -> None:
    s = parse_state(EDU_SDK20.encode() + b"\r\n", 12.5)
    assert s.received_at_s == 12.5
    assert s.battery_pct == 51 and isinstance(s.fields["bat"], int)
    assert s.fields["baro"] == 147.94 and isinstance(s.fields["baro"], float)
    assert s.mpry == (0, 0, 0)
    assert s.pad_id == -1 and s.pad_position_cm is None
    assert s.velocity == (0, 0, 0)
    assert s.fields["agz"] == -1004.0
    assert s.height_cm == 0 and s.tof_cm == 10 and s.motor_time_s == 0


def test_sdk13_packet_has_no_pad_fields() -> None:
    s = parse_state(TELLO_SDK13)
    assert s.pad_id is None and s.mpry is None and s.battery_pct == 83


def test_documented_typos_vgy_without_colon_and_spaces() -> None:
    doc = (
        "pitch:0;roll:0;yaw:-20;vgx:1;vgy-2;vgz:0;templ:1;temph:2;tof:9;h:30;bat:7;"
        "baro: 1.50; time:16;"
    )
    s = parse_state(doc + "\x00")
    assert s.velocity == (1, -2, 0)
    assert s.fields["baro"] == 1.5
    assert s.motor_time_s == 16
    assert s.yaw_deg == -20


def test_unknown_keys_are_kept_and_junk_is_skipped() -> None:
    s = parse_state(b"bat:40;newkey:abc;garbage;;h:12;mid:3;x:10;y:-5;z:80;")
    assert s.fields["newkey"] == "abc"
    assert s.battery_pct == 40 and s.height_cm == 12
    assert s.pad_position_cm == (10, -5, 80)
    assert "garbage" not in s.fields


def test_empty_or_ok_packet_gives_no_fields() -> None:
    assert parse_state(b"").battery_pct is None
    assert parse_state(b"ok").fields == {}


def _by_regex(text: str) -> object:
    """The value rules as the regexes state them (the parser's quick str tests must agree)."""
    text = text.replace(" ", "")
    if _INT.match(text):
        return int(text)
    if _FLOAT.match(text):
        return float(text)
    if "," in text and all(_INT.match(p) for p in text.split(",")):
        return tuple(int(p) for p in text.split(","))
    return text


@settings(max_examples=400, deadline=None)
@given(st.text(alphabet="0123456789+-.,e \t٣x", max_size=8))
def test_the_quick_value_shapes_agree_with_the_regexes(text: str) -> None:
    got, want = _value(text), _by_regex(text)
    assert (type(got), got) == (type(want), want)


def test_a_pair_memo_gives_each_packet_the_fields_a_fresh_parse_gives() -> None:
    """The transport keeps a memo of what each ``key:value`` pair parsed to; odd spacing,
    glued keys, junk and a key sent twice must come out as without it."""
    memo: PairMemo = {}
    packets = [EDU_SDK20, TELLO_SDK13, EDU_SDK20.replace("bat:51", "bat:50"),
               "pitch:%d; roll:% d;vgy5; h :7 ;bat:40;bat:41;junk;;mpry:1,-2,3;x:+4;\r\n\x00",
               "vgy5;h:7\t;baro: 12.5 ;", EDU_SDK20, "bat:40;h:7;bat:41;x:+4;;;",
               "bat:40;h:7;bat:41;x:+4;;;"]  # fmt: skip
    for text in packets:
        got, fresh = parse_state(text, 1.0, memo), parse_state(text, 1.0)
        assert list(got.fields.items()) == list(fresh.fields.items())
        assert [type(v) for v in got.fields.values()] == [type(v) for v in fresh.fields.values()]
    assert memo["bat:51"] == ("bat", 51)  # the memo was used (and is what a parse gives)
    for k in range(MEMO_PAIRS + 10):  # a flood of distinct pairs: the memo stays bounded
        parse_state(f"baro:{k}.5;", 0.0, memo)
    assert len(memo) <= MEMO_PAIRS + 1
