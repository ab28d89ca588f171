"""Helpers for the bridge tests: pymavlink messages as a GCS would send them."""

from __future__ import annotations

from bridge.mavlink_dialect import mavlink

GCS = (255, 190)


def from_gcs(msg: mavlink.MAVLink_message, src: tuple[int, int] = GCS) -> mavlink.MAVLink_message:
    """Pack ``msg`` as sent by ``src`` and decode it again, as the bridge would receive it."""
    enc = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    buf = msg.pack(enc)
    dec = mavlink.MAVLink(None)
    out = dec.parse_buffer(buf)
    assert out and len(out) == 1, out
    return out[0]


def item(
    seq: int,
    command: int,
    lat: float = 0.0,
    lon: float = 0.0,
    alt: float = 1.0,
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    p1: float = 0.0,
    p2: float = 0.0,
    p4: float = float("nan"),
    target: int = 1,
) -> mavlink.MAVLink_message:
    return from_gcs(mavlink.MAVLink_mission_item_int_message(
        target, 1, seq, frame, command, int(seq == 0), 1, p1, p2, 0.0, p4,
        round(lat * 1e7), round(lon * 1e7), alt, 0))  # fmt: skip
