"""The calibrated power model reproduces its table (docs/models.md#tello-calibration)."""

from __future__ import annotations

import pytest

from planner.energy import TELLO_TT, EnergyModel

pytestmark = pytest.mark.core


@pytest.mark.parametrize(
    ("speed_mps", "power_w"),
    [(0, 19.29), (0.5, 19.25), (1, 19.15)],  # the SDK's speed range; see the module note
)
def test_power_matches_reference_table(speed_mps: float, power_w: float) -> None:
    assert TELLO_TT.power_w(speed_mps) == pytest.approx(power_w, abs=0.03)


def test_power_has_an_efficient_cruise_valley_below_hover() -> None:
    powers = [TELLO_TT.power_w(v / 2) for v in range(1, 17)]
    assert min(powers) < TELLO_TT.hover_w - 1.5
    assert TELLO_TT.power_w(30.0) > TELLO_TT.hover_w  # parasite drag wins at speed


def test_hover_drains_battery_in_about_13_minutes() -> None:
    minutes = TELLO_TT.battery_j / TELLO_TT.hover_w / 60.0
    assert minutes == pytest.approx(13.0, abs=0.1)


def test_energy_integrates_power_over_time_with_climb_and_lamp() -> None:
    model = EnergyModel()
    hover = model.energy_j(10.0)
    assert hover == pytest.approx(10.0 * model.hover_w)
    assert model.energy_j(10.0, lamp_on=True) == pytest.approx(hover + 10.0 * 0.2)
    assert model.energy_j(10.0, climb_mps=1.0) > hover
    assert model.energy_j(10.0, climb_mps=-1.0) == pytest.approx(hover)
    with pytest.raises(ValueError, match="duration_s"):
        model.energy_j(-1.0)


def test_battery_pct_clamps_at_zero() -> None:
    assert TELLO_TT.battery_pct(0.0) == 100.0
    assert TELLO_TT.battery_pct(TELLO_TT.battery_j / 2) == pytest.approx(50.0)
    assert TELLO_TT.battery_pct(2 * TELLO_TT.battery_j) == 0.0
