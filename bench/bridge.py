"""Benchmark the MAVLink bridge: 20 vehicles on one UDP link with full telemetry.

    python bench/bridge.py [--vehicles 20] [--seconds 10] [--items 200] [--joystick 10]
    python bench/bridge.py --joystick-only      # only the joystick figure (10 vehicles)

Runs N SITL Tellos (in-process, loopback, OS-assigned ports) behind one bridge whose one link
is ``udpout`` to a pymavlink listener in this process, on the wall clock (speed 1: telemetry at
its real rates). Reported, all measured here in this run:

* *CPU*: the bridge thread's own CPU time (``/proc/self/task/TID/stat``) over the window,
  as a fraction of one core. Target < 1 core.
* *rates kept*: messages per second received per vehicle and type, against the configured
  rate (``bridge.telemetry.DEFAULT_RATES_HZ``); the worst vehicle's fraction is shown (a
  window of 10 s holds 9 or 10 one-hertz messages depending on phase: 90 % is "all kept").
* *command → SDK string latency*: from sending COMMAND_LONG DO_SET_RELAY (lamp) to a vehicle
  until the transport puts its ``EXT led`` datagram on the wire (a transport listener),
  median / p95 / max over the samples. Target < 10 ms.
* *mission upload*: MISSION_COUNT → MISSION_ACK for ``--items`` waypoints from a pymavlink
  client answering each MISSION_REQUEST_INT. Target < 1 s.
* *joystick → rc latency*: ``--joystick`` vehicles (10) take off and enter Position; each
  gets MANUAL_CONTROL at ``--joystick-hz`` (20, QGC's 10-25 Hz) for ``--joystick-seconds``,
  the forward stick changing every message (its sign alternating, so the drones stay near
  their pads); from each MANUAL_CONTROL sent until the transport puts that stick's ``rc``
  string on the wire (median / p99 / max). Target < 10 ms.

Baseline (this machine, 2 cores shared with other work, one run of the defaults): printed
with each figure (:data:`BASELINE`) and recorded in ``docs/bridge.md#tests-and-benchmark``.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import statistics
import sys
import threading
import time
from collections import Counter
from pathlib import Path

# This file is named bridge.py: drop its folder from the path, or `import bridge` finds it.
_HERE = str(Path(__file__).resolve().parent)
sys.path[:] = [p for p in sys.path if str(Path(p or ".").resolve()) != _HERE]

from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from bridge.manual import RC_MAX_HZ, sticks_rc  # noqa: E402
from bridge.mavlink_dialect import mavlink as m  # noqa: E402
from bridge.modes import Mode, Phase  # noqa: E402
from bridge.server import Bridge, BridgeConfig  # noqa: E402
from bridge.telemetry import DEFAULT_RATES_HZ  # noqa: E402
from bridge.transport import TelloTransport  # noqa: E402
from planner.clock import ScaledClock  # noqa: E402
from planner.geo import Origin, enu_to_geo  # noqa: E402
from sim.swarm import Swarm, SwarmConfig  # noqa: E402

HOME = Origin(39.9929, 116.3964, 45.0)
BASELINE = {  # one run of the defaults on the 2-core development machine (docs/bridge.md)
    # 10 vehicles at 20 Hz, 1000 sticks, on a 2-core machine at load average 7.4 (8 engineers'
    # work); the same path at load 4.6-6.5 ran median 3.6-4.8 ms, p99 17-32 ms.
    "joystick": "median 9.71 ms, p99 63.17 ms (load 7.4)",
}


def thread_cpu_s(native_id: int) -> float:
    """utime + stime of one thread of this process, in seconds."""
    fields = Path(f"/proc/self/task/{native_id}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Listener:
    """A pymavlink GCS on udpin that counts everything per (sysid, type) in its own thread."""

    def __init__(self) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255,
                                               source_component=190)  # fmt: skip
        self.parser = m.MAVLink(None)
        self.parser.robust_parsing = True
        self.enc = m.MAVLink(self.conn, srcSystem=255, srcComponent=190)
        self.counts: Counter[tuple[int, str]] = Counter()
        self.counting = False
        self.inbox: list[m.MAVLink_message] = []
        self.cond = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        host, port = self.conn.port.getsockname()[:2]
        return f"udpout:{host}:{port}"

    def _run(self) -> None:
        import select

        sock = self.conn.port
        while not self._stop.is_set():
            ready, _, _ = select.select([sock], [], [], 0.1)
            if not ready:
                continue
            while True:
                try:
                    data, addr = sock.recvfrom(65535)
                except BlockingIOError:
                    break
                self.conn.clients.add(addr)  # so the udpin socket can answer the bridge
                self.conn.clients_last_alive[addr] = time.time()
                for msg in self.parser.parse_buffer(bytearray(data)) or []:
                    kind = msg.get_type()
                    if self.counting:
                        self.counts[(msg.get_srcSystem(), kind)] += 1
                    if kind in ("MISSION_REQUEST_INT", "MISSION_ACK", "COMMAND_ACK"):
                        with self.cond:
                            self.inbox.append(msg)
                            self.cond.notify_all()

    def wait(self, kind: str, sysid: int, timeout_s: float = 5.0) -> m.MAVLink_message:
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while True:
                for i, msg in enumerate(self.inbox):
                    if msg.get_type() == kind and msg.get_srcSystem() == sysid:
                        return self.inbox.pop(i)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no {kind} from {sysid}")
                self.cond.wait(left)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.conn.close()


def upload_items(n: int) -> list[m.MAVLink_mission_item_int_message]:
    rng = random.Random(1)
    items = []
    for seq in range(n):
        r, a = rng.uniform(0, 25), rng.uniform(0, 6.283)
        lat, lon, _ = enu_to_geo(HOME, r * math.cos(a), r * math.sin(a))
        items.append(m.MAVLink_mission_item_int_message(
            1, 1, seq, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_NAV_WAYPOINT, int(seq == 0),
            1, 0, 0, 0, float("nan"), round(lat * 1e7), round(lon * 1e7), 1.5, 0))  # fmt: skip
    return items


def stick_x(k: int) -> int:
    """The k-th forward stick: a new value every message, alternating sign."""
    return (1 if k % 2 else -1) * (200 + (k * 37) % 700)


def joystick_latency(
    gcs: Listener, bridge: Bridge, sends: dict[tuple[str, str], list[float]],
    addresses: list[tuple[str, int]], hz: float, seconds: float,
) -> tuple[list[tuple[float, float]], int] | str:  # fmt: skip
    """Take the vehicles off, fly them by MANUAL_CONTROL in Position: per stick that went out,
    its latency and the gap since that vehicle's previous stick (ms); and how many were
    coalesced (never sent)."""
    sysids = list(range(1, len(addresses) + 1))
    for sysid in sysids:
        gcs.enc.command_long_send(sysid, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        gcs.wait("COMMAND_ACK", sysid)
        gcs.enc.command_long_send(sysid, 1, m.MAV_CMD_NAV_TAKEOFF, 0, *[math.nan] * 7)
        gcs.wait("COMMAND_ACK", sysid)

    def up(b: Bridge) -> bool:
        return all(b.vehicle(s).phase is Phase.AIRBORNE and b.vehicle(s).mode is Mode.HOLD
                   and not b.vehicle(s).main_busy for s in sysids)  # fmt: skip

    if not bridge.wait_for(up, 40):
        return "not every joystick vehicle took off"
    sent: list[tuple[int, str, float]] = []
    for sysid in sysids:  # a first stick, then Position (refused without one)
        gcs.enc.manual_control_send(sysid, 0, 0, 500, 0, 0)
        gcs.enc.set_mode_send(sysid, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(Mode.POSCTL))
    if not bridge.wait_for(lambda b: all(b.vehicle(s).mode is Mode.POSCTL for s in sysids), 5):
        return "Position mode not entered"
    period = 1.0 / hz
    start = time.perf_counter()
    k = 0
    while time.perf_counter() - start < seconds:
        for sysid in sysids:
            x = stick_x(k)
            text = sticks_rc(x, 0, 500, 0).text
            sent.append((sysid, text, time.perf_counter()))
            gcs.enc.manual_control_send(sysid, x, 0, 500, 0, 0)
        k += 1
        # The stream's own pace (QGC's joystick timer), not a synchronisation.
        time.sleep(max(0.0, start + k * period - time.perf_counter()))
    time.sleep(0.2)  # let the last rc strings leave before reading the stamps
    lat_ms: list[tuple[float, float]] = []
    previous: dict[int, float] = {}
    for sysid, text, t in sent:
        stamps = sends.get((addresses[sysid - 1][0], text), [])
        after = [s for s in stamps if s >= t]
        gap_ms = (t - previous.get(sysid, -math.inf)) * 1000
        previous[sysid] = t
        if after:
            lat_ms.append(((after[0] - t) * 1000, gap_ms))
    for sysid in sysids:
        gcs.enc.command_long_send(sysid, 1, m.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
    # A stick not sent at all was superseded while the 25 Hz cap held it (the latest wins).
    return lat_ms, len(sent) - len(lat_ms)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--items", type=int, default=200)
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--joystick", type=int, default=10, help="vehicles flown by joystick")
    ap.add_argument("--joystick-hz", type=float, default=20.0)
    ap.add_argument("--joystick-seconds", type=float, default=5.0)
    ap.add_argument("--joystick-only", action="store_true", help="only the joystick figure")
    args = ap.parse_args()
    if args.joystick_only:
        args.vehicles = args.joystick
    console = Console(highlight=False)
    clock = ScaledClock(1.0)
    gcs = Listener()
    sends: dict[tuple[str, int], list[float]] = {}
    rc_sends: dict[tuple[str, str], list[float]] = {}  # (drone IP, rc text) -> send times
    joy: tuple[list[tuple[float, float]], int] | str = ([], 0)
    counts: dict[tuple[int, str], int] = {}
    lat_ms: list[float] = []
    upload_s, ack, wall, cpu, proc_cpu = 0.0, None, 0.0, 0.0, 0.0
    try:
        with (
            TelloTransport(local_ip="127.0.0.1", command_port=0, state_port=0, clock=clock) as tp,
            Swarm.start(SwarmConfig(n=args.vehicles, first_ip="127.0.60.11", port=0,
                                    state_port=tp.state_port), clock=clock) as swarm,
        ):  # fmt: skip

            def on_event(ev) -> None:
                if ev.kind == "send" and ev.text.startswith("EXT led"):
                    sends.setdefault(tuple(ev.address), []).append(time.perf_counter())
                elif ev.kind == "send" and ev.text.startswith("rc "):
                    key = (ev.address[0], ev.text)
                    rc_sends.setdefault(key, []).append(time.perf_counter())

            tp.add_listener(on_event)
            cfg = BridgeConfig(tellos=[d.address for d in swarm.drones],
                               mavlink_urls=[gcs.url], home=(HOME.lat_deg, HOME.lon_deg,
                                                             HOME.alt_m))  # fmt: skip
            with Bridge(cfg, clock=clock, transport=tp) as bridge:
                if not bridge.wait_for(lambda b: all(v.link_ok for v in b.vehicles), 20):
                    console.print("[red]not every Tello link came up[/red]")
                    return 1
                addresses = [d.address for d in swarm.drones[: args.joystick]]

                def fly_joystick() -> tuple[list[tuple[float, float]], int] | str:
                    return joystick_latency(gcs, bridge, rc_sends, addresses,
                                            args.joystick_hz, args.joystick_seconds)  # fmt: skip

                if args.joystick_only:
                    joy = fly_joystick()
                    errors = bridge.errors
                    return report_joystick(console, args, joy, errors)
                tid = bridge._thread.native_id  # type: ignore[union-attr]
                assert tid is not None  # the bridge's I/O thread is running
                # 1. Telemetry and CPU over a window.
                cpu0, t0 = thread_cpu_s(tid), time.perf_counter()
                proc0 = sum(os.times()[:2])
                gcs.counting = True
                time.sleep(args.seconds)  # a measurement window, not synchronisation
                gcs.counting = False
                wall = time.perf_counter() - t0
                cpu = (thread_cpu_s(tid) - cpu0) / wall
                proc_cpu = (sum(os.times()[:2]) - proc0) / wall
                counts = dict(gcs.counts)
                # 2. Command → SDK string latency.
                lat_ms = []
                rng = random.Random(2)
                for k in range(args.samples):
                    sysid = rng.randrange(1, args.vehicles + 1)
                    addr = swarm.drones[sysid - 1].address
                    before = len(sends.get(addr, []))
                    sent = time.perf_counter()
                    gcs.enc.command_long_send(sysid, 1, m.MAV_CMD_DO_SET_RELAY, 0, 0, k % 2,
                                              0, 0, 0, 0, 0)  # fmt: skip
                    gcs.wait("COMMAND_ACK", sysid)  # IN_PROGRESS
                    gcs.wait("COMMAND_ACK", sysid)  # final
                    stamps = sends.get(addr, [])
                    if len(stamps) > before:
                        lat_ms.append((stamps[before] - sent) * 1000)
                # 3. Mission upload.
                items = upload_items(args.items)
                t = time.perf_counter()
                gcs.enc.mission_count_send(1, 1, len(items), 0)
                while True:
                    try:
                        req = gcs.wait("MISSION_REQUEST_INT", 1, 0.0)
                    except TimeoutError:
                        try:
                            ack = gcs.wait("MISSION_ACK", 1, 0.0)
                            break
                        except TimeoutError:
                            with gcs.cond:
                                gcs.cond.wait(1.0)
                            continue
                    gcs.enc.send(items[req.seq])
                upload_s = time.perf_counter() - t
                # 4. Joystick → rc latency (last: it flies the drones).
                if args.joystick:
                    joy = fly_joystick()
                errors = bridge.errors
    finally:
        gcs.close()

    table = Table(title=f"bridge: {args.vehicles} vehicles, one UDP link, {wall:.1f} s window")
    table.add_column("stream")
    table.add_column("configured Hz", justify="right")
    table.add_column("mean Hz / vehicle", justify="right")
    table.add_column("worst vehicle kept", justify="right")
    for name, rate in DEFAULT_RATES_HZ.items():
        if rate <= 0:
            continue  # off unless a ground station asks for it
        per = [counts.get((s, name), 0) / wall for s in range(1, args.vehicles + 1)]
        table.add_row(name, f"{rate:g}", f"{statistics.fmean(per):.2f}",
                      f"{min(per) / rate:.0%}")  # fmt: skip
    console.print(table)
    total = sum(counts.values()) / wall
    console.print(f"messages received: {total:.0f}/s in all")
    console.print(f"bridge thread CPU: {cpu:.2f} core (target < 1); whole process (SITL, "
                  f"transport, listener included): {proc_cpu:.2f} core")  # fmt: skip
    if lat_ms:
        q = statistics.quantiles(lat_ms, n=20)
        console.print(
            f"command → SDK string: median {statistics.median(lat_ms):.2f} ms, "
            f"p95 {q[18]:.2f} ms, max {max(lat_ms):.2f} ms over {len(lat_ms)} (target < 10 ms)"
        )
    result = "ACCEPTED" if ack.type == 0 else f"result {ack.type}"
    console.print(f"mission upload: {args.items} items in {upload_s * 1000:.0f} ms ({result}; "
                  "target < 1 s)")  # fmt: skip
    if args.joystick:
        report_joystick(console, args, joy, None)
    console.print(f"bridge errors: {errors}")
    return 0


def _figures(ms: list[float]) -> str:
    q = statistics.quantiles(ms, n=100) if len(ms) > 1 else ms * 99
    return f"median {statistics.median(ms):.2f} ms, p99 {q[98]:.2f} ms, max {max(ms):.2f} ms"


def report_joystick(console: Console, args: argparse.Namespace,
                    result: tuple[list[tuple[float, float]], int] | str,
                    errors: int | None) -> int:  # fmt: skip
    if isinstance(result, str) or not result[0]:
        console.print(f"[red]joystick: {result or 'no stick went out'}[/red]")
        return 1
    joy, coalesced = result
    every = [lat for lat, _ in joy]
    # A stick sooner than the 25 Hz cap allows (bridge.manual.RC_MAX_HZ, a burst of 2) waits
    # for it by design; how many came that soon after the one before, as sent:
    soon = sum(gap < 1000 / RC_MAX_HZ for _, gap in joy)
    console.print(
        f"joystick MANUAL_CONTROL → rc string ({args.joystick} vehicles at "
        f"{args.joystick_hz:g} Hz, {args.joystick_seconds:g} s, target < 10 ms): "
        f"{_figures(every)} over {len(every)} sticks ({soon} sent within 40 ms of the one "
        f"before, {coalesced} coalesced); baseline {BASELINE['joystick']}"
    )
    if errors is not None:
        console.print(f"bridge errors: {errors}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
