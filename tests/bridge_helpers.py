"""Helpers for the bridge tests: pymavlink messages as a GCS would send them."""

from __future__ import annotations

from typing import Any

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
    seq: int, command: int, *fields: Any, target: int = 1, **named: Any
) -> mavlink.MAVLink_message:
    """A MISSION_ITEM_INT to ``target`` as the vehicle decodes it off the wire (the fields as
    :func:`raw_item` takes them)."""
    return from_gcs(
        raw_item(seq, command, *fields, target_system=target, target_component=1, **named)
    )


class Gcs:
    """A pymavlink ground station on loopback (``udpin`` on an OS-assigned port)."""

    def __init__(self, url: str = "udpin:127.0.0.1:0", sysid: int = 255, compid: int = 190):
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid)
        self.mav = self.conn.mav
        # Every STATUSTEXT seen: (sysid, text); a chunked text also whole once its last
        # chunk (shorter than 50 characters) arrived.
        self.texts: list[tuple[int, str]] = []
        self._chunks: dict[tuple[int, int], list[str]] = {}
        self.beating = False  # send a GCS heartbeat every second while waiting
        self._last_beat = 0.0

    @property
    def url_for_bridge(self) -> str:
        host, port = self.conn.port.getsockname()[:2]
        return f"udpout:{host}:{port}"

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Gcs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def wait(
        self,
        kind: str | tuple[str, ...],
        pred=None,
        sysid: int | None = None,
        timeout_s: float = 15.0,
    ):
        """The next message of ``kind`` from ``sysid`` satisfying ``pred`` (wall timeout)."""
        import time

        kinds = (kind,) if isinstance(kind, str) else kind
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.beating and time.monotonic() - self._last_beat >= 1.0:
                self._last_beat = time.monotonic()
                self.heartbeat()
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                self._note(msg)
            if msg.get_type() not in kinds:
                continue
            if sysid is not None and msg.get_srcSystem() != sysid:
                continue
            if pred is None or pred(msg):
                return msg
        raise AssertionError(f"no {kinds} from {sysid} within {timeout_s} s")

    def drain(self) -> None:
        """Read away what queued up (noting STATUSTEXTs), so a reply is not lost to a full
        socket buffer and the next wait sees fresh messages."""
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            if msg.get_type() == "STATUSTEXT":
                self._note(msg)

    def _note(self, msg) -> None:
        sysid = msg.get_srcSystem()
        self.texts.append((sysid, msg.text))
        if msg.id == 0:
            return
        parts = self._chunks.setdefault((sysid, msg.id), [])
        parts.append(msg.text)
        if len(msg.text) < 50:  # the last chunk (the NUL the receiver stops at)
            self.texts.append((sysid, "".join(parts)))
            del self._chunks[(sysid, msg.id)]

    def said(self, sysid: int, text: str, timeout_s: float = 10.0) -> bool:
        """Whether ``sysid`` sent a STATUSTEXT containing ``text`` (waiting if not yet)."""
        import contextlib

        def seen() -> bool:
            return any(s == sysid and text in t for s, t in self.texts)

        if not seen():
            with contextlib.suppress(AssertionError):
                self.wait("STATUSTEXT", lambda m: seen(), sysid, timeout_s)
        return seen()

    def command(
        self,
        sysid: int,
        command: int,
        *params: float,
        timeout_s: float = 10.0,
        confirmation: int = 0,
    ):
        p = list(params) + [0.0] * (7 - len(params))
        self.drain()
        self.mav.command_long_send(sysid, 1, command, confirmation, *p)
        return self.wait("COMMAND_ACK", lambda a: a.command == command, sysid, timeout_s)

    def upload(self, sysid: int, items: list, mission_type: int = 0, timeout_s: float = 15.0):
        """Plain mission upload: answer each MISSION_REQUEST_INT; return the MISSION_ACK."""
        self.drain()
        self.mav.mission_count_send(sysid, 1, len(items), mission_type)
        while True:
            msg = self.wait(
                ("MISSION_REQUEST_INT", "MISSION_ACK"), sysid=sysid, timeout_s=timeout_s
            )
            if msg.get_type() == "MISSION_ACK":
                return msg
            it = items[msg.seq]
            self.mav.mission_item_int_send(
                sysid,
                1,
                msg.seq,
                it.frame,
                it.command,
                it.current,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                it.x,
                it.y,
                it.z,
                mission_type,
            )

    def download(self, sysid: int, timeout_s: float = 15.0) -> list:
        self.drain()
        self.mav.mission_request_list_send(sysid, 1, 0)
        count = self.wait("MISSION_COUNT", sysid=sysid, timeout_s=timeout_s).count
        items = []
        for seq in range(count):
            self.mav.mission_request_int_send(sysid, 1, seq, 0)
            items.append(self.wait("MISSION_ITEM_INT", lambda i, s=seq: i.seq == s, sysid))
        self.mav.mission_ack_send(sysid, 1, 0, 0)
        return items


def raw_item(
    seq: int,
    command: int,
    lat: float = 0.0,
    lon: float = 0.0,
    alt: float = 1.0,
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    p1: float = 0.0,
    p2: float = 0.0,
    p4: float = float("nan"),
    *,
    target_system: int = 0,
    target_component: int = 0,
    mission_type: int = 0,
    p3: float = 0.0,
) -> mavlink.MAVLink_message:
    """A MISSION_ITEM_INT to send (not decoded)."""
    return mavlink.MAVLink_mission_item_int_message(
        target_system, target_component, seq, frame, command, int(seq == 0), 1, p1, p2, p3, p4,
        round(lat * 1e7), round(lon * 1e7), alt, mission_type)  # fmt: skip
