"""The station-mode step of DJI's swarm set-up: tell a Tello, on its own access point, to join
the swarm's Wi-Fi network instead.

A Tello out of the box is an access point (SSID ``TELLO-XXXXXX`` / ``RMTT-XXXXXX``, the drone
at 192.168.10.1). DJI's swarm README has the host join that network and send ``command``, then
``ap SSID PASS``; the drone answers ``OK,drone will reboot in 3s`` and comes back as a client
of SSID (docs/tello-field.md#link). :func:`join_network` does that over the project's Tello
transport (so a lost ``command`` is re-sent, and the reply is matched as any other).
"""

from __future__ import annotations

from planner.clock import Clock
from planner.errors import SkylampError

__all__ = ["TELLO_AP_ADDRESS", "check_credentials", "join_network"]

TELLO_AP_ADDRESS = ("192.168.10.1", 8889)  # the drone on its own access point
# WPA2-PSK passphrases are 8..63 printable characters (IEEE 802.11i); SSIDs up to 32 bytes.
# The SDK splits its arguments on spaces, so neither may contain one.
MIN_PASS, MAX_PASS, MAX_SSID = 8, 63, 32


def check_credentials(ssid: str, password: str) -> None:
    """A one-line SkylampError for an SSID or passphrase the drone cannot be given."""
    if not ssid or len(ssid.encode()) > MAX_SSID or any(c.isspace() for c in ssid):
        raise SkylampError(f"SSID {ssid!r}: 1..{MAX_SSID} bytes without spaces")
    if not MIN_PASS <= len(password) <= MAX_PASS or any(c.isspace() for c in password):
        raise SkylampError(f"password: {MIN_PASS}..{MAX_PASS} characters without spaces")
    if not (ssid + password).isprintable():
        raise SkylampError("SSID and password must be printable characters")


def join_network(
    address: tuple[str, int], ssid: str, password: str, *, clock: Clock, local_ip: str
) -> str:
    """Send ``command`` then ``ap SSID PASS`` to the drone at ``address``; return its answer.
    SkylampError (one line) if it does not answer or refuses."""
    from bridge.transport import TelloTransport

    check_credentials(ssid, password)
    with TelloTransport(local_ip, 0, 0, clock=clock) as tp:
        d = tp.drone(address)
        first = d.send("command")
        if not first.ok:
            raise SkylampError(f"drone {address[0]}:{address[1]}: no SDK mode ({first.text})")
        reply = d.send(f"ap {ssid} {password}")
    if not reply.text.upper().startswith("OK"):
        raise SkylampError(f"drone {address[0]}:{address[1]}: 'ap' answered {reply.text!r}")
    return reply.text
