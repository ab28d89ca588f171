"""Small link services a PX4 vehicle answers that carry no flight meaning (sans-I/O).

* TIMESYNC: a request (``tc1`` = 0) is answered with the vehicle's clock in ``tc1`` and the
  request's ``ts1`` echoed, so MAVSDK and MAVROS can estimate the offset and round trip; an
  answer (``tc1`` ≠ 0) is someone else's and ignored.
* MAVLink FTP (FILE_TRANSFER_PROTOCOL): the bridge has no file system to offer, so every
  request is NAKed at once (``FileNotFound`` for an open, ``UnknownCommand`` otherwise).
  MAVProxy and QGC try ``@PARAM/param.pck`` over FTP at connect; silence made them wait out
  their FTP timeout before falling back to the parameter protocol
  (docs/bridge.md#link-services).
"""

from __future__ import annotations

from bridge.mavlink_dialect import Out, mavlink

__all__ = ["FTP_NAK", "ftp_nak", "timesync_reply"]

FTP_ACK, FTP_NAK = 128, 129  # opcodes of the FTP payload header
FTP_OPEN_FILE_RO, FTP_OPEN_FILE_WO, FTP_CREATE_FILE = 4, 11, 6
FTP_FAIL_FILE_NOT_FOUND, FTP_FAIL_UNKNOWN_COMMAND = 10, 7
_HEADER = 12  # seq(2) session(1) opcode(1) size(1) req_opcode(1) burst(1) pad(1) offset(4)


def timesync_reply(msg: mavlink.MAVLink_message, now_s: float) -> list[Out]:
    """The answer to a TIMESYNC request, stamped ``now_s`` (the vehicle's clock) in ns."""
    if msg.tc1 != 0:
        return []
    return [Out(mavlink.MAVLink_timesync_message(round(now_s * 1e9), msg.ts1), reply=True)]


def ftp_nak(msg: mavlink.MAVLink_message) -> list[Out]:
    """A NAK for any FTP request: this vehicle serves no files."""
    payload = bytes(msg.payload)
    if len(payload) < _HEADER:
        return []
    seq = payload[0] | payload[1] << 8
    session, opcode = payload[2], payload[3]
    if opcode in (FTP_ACK, FTP_NAK):
        return []  # a reply, not a request
    opens = (FTP_OPEN_FILE_RO, FTP_OPEN_FILE_WO, FTP_CREATE_FILE)
    error = FTP_FAIL_FILE_NOT_FOUND if opcode in opens else FTP_FAIL_UNKNOWN_COMMAND
    nxt = (seq + 1) & 0xFFFF
    header = bytes([nxt & 0xFF, nxt >> 8, session, FTP_NAK, 1, opcode, 0, 0, 0, 0, 0, 0])
    body = (header + bytes([error])).ljust(251, b"\x00")
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    return [Out(mavlink.MAVLink_file_transfer_protocol_message(0, *src, list(body)), reply=True)]
