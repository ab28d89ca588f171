"""`skylamp setup-ap SSID PASSWORD [--drone IP[:PORT]]`: join a Tello to the swarm's network."""

from __future__ import annotations

import argparse

from planner.errors import SkylampError

HELP = "tell a Tello on its own access point to join network SSID (DJI's station mode)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("ssid", metavar="SSID", help="the network the drone is to join")
    parser.add_argument("password", metavar="PASSWORD", help="its WPA2 passphrase (8-63)")
    parser.add_argument(
        "--drone", default="192.168.10.1:8889", metavar="IP[:PORT]",
        help="the drone on its own access point (default 192.168.10.1:8889)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from gcs.tello.setup_ap import check_credentials, join_network
    from planner.clock import WallClock

    check_credentials(args.ssid, args.password)  # before any datagram
    ip, _, port = args.drone.partition(":")
    try:
        address = (ip, int(port or 8889))
    except ValueError:
        raise SkylampError(f"--drone {args.drone!r}: expected IP[:PORT]") from None
    local = "127.0.0.1" if ip.startswith("127.") else "0.0.0.0"
    answer = join_network(address, args.ssid, args.password, clock=WallClock(), local_ip=local)
    print(f"{ip}: {answer}; it reboots and joins {args.ssid} (find it there with `sn?`)")
    return 0
