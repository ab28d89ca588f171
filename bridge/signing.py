"""MAVLink 2 message signing for the bridge's links, via pymavlink.

The rules are in ``docs/mavlink-vehicle.md#signing`` and ``docs/security.md#mavlink-2-signing``.

The key comes from a file: 64 hex characters, or exactly 32 raw bytes, or otherwise a
passphrase whose SHA-256 is the key (as QGC and MAVProxy derive it, so ``signing key PASS``
in MAVProxy matches a key file holding ``PASS``). The key is never logged or sent.

With a key every outgoing frame is signed (one pymavlink encoder per vehicle per link, each
with the link's ``link_id``), and every incoming frame must be signed with it: unsigned frames
are refused (except RADIO_STATUS, which radios inject), and so are wrong signatures and
replays (a timestamp not newer than the last one of its stream, or a new stream more than a
minute behind the bridge's timestamp).

Three rules pymavlink alone does not keep, kept by one :class:`SigningState` per bridge:

- **Verify, then remember.** pymavlink's ``check_signature`` stores a frame's timestamp as
  its stream's newest *before* comparing the signature, so one forged frame stamped an hour
  ahead made every genuine frame of that stream a "replay". :class:`GuardedMAVLink` lets
  pymavlink check the frame against a scratch copy of the stream's entry and commits the
  timestamp only when the signature matched.
- **One replay table for the whole bridge**, keyed (link id, system, component) as the
  frame's trailer names its stream: a frame captured on one link and replayed into another
  is the same stream, already seen.
- **Write-ahead timestamp.** ``KEY.timestamp`` holds a reservation: no frame is signed or
  accepted with a timestamp beyond what is on disk (written, fsynced, before use), and a
  restart begins one minute past the reservation (as ArduPilot restores its stored stamp
  plus 60 s), so every frame seen before a kill -9 is too old for a new stream.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from bridge.mavlink_dialect import mavlink
from planner.errors import SkylampError

__all__ = ["GuardedMAVLink", "SigningKey", "SigningState", "load_key"]

EPOCH_2015_S = 1420070400
UNITS_PER_S = 100_000  # signing timestamps count 10 µs
MINUTE_UNITS = 60 * UNITS_PER_S
RESERVE_UNITS = 10 * UNITS_PER_S  # how far past use the on-disk reservation reaches

Stream = tuple[int, int, int]  # (link id, system, component) as a frame's trailer names it


class SigningError(SkylampError):
    """The signing key file cannot be used."""


def now_units() -> int:
    """The wall clock as a signing timestamp (10 µs since 2015-01-01 UTC)."""
    return int((max(time.time(), EPOCH_2015_S) - EPOCH_2015_S) * UNITS_PER_S)


@dataclass
class SigningKey:
    """A 32-byte key and where its timestamp is kept (``None``: not persisted)."""

    key: bytes
    timestamp_path: Path | None = None

    def stored_timestamp(self) -> int:
        """The reservation on disk (0: none or unreadable)."""
        if self.timestamp_path is None or not self.timestamp_path.exists():
            return 0
        try:
            return max(0, int(self.timestamp_path.read_text().strip() or 0))
        except (OSError, ValueError):
            return 0

    def save_timestamp(self, timestamp: int) -> None:
        """Write ``timestamp`` durably: temporary file, fsync, rename, fsync the folder
        (a reservation a power cut can lose is no reservation)."""
        if self.timestamp_path is None:
            return
        tmp = self.timestamp_path.with_name(self.timestamp_path.name + ".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(fd, f"{timestamp}\n".encode())
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, self.timestamp_path)
        dir_fd = os.open(self.timestamp_path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)

    def apply(self, mav: mavlink.MAVLink, link_id: int, timestamp: int, sign: bool) -> None:
        """Turn signing on for one pymavlink MAVLink object (encoder or parser)."""
        s = mav.signing
        s.secret_key = self.key
        s.link_id = link_id & 0xFF
        s.timestamp = timestamp
        s.sign_outgoing = sign
        s.allow_unsigned_callback = _allow_unsigned


class SigningState:
    """The bridge's one signing clock and replay table, shared by every link.

    ``local`` is the bridge's timestamp (the newest it signed or accepted); ``reserved`` what
    is on disk, always >= every timestamp used. ``streams`` maps each stream to the newest
    timestamp *verified* on it. Used only from the bridge's I/O thread.
    """

    def __init__(
        self,
        key: SigningKey,
        *,
        reserve_units: int = RESERVE_UNITS,
        clock_units: Callable[[], int] = now_units,
    ) -> None:
        self.key = key
        self.reserve_units = reserve_units
        self.clock_units = clock_units
        self.streams: dict[Stream, int] = {}
        stored = key.stored_timestamp()
        # Past the reservation by a minute: a frame stamped at or before it (anything the
        # previous run could have accepted or sent) is then too old to open a new stream.
        self.local = max(clock_units(), stored + MINUTE_UNITS + 1 if stored else 0)
        self.reserved = 0
        self.reserve(self.local)

    def reserve(self, timestamp: int) -> None:
        """Make sure ``timestamp`` is covered on disk before it is used (raises OSError)."""
        if timestamp <= self.reserved:
            return
        ahead = timestamp + self.reserve_units
        self.key.save_timestamp(ahead)
        self.reserved = ahead

    def outgoing(self, current: int) -> int:
        """The timestamp an encoder whose stream stands at ``current`` signs its next frame
        with: never behind the wall clock or anything accepted (a peer opening a new stream
        measures it against its own clock), and reserved on disk first."""
        stamp = max(current, self.local, self.clock_units())
        self.reserve(stamp + 1)
        self.local = stamp
        return stamp

    def accept(self, stream: Stream, timestamp: int) -> None:
        """A frame on ``stream`` verified: reserve its timestamp, then remember it."""
        self.reserve(timestamp)
        self.streams[stream] = timestamp
        self.local = max(self.local, timestamp)


class GuardedMAVLink(mavlink.MAVLink):  # type: ignore[misc]
    """A pymavlink parser whose signature check commits a stream's timestamp only after the
    signature verified, into the bridge's shared :class:`SigningState`."""

    guard: SigningState | None = None
    persist_failures = 0

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
        guard = self.guard
        if guard is None:
            return bool(super().check_signature(msgbuf, srcSystem, srcComponent))
        stream: Stream = (msgbuf[-13], srcSystem, srcComponent)
        # pymavlink checks replay and signature against this scratch table and clock, and
        # writes the frame's stamp into it before it knows the signature is good.
        scratch = {stream: guard.streams[stream]} if stream in guard.streams else {}
        self.signing.stream_timestamps = scratch
        self.signing.timestamp = guard.local
        if not super().check_signature(msgbuf, srcSystem, srcComponent):
            return False
        try:
            guard.accept(stream, scratch[stream])
        except OSError:
            # Cannot reserve on disk: refuse rather than accept beyond the reservation.
            self.persist_failures += 1
            return False
        return True


def _allow_unsigned(mav: mavlink.MAVLink, msg_id: int) -> bool:
    return bool(msg_id == mavlink.MAVLINK_MSG_ID_RADIO_STATUS)


def key_from_bytes(data: bytes) -> bytes:
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(data) == 32:
        return data
    if not text:
        raise SigningError("signing key: empty")
    return hashlib.sha256(text).digest()


def load_key(source: bytes | str | os.PathLike[str]) -> SigningKey:
    """A key given as 32 bytes, or the path of a key file (see module docstring)."""
    if isinstance(source, bytes):
        return SigningKey(key_from_bytes(source))
    path = Path(source)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SigningError(f"--signing-key {path}: {exc.strerror}") from None
    return SigningKey(key_from_bytes(data), path.with_name(path.name + ".timestamp"))
