"""A ground station's STATUSTEXT reaches every other ground station linked to the bridge
(bridge/gcs_text.py; docs/mavlink-vehicle.md#ground-station-texts)."""

from __future__ import annotations

import pytest

from bridge.gcs_text import MAX_OPEN_TEXTS, GcsText, TextAssembly
from bridge.mavlink_dialect import mavlink as m
from bridge.mavlink_dialect import statustext_chunks
from bridge.server import Bridge, BridgeConfig
from bridge.transport import TelloTransport
from gcs.link.mavlink_gcs import GcsLink
from gcs.run.dispatch_events import FleetShort
from planner.clock import sim_clock
from sim.swarm import Swarm, SwarmConfig
from tests.bridge_helpers import Gcs
from tests.loopback import LoopbackBlock

W = m.MAV_SEVERITY_WARNING

# The chunk assembly tests are core (marked each); the station-to-station one runs on loopback.
pytestmark = pytest.mark.loopback


def _feed(
    asm: TextAssembly, text: str, text_id: int, order: list[int] | None = None
) -> list[GcsText | None]:
    chunks = statustext_chunks(W, text, text_id)
    out: list[GcsText | None] = []
    for k in order or range(len(chunks)):
        c = chunks[k]
        out.append(asm.feed(0, 255, 190, c.severity, c.text, c.id, c.chunk_seq))
    return out


def _text(got: GcsText | None) -> str | None:
    return None if got is None else got.text


@pytest.mark.core
def test_chunks_are_joined_once_whole_in_any_order_per_sender() -> None:
    asm = TextAssembly()
    text = "x" * 49 + "y" * 50 + "tail"
    got = _feed(asm, text, 7, order=[2, 0, 1])
    assert got[:2] == [None, None] and _text(got[2]) == text
    assert _text(_feed(asm, "short", 0)[0]) == "short"
    exact = "z" * 100  # a multiple of 50: an empty last chunk ends it
    assert _text(_feed(asm, exact, 8)[-1]) == exact
    # two senders with the same id do not mix
    a = statustext_chunks(W, "a" * 60, 3)
    b = statustext_chunks(W, "b" * 60, 3)
    assert asm.feed(0, 255, 190, W, a[0].text, 3, 0) is None
    assert asm.feed(0, 245, 190, W, b[0].text, 3, 0) is None
    assert _text(asm.feed(0, 255, 190, W, a[1].text, 3, 1)) == "a" * 60
    assert _text(asm.feed(0, 245, 190, W, b[1].text, 3, 1)) == "b" * 60


@pytest.mark.core
def test_texts_whose_end_is_lost_are_not_kept_for_ever() -> None:
    asm = TextAssembly()
    for k in range(1, 3 * MAX_OPEN_TEXTS):
        asm.feed(0, 255, 190, W, "q" * 50, k, 0)  # never ended
    assert len(asm._open) == MAX_OPEN_TEXTS


def test_the_station_fleet_short_text_reaches_a_pymavlink_station_on_another_link(
    loopback: LoopbackBlock,
) -> None:
    clock = sim_clock(20.0)
    event = FleetShort(duties="S1#3,S2#3,S3#2", stations="S1,S2,S3", short_s=412.5,
                       free_vehicles=1)  # fmt: skip
    with (
        Gcs() as watcher,
        TelloTransport(local_ip="127.0.0.1", command_port=0, state_port=0, clock=clock) as tp,
        Swarm.start(
            SwarmConfig(n=2, first_ip=loopback.ip(11), port=0, state_port=tp.state_port),
            clock=clock,
        ) as swarm,  # fmt: skip
    ):
        cfg = BridgeConfig(
            tellos=[d.address for d in swarm.drones],
            mavlink_urls=["udpin:127.0.0.1:0", watcher.url_for_bridge],
        )
        with Bridge(cfg, clock=clock, transport=tp) as bridge:
            address = bridge.links[0].address
            assert address is not None
            host, port = address
            with GcsLink(f"udpout:{host}:{port}", clock) as station:
                assert station.wait_vehicles(2, timeout_s=10.0) == [1, 2]
                watcher.wait("HEARTBEAT", sysid=1)
                station.say(W, event.statustext())
                want = f"GCS 255: {event.statustext()}"
                assert len(want) > 50  # it crossed the links in chunks
                seen = watcher.wait(
                    "STATUSTEXT",
                    lambda msg: any(t == want for _, t in watcher.texts),
                    sysid=1,
                    timeout_s=10.0,
                )
                assert seen.severity == W
                assert (1, want) in watcher.texts
                assert not any(want in t for s, t in watcher.texts if s == 2)  # said once
            assert [t.text for t in bridge.gcs_texts] == [event.statustext()]
            assert bridge.errors == 0, bridge.last_error
