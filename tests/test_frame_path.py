"""The bridge's frame path gives the bytes of the long way round (docs/simulation.md#cost).

:meth:`bridge.mavlink_link.Link.send` packs with pymavlink's own ``pack`` and writes without
``MAVLink.send``; :meth:`bridge.vehicle.Vehicle._telemetry` sends a heartbeat built again only
when what it says changed, and its other untimed streams (:class:`bridge.telemetry.Untimed`)
the last message again while the fields it carries are the same. Each test compares the
frames with what a fresh message sent through pymavlink gives, sequence numbers and CRCs
included.
"""

from __future__ import annotations

from typing import Any

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.mavlink_link import Link
from bridge.telemetry import DEFAULT_RATES_HZ, SENSORS, Snapshot, Untimed, build, heartbeat
from bridge.vehicle import Mode, Vehicle
from gcs.sitl.lockstep_edges import EndpointConn
from planner.geo import Origin
from sim.lockstep.network import DatagramNetwork

pytestmark = pytest.mark.core

HOME = Origin(39.9929, 116.3964, 45.0)
PEER = ("127.0.0.1", 14550)


class _Sink:
    """What pymavlink's encoder writes to: the frames, kept."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.frames.append(bytes(buf))


def _link() -> tuple[Link, DatagramNetwork]:
    net = DatagramNetwork(lambda: 0.0)
    ours = net.bind(("127.0.0.1", 0))
    net.bind(PEER)
    return Link(f"lockstep:{PEER[0]}:{PEER[1]}", [7], conn=EndpointConn(ours, PEER)), net


def _landed(net: DatagramNetwork) -> list[bytes]:
    net.deliver_due(0.0)
    inbox = net._bound[PEER].inbox
    return [data for data, _ in inbox]


def test_frames_are_pymavlinks_own_through_a_sequence_wrap() -> None:
    link, net = _link()
    sink = _Sink()
    reference = m.MAVLink(sink, srcSystem=7, srcComponent=1)
    msgs = [
        heartbeat(i % 2 == 0, int(Mode.HOLD), m.MAV_STATE_STANDBY) if i % 3 else
        m.MAVLink_extended_sys_state_message(0, 1 + i % 4)
        for i in range(300)  # past 255: the sequence wraps as pymavlink's does
    ]  # fmt: skip
    for msg in msgs:
        link.send(7, msg)
        reference.send(msg)
    assert _landed(net) == sink.frames
    assert link.encoders[7].seq == reference.seq == 300 % 256


def test_a_failed_write_uses_no_sequence_number() -> None:
    link, net = _link()
    sink = _Sink()
    reference = m.MAVLink(sink, srcSystem=7, srcComponent=1)
    refused = [False]
    writer = link._write

    def flaky(buf: bytes) -> None:  # a udpout peer not listening yet: ECONNREFUSED once
        if not refused[0]:
            refused[0] = True
            raise ConnectionRefusedError
        writer(buf)

    link._write = flaky
    msg = heartbeat(False, int(Mode.HOLD), m.MAV_STATE_STANDBY)
    for _ in range(3):
        link.send(7, msg)
    for _ in range(2):
        reference.send(msg)
    assert _landed(net) == sink.frames  # sequence 0 and 1: the refused frame took none


def test_a_reused_heartbeat_says_each_change_at_once() -> None:
    v = Vehicle(1, HOME, clock_speed=1.0)

    def fresh() -> tuple[int, int, int, int]:
        (out,) = v._telemetry(["HEARTBEAT"], 1.0)
        hb = out.msg
        return hb.base_mode, hb.custom_mode, hb.system_status, hb.type

    def long_way() -> tuple[int, int, int, int]:
        hb = heartbeat(v.armed, int(v.mode), v._system_status())
        return hb.base_mode, hb.custom_mode, hb.system_status, hb.type

    seen = [fresh()]
    assert seen[-1] == long_way()
    first = v._telemetry(["HEARTBEAT"], 2.0)[0]
    assert v._telemetry(["HEARTBEAT"], 3.0)[0] is first  # nothing changed: the same message
    v.armed = True  # each field the heartbeat carries, changed in turn
    seen.append(fresh())
    v.mode = Mode.MISSION
    seen.append(fresh())
    v._link_ok = not v._link_ok
    seen.append(fresh())
    v.armed = False
    seen.append(fresh())
    assert seen[-1] == long_way()
    assert len(set(seen)) == len(seen)  # every change went out in the next heartbeat


def _snapshot(**changed: Any) -> Snapshot:
    base = Snapshot(
        sysid=1, boot_s=0.0, armed=False, custom_mode=int(Mode.HOLD),
        system_status=m.MAV_STATE_STANDBY, landed_state=m.MAV_LANDED_STATE_ON_GROUND,
        east_m=0.0, north_m=0.0, up_m=0.0, vel_enu_mps=(0.0, 0.0, 0.0), yaw_deg=0.0,
        pitch_deg=0.0, roll_deg=0.0, battery_pct=80.0, reserve_pct=20.0, healthy=SENSORS,
        home_lat_deg=HOME.lat_deg, home_lon_deg=HOME.lon_deg, home_alt_m=HOME.alt_m,
        lat_deg=HOME.lat_deg, lon_deg=HOME.lon_deg, mission_seq=0, mission_total=0,
        mission_state=m.MISSION_STATE_NO_MISSION, uid=1,
    )  # fmt: skip
    return base._replace(**changed)


def test_untimed_streams_are_the_messages_build_gives() -> None:
    untimed = Untimed()
    snaps = [  # each field an untimed message carries, changed in turn, and back
        _snapshot(),
        _snapshot(up_m=1.5, yaw_deg=90.0),  # none of theirs: the same messages again
        _snapshot(armed=True),
        _snapshot(armed=True, custom_mode=int(Mode.MISSION)),
        _snapshot(system_status=m.MAV_STATE_ACTIVE),
        _snapshot(landed_state=m.MAV_LANDED_STATE_IN_AIR),
        _snapshot(mission_seq=2, mission_total=5, mission_state=m.MISSION_STATE_ACTIVE),
        _snapshot(mission_total=5),
        _snapshot(healthy=0),
        _snapshot(battery_pct=None),
        _snapshot(battery_pct=79.4),
        _snapshot(),
    ]
    names = [*DEFAULT_RATES_HZ, "AUTOPILOT_VERSION"]
    sink = _Sink()
    encoder = m.MAVLink(sink, srcSystem=1, srcComponent=1)
    reused = 0
    for t, snap in enumerate(snaps):
        for name in names:
            got, want = untimed.build(name, snap, float(t)), build(name, snap, float(t))
            reused += got is untimed.build(name, snap, float(t))
            assert type(got) is type(want)
            assert got.to_dict() == want.to_dict(), (t, name)
            seq = encoder.seq
            got_bytes = got.pack(encoder)
            encoder.seq = seq
            assert got_bytes == want.pack(encoder), (t, name)
            encoder.seq = (seq + 1) % 256
    assert reused == 4 * len(snaps)  # the four untimed streams, each asked again as it was
