"""The EDU/TT "Re" sequence framing of SDK commands and replies (pure functions, no I/O).

DJI's swarm manager (Multi-Tello-Formation ``tello_manager.py``; ``docs/tello-link.md``) puts a
7-byte header before a command: ``'R' 'e' idx_hi idx_lo 0x01 copy 0x20`` with
``idx_hi = idx // 128 + 1`` and ``idx_lo = idx % 128`` (0 replaced by 2), ``copy`` 2..5. It
sends each command in four copies; firmware that speaks the framing runs a command once per
index however many copies arrive and answers with the same header, so a client matches a
reply to its command by index instead of by arrival time.

Two choices of ours, both so that a header is plain 7-bit ASCII and unambiguous: indices run
from 1 to :data:`MAX_INDEX` and skip every multiple of 128 (DJI's "0 replaced by 2" would make
index 128·k and 128·k + 2 share a header), so ``idx_hi`` stays below 128 and each index has a
header of its own. :func:`next_index` wraps around after :data:`MAX_INDEX`; a drone only needs
to tell the last few indices apart.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = [
    "COPIES",
    "HEADER_LEN",
    "MAX_INDEX",
    "Frame",
    "frame",
    "frame_key",
    "next_index",
    "unframe",
]

HEADER_LEN = 7
COPIES = 4  # DJI sends every framed command four times (copy bytes 2..5)
MAX_INDEX = 126 * 128 + 127  # idx_hi = idx // 128 + 1 <= 127: the header stays 7-bit ASCII
_FIRST_COPY = 2


class Frame(NamedTuple):
    """A framed datagram taken apart: its index key, copy number and the text after it."""

    key: tuple[int, int]  # (idx_hi, idx_lo) as on the wire: what a reply is matched by
    copy: int
    payload: str


def frame_key(index: int) -> tuple[int, int]:
    """The two index bytes of ``index`` (1..MAX_INDEX, not a multiple of 128)."""
    if not 1 <= index <= MAX_INDEX or index % 128 == 0:
        raise ValueError(f"frame index must be 1..{MAX_INDEX}, not a multiple of 128: {index}")
    return index // 128 + 1, index % 128


def next_index(index: int) -> int:
    """The index after ``index`` (0 starts the sequence), skipping multiples of 128."""
    n = index + 1
    if n > MAX_INDEX:
        n = 1
    if n % 128 == 0:
        n += 1
    return n


def frame(index: int, copy: int, text: str) -> str:
    """``text`` behind the header of ``index``'s ``copy``-th copy (0-based: copy byte 2 + copy)."""
    hi, lo = frame_key(index)
    return "Re" + chr(hi) + chr(lo) + "\x01" + chr(_FIRST_COPY + copy) + " " + text


def unframe(data: bytes | str) -> Frame | None:
    """The frame of a datagram, or None when it does not start with a well-formed header."""
    raw = data if isinstance(data, bytes) else data.encode("latin-1", errors="replace")
    if len(raw) < HEADER_LEN or raw[:2] != b"Re" or raw[4] != 0x01 or raw[6] != 0x20:
        return None
    hi, lo = raw[2], raw[3]
    if not 1 <= hi <= 127 or not 1 <= lo <= 127:
        return None
    payload = raw[HEADER_LEN:].decode("utf-8", errors="replace")
    return Frame((hi, lo), raw[5], payload)
