"""Signing as the issue #19 attacker tried it, on loopback: cross-link replay, a forged
future timestamp against the station's own stream, and a kill -9 followed by a restart."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from bridge.mavlink_dialect import mavlink as m
from bridge.server import Bridge
from bridge.signing import MINUTE_UNITS, UNITS_PER_S, SigningKey, SigningState, now_units
from planner.clock import sim_clock
from tests import rig
from tests.bridge_helpers import Gcs
from tests.loopback import LoopbackBlock

pytestmark = pytest.mark.loopback

PASS = b"correct horse battery staple"
KEY = hashlib.sha256(PASS).digest()
LINK_ID = 7  # the station's signing link id, fixed so the forger can name its stream


@pytest.fixture
def sitl(loopback: LoopbackBlock):
    clock = sim_clock(20.0)
    with rig.sitl(clock, loopback.ip(11)) as (tp, swarm):
        yield clock, tp, swarm


def bridge_for(sitl, urls, key_file: Path) -> Bridge:
    clock, tp, swarm = sitl
    return rig.bridge_over(clock, tp, swarm, urls, signing_key=str(key_file))


def key_file_in(folder: Path) -> Path:
    path = folder / "bridge.key"
    path.write_bytes(PASS + b"\n")
    return path


def signed_frame(gcs: Gcs, speed: float) -> bytes:
    """A signed DO_CHANGE_SPEED as the station would send it (packed by pymavlink)."""
    msg = m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_CHANGE_SPEED, 0, 1, speed, -1,
                                         0, 0, 0, 0)  # fmt: skip
    return msg.pack(gcs.conn.mav)


def answered(gcs: Gcs, timeout_s: float = 1.5) -> bool:
    try:
        gcs.wait("COMMAND_ACK", lambda a: a.command == m.MAV_CMD_DO_CHANGE_SPEED, 1, timeout_s)
    except AssertionError:
        return False
    return True


def stamp_of(frame: bytes) -> int:
    return int.from_bytes(frame[-12:-6], "little")


def test_a_frame_captured_on_one_link_is_refused_on_another(sitl, tmp_path: Path) -> None:
    with (
        Gcs() as station,
        Gcs() as attacker,
        bridge_for(sitl, [station.url_for_bridge, attacker.url_for_bridge],
                   key_file_in(tmp_path)) as bridge,
    ):  # fmt: skip
        station.conn.setup_signing(KEY, sign_outgoing=True, link_id=LINK_ID)
        station.wait("HEARTBEAT", sysid=1)
        attacker.wait("HEARTBEAT", sysid=1)
        for i in range(3):
            frame = signed_frame(station, 0.5 + 0.1 * i)
            station.drain()
            station.conn.write(frame)
            assert answered(station, 10)
            attacker.drain()
            before = bridge.signing_rejects
            attacker.conn.port.sendto(frame, station_address(bridge, 1))
            assert not answered(attacker), "a replay into the other link was obeyed"
            assert bridge.signing_rejects > before
        assert bridge.errors == 0, bridge.last_error


def station_address(bridge: Bridge, index: int) -> tuple[str, int]:
    """Where the bridge's ``udpout`` link ``index`` listens for replies (its own socket)."""
    return bridge.links[index].conn.port.getsockname()[:2]


def test_a_forged_future_timestamp_cannot_lock_the_station_out(sitl, tmp_path: Path) -> None:
    key_file = key_file_in(tmp_path)
    with Gcs() as station, bridge_for(sitl, [station.url_for_bridge], key_file) as bridge:
        station.conn.setup_signing(KEY, sign_outgoing=True, link_id=LINK_ID)
        station.wait("HEARTBEAT", sysid=1)
        station.drain()
        station.conn.write(signed_frame(station, 0.5))
        assert answered(station, 10)
        # The forger: the station's stream (link id, 255/190), a wrong key (so a garbage
        # signature) and a timestamp one hour ahead.
        forger = m.MAVLink(None, srcSystem=255, srcComponent=190)
        forger.signing.secret_key = hashlib.sha256(b"not the key").digest()
        forger.signing.sign_outgoing = True
        forger.signing.link_id = LINK_ID
        forger.signing.timestamp = now_units() + 3600 * UNITS_PER_S
        forged = m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 3.0, -1,
                                                0, 0, 0, 0).pack(forger)  # fmt: skip
        before = bridge.signing_rejects
        station.conn.write(forged)
        assert not answered(station)
        assert bridge.signing_rejects > before
        # The forged frame advanced nothing: not the reservation on disk...
        stored = int(key_file.with_name("bridge.key.timestamp").read_text())
        assert stored < forger.signing.timestamp - 3000 * UNITS_PER_S
        for speed in (0.6, 0.7, 0.8):  # the real station is still obeyed
            station.drain()
            station.conn.write(signed_frame(station, speed))
            assert answered(station, 10), "the station was locked out by a forged frame"


def test_after_a_kill_and_restart_old_frames_are_refused(sitl, tmp_path: Path) -> None:
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir()
    key_file = key_file_in(first)
    frames = []
    with Gcs() as station, bridge_for(sitl, [station.url_for_bridge], key_file):
        station.conn.setup_signing(KEY, sign_outgoing=True, link_id=LINK_ID)
        station.wait("HEARTBEAT", sysid=1)
        for speed in (0.5, 0.6):
            frames.append(signed_frame(station, speed))
            station.drain()
            station.conn.write(frames[-1])
            assert answered(station, 10)
        # Write-ahead: what is on disk already covers every frame accepted. Copy the folder
        # as a kill -9 would leave it, before the bridge gets any chance to close.
        stored = int(key_file.with_name("bridge.key.timestamp").read_text())
        assert stored >= max(stamp_of(f) for f in frames)
        shutil.copytree(first, second)
    with Gcs() as station, bridge_for(sitl, [station.url_for_bridge], second / "bridge.key"
                                      ) as bridge:  # fmt: skip
        station.wait("HEARTBEAT", sysid=1)
        for frame in frames:
            station.drain()
            station.conn.write(frame)
            assert not answered(station), "a frame from before the restart was obeyed"
        assert bridge.signing_rejects >= len(frames)
        # A legitimate station recovers: it hears the bridge's signed heartbeat, adopts its
        # timestamp (as MAVLink implementations do) and is obeyed.
        station.conn.setup_signing(KEY, sign_outgoing=True, link_id=LINK_ID)
        station.wait("HEARTBEAT", sysid=1)
        station.drain()
        station.conn.write(signed_frame(station, 0.9))
        assert answered(station, 10)


class FakeClock:
    def __init__(self, units: int) -> None:
        self.units = units

    def __call__(self) -> int:
        return self.units


def test_signing_state_reserves_before_use_and_restarts_past_the_reservation(
    tmp_path: Path,
) -> None:
    key = SigningKey(KEY, tmp_path / "k.timestamp")
    clock = FakeClock(1_000 * UNITS_PER_S)
    state = SigningState(key, clock_units=clock)
    assert key.stored_timestamp() >= state.local
    state.accept((0, 255, 190), clock.units + 50 * UNITS_PER_S)  # a station running ahead
    assert key.stored_timestamp() >= clock.units + 50 * UNITS_PER_S
    stamp = state.outgoing(0)
    assert stamp <= key.stored_timestamp()
    before = key.stored_timestamp()
    restarted = SigningState(key, clock_units=clock)
    # Every timestamp usable before is more than a minute behind the restarted clock.
    assert restarted.local > before + MINUTE_UNITS
    assert key.stored_timestamp() >= restarted.local
