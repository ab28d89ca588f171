"""MAVLink link URLs, checked before anything is opened (docs/bridge.md#command-line).

pymavlink takes a URL and fails late and obscurely on a bad one (``bogus:thing`` reaches
``int()`` and says ``invalid literal for int()``), and it binds listening UDP sockets with
``SO_REUSEADDR``, so a second program on a port already taken binds "successfully" and hears
nothing. :func:`check_link_url` names what is wrong with a URL in one line;
:func:`check_port_free` finds a taken listening port before the program says it is ready.
"""

from __future__ import annotations

import errno
import socket
from dataclasses import dataclass

from planner.errors import SkylampError

__all__ = ["LinkUrl", "LinkUrlError", "check_link_url", "check_port_free"]

SOCKET_SCHEMES = ("udpout", "udpin", "udp", "tcpin", "tcp")
_FORMS = (
    "udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device "
    "/dev/NAME[,BAUD]"
)


class LinkUrlError(SkylampError):
    """A MAVLink URL that is malformed, or names a port another program holds."""


@dataclass(frozen=True)
class LinkUrl:
    """A checked URL: a socket (scheme, host, port) or a serial device (device, baud)."""

    url: str
    scheme: str  # one of SOCKET_SCHEMES, or "serial"
    host: str = ""
    port: int = 0
    baud: int = 0

    @property
    def listens(self) -> bool:
        """Whether opening it binds a local port (``udpin``, ``tcpin``, ``udp``)."""
        return self.scheme in ("udpin", "tcpin", "udp")


def check_link_url(url: str) -> LinkUrl:
    """Parse ``url`` or raise :class:`LinkUrlError` naming what is wrong."""
    scheme, sep, rest = url.partition(":")
    if sep and scheme in SOCKET_SCHEMES:
        host, sep2, port_text = rest.rpartition(":")
        if not sep2 or not host:
            raise LinkUrlError(f"{url!r}: expected {scheme}:HOST:PORT")
        if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
            raise LinkUrlError(f"{url!r}: port {port_text!r} is not a number in 0..65535")
        port = int(port_text)
        if port == 0 and scheme in ("udpout", "tcp"):
            raise LinkUrlError(f"{url!r}: a link that sends needs a port, not 0")
        return LinkUrl(url, scheme, host, port)
    if url.startswith("/dev/") or url.startswith("COM"):
        device, _, baud_text = url.partition(",")
        baud = 57600
        if baud_text:
            if not baud_text.isdigit() or not 50 <= int(baud_text) <= 12_000_000:
                raise LinkUrlError(f"{url!r}: baud rate {baud_text!r} is not a number")
            baud = int(baud_text)
        return LinkUrl(url, "serial", device, 0, baud)
    raise LinkUrlError(f"{url!r}: not a MAVLink URL (expected {_FORMS})")


def check_port_free(link: LinkUrl) -> None:
    """Raise :class:`LinkUrlError` if ``link`` listens on a port another program holds.

    The probe binds without ``SO_REUSEADDR``: a socket bound *with* it (pymavlink's) still
    refuses it, which the listening URL itself would not notice.
    """
    if not link.listens or link.port == 0:
        return
    kind = socket.SOCK_STREAM if link.scheme == "tcpin" else socket.SOCK_DGRAM
    try:
        infos = socket.getaddrinfo(link.host, link.port, type=kind)
    except OSError as exc:
        raise LinkUrlError(f"{link.url!r}: cannot resolve {link.host!r} ({exc})") from None
    family, _, _, _, addr = infos[0]
    probe = socket.socket(family, kind)
    try:
        probe.bind(addr)
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise LinkUrlError(
                f"{link.url!r}: port {link.port} is already in use (another bridge, ground "
                "station or skylamp is listening there)"
            ) from None
        raise LinkUrlError(f"{link.url!r}: cannot listen ({exc.strerror})") from None
    finally:
        probe.close()
