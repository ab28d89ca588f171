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

__all__ = ["Out", "mavlink", "STATUSTEXT_MAX", "statustext"]

STATUSTEXT_MAX = 50  # characters in one STATUSTEXT


@dataclass(frozen=True)
class Out:
    """One message a core wants sent: to the requesting link only, or to all links."""

    msg: mavlink.MAVLink_message
    reply: bool = False


def statustext(severity: int, text: str) -> Out:
    """A STATUSTEXT for every link, cut to the 50 characters the message holds."""
    return Out(mavlink.MAVLink_statustext_message(severity, text[:STATUSTEXT_MAX].encode()))
