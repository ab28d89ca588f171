"""The one place the bridge chooses its MAVLink dialect, plus what every MAVLink core returns.

pymavlink picks MAVLink 1 or 2 when ``pymavlink.mavutil`` is first imported, from the
``MAVLINK20`` environment variable (``docs/mavlink-vehicle.md#link``). QGroundControl drops
MAVLink 1, so the bridge sets ``MAVLINK20=1`` here, before anything of the bridge imports
``mavutil``. The cores and the links use the v2 ``common`` dialect module directly, so even a
process that imported ``mavutil`` earlier in MAVLink 1 speaks MAVLink 2 through the bridge.

Every sans-I/O core (:mod:`bridge.mission`, :mod:`bridge.params`, :mod:`bridge.commands`,
:mod:`bridge.vehicle`) returns a list of :class:`Out`: a pymavlink message object to send and
whether it answers the link it came from (``reply=True``) or goes to every link. The I/O loop
(:mod:`bridge.server`) packs and writes them; no core ever touches bytes.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from dataclasses import dataclass  # noqa: E402

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

__all__ = ["Out", "mavlink", "STATUSTEXT_MAX", "statustext", "statustext_chunks"]

STATUSTEXT_MAX = 50  # characters in one STATUSTEXT


@dataclass(frozen=True)
class Out:
    """One message a core wants sent: to the requesting link only, or to all links."""

    msg: mavlink.MAVLink_message
    reply: bool = False


def statustext(severity: int, text: str) -> Out:
    """A STATUSTEXT for every link; the link edge splits a text over 50 characters into
    chunks (:func:`statustext_chunks`)."""
    return Out(mavlink.MAVLink_statustext_message(severity, text.encode()))


def statustext_chunks(
    severity: int, text: str, text_id: int
) -> list[mavlink.MAVLink_statustext_message]:
    """``text`` as MAVLink 2 STATUSTEXT chunks: one message when it fits in 50 characters
    (``id`` 0), else chunks sharing ``text_id`` (1..65535) with ``chunk_seq`` 0, 1, ...

    A receiver knows the text ended from a chunk shorter than 50 characters (its NUL), so a
    text whose length is a multiple of 50 gets an empty last chunk.
    """
    raw = text.encode()
    if len(raw) <= STATUSTEXT_MAX:
        return [mavlink.MAVLink_statustext_message(severity, raw)]
    parts = [raw[i : i + STATUSTEXT_MAX] for i in range(0, len(raw), STATUSTEXT_MAX)]
    if len(parts[-1]) == STATUSTEXT_MAX:
        parts.append(b"")
    return [
        mavlink.MAVLink_statustext_message(severity, part, text_id, seq)
        for seq, part in enumerate(parts)
    ]
