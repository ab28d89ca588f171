"""Mission legs → SDK strings (pure): frames, splitting to the SDK's ranges, turns, the lamp."""

from __future__ import annotations

import pytest

from bridge.translate import lamp_command, move_legs, speed_cm_s, yaw_legs
from planner.tello import body_to_world_m, parse_command

pytestmark = pytest.mark.core


def total(legs) -> tuple[float, float, float]:
    return tuple(sum(leg.delta_m[i] for leg in legs) for i in range(3))  # type: ignore[return-value]


def test_body_frame_from_the_tracked_heading() -> None:
    assert [leg.text for leg in move_legs((0.0, 1.0, 0.0), 0.0, 0.5)] == ["go 100 0 0 50"]
    assert [leg.text for leg in move_legs((1.0, 0.0, 0.0), 0.0, 0.5)] == ["go 0 -100 0 50"]
    assert [leg.text for leg in move_legs((1.0, 0.0, 0.3), 90.0, 1.0)] == ["go 100 0 30 100"]
    (leg,) = move_legs((-2.0, 1.5, 0.0), 30.0, 0.5)
    x, y, _, _ = parse_command(leg.text).args
    east, north = body_to_world_m(float(x) / 100, float(y) / 100, 30.0)
    assert (east, north) == pytest.approx((-2.0, 1.5), abs=0.01)
    assert leg.delta_m[:2] == pytest.approx((-2.0, 1.5), abs=0.01)


def test_long_legs_split_into_equal_valid_pieces_that_add_up() -> None:
    legs = move_legs((0.0, 12.0, 1.0), 0.0, 0.8)
    assert [leg.text for leg in legs] == ["go 400 0 33 80", "go 400 0 34 80", "go 400 0 33 80"]
    assert total(legs) == pytest.approx((0.0, 12.0, 1.0), abs=1e-9)
    for leg in move_legs((17.3, -9.1, 2.2), 47.0, 0.3):
        parse_command(leg.text)  # within -500..500, not all inside ±20


def test_reached_legs_are_not_flown_and_vertical_ones_use_up_down() -> None:
    assert move_legs((0.1, 0.1, 0.05), 0.0, 1.0) == []  # within the 10 cm acceptance radius
    assert move_legs((0.0, 0.0, 0.10), 0.0, 1.0) == []
    assert [leg.text for leg in move_legs((0.0, 0.0, 0.5), 10.0, 1.0)] == ["up 50"]
    assert [leg.text for leg in move_legs((0.0, 0.0, -6.0), 0.0, 1.0)] == ["down 300", "down 300"]


def test_short_legs_past_the_radius_fly_out_and_back_to_the_target() -> None:
    """The one dead-band rule (planner.legs): a leg the SDK refuses as too short but beyond
    the acceptance radius is flown past the 20 cm minimum and back, never dropped."""
    up = move_legs((0.0, 0.0, 0.15), 0.0, 1.0)
    assert [leg.text for leg in up] == ["up 35", "down 20"]
    assert total(up) == pytest.approx((0.0, 0.0, 0.15), abs=1e-9)
    down = move_legs((0.0, 0.0, -0.15), 0.0, 1.0)
    assert [leg.text for leg in down] == ["up 20", "down 35"]  # never below the target
    level = move_legs((0.0, 0.15, 0.0), 0.0, 0.5)
    assert [leg.text for leg in level] == ["go 45 0 0 50", "go -30 0 0 50"]
    assert total(level) == pytest.approx((0.0, 0.15, 0.0), abs=1e-9)
    for leg in [*up, *down, *level]:
        parse_command(leg.text)


def test_flight_text_and_bridge_share_the_translator() -> None:
    """The same body-frame leg gives the same strings on both paths; only what counts as
    reached differs (the flight text flies every centimetre of the plan's offsets)."""
    from planner.flight_text import climb_commands, go_commands

    assert go_commands(150, -120, 50) == [leg.text for leg in move_legs((1.2, 1.5, 0), 0, 0.5)]
    assert go_commands(-700, 0, 80) == [leg.text for leg in move_legs((0, -7.0, 0), 0, 0.8)]
    assert climb_commands(15) == [leg.text for leg in move_legs((0, 0, 0.15), 0, 1)]
    assert climb_commands(5) == ["up 25", "down 20"] and move_legs((0, 0, 0.05), 0, 1) == []


def test_turns_go_the_short_way_and_speeds_clamp() -> None:
    assert [leg.text for leg in yaw_legs(350.0, 10.0)] == ["cw 20"]
    assert [leg.text for leg in yaw_legs(10.0, -10.0)] == ["ccw 20"]
    assert yaw_legs(-179.6, 180.0) == []  # 0.4° across the ±180 seam
    assert yaw_legs(45.0, 45.2) == []
    assert (speed_cm_s(0.01), speed_cm_s(0.55), speed_cm_s(3.0)) == (10, 55, 100)
    assert lamp_command(True, 200) == "EXT led 200 200 200"
    assert lamp_command(False) == "EXT led 0 0 0"


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, 217.0])
def test_circle_legs_stay_on_the_circle_from_any_heading(yaw_deg: float) -> None:
    """Each `curve`'s two points, turned from the body frame at ``yaw_deg`` back to the world,
    lie on the circle, go round the right way, and a whole turn ends where it began."""
    import math

    from bridge.translate import circle_legs
    from planner.tello import body_to_world_m

    centre, start = (2.0, 1.0), (2.0, 2.5)  # radius 1.5, starting north of the centre
    for clockwise, sign in ((True, -1), (False, 1)):
        legs = circle_legs(start, centre, 2.0, clockwise, yaw_deg, 0.5)
        here = start
        swept = 0.0

        def angle(p: tuple[float, float]) -> float:
            return math.atan2(p[1] - centre[1], p[0] - centre[0])

        for leg in legs:
            word, *nums = leg.text.split()
            assert word == "curve" and int(nums[6]) == 50 and nums[2] == nums[5] == "0"
            points = [here]
            for x_cm, y_cm in ((nums[0], nums[1]), (nums[3], nums[4])):
                de, dn = body_to_world_m(int(x_cm) / 100, int(y_cm) / 100, yaw_deg)
                points.append((here[0] + de, here[1] + dn))
                assert math.dist(points[-1], centre) == pytest.approx(1.5, abs=0.02)
            for a, b in zip(points, points[1:], strict=False):  # start -> mid -> end
                swept += (angle(b) - angle(a) + math.pi) % (2 * math.pi) - math.pi
            here = (here[0] + leg.delta_m[0], here[1] + leg.delta_m[1])
            assert math.dist(here, points[-1]) < 1e-9  # the estimate moves to the arc's end
        assert math.dist(here, start) < 0.02
        assert len(legs) == 4 and sign * swept == pytest.approx(2 * math.pi * 2, abs=0.05)
