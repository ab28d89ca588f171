"""One MAVLink link of the bridge (UDP out/in, TCP in, serial), speaking for several systems.

URLs are pymavlink's: ``udpout:HOST:PORT`` (send to a GCS that listens: QGC 14550, MAVSDK
14540), ``udpin:HOST:PORT`` (listen; replies go to the peers heard from; port 0 = any, see
:attr:`Link.address`), ``tcpin:HOST:PORT``, ``tcp:HOST:PORT`` and a serial device
``/dev/ttyUSB0,57600`` (through pyserial; a pty works the same). pymavlink opens the socket or
port; the bridge only uses its ``recv``/``write`` and a non-blocking file descriptor, so one
selector thread serves every link (:mod:`bridge.server`).

Each vehicle has its own pymavlink encoder on each link (``srcSystem`` = its sysid, component
1), so every system has its own packet sequence and, with signing, its own signed stream.
Incoming bytes go through one parser per link with ``robust_parsing``: random bytes,
truncated frames and bad CRCs become BAD_DATA (counted in :attr:`Link.bad_frames`) and never
raise. On UDP each datagram is parsed afresh (frames never span datagrams), so a corrupt
header cannot swallow the good frames that follow it.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from typing import Any

from bridge.link_url import check_link_url, check_port_free
from bridge.mavlink_dialect import mavlink  # first: sets MAVLINK20 before mavutil loads
from bridge.signing import GuardedMAVLink, SigningState
from planner.errors import SkylampError

__all__ = ["Link", "LinkError"]

_SOCKET_PREFIXES = ("udpout:", "udpin:", "udp:", "tcpin:", "tcp:")
CLIENT_TIMEOUT_S = 10.0  # wall seconds a silent udpin peer is still sent to


class LinkError(SkylampError):
    """A MAVLink URL that cannot be opened."""


class Link:
    """A pymavlink connection with one encoder per system id."""

    def __init__(
        self,
        url: str,
        sysids: list[int],
        *,
        link_id: int = 0,
        signing: SigningState | None = None,
        conn: Any = None,
    ) -> None:
        self.url = url
        self.sysids = list(sysids)
        self.bad_frames = 0
        self.faults: list[str] = []  # parser exceptions, for the bridge to report
        self.signing = signing
        from pymavlink import mavutil  # after bridge.mavlink_dialect has set MAVLINK20

        if conn is None:
            check_port_free(check_link_url(url))  # one line naming a bad URL or a taken port
        try:
            if conn is not None:  # a lockstep network endpoint (gcs.sitl.lockstep_edges): datagrams
                pass
            elif url.startswith(_SOCKET_PREFIXES):
                conn = mavutil.mavlink_connection(url, source_system=sysids[0], source_component=1)
            else:
                device, _, baud = url.partition(",")
                conn = mavutil.mavlink_connection(
                    device, baud=int(baud or 57600), source_system=sysids[0], source_component=1
                )
        except (OSError, ValueError) as exc:
            raise LinkError(f"--mavlink {url}: {exc}") from None
        self.conn = conn
        self._udp_server = bool(getattr(conn, "udp_server", False))  # fixed at open
        self._write: Callable[[bytes], None] = self.write  # the plain case: conn.write, below
        self.dropped = 0  # frames a full serial port could not take
        self._datagrams = url.startswith(("udpout:", "udpin:", "udp:", "lockstep:"))
        self._serial: int | None = None
        if not url.startswith((*_SOCKET_PREFIXES, "lockstep:")):
            # A radio slower than the telemetry must drop frames, not block the one loop that
            # also sends the heartbeats: non-blocking writes straight to the descriptor
            # (pyserial's own write_timeout=0 spins forever on EAGAIN).
            self._serial = conn.port.fileno()
            os.set_blocking(self._serial, False)
        elif not self._udp_server:
            self._write = conn.write  # what write() would call: one call less a frame
        # Our own MAVLink 2 parser, whatever dialect mavutil was first imported with.
        self.parser = GuardedMAVLink(conn, srcSystem=sysids[0], srcComponent=1)
        self.parser.robust_parsing = True
        conn.mav = self.parser
        self.encoders = {
            sysid: mavlink.MAVLink(self, srcSystem=sysid, srcComponent=1) for sysid in sysids
        }
        self.unsent_unreserved = 0  # frames not signed: the timestamp could not be reserved
        if signing is not None:
            # One replay table and clock for every link (see bridge.signing).
            self.parser.guard = signing
            signing.key.apply(self.parser, link_id, signing.local, sign=False)
            for enc in self.encoders.values():
                signing.key.apply(enc, link_id, signing.local, sign=True)

    @property
    def address(self) -> tuple[str, int] | None:
        """The local (ip, port) of a socket link (the OS-assigned one for port 0)."""
        for name in ("listen", "port"):
            sock = getattr(self.conn, name, None)
            if sock is not None and hasattr(sock, "getsockname"):
                try:
                    return sock.getsockname()[:2]
                except OSError:
                    return None
        return None

    def fileno(self) -> int | None:
        return self.conn.fd

    def read(self) -> list[mavlink.MAVLink_message]:
        """Everything readable now, decoded; BAD_DATA dropped and counted."""
        out: list[mavlink.MAVLink_message] = []
        for _ in range(64):  # bounded: one busy link cannot starve the others
            try:
                data = self.conn.recv(65535) if not self.url.startswith("tcp") else self.conn.recv()
            except OSError:
                break
            if not data:
                break
            if self._datagrams:
                self._restart_parser()
            try:
                msgs = self.parser.parse_buffer(bytearray(data)) or []
            except Exception as exc:  # noqa: BLE001  (a parser bug must not stop the bridge)
                self.bad_frames += 1
                self.faults.append(f"link {self.url}: parser {type(exc).__name__}: {exc}")
                continue
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    self.bad_frames += 1
                else:
                    out.append(msg)
        return out

    def _restart_parser(self) -> None:
        """UDP carries whole frames per datagram: whatever a bad datagram left half-parsed
        (a fake header announcing 255 bytes) must not swallow the next, good one."""
        p = self.parser
        if p.buf_len() > 0:
            self.bad_frames += 1
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2

    def send(self, sysid: int, msg: mavlink.MAVLink_message) -> None:
        enc = self.encoders.get(sysid)
        if enc is None:
            return
        if self.signing is not None:
            try:
                enc.signing.timestamp = self.signing.outgoing(enc.signing.timestamp)
            except OSError:
                self.unsent_unreserved += 1  # never sign beyond what is on disk
                return
        # pymavlink's MAVLink.send written out (this runs for every frame the bridge sends):
        # its own pack, our writer straight away, and the sequence counted as it counts it
        # (not on a failed write). No send callback is ever set on these encoders.
        buf = msg.pack(enc)
        try:
            self._write(buf)
        except OSError:
            # e.g. a udpout peer not listening yet (ECONNREFUSED): telemetry is lossy anyway.
            return
        enc.seq = (enc.seq + 1) % 256

    def write(self, buf: bytes) -> None:
        """What the encoders write to. A ``udpin`` link answers every peer heard from within
        CLIENT_TIMEOUT_S; pymavlink's own loop stops at the first failing peer (a closed port
        on loopback makes the *next* ``sendto`` fail), so each peer gets its own try here."""
        conn = self.conn
        if self._serial is not None:
            try:
                if os.write(self._serial, buf) < len(buf):
                    self.dropped += 1  # the tail is lost; the receiver resyncs on the next frame
            except OSError:  # EAGAIN: the port's buffer is full
                self.dropped += 1
            return
        if not self._udp_server:
            conn.write(buf)
            return
        now = time.time()  # pymavlink stamps clients_last_alive with time.time()
        clients = list(conn.clients)
        for address in clients:
            last = conn.clients_last_alive.get(address, now)
            if len(conn.clients) > 1 and now - last > CLIENT_TIMEOUT_S:
                conn.clients.discard(address)
                conn.clients_last_alive.pop(address, None)
                continue
            for _ in range(2):  # a pending ICMP error fails one sendto: try once more
                try:
                    conn.port.sendto(buf, address)
                    break
                except OSError:
                    continue

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()
