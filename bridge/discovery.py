"""Finding Tellos: ``scan N`` over an explicit list of addresses, identity by ``sn?``.

In station mode a Tello EDU/TT gets its address from the router's DHCP and no SDK command
reports it (``docs/tello-sdk.md#direct-and-station-mode``). DJI's swarm script therefore sends
``command`` to every host of the /24 of each interface and takes whoever answers ``ok``; it
loops forever when fewer than N answer and numbers drones by the order they answered. Here the
candidate list is explicit (:func:`subnets_24` builds DJI's list from interface addresses as a
pure function; :func:`candidate_range` a loopback range for the SITL), the scan has an overall
timeout and fails with a message naming what it did find, and a drone's identity is its
serial (``sn?``), not the order of discovery.
"""

from __future__ import annotations

import ipaddress
import threading
from collections.abc import Iterable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass

from bridge.tello_protocol import Reply, ReplyKind
from bridge.transport import Address, TelloTransport
from planner.errors import SkylampError
from planner.tello import COMMAND_PORT

__all__ = [
    "FoundDrone",
    "ScanError",
    "candidate_range",
    "local_ipv4_interfaces",
    "scan",
    "subnets_24",
]


class ScanError(SkylampError):
    """Fewer drones answered than the flight needs."""


@dataclass(frozen=True)
class FoundDrone:
    address: Address
    serial: str


def subnets_24(interfaces: Iterable[tuple[str, str]]) -> list[str]:
    """DJI's candidate hosts: every host of each ``/24`` interface, minus the PC's own.

    ``interfaces`` are ``(ipv4, netmask)`` pairs; as in DJI's script only netmask
    ``255.255.255.0`` counts, and ``.0``/``.255`` and the interface addresses are left out.
    Pure: it never sends anything (a test network never leaves loopback).
    """
    own = set()
    hosts: list[str] = []
    pairs = list(interfaces)
    for ip, _ in pairs:
        own.add(ip)
    for ip, mask in pairs:
        if mask != "255.255.255.0":
            continue
        net = ipaddress.ip_network(f"{ip}/24", strict=False)
        for host in net.hosts():
            text = str(host)
            if text not in own and text not in hosts:
                hosts.append(text)
    return hosts


def candidate_range(first_ip: str, count: int, port: int = COMMAND_PORT) -> list[Address]:
    """``count`` consecutive addresses from ``first_ip`` on ``port`` (the SITL's layout)."""
    first = ipaddress.ip_address(first_ip)
    return [(str(first + i), port) for i in range(count)]


def scan(
    transport: TelloTransport,
    candidates: Sequence[Address],
    n: int,
    timeout_s: float = 10.0,
) -> list[FoundDrone]:
    """Send ``command`` to every candidate until ``n`` answer ``ok`` or ``timeout_s`` passes.

    Returns the drones found (in candidate order) with their serials; raises
    :class:`ScanError` naming those found when fewer than ``n`` answered. Handles of silent
    candidates are dropped from the transport.
    """
    clock = transport.clock
    deadline = clock.now() + timeout_s
    changed = threading.Event()
    answered: dict[Address, bool] = {}
    pending: dict[Address, Future[Reply]] = {}

    def probe(addr: Address) -> None:
        fut = transport.drone(addr).submit("command")
        fut.add_done_callback(lambda _f: changed.set())
        pending[addr] = fut

    for addr in candidates:
        probe(addr)
    while True:
        for addr, fut in list(pending.items()):
            if not fut.done():
                continue
            reply = fut.result()
            if reply.kind is ReplyKind.OK:
                answered[addr] = True
                del pending[addr]
            elif clock.now() < deadline:
                probe(addr)  # DJI re-sends `command` to the silent ones until enough answer
        if len(answered) >= n or clock.now() >= deadline:
            break
        changed.clear()
        clock.wait(changed, min(1.0, max(0.0, deadline - clock.now())))
    for addr in pending:
        transport.forget(addr)
    found: list[FoundDrone] = []
    for addr in candidates:
        if addr in answered:
            reply = transport.drone(addr).send("sn?")
            serial = str(reply.value) if reply.kind is ReplyKind.VALUE else "?"
            found.append(FoundDrone(addr, serial))
    if len(found) < n:
        names = ", ".join(f"{a[0]}:{a[1]} ({f.serial})" for f in found for a in [f.address])
        span = _describe(candidates)
        raise ScanError(
            f"scan {n}: found {len(found)} of {n} drones within {timeout_s:g} s "
            f"[{names or 'none'}]; searched {span}"
        )
    return found[:n] if len(found) > n else found


def _describe(candidates: Sequence[Address]) -> str:
    if not candidates:
        return "no addresses"
    if len(candidates) == 1:
        return f"{candidates[0][0]}:{candidates[0][1]}"
    return f"{len(candidates)} addresses {candidates[0][0]} … {candidates[-1][0]}"


def local_ipv4_interfaces() -> list[tuple[str, str]]:
    """``(address, netmask)`` of each IPv4 interface (Linux ioctls; empty elsewhere).

    Only for :func:`subnets_24` on a real network; tests never send to what it returns.
    """
    try:
        import fcntl
    except ImportError:  # not POSIX
        return []
    import socket
    import struct

    siocgifaddr, siocgifnetmask = 0x8915, 0x891B
    out: list[tuple[str, str]] = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _, name in socket.if_nameindex():
            req = struct.pack("256s", name.encode()[:15])
            try:
                addr = fcntl.ioctl(s.fileno(), siocgifaddr, req)[20:24]
                mask = fcntl.ioctl(s.fileno(), siocgifnetmask, req)[20:24]
            except OSError:
                continue
            out.append((socket.inet_ntoa(addr), socket.inet_ntoa(mask)))
    return out
