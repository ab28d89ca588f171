"""Issue #19: every command and message parameter checked before it acts (NaN, inf, range),
the force-disarm magic only with exact values, and faults told, not only counted."""

from __future__ import annotations

import math

import pytest

from bridge.commands import RULES
from bridge.mavlink_dialect import mavlink as m
from bridge.vehicle import Phase, Vehicle
from tests import rig
from tests.bridge_helpers import Gcs, from_gcs
from tests.loopback import LoopbackBlock
from tests.test_bridge_vehicle import HOME, state, take_off, up

pytestmark = pytest.mark.loopback

NAN, INF = float("nan"), float("inf")


def flying() -> Vehicle:
    v = take_off(Vehicle(1, HOME))
    assert v.phase is Phase.AIRBORNE and v.armed
    return v


def command(v: Vehicle, cmd: int, *p: float, t: float = 4.0) -> int:
    params = list(p) + [0.0] * (7 - len(p))
    msg = from_gcs(m.MAVLink_command_long_message(1, 1, cmd, 0, *params))
    (ack, *_) = [o.msg for o in v.handle(msg, t, t) if o.msg.get_type() == "COMMAND_ACK"]
    return int(ack.result)


def sent(v: Vehicle) -> list[str]:
    return [r.text for r in v.take_sdk()]


@pytest.mark.parametrize(
    ("p1", "p2"),
    [(NAN, 21196), (0.3, 21196), (-0.2, 21196), (0.0, 21196.4), (0.0, 2989), (0.0, NAN),
     (INF, 21196)],
)  # fmt: skip
def test_a_disarm_in_flight_is_not_forced_by_inexact_values(p1: float, p2: float) -> None:
    v = flying()
    assert command(v, m.MAV_CMD_COMPONENT_ARM_DISARM, p1, p2) == m.MAV_RESULT_DENIED
    assert "emergency" not in sent(v) and v.armed


def test_the_exact_force_disarm_kills_the_motors_as_px4_does() -> None:
    v = flying()
    assert command(v, m.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196) == m.MAV_RESULT_ACCEPTED
    assert "emergency" in sent(v) and not v.armed


def test_set_message_interval_nan_is_refused_and_the_heartbeat_goes_on() -> None:
    v = flying()
    hb = m.MAVLINK_MSG_ID_HEARTBEAT
    assert command(v, m.MAV_CMD_SET_MESSAGE_INTERVAL, hb, NAN) == m.MAV_RESULT_DENIED
    assert command(v, m.MAV_CMD_SET_MESSAGE_INTERVAL, hb, INF) == m.MAV_RESULT_DENIED
    assert command(v, m.MAV_CMD_SET_MESSAGE_INTERVAL, hb, -1) != m.MAV_RESULT_ACCEPTED
    assert command(v, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 1) == 0
    assert v.streams.rates_hz["ATTITUDE"] <= 50.0  # clamped to the floor interval
    beats = 0
    for k in range(1, 6):
        t = 4.0 + k
        v.on_state(state(t, h_cm=120), t)
        outs = v.tick(t, t)
        beats += sum(o.msg.get_type() == "HEARTBEAT" for o in outs)
    assert beats >= 4


def test_every_used_parameter_refuses_inf_and_nan_unless_nan_means_unset() -> None:
    for cmd, rules in RULES.items():
        for rule in rules:
            for bad in (INF, -INF) + (() if rule.unset_ok else (NAN,)):
                v = flying()
                p = [1.0] * 7
                p[rule.index] = bad
                assert command(v, cmd, *p) == m.MAV_RESULT_DENIED, (cmd, rule, bad)
                assert any("refused" in s for s in v.statustexts)
                assert v.command_errors == []


def test_out_of_range_parameters_are_refused() -> None:
    v = flying()
    assert command(v, m.MAV_CMD_COMPONENT_ARM_DISARM, 7) == m.MAV_RESULT_DENIED
    assert command(v, m.MAV_CMD_DO_SET_MODE, 1, 4e9, 0) == m.MAV_RESULT_DENIED
    assert command(v, m.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, 123.0, 10.0, NAN) == 2
    assert v.armed and v.phase is Phase.AIRBORNE


def _legacy_item(seq: int, x: float, y: float) -> m.MAVLink_message:
    return from_gcs(m.MAVLink_mission_item_message(
        1, 1, seq, m.MAV_FRAME_GLOBAL_RELATIVE_ALT, m.MAV_CMD_NAV_WAYPOINT, 0, 1,
        0, 0, 0, NAN, x, y, 1.5, 0))  # fmt: skip


@pytest.mark.parametrize("xy", [(NAN, 116.3964), (39.9929, NAN), (INF, 0.0), (1e30, 1.0)])
def test_a_legacy_mission_item_with_nan_position_is_refused_cleanly(xy) -> None:
    v = Vehicle(1, HOME)
    up(v)
    v.handle(from_gcs(m.MAVLink_mission_count_message(1, 1, 1, 0)), 0.0, 0.0)
    outs = [o.msg for o in v.handle(_legacy_item(0, *xy), 0.1, 0.1)]
    (ack,) = [o for o in outs if o.get_type() == "MISSION_ACK"]
    assert ack.type in (m.MAV_MISSION_INVALID_PARAM5_X, m.MAV_MISSION_INVALID_PARAM6_Y)
    assert any("Mission rejected" in o.text for o in outs if o.get_type() == "STATUSTEXT")
    assert v.mission.items == () and v.command_errors == []


def test_a_handler_exception_is_told_to_the_gcs_and_the_console(
    monkeypatch, loopback: LoopbackBlock
) -> None:
    """A bug in a handler: answered FAILED, told by STATUSTEXT, and listed for the console."""
    from bridge import vehicle as vehicle_module
    from planner.clock import sim_clock

    def broken(self, *args):  # noqa: ANN001, ANN002
        raise RuntimeError("boom")

    monkeypatch.setattr(vehicle_module.Vehicle, "set_mission_current", broken)
    clock = sim_clock(20.0)
    with (
        rig.sitl(clock, loopback.ip(11)) as (tp, swarm),
        Gcs() as gcs,
        rig.bridge_over(clock, tp, swarm, [gcs.url_for_bridge]) as bridge,
    ):
        gcs.wait("HEARTBEAT", sysid=1)
        ack = gcs.command(1, m.MAV_CMD_DO_SET_MISSION_CURRENT, 0)
        assert ack.result == m.MAV_RESULT_FAILED
        assert gcs.said(1, "failed: RuntimeError")
        assert gcs.said(1, "Bridge fault")
        lines = bridge.take_faults()
        assert any("boom" in line for line in lines), lines
        assert bridge.errors == 1
    assert math.isfinite(clock.now())


def test_a_transport_listener_exception_reaches_the_bridge_console(loopback) -> None:  # noqa: ANN001
    from planner.clock import sim_clock

    clock = sim_clock(20.0)
    with (
        rig.sitl(clock, loopback.ip(11)) as (tp, swarm),
        Gcs() as gcs,
        rig.bridge_over(clock, tp, swarm, [gcs.url_for_bridge]) as bridge,
    ):

        def broken(ev: object) -> None:
            raise ValueError("listener bug")

        tp.add_listener(broken)
        assert gcs.said(1, "Bridge fault")
        lines = bridge.take_faults()
        assert any("listener bug" in line for line in lines), lines
