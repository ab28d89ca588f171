"""The flight-text parser: DJI's examples parse; every bad line is an error with its number."""

from __future__ import annotations

import pytest

from gcs.tello.flight_text import (
    ALL_DRONES,
    BatteryCheck,
    Bind,
    Command,
    CorrectIp,
    Delay,
    FlightTextError,
    Scan,
    Sync,
    parse_flight_text,
)

pytestmark = pytest.mark.core

# Verbatim from Multi-Tello-Formation README.md and example_script/test_for_1.txt
# (docs/tello-sdk.md#swarm-script).
DJI_README = """scan 1
battery_check 20
correct_ip
1=0TQDF6GBMB5SMF
*>takeoff
sync 10
1>land
"""
DJI_TEST_FOR_1 = """scan 1
battery_check 20
correct_ip
1=0TQDF72EDB2BP8
*>mon
*>takeoff
sync 15
1>go 50 0 80 60 m3
sync 15
1>flip r
sync 15
*>land
"""
DJI_IP = "scan 1\ncorrect_ip\ndelay 20\n"


def test_dji_readme_example() -> None:
    ft = parse_flight_text(DJI_README)
    kinds = [type(d) for d in ft.directives]
    assert kinds == [Scan, BatteryCheck, CorrectIp, Bind, Command, Sync, Command]
    assert ft.scan_n == 1 and ft.bindings == {1: "0TQDF6GBMB5SMF"}
    takeoff = ft.directives[4]
    assert isinstance(takeoff, Command) and takeoff.drone == ALL_DRONES and takeoff.line == 5


def test_dji_mission_pad_example() -> None:
    ft = parse_flight_text(DJI_TEST_FOR_1)
    cmds = [d.text for d in ft.directives if isinstance(d, Command)]
    assert cmds == ["mon", "takeoff", "go 50 0 80 60 m3", "flip r", "land"]
    assert [d.timeout_s for d in ft.directives if isinstance(d, Sync)] == [15, 15, 15]


def test_dji_ip_script() -> None:
    ft = parse_flight_text(DJI_IP)
    assert isinstance(ft.directives[-1], Delay) and ft.directives[-1].duration_s == 20


def test_comments_blank_lines_and_trailing_comment_keep_the_command() -> None:
    ft = parse_flight_text("// a flight\n\nscan 2\n1=AAA\n2=BBB\n1>land // go home\n  2 > land\n")
    cmds = [(d.drone, d.text, d.line) for d in ft.directives if isinstance(d, Command)]
    assert cmds == [(1, "land", 6), (2, "land", 7)]


def test_planner_hint_comments_are_read() -> None:
    text = (
        "scan 1\n1=SERIAL_UAV1\n"
        "// t=0.00 s  UAV 1 -> S1 (sortie 1 of 1), on station 14.20-134.20 s at 1.20 m\n"
        "1>takeoff\n"
    )
    (hint,) = parse_flight_text(text).hints
    assert (hint.uav, hint.station, hint.on_station_s, hint.off_station_s, hint.altitude_m) == (
        1, "S1", 14.2, 134.2, 1.2,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("text", "line", "needle"),
    [
        ("scan 1\n1=AAA\nhover 3\n", 3, "unknown directive 'hover'"),
        ("scan 1\n1=AAA\n2>takeoff\n", 3, "drone 2 has no serial binding"),
        ("scan 2\n1>takeoff\n1=AAA\n", 2, "drone 1 has no serial binding"),
        ("scan 1\n1=AAA\n1>forward 600\n", 3, "out of range"),
        ("scan 1\n1=AAA\n1>cw 0\n", 3, "out of range"),
        ("scan 1\n1=AAA\n1>go 10 10 10 50\n", 3, "out of range"),
        ("scan 1\n1=AAA\n1>delay 1\n", 3, "unknown command"),
        ("scan 1\n1=AAA\n1>Rx takeoff\n", 3, "unknown command"),
        ("scan 1\n1=AAA\n1>Re hover\n", 3, "unknown command"),
        ("scan 1\n2=AAA\n", 2, "outside 1..1"),
        ("scan 2\n1=AAA\n2=AAA\n", 3, "bound to two drones"),
        ("scan 1\n1=AAA\n1=BBB\n", 3, "bound twice"),
        ("1=AAA\nscan 1\n", 1, "before `scan N`"),
        ("scan 1\nscan 1\n", 2, "given twice"),
        ("scan x\n", 1, "not a number"),
        ("scan 1\nsync -3\n", 2, "non-negative"),
        ("scan 1\nbattery_check 120\n", 2, "0..100"),
        ("scan 1\n*>takeoff\n", 2, "before any drone is bound"),
        ("scan 1\nx>takeoff\n", 2, "not a number or '*'"),
    ],
)
def test_errors_name_the_line(text: str, line: int, needle: str) -> None:
    with pytest.raises(FlightTextError) as info:
        parse_flight_text(text, "f.txt")
    message = str(info.value)
    assert message.startswith(f"f.txt:{line}: "), message
    assert needle in message
    assert "\n" not in message


def test_no_scan_is_an_error() -> None:
    with pytest.raises(FlightTextError, match="no `scan N`"):
        parse_flight_text("// nothing\n")


def test_re_lines_are_commands_sent_framed() -> None:
    text = "scan 1\n1=AAA\n1>Re takeoff\n1>Re go 60 -258 0 100 // DJI's grammar\n1>land\n"
    cmds = [d for d in parse_flight_text(text).directives if isinstance(d, Command)]
    assert [(c.text, c.framed) for c in cmds] == [
        ("takeoff", True), ("go 60 -258 0 100", True), ("land", False),
    ]  # fmt: skip
