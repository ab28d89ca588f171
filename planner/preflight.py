"""Warnings before takeoff: what in a scene a real Tello's vision positioning cannot handle.

Pure: a scenario and its plan in, one line per warning out (``skylamp run`` and ``skylamp
plan`` print them; a run logs them as ``preflight_warning`` events). The numbers are the
RoboMaster TT manual's (docs/tello-field.md#positioning): the downward vision positioning
(VPS) needs at least 300 lux on the floor, and above 6 m three seconds without it start an
automatic landing.
"""

from __future__ import annotations

from planner.plan import Plan
from planner.scenario import Scenario

__all__ = ["VPS_MIN_LUX", "VPS_SAFE_HEIGHT_M", "field_warnings"]

VPS_MIN_LUX = 300.0
VPS_SAFE_HEIGHT_M = 6.0


def field_warnings(scenario: Scenario, plan: Plan) -> list[str]:
    """One line per problem the field will pose to this plan (empty: none known)."""
    out: list[str] = []
    lux = scenario.site.floor_lux
    if lux is not None and lux < VPS_MIN_LUX:
        out.append(
            f"site.floor_lux {lux:g} lx is under the {VPS_MIN_LUX:g} lx a Tello's vision "
            "positioning needs: a drone whose floor no lamp lights drifts (attitude mode) and "
            "answers moves with 'error No valid imu'"
        )
    for st in plan.stations:
        if st.altitude_m > VPS_SAFE_HEIGHT_M:
            out.append(
                f"station {st.id} hovers at {st.altitude_m:.1f} m, above {VPS_SAFE_HEIGHT_M:g} m:"
                " 3 s without vision positioning there start an automatic landing"
            )
    return out
