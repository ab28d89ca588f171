"""Links other than plain UDP: serial over a pseudo-terminal, TCP, signing, and garbage input."""

from __future__ import annotations

import os
import random
import select
import socket
import time
import tty
from pathlib import Path

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.server import Bridge
from planner.clock import sim_clock
from tests import rig
from tests.bridge_helpers import Gcs, raw_item
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback


@pytest.fixture
def sitl(loopback: LoopbackBlock):
    clock = sim_clock(20.0)
    with rig.sitl(clock, loopback.ip(11), n=2) as (tp, swarm):
        yield clock, tp, swarm


def bridge_for(sitl, urls, **kw) -> Bridge:
    clock, tp, swarm = sitl
    return rig.bridge_over(clock, tp, swarm, urls, **kw)


class PtyGcs:
    """A pymavlink MAVLink object on the master side of a pty (the bridge has the slave)."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.mav = m.MAVLink(self, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True

    def write(self, buf: bytes) -> None:
        os.write(self.fd, buf)

    def wait(self, kind: str, pred=None, sysid: int | None = None, timeout_s: float = 10.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            ready, _, _ = select.select([self.fd], [], [], 0.2)
            if not ready:
                continue
            for msg in self.mav.parse_buffer(os.read(self.fd, 4096)) or []:
                if msg.get_type() != kind or (sysid and msg.get_srcSystem() != sysid):
                    continue
                if pred is None or pred(msg):
                    return msg
        raise AssertionError(f"no {kind} from {sysid} on the pty within {timeout_s} s")


def test_serial_link_over_a_pty_sees_vehicles_and_takes_a_mission(sitl) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line discipline: a byte pipe like a radio
    try:
        with bridge_for(sitl, [f"{os.ttyname(slave)},57600"]) as bridge:
            gcs = PtyGcs(master)
            for sysid in (1, 2):
                hb = gcs.wait("HEARTBEAT", sysid=sysid)
                assert hb.autopilot == m.MAV_AUTOPILOT_PX4
            items = [raw_item(0, m.MAV_CMD_NAV_TAKEOFF, alt=1.2),
                     raw_item(1, m.MAV_CMD_NAV_LAND, frame=m.MAV_FRAME_MISSION)]  # fmt: skip
            gcs.mav.mission_count_send(2, 1, len(items), 0)
            while True:
                req = gcs.wait("MISSION_REQUEST_INT", sysid=2)
                it = items[req.seq]
                gcs.mav.mission_item_int_send(
                    2, 1, req.seq, it.frame, it.command, it.current, 1, 0, 0, 0, it.param4,
                    it.x, it.y, it.z, 0)  # fmt: skip
                if req.seq == len(items) - 1:
                    break
            assert gcs.wait("MISSION_ACK", sysid=2).type == m.MAV_MISSION_ACCEPTED
            with bridge.lock:
                assert [s.command for s in bridge.vehicle(2).mission.steps] == [22, 21]
            assert bridge.errors == 0, bridge.last_error
    finally:
        os.close(master)
        os.close(slave)


def test_a_full_serial_port_drops_frames_and_never_blocks_the_loop(sitl) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        with Gcs() as gcs, bridge_for(sitl, [f"{os.ttyname(slave)},57600", gcs.url_for_bridge]
                                      ) as bridge:  # fmt: skip
            # Nobody reads the pty: its buffer fills within a second or two.
            assert bridge.wait_for(lambda b: b.links[0].dropped > 0, 20)
            gcs.drain()
            for _ in range(3):
                gcs.wait("HEARTBEAT", sysid=1, timeout_s=5)  # the UDP link is still served
            ack = gcs.command(1, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_HOME_POSITION)
            assert ack.result == m.MAV_RESULT_ACCEPTED
    finally:
        os.close(master)
        os.close(slave)


def test_tcp_link(sitl) -> None:
    with bridge_for(sitl, ["tcpin:127.0.0.1:0"]) as bridge:
        address = bridge.links[0].address
        assert address is not None
        host, port = address
        with Gcs(f"tcp:{host}:{port}") as gcs:
            gcs.heartbeat()
            gcs.wait("HEARTBEAT", sysid=2)
            ack = gcs.command(2, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert ack.result == m.MAV_RESULT_ACCEPTED


def test_signing_accepts_signed_refuses_unsigned_and_replayed(sitl, tmp_path: Path) -> None:
    key_file = tmp_path / "bridge.key"
    key_file.write_text("correct horse battery staple\n")  # a passphrase: key = SHA-256
    import hashlib

    key = hashlib.sha256(b"correct horse battery staple").digest()
    with (
        Gcs() as signed,
        Gcs() as unsigned,
        bridge_for(sitl, [signed.url_for_bridge, unsigned.url_for_bridge],
                   signing_key=str(key_file)) as bridge,
    ):  # fmt: skip
        signed.conn.setup_signing(key, sign_outgoing=True)
        hb = signed.wait("HEARTBEAT", sysid=1)
        assert hb.get_signed()  # what the bridge sends is signed
        # Signed: accepted and answered.
        ack = signed.command(1, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack.result == m.MAV_RESULT_ACCEPTED
        # Unsigned: refused (no answer) and counted.
        before = bridge.signing_rejects
        unsigned.wait("HEARTBEAT", sysid=1)
        unsigned.drain()
        unsigned.mav.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0)
        with pytest.raises(AssertionError):
            unsigned.wait("COMMAND_ACK", sysid=1, timeout_s=1.5)
        assert bridge.signing_rejects > before
        assert signed.said(1, "Signing: refused")  # told to the GCS that can read it
        # Replayed: the same signed frame twice; only the first is answered.
        msg = m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 0.6, -1,
                                             0, 0, 0, 0)  # fmt: skip
        frame = msg.pack(signed.conn.mav)
        signed.drain()
        before = bridge.signing_rejects
        signed.conn.write(frame)
        ok = signed.wait("COMMAND_ACK", lambda a: a.command == m.MAV_CMD_DO_CHANGE_SPEED, 1)
        assert ok.result == m.MAV_RESULT_ACCEPTED
        signed.conn.write(frame)
        with pytest.raises(AssertionError):
            signed.wait("COMMAND_ACK", lambda a: a.command == m.MAV_CMD_DO_CHANGE_SPEED, 1, 1.5)
        assert bridge.signing_rejects > before
        assert bridge.errors == 0, bridge.last_error
    stamp = int((tmp_path / "bridge.key.timestamp").read_text())
    assert stamp > 0


def test_random_truncated_and_bad_crc_frames_do_not_stop_service(sitl) -> None:
    with bridge_for(sitl, ["udpin:127.0.0.1:0"]) as bridge, Gcs() as gcs:
        address = bridge.links[0].address
        assert address is not None
        host, port = address
        enc = m.MAVLink(None, srcSystem=255, srcComponent=190)
        good = m.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1).pack(enc)
        gcs.conn.port.sendto(good, (host, port))  # the GCS is a peer of the udpin link
        gcs.wait("HEARTBEAT", sysid=1)
        rng = random.Random(5)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            for i in range(3000):
                kind = i % 3
                if kind == 0:
                    data = rng.randbytes(rng.randint(1, 300))
                elif kind == 1:
                    data = good[: rng.randint(1, len(good) - 1)]  # truncated
                else:
                    bad = bytearray(good)
                    bad[rng.randrange(10, len(bad))] ^= 0xFF  # corrupt payload or CRC
                    data = bytes(bad)
                if rng.random() < 0.3:
                    data = bytes([0xFD]) + data  # looks like a frame start
                s.sendto(data, (host, port))
        # Service goes on: heartbeats from both vehicles, and a request is answered (it is
        # re-sent: the flood may have filled the socket buffer and dropped it).
        gcs.drain()
        for sysid in (1, 2):
            gcs.wait("HEARTBEAT", sysid=sysid)
        for _ in range(5):
            gcs.conn.port.sendto(good, (host, port))
            try:
                pv = gcs.wait("PARAM_VALUE", lambda p: p.param_id == "MIS_TAKEOFF_ALT", 1, 2.0)
                break
            except AssertionError:
                continue
        assert pv.param_value == pytest.approx(1.2)
        # A header announcing 255 bytes, then one good request: answered, not swallowed.
        gcs.conn.port.sendto(bytes([0xFD, 0xFF, 0, 0, 7, 1, 1, 0, 0, 0]), (host, port))
        gcs.conn.port.sendto(good, (host, port))
        gcs.wait("PARAM_VALUE", lambda p: p.param_id == "MIS_TAKEOFF_ALT", 1, 5.0)
        assert bridge.links[0].bad_frames > 100
        assert bridge.errors == 0, bridge.last_error
