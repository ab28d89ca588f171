"""The station's MAVLink cores: mission upload, command/ACK and telemetry, driven with real
pymavlink frames (packed by a vehicle-side ``MAVLink`` encoder and parsed back), and the I/O
edge against a pymavlink vehicle on loopback."""

from __future__ import annotations

import math
import os
import threading
from typing import Any

os.environ["MAVLINK20"] = "1"
import pytest
from pymavlink import mavutil  # noqa: E402

from bridge.telemetry import SENSORS  # noqa: E402
from gcs.link.command_tx import (  # noqa: E402
    CommandSpec,
    CommandTransaction,
    arm_command,
    land_command,
    set_mode_command,
)
from gcs.link.mavlink_gcs import GcsLink  # noqa: E402
from gcs.link.mavlink_ids import px4_custom_mode, px4_mode_name  # noqa: E402
from gcs.link.mission_upload import MissionUpload, UploadState  # noqa: E402
from gcs.link.telemetry import AIRCRAFT_SENSORS, TelemetryCache  # noqa: E402
from planner.clock import sim_clock  # noqa: E402
from planner.mission import MissionItem  # noqa: E402
from tests.loopback import LoopbackBlock  # noqa: E402

pytestmark = pytest.mark.loopback

mavlink = mavutil.mavlink


class _Wire:
    """Packs messages as a given system would and parses them back: real frames, no socket."""

    def __init__(self, sysid: int, compid: int = 1) -> None:
        self._enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._dec = mavlink.MAVLink(None)

    def __call__(self, msg: object) -> object:
        buf = msg.pack(self._enc)  # type: ignore[attr-defined]
        out = self._dec.parse_buffer(buf)
        assert out and len(out) == 1
        return out[0]


def _items(n: int) -> list[MissionItem]:
    return [
        MissionItem.from_wire(
            command=mavlink.MAV_CMD_NAV_WAYPOINT, frame=6, x=399929000 + i, y=1163964000, z_alt=2
        )
        for i in range(n)
    ]


def _req(v: _Wire, seq: int, mission_type: int = 0, legacy: bool = False) -> object:
    cls = (
        mavlink.MAVLink_mission_request_message
        if legacy
        else (mavlink.MAVLink_mission_request_int_message)
    )
    return v(cls(255, 190, seq, mission_type))


def _ack(v: _Wire, result: int = 0, mission_type: int = 0) -> object:
    return v(mavlink.MAVLink_mission_ack_message(255, 190, result, mission_type))


# ---- mission upload


def test_upload_happy_path_sends_count_then_each_requested_item_then_done() -> None:
    v = _Wire(3)
    up = MissionUpload(3, _items(3))
    (count,) = up.start(0.0)
    assert count.get_type() == "MISSION_COUNT" and count.count == 3 and count.target_system == 3
    for seq in range(3):
        (item,) = up.on_message(_req(v, seq), 0.1 * seq)
        assert item.get_type() == "MISSION_ITEM_INT"
        assert item.seq == seq and item.x == 399929000 + seq and item.mission_type == 0
        assert item.current == (1 if seq == 0 else 0)
    assert up.state is UploadState.SENDING
    assert up.on_message(_ack(v), 0.5) == []
    assert up.state is UploadState.DONE and up.outcome is not None and up.outcome.ok


def test_upload_answers_legacy_mission_request_with_item_int() -> None:
    v = _Wire(1)
    up = MissionUpload(1, _items(1))
    up.start(0.0)
    (item,) = up.on_message(_req(v, 0, legacy=True), 0.1)
    assert item.get_type() == "MISSION_ITEM_INT"


def test_upload_ignores_other_vehicle_other_mission_type_and_stale_messages() -> None:
    up = MissionUpload(2, _items(2))
    up.start(0.0)
    assert up.on_message(_req(_Wire(5), 0), 0.1) == []  # another sysid
    assert up.on_message(_req(_Wire(2), 0, mission_type=1), 0.1) == []  # fence, not mission
    assert up.on_message(_Wire(2)(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3)), 0.1) == []
    assert up.on_message(_req(_Wire(2), 7), 0.1) == []  # beyond the count
    assert up.state is UploadState.AWAIT_REQUEST


def test_upload_echoes_mission_type() -> None:
    v = _Wire(1)
    up = MissionUpload(1, _items(1), mission_type=mavlink.MAV_MISSION_TYPE_FENCE)
    (count,) = up.start(0.0)
    assert count.mission_type == 1
    (item,) = up.on_message(_req(v, 0, mission_type=1), 0.1)
    assert item.mission_type == 1
    up.on_message(_ack(v, mission_type=1), 0.2)
    assert up.outcome is not None and up.outcome.ok


def test_upload_resends_count_on_timeout_then_fails_after_retries() -> None:
    up = MissionUpload(1, _items(2), ack_timeout_s=1.5, max_retries=5)
    up.start(0.0)
    assert up.poll(1.4) == []
    sent = []
    t = 0.0
    for _ in range(5):
        t += 1.5
        out = up.poll(t)
        assert [m.get_type() for m in out] == ["MISSION_COUNT"]
        sent += out
    assert up.poll(t + 1.5) == []
    assert up.state is UploadState.FAILED and up.outcome is not None
    assert not up.outcome.ok and up.outcome.result is None
    assert "MISSION_COUNT" in up.outcome.reason and up.outcome.retries == 5


def test_upload_resends_last_item_when_next_request_is_lost_and_serves_rerequests() -> None:
    v = _Wire(1)
    up = MissionUpload(1, _items(3), item_timeout_s=0.25)
    up.start(0.0)
    up.on_message(_req(v, 0), 0.1)
    (again,) = up.poll(0.4)  # the request for 1 never came
    assert again.get_type() == "MISSION_ITEM_INT" and again.seq == 0
    (item0,) = up.on_message(_req(v, 0), 0.45)  # the vehicle re-requests 0: served again
    assert item0.seq == 0
    for seq in (1, 2):
        up.on_message(_req(v, seq), 0.5)
    up.on_message(_ack(v), 0.6)
    assert up.outcome is not None and up.outcome.ok and up.outcome.retries == 1


def test_upload_error_ack_fails_with_the_result_name() -> None:
    v = _Wire(4)
    up = MissionUpload(4, _items(2))
    up.start(0.0)
    up.on_message(_req(v, 0), 0.1)
    up.on_message(_ack(v, mavlink.MAV_MISSION_DENIED), 0.2)
    assert up.state is UploadState.FAILED and up.outcome is not None
    assert up.outcome.result == mavlink.MAV_MISSION_DENIED
    assert "MAV_MISSION_DENIED" in up.outcome.reason


def test_upload_premature_accept_is_not_success() -> None:
    v = _Wire(1)
    up = MissionUpload(1, _items(3))
    up.start(0.0)
    up.on_message(_req(v, 0), 0.1)
    up.on_message(_ack(v), 0.2)
    assert up.outcome is not None and not up.outcome.ok


def test_upload_of_zero_items_is_count_zero_then_ack() -> None:
    v = _Wire(1)
    up = MissionUpload(1, [])
    (count,) = up.start(0.0)
    assert count.count == 0
    up.on_message(_ack(v), 0.1)
    assert up.outcome is not None and up.outcome.ok


# ---- commands


def _cmd_ack(v: _Wire, command: int, result: int, progress: int = 0) -> object:
    return v(mavlink.MAVLink_command_ack_message(command, result, progress, 0, 255, 190))


def test_command_accepted_on_matching_ack_only() -> None:
    v = _Wire(2)
    tx = CommandTransaction(2, arm_command())
    (msg,) = tx.start(0.0)
    assert msg.get_type() == "COMMAND_LONG" and msg.command == 400 and msg.param1 == 1
    assert msg.confirmation == 0 and msg.target_system == 2 and msg.target_component == 1
    tx.on_message(_cmd_ack(_Wire(3), 400, 0), 0.1)  # another vehicle
    tx.on_message(_cmd_ack(v, 21, 0), 0.1)  # another command
    assert not tx.finished
    tx.on_message(_cmd_ack(v, 400, 0), 0.2)
    assert tx.outcome is not None and tx.outcome.ok and tx.outcome.attempts == 1


def test_command_retries_with_incremented_confirmation_then_times_out() -> None:
    tx = CommandTransaction(1, land_command(), timeout_s=1.0, max_attempts=3)
    (first,) = tx.start(0.0)
    assert first.command == mavlink.MAV_CMD_NAV_LAND and math.isnan(first.param7)
    (second,) = tx.poll(1.0)
    (third,) = tx.poll(2.0)
    assert (second.confirmation, third.confirmation) == (1, 2)
    assert tx.poll(3.0) == [] and tx.outcome is not None
    assert tx.outcome.result is None and "no COMMAND_ACK after 3" in tx.outcome.reason


def test_command_in_progress_stops_retries_until_final_result() -> None:
    v = _Wire(1)
    tx = CommandTransaction(1, CommandSpec(22), timeout_s=1.0, in_progress_timeout_s=30.0)
    tx.start(0.0)
    tx.on_message(_cmd_ack(v, 22, mavlink.MAV_RESULT_IN_PROGRESS, 10), 0.5)
    assert tx.poll(5.0) == [] and not tx.finished
    tx.on_message(_cmd_ack(v, 22, mavlink.MAV_RESULT_ACCEPTED), 6.0)
    assert tx.outcome is not None and tx.outcome.ok


def test_command_refusal_is_reported_by_name() -> None:
    v = _Wire(1)
    tx = CommandTransaction(1, set_mode_command("rtl"))
    (msg,) = tx.start(0.0)
    assert (msg.command, msg.param1, msg.param2, msg.param3) == (176, 1, 4, 5)
    tx.on_message(_cmd_ack(v, 176, mavlink.MAV_RESULT_DENIED), 0.1)
    assert tx.outcome is not None and not tx.outcome.ok
    assert tx.outcome.reason == "MAV_CMD_DO_SET_MODE: MAV_RESULT_DENIED"


def test_px4_mode_encoding_matches_reference_table() -> None:
    assert px4_custom_mode(4, 4) == 67371008
    assert px4_custom_mode(4, 5) == 84148224
    assert px4_custom_mode(4, 6) == 100925440
    assert px4_custom_mode(4, 3) == 50593792
    assert px4_mode_name(67371008) == "mission"
    assert px4_mode_name(65536) == "manual"
    assert px4_mode_name(12345).startswith("unknown")
    for mode, (main, sub) in [("mission", (4, 4)), ("hold", (4, 3)), ("land", (4, 6))]:
        spec = set_mode_command(mode)
        assert spec.params[1:3] == (main, sub)


# ---- telemetry


def test_telemetry_cache_tracks_each_vehicle_from_its_broadcasts() -> None:
    cache = TelemetryCache()
    v1, v2, gcs = _Wire(1), _Wire(2), _Wire(255, 190)
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 1 | 128, px4_custom_mode(4, 4), 4, 3)
    cache.on_message(v1(hb), 1.0)
    cache.on_message(v2(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3)), 1.0)
    cache.on_message(gcs(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)), 1.0)
    assert sorted(cache.vehicles) == [1, 2]
    v = cache.vehicles[1]
    assert v.armed and v.mode == "mission" and v.last_heartbeat_s == 1.0
    cache.on_message(
        v1(mavlink.MAVLink_battery_status_message(0, 0, 0, 0, [65535] * 10, -1, -1, -1, 73)), 2.0
    )
    cache.on_message(v1(mavlink.MAVLink_extended_sys_state_message(0, 2)), 2.0)
    cache.on_message(
        v1(mavlink.MAVLink_local_position_ned_message(0, 3.0, 4.0, -1.5, 0, 0, 0)), 2.0
    )
    cache.on_message(v1(mavlink.MAVLink_mission_current_message(2, 5)), 2.0)
    cache.on_message(v1(mavlink.MAVLink_mission_item_reached_message(1)), 2.0)
    cache.on_message(v1(mavlink.MAVLink_statustext_message(4, b"Tello link lost")), 2.0)
    cache.on_message(v1(_sys_status(healthy=SENSORS & ~AIRCRAFT_SENSORS)), 2.0)
    assert v.battery_pct == 73 and v.landed_state == "in_air"
    assert (v.east_m, v.north_m, v.up_m) == (4.0, 3.0, 1.5)
    assert v.mission_seq == 2 and v.mission_total == 5 and v.reached == [1]
    assert v.last_text == "Tello link lost" and v.link_lost
    assert cache.vehicles[2].battery_pct is None


def _sys_status(healthy: int, present: int = SENSORS) -> object:
    return mavlink.MAVLink_sys_status_message(present, present, healthy, 0, 0, -1, 80,
                                              0, 0, 0, 0, 0, 0)  # fmt: skip


def test_link_loss_is_read_from_the_health_bits_not_from_text() -> None:
    """A vehicle is lost to its aircraft when SYS_STATUS says its IMU is unhealthy; the
    bridge's "GCS link lost" text (its own failsafe) says nothing about the aircraft."""
    cache = TelemetryCache()
    v1 = _Wire(1)
    cache.on_message(v1(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 4, 3)), 1.0)
    v = cache.vehicles[1]
    cache.on_message(v1(mavlink.MAVLink_statustext_message(2, b"GCS link lost: holding")), 1.5)
    assert not v.link_lost
    cache.on_message(v1(_sys_status(healthy=SENSORS & ~AIRCRAFT_SENSORS)), 2.0)
    assert v.link_lost
    cache.on_message(v1(_sys_status(healthy=SENSORS)), 3.0)
    assert not v.link_lost
    # Sensors a vehicle does not have (or has switched off) cannot be unhealthy.
    cache.on_message(v1(_sys_status(healthy=0, present=mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)), 4.0)
    assert not v.link_lost


# ---- the I/O edge against a pymavlink vehicle on loopback


class _TinyVehicle:
    """A pymavlink vehicle (sysid 1) that heartbeats and answers a mission upload and arm."""

    def __init__(self, gcs_port: int, sysid: int = 1) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{gcs_port}", source_system=sysid, source_component=1
        )
        self.items: list[Any] = []
        self.count = -1
        self.commands: list[tuple[int, int]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> _TinyVehicle:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.conn.close()

    def _run(self) -> None:
        mav = self.conn.mav
        beat = 0
        while not self._stop.is_set():
            if beat % 10 == 0:
                mav.heartbeat_send(2, 12, 1, px4_custom_mode(4, 3), 3)
            beat += 1
            m = self.conn.recv_match(blocking=True, timeout=0.02)
            if m is None:
                continue
            t = m.get_type()
            if t == "MISSION_COUNT":
                self.count, self.items = m.count, []
                mav.mission_request_int_send(255, 190, 0, m.mission_type)
            elif t == "MISSION_ITEM_INT" and m.seq == len(self.items):
                self.items.append(m)
                if len(self.items) < self.count:
                    mav.mission_request_int_send(255, 190, len(self.items), m.mission_type)
                else:
                    mav.mission_ack_send(255, 190, 0, m.mission_type)
            elif t == "COMMAND_LONG":
                self.commands.append((m.command, m.confirmation))
                if m.command == 400:
                    mav.command_ack_send(400, 0, 0, 0, 255, 190)
                # NAV_LAND is never answered: the station must retry and give up.


def test_gcs_link_discovers_uploads_and_commands_over_udp(tmp_path) -> None:
    clock = sim_clock(10.0)
    tlog = tmp_path / "run.tlog"
    with GcsLink("udpin:127.0.0.1:0", clock, tlog_path=tlog, min_wall_timeout_s=0.2) as link:
        port = link.local_port
        assert port
        with _TinyVehicle(port) as vehicle:
            assert link.wait_vehicles(1, timeout_s=60) == [1]
            outcome = link.upload_mission(1, _items(4)).result(timeout=30)
            assert outcome.ok, outcome.reason
            assert [it.seq for it in vehicle.items] == [0, 1, 2, 3]
            assert vehicle.items[2].x == 399929002
            assert link.command(1, arm_command()).result(timeout=30).ok
            lost = link.command(1, land_command()).result(timeout=60)
            assert lost.result is None and lost.attempts == 4
            assert [c for c in vehicle.commands if c[0] == 21] == [(21, i) for i in range(4)]
            assert link.vehicle(1).mode == "hold"  # type: ignore[union-attr]
    # The .tlog reads back with pymavlink as mavlogdump does, in both directions.
    log = mavutil.mavlink_connection(str(tlog))
    kinds = set()
    while (m := log.recv_match()) is not None:
        kinds.add(m.get_type())
    log.close()
    assert {"HEARTBEAT", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK", "COMMAND_ACK"} <= kinds


def test_planner_mission_items_go_on_the_wire_in_degE7() -> None:
    from planner.build import build_plan
    from planner.mission import mission_items
    from planner.scenario import parse_scenario

    scene = {"users": [{"id": "u", "x": 3.0, "y": 4.0, "level": 1, "duration_s": 30}]}
    plan = build_plan(parse_scenario(scene))
    items = mission_items(plan, plan.uavs[0], 0)
    up = MissionUpload(1, items)
    up.start(0.0)
    v = _Wire(1)
    sent = [up.on_message(_req(v, seq), 0.1)[0] for seq in range(len(items))]
    for item, msg in zip(items, sent, strict=True):
        assert msg.command == item.command and msg.frame == item.frame
        if item.frame == 3:  # global relative: degrees × 1e7, as QGC and MAVProxy send them
            assert msg.x == round(item.x_lat * 1e7) and msg.y == round(item.y_lon * 1e7)
            assert abs(msg.z - item.z_alt) < 1e-6
        assert item.wire_xy == (msg.x, msg.y)
    from planner.mission import SortieSeq

    loiter = sent[SortieSeq.LOITER]  # the lighting hover (the one before it is the hold)
    assert loiter.command == mavlink.MAV_CMD_NAV_LOITER_TIME and loiter.param1 == 30.0


def test_param_set_waits_for_the_echo_and_retries() -> None:
    from bridge import param_codec
    from gcs.link.param_set import ParamSetTransaction

    v = _Wire(2)
    tx = ParamSetTransaction(2, "BAT_RESERVE_PCT", 20, param_type=6, timeout_s=1.0)
    (msg,) = tx.start(0.0)
    assert msg.get_type() == "PARAM_SET" and msg.param_id == "BAT_RESERVE_PCT"
    assert msg.param_value == param_codec.encode(20, 6) != 20.0  # an INT32 travels bytewise
    (again,) = tx.poll(1.0)
    assert again.get_type() == "PARAM_SET" and tx.attempts == 2
    other = v(mavlink.MAVLink_param_value_message(b"MIS_TAKEOFF_ALT", 1.2, 9, 12, 1))
    tx.on_message(other, 1.1)
    assert not tx.finished
    wire = param_codec.encode(20, 6)
    echo = mavlink.MAVLink_param_value_message(b"BAT_RESERVE_PCT", wire, 6, 12, 4)
    tx.on_message(v(echo), 1.2)
    assert tx.finished and tx.result == 20.0


def test_gcs_link_over_tcp_to_the_bridge(loopback: LoopbackBlock) -> None:
    from gcs.sitl.embedded import EmbeddedStack

    with (
        EmbeddedStack(1, speed=20.0, first_ip=loopback.ip(11), link="tcp") as stack,
        GcsLink(stack.gcs_url, stack.clock) as link,
    ):
        assert stack.gcs_url.startswith("tcp:")
        assert link.wait_vehicles(1, timeout_s=60) == [1]
        hover = MissionItem(command=mavlink.MAV_CMD_NAV_LOITER_UNLIM, frame=3, z_alt=1.0)
        assert link.upload_mission(1, [hover]).result(timeout=30).ok
        assert link.wait_for(lambda: link.telemetry.vehicles[1].battery_pct is not None, 60)


def test_an_io_thread_that_dies_settles_waiters_and_its_error_reaches_close(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The link's thread belongs to a ThreadGroup: a failure in it wakes everyone waiting on
    a transaction (instead of hanging the run) and is raised by close(), not lost."""
    from gcs.link.command_tx import rtl_command

    link = GcsLink("udpin:127.0.0.1:0", sim_clock(20.0))
    assert not any(t.name.startswith("gcs-link") for t in threading.enumerate())  # not yet
    fut = link.command(1, rtl_command())  # a vehicle that will never answer
    boom = RuntimeError("parser exploded")

    def explode(msg: Any, now: float) -> None:
        raise boom

    monkeypatch.setattr(link, "_handle", explode)
    link.start()
    outcome = fut.result(timeout=10)  # settled, not left waiting
    assert not outcome.ok
    with pytest.raises(RuntimeError, match="parser exploded"):
        link.close()
    link.close()  # idempotent: closed once, raised once
