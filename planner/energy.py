"""Battery energy: Zeng's rotary-wing power model calibrated for a Tello, integrated over time.

The paper's eq. (8) is Zeng et al.'s energy *per metre*, which diverges at hover (V → 0).
skylamp integrates *power over time* instead (``docs/models.md#energy``):
``E = ∫ P(v(t)) dt + P_led · T_light``.

``P(V)`` is Zeng's form with the lumped coefficients of ``docs/models.md#tello-calibration``
(RoboMaster TT, 87 g): electrical power = avionics + aerodynamic power / efficiency, fitted so
hover draws 19.29 W — the 15,048 J battery over the 13-minute hover time. Climb is not in
Zeng's ``P(V)``; it is added as the rate of potential energy gained, divided by the same
efficiency (W·v_z/η, weight in newtons: g counted once). Descent is charged at hover power
(small props recover nothing).

One deliberate departure: the calibration source's sample table (19.29 W … 15.73 W at 8 m/s) was
computed with the parasite term *not* divided by η (0.00305 instead of the stated
0.00826 W/(m/s)³). skylamp divides every aerodynamic term by η, as the stated calibration
says; at the SDK's ≤ 1 m/s the two agree within 0.01 W, so no Tello forecast changes.

The planner forecasts with these functions and the SITL drains its simulated batteries with
them, so forecast and "measured" differ only by the SITL's per-drone spread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["EnergyModel", "TELLO_TT"]

_G_MPS2 = 9.81


@dataclass(frozen=True)
class EnergyModel:
    """Electrical power of a small quadrotor; every field carries its unit."""

    blade_profile_w: float = 5.73  # P0' = P0/η
    induced_w: float = 11.56  # Pi' = Pi/η
    tip_speed_mps: float = 55.2  # U_tip
    induced_velocity_mps: float = 4.37  # v0, mean induced velocity in hover
    parasite_w_per_mps3: float = 0.00826  # ½·d0·ρ·s·A / η
    avionics_w: float = 2.0  # P_av
    efficiency: float = 0.37  # η, motor + ESC + propeller
    mass_kg: float = 0.087
    lamp_w: float = 0.2  # the paper's μ = 0.2, read as the lamp's power in watts
    battery_j: float = 15048.0  # 1100 mAh × 3.8 V = 4.18 Wh

    def power_w(self, speed_mps: float) -> float:
        """Electrical power in level flight at horizontal speed ``speed_mps`` (Zeng's P(V))."""
        v = abs(speed_mps)
        v0 = self.induced_velocity_mps
        profile = self.blade_profile_w * (1.0 + 3.0 * v * v / self.tip_speed_mps**2)
        induced = self.induced_w * math.sqrt(
            math.sqrt(1.0 + v**4 / (4.0 * v0**4)) - v * v / (2.0 * v0 * v0)
        )
        parasite = self.parasite_w_per_mps3 * v**3
        return self.avionics_w + profile + induced + parasite

    @property
    def hover_w(self) -> float:
        """Electrical power in hover, P(0) ≈ 19.29 W."""
        return self.power_w(0.0)

    def climb_w(self, climb_mps: float) -> float:
        """Extra electrical power to climb at ``climb_mps`` (0 for descent)."""
        return max(0.0, climb_mps) * self.mass_kg * _G_MPS2 / self.efficiency

    def flight_power_w(
        self, speed_mps: float, climb_mps: float = 0.0, lamp_on: bool = False
    ) -> float:
        """Total electrical power: level flight + climb + lamp."""
        return self.power_w(speed_mps) + self.climb_w(climb_mps) + (self.lamp_w if lamp_on else 0.0)

    def energy_j(
        self,
        duration_s: float,
        speed_mps: float = 0.0,
        climb_mps: float = 0.0,
        lamp_on: bool = False,
    ) -> float:
        """Energy of a phase of ``duration_s`` at constant speed, climb rate and lamp state."""
        if duration_s < 0:
            raise ValueError(f"duration_s must be >= 0, got {duration_s!r}")
        return duration_s * self.flight_power_w(speed_mps, climb_mps, lamp_on)

    def battery_pct(self, energy_used_j: float, capacity_j: float | None = None) -> float:
        """Battery left in percent after ``energy_used_j`` (clamped at 0)."""
        cap = self.battery_j if capacity_j is None else capacity_j
        return max(0.0, 100.0 * (1.0 - energy_used_j / cap))


TELLO_TT = EnergyModel()
"""The calibrated RoboMaster TT (87 g) of ``docs/models.md#tello-calibration``."""
