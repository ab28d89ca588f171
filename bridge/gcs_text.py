"""What a ground station says (STATUSTEXT), whole again from its chunks, for the bridge to
tell the other ground stations (sans-I/O).

The bridge is the router between its vehicles and every ground station linked to it. A
STATUSTEXT carries no target: MAVLink's routing forwards such a message to every other link
(docs/mavlink-vehicle.md#ground-station-texts). So that a ground station on another link
(QGroundControl, MAVProxy) shows it as any vehicle's text, the bridge says it again as a
vehicle that link carries, prefixed ``GCS <sysid>:``. A text longer than 50 characters comes
as MAVLink 2 chunks sharing an ``id`` (``chunk_seq`` 0, 1, ...; the last one shorter than 50
characters): :class:`TextAssembly` joins them, per sender, and hands back each whole text
once.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

from bridge.mavlink_dialect import STATUSTEXT_MAX

__all__ = ["GcsText", "TextAssembly"]

MAX_OPEN_TEXTS = 16  # chunked texts being joined at once; the oldest is dropped beyond
MAX_TEXT_CHUNKS = 32  # a text this many chunks long is not waited for any more


@dataclass(frozen=True)
class GcsText:
    """A whole text a ground station said."""

    sysid: int
    compid: int
    severity: int
    text: str

    def relayed(self) -> str:
        return f"GCS {self.sysid}: {self.text}"


class TextAssembly:
    """Joins STATUSTEXT chunks per (link, sender, id); :meth:`feed` returns a text once it
    is whole. Chunks of one id arriving out of order are put in order by ``chunk_seq``; a
    text whose last chunk is lost is dropped when newer ones push it out."""

    def __init__(self) -> None:
        self._open: OrderedDict[tuple[int, int, int, int], dict[int, str]] = OrderedDict()

    def feed(
        self,
        link: int,
        sysid: int,
        compid: int,
        severity: int,
        text: str | bytes,
        text_id: int = 0,
        chunk_seq: int = 0,
    ) -> GcsText | None:
        part = text.decode(errors="replace") if isinstance(text, bytes) else text
        part = part.split("\0", 1)[0]
        if text_id == 0:
            return GcsText(sysid, compid, severity, part)
        key = (link, sysid, compid, text_id)
        parts = self._open.setdefault(key, {})
        self._open.move_to_end(key)
        parts[chunk_seq] = part
        while len(self._open) > MAX_OPEN_TEXTS:
            self._open.popitem(last=False)
        last = max(parts)
        ended = len(parts[last]) < STATUSTEXT_MAX
        if (ended and len(parts) == last + 1) or len(parts) >= MAX_TEXT_CHUNKS:
            del self._open[key]
            return GcsText(sysid, compid, severity, "".join(parts[i] for i in sorted(parts)))
        return None
