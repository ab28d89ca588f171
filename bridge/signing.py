"""MAVLink 2 message signing for the bridge's links, via pymavlink.

The rules are in ``docs/mavlink-vehicle.md#signing``.

The key comes from a file: 64 hex characters, or exactly 32 raw bytes, or otherwise a
passphrase whose SHA-256 is the key (as QGC and MAVProxy derive it, so ``signing key PASS``
in MAVProxy matches a key file holding ``PASS``). The key is never logged or sent.

With a key every outgoing frame is signed (one pymavlink encoder per vehicle per link, each
with the link's ``link_id``, so each (sysid, compid, link) stream has its own monotonic
timestamps), and every incoming frame must be signed with it: pymavlink refuses unsigned
frames (except RADIO_STATUS, which radios inject), wrong signatures, and replays (a timestamp
not newer than the last one of its stream, or a new stream more than a minute old); the
refusals are counted in ``signing.reject_count``/``badsig_count`` and surface as BAD_DATA.

The signing timestamp (10 µs units since 2015-01-01) is persisted beside the key file
(``KEY.timestamp``) when the bridge closes, and on start the bridge uses
max(now, stored + 1 minute), as ArduPilot does, so a restart never reuses timestamps.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass
from pathlib import Path

from bridge.mavlink_dialect import mavlink
from planner.errors import SkylampError

__all__ = ["SigningKey", "load_key"]

EPOCH_2015_S = 1420070400
MINUTE_UNITS = 60 * 100_000


class SigningError(SkylampError):
    """The signing key file cannot be used."""


def _now_units() -> int:
    return int((max(time.time(), EPOCH_2015_S) - EPOCH_2015_S) * 100_000)


@dataclass
class SigningKey:
    """A 32-byte key and where its timestamp is kept (``None``: not persisted)."""

    key: bytes
    timestamp_path: Path | None = None

    def initial_timestamp(self) -> int:
        stored = 0
        if self.timestamp_path is not None and self.timestamp_path.exists():
            try:
                stored = int(self.timestamp_path.read_text().strip() or 0) + MINUTE_UNITS
            except ValueError:
                stored = 0
        return max(_now_units(), stored)

    def save_timestamp(self, timestamp: int) -> None:
        if self.timestamp_path is None:
            return
        tmp = self.timestamp_path.with_suffix(".tmp")
        tmp.write_text(f"{timestamp}\n")
        os.replace(tmp, self.timestamp_path)

    def apply(self, mav: mavlink.MAVLink, link_id: int, timestamp: int, sign: bool) -> None:
        """Turn signing on for one pymavlink MAVLink object (encoder or parser)."""
        s = mav.signing
        s.secret_key = self.key
        s.link_id = link_id & 0xFF
        s.timestamp = timestamp
        s.sign_outgoing = sign
        s.allow_unsigned_callback = _allow_unsigned


def _allow_unsigned(mav: mavlink.MAVLink, msg_id: int) -> bool:
    return msg_id == mavlink.MAVLINK_MSG_ID_RADIO_STATUS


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
