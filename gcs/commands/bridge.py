"""`skylamp bridge`: expose each Tello as a MAVLink vehicle (system id 1..N in order given).

Thin: parse, build a :class:`bridge.server.BridgeConfig`, run until SIGINT/SIGTERM (the CLI's
stop token). Without
``--mavlink`` the vehicles talk to ``udpout:127.0.0.1:14550`` (a QGroundControl on this host);
every link is loopback unless an address is given explicitly.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from typing import Any

from rich.console import Console

from gcs import argtypes
from planner.errors import SkylampError
from planner.tello import COMMAND_PORT, STATE_PORT

STOPPABLE = True
HELP = "expose each Tello as a MAVLink vehicle for QGroundControl, MAVProxy or MAVSDK"


def _tello(text: str) -> tuple[str, int]:
    host, _, port = text.partition(":")
    try:
        return host, int(port) if port else COMMAND_PORT
    except ValueError:
        raise argparse.ArgumentTypeError(f"--tello {text!r}: expected IP[:PORT]") from None


def _pad_homes(home: tuple[float, float, float], n: int) -> tuple[tuple[float, float, float], ...]:
    """Each Tello's home: pad k of the default grid east/south of the base (where
    ``skylamp sim`` puts its drones and ``skylamp run`` expects vehicle k)."""
    from planner.geo import enu_to_geo
    from planner.scenario import Origin, pad_grid

    origin = Origin(*home)
    return tuple(enu_to_geo(origin, x, y, 0.0) for x, y in pad_grid((0.0, 0.0), n))


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--home {text!r}: expected LAT,LON,ALT") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"--home {text!r}: latitude/longitude out of range")
    return lat, lon, alt


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--param {text!r}: expected NAME=VALUE") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--tello",
        action="append",
        type=_tello,
        required=True,
        metavar="IP[:PORT]",
        help="a Tello (repeat; system ids 1..N in order)",
    )
    parser.add_argument(
        "--mavlink",
        type=argtypes.link_url,
        action="append",
        metavar="URL",
        help="pymavlink URL (repeat): udpout:HOST:PORT (default "
        "udpout:127.0.0.1:14550), udpin:, tcpin:, /dev/ttyUSB0,57600",
    )
    parser.add_argument(
        "--home",
        type=_home,
        metavar="LAT,LON,ALT",
        help="geodetic position of the base (default 39.9929,116.3964,45); Tello k stands on "
        "pad k of the default pad grid from it (docs/separation.md#pads)",
    )
    parser.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing key file (hex, 32 bytes, or a passphrase)",
    )
    parser.add_argument(
        "--param",
        action="append",
        type=_param,
        default=[],
        metavar="NAME=VALUE",
        help="initial parameter value (repeat)",
    )
    parser.add_argument(
        "--speed",
        type=argtypes.speed,
        default=1.0,
        help="clock speed, to match a SITL started with the same --speed",
    )
    parser.add_argument(
        "--local-ip",
        default=None,
        help="address for the Tello sockets (default 127.0.0.1 for loopback Tellos, else 0.0.0.0)",
    )
    parser.add_argument("--state-port", type=argtypes.port, default=STATE_PORT,
                        help=f"Tello state port to listen on (default {STATE_PORT})")  # fmt: skip
    parser.add_argument("--pad", action="append", default=[], metavar="MID,X,Y", type=argtypes.pad,
                        help="a mission pad on the floor, metres east, north of --home "
                        "(repeat): the drones fix their position over it and re-centre on it "
                        "before landing there (docs/bridge.md#position-in-the-field)")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from bridge.server import DEFAULT_HOME, Bridge, BridgeConfig
    from planner.clock import ScaledClock
    from planner.geo import Origin, enu_to_geo

    if not args.speed > 0:
        raise SkylampError(f"--speed must be > 0, got {args.speed}")
    local_ip = args.local_ip
    if local_ip is None:
        loopback = all(ip.startswith("127.") for ip, _ in args.tello)
        local_ip = "127.0.0.1" if loopback else "0.0.0.0"
    home = args.home or DEFAULT_HOME
    mids = [mid for mid, _, _ in args.pad]
    if len(set(mids)) != len(mids):
        raise SkylampError(f"--pad: pad m{max(mids, key=mids.count)} given twice")
    pads = tuple((mid, *enu_to_geo(Origin(*home), x, y, 0.0)[:2]) for mid, x, y in args.pad)
    cfg = BridgeConfig(
        tellos=args.tello,
        mavlink_urls=args.mavlink or ["udpout:127.0.0.1:14550"],
        home=args.home or DEFAULT_HOME,
        homes=_pad_homes(args.home or DEFAULT_HOME, len(args.tello)),
        signing_key=args.signing_key,
        params=dict(args.param),
        local_ip=local_ip,
        state_port=args.state_port,
        pads=pads,
    )
    bridge = Bridge(cfg, clock=ScaledClock(args.speed))
    stop = args.stop
    console = Console(highlight=False)
    try:
        bridge.start()
    except OSError as exc:
        raise SkylampError(f"cannot open the bridge's sockets: {exc.strerror or exc}") from None
    try:
        for v, (ip, port) in zip(bridge.vehicles, cfg.tellos, strict=True):
            console.print(f"system {v.sysid}: Tello {ip}:{port}")
        for link in bridge.links:
            where = f" (bound {link.address[0]}:{link.address[1]})" if link.address else ""
            console.print(f"link {link.url}{where}")
        print("ready", flush=True)
        watch = _LinkConsole(bridge, cfg.tellos, console)
        while not stop.wait(0.5):
            for line in bridge.take_faults():  # caught in the loop: the operator must see it
                console.print(f"[red]bridge fault[/red] {line}", markup=True)
            watch.poll()
    finally:
        bridge.close()
    return 0


class _LinkConsole:
    """Says on the console when a Tello's link comes or goes, and when one never answered —
    the first thing an operator must know, before any ground station blames its telemetry."""

    NEVER_ANSWERED_S = 5.0  # wall seconds after ready

    def __init__(self, bridge: Any, tellos: Sequence[tuple[str, int]], console: Console) -> None:
        self._bridge = bridge
        self._tellos = tellos
        self._console = console
        self._was: dict[int, bool] = {}
        self._since = time.monotonic()
        self._told_silent: set[int] = set()

    def poll(self) -> None:
        with self._bridge.lock:
            states = [(v.sysid, v.link_ok) for v in self._bridge.vehicles]
        for (sysid, ok), (ip, port) in zip(states, self._tellos, strict=True):
            before = self._was.get(sysid)
            self._was[sysid] = ok
            if ok and before is not True:
                if before is not None or sysid in self._told_silent:
                    self._console.print(f"system {sysid}: Tello {ip}:{port} link regained")
                continue
            if not ok and before is True:
                self._console.print(
                    f"[red]system {sysid}: Tello {ip}:{port} link lost[/red] (no state stream)",
                    markup=True,
                )
            elif (not ok and before is not True and sysid not in self._told_silent
                  and time.monotonic() - self._since >= self.NEVER_ANSWERED_S):  # fmt: skip
                self._told_silent.add(sysid)
                self._console.print(
                    f"[red]system {sysid}: Tello {ip}:{port} does not answer[/red] (no state "
                    "after 5 s: is it powered, in SDK mode, on this network?)",
                    markup=True,
                )
