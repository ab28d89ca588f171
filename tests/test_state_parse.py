"""The state string parser against real and documented packets (docs/tello-sdk.md#state-string)."""

from __future__ import annotations

import pytest

from bridge.state import parse_state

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
