"""The SDK grammar that every layer shares: ranges, reply strings, frames."""

from __future__ import annotations

import pytest

from planner.tello import CommandKind, SdkSyntaxError, body_to_world_m, parse_command

pytestmark = pytest.mark.core


@pytest.mark.parametrize(
    ("text", "reply"),
    [
        ("forward 19", "out of range"),
        ("forward 501", "out of range"),
        ("cw 0", "out of range"),
        ("cw 361", "out of range"),
        ("go 20 20 20 50", "out of range"),  # all within ±20 at once
        ("go 100 0 0 9", "out of range"),
        ("go 100 0 0 101", "out of range"),
        ("speed 9", "out of range"),
        ("rc 0 0 0 101", "out of range"),
        ("forward", "error"),
        ("forward ten", "error"),
        ("hover 10", "unknown command: hover 10"),
    ],
)
def test_refused_commands_carry_the_drones_reply(text: str, reply: str) -> None:
    with pytest.raises(SdkSyntaxError) as info:
        parse_command(text)
    assert info.value.reply == reply


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("forward 20", CommandKind.MOTION),
        ("back 500", CommandKind.MOTION),
        ("cw 1", CommandKind.MOTION),
        ("ccw 360", CommandKind.MOTION),
        ("go 21 0 0 10", CommandKind.MOTION),
        ("go -500 500 0 100 m1", CommandKind.MOTION),
        ("land", CommandKind.LAND),
        ("battery?", CommandKind.READ),
        ("rc -100 100 0 0", CommandKind.NO_REPLY),
        ("EXT led 255 255 255", CommandKind.EXT),
        ("command\r\n", CommandKind.ENTER),
    ],
)
def test_accepted_commands_and_their_kind(text: str, kind: CommandKind) -> None:
    assert parse_command(text).kind is kind


def test_only_moves_are_unsafe_to_resend() -> None:
    assert not parse_command("forward 100").is_idempotent
    assert parse_command("land").is_idempotent
    assert parse_command("sn?").is_idempotent


@pytest.mark.parametrize(
    ("yaw_deg", "forward_m", "left_m", "east", "north"),
    [(0, 1, 0, 0, 1), (90, 1, 0, 1, 0), (0, 0, 1, -1, 0), (90, 0, 1, 0, 1), (180, 1, 0, 0, -1)],
)
def test_body_to_world(
    yaw_deg: float, forward_m: float, left_m: float, east: float, north: float
) -> None:
    assert body_to_world_m(forward_m, left_m, yaw_deg) == pytest.approx((east, north), abs=1e-9)
