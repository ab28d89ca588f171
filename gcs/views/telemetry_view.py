"""The dashboard's view of MAVLink vehicles: phases, drone rows and event lines from what
the vehicles report on a :class:`~gcs.link.mavlink_gcs.GcsLink`."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from gcs.link.mavlink_ids import Px4Mode
from gcs.link.telemetry import LandedState, VehicleTelemetry

if TYPE_CHECKING:
    from gcs.link.mavlink_gcs import GcsLink


def vehicle_phase(v: VehicleTelemetry, now_s: float, lost_after_s: float) -> str:
    """The dashboard phase of a vehicle from its telemetry alone (see ``gcs.views.dashboard``)."""
    if v.heartbeat_age_s(now_s) > lost_after_s or (v.critical and v.link_lost):
        return "lost"
    if v.landed_state == LandedState.TAKEOFF:
        return "taking off"
    home = v.mode in (Px4Mode.RTL, Px4Mode.LAND)
    if v.landed_state == LandedState.LANDING or (v.landed_state == LandedState.IN_AIR and home):
        return "returning"
    if v.landed_state == LandedState.IN_AIR:
        return "en route" if v.mode == Px4Mode.MISSION else "hovering"
    return "landed" if v.reached else "idle"


def drone_views(
    vehicles: dict[int, VehicleTelemetry],
    now_s: float,
    *,
    lost_after_s: float = 5.0,
    phases: dict[int, str] | None = None,
    lighting_left_s: dict[int, float] | None = None,
    labels: dict[int, str] | None = None,
) -> list[Any]:
    """One ``gcs.views.dashboard.DroneView`` per vehicle; ``phases`` overrides (the run knows
    which vehicle is lighting)."""
    from gcs.views.dashboard import DroneView

    out = []
    for sysid in sorted(vehicles):
        v = vehicles[sysid]
        phase = (phases or {}).get(sysid) or vehicle_phase(v, now_s, lost_after_s)
        seq = "" if v.mission_seq is None else f"item {v.mission_seq}"
        out.append(
            DroneView(
                number=sysid,
                serial=(labels or {}).get(sysid, f"sysid {sysid}"),
                address=v.mode,
                phase=phase,
                battery_pct=v.battery_pct,
                height_m=v.up_m if v.up_m is not None else v.relative_alt_m,
                yaw_deg=v.yaw_deg,
                last_command=seq,
                last_reply=v.last_text or "",
                lighting_left_s=(lighting_left_s or {}).get(sysid),
            )
        )
    return out


class TelemetryEvents:
    """Event lines for the dashboard from what the vehicles say: STATUSTEXT, mode and
    landed-state changes, mission items reached. Fed by a :class:`GcsLink` listener."""

    def __init__(self, link: GcsLink, *, max_events: int = 200) -> None:
        self.link = link
        self._lock = threading.Lock()
        self._lines: list[tuple[float, str, str]] = []
        self._last: dict[int, tuple[str, str]] = {}
        self._max = max_events
        self._t0 = link.clock.now()

    def on_message(self, msg: Any, now_s: float) -> None:
        kind = msg.get_type()
        sysid = msg.get_srcSystem()
        t = now_s - self._t0
        line: tuple[float, str, str] | None = None
        if kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            level = "error" if msg.severity <= 2 else "warn" if msg.severity <= 4 else "info"
            line = (t, f"vehicle {sysid}: {text.rstrip(chr(0))}", level)
        elif kind == "MISSION_ITEM_REACHED":
            line = (t, f"vehicle {sysid}: reached item {msg.seq}", "info")
        elif kind in ("HEARTBEAT", "EXTENDED_SYS_STATE"):
            v = self.link.vehicle(sysid)
            if v is None:
                return
            now = (v.mode, v.landed_state)
            if self._last.get(sysid) != now:
                if sysid in self._last:
                    line = (t, f"vehicle {sysid}: {v.mode}, {v.landed_state}", "info")
                self._last[sysid] = now
        if line is not None:
            with self._lock:
                self._lines.append(line)
                del self._lines[: -self._max]

    def frame_source(self, title: str) -> Callable[[], Any]:
        from gcs.views.dashboard import DashboardFrame, EventLine

        def source() -> Any:
            now = self.link.clock.now()
            vehicles = self.link.vehicles()
            views = drone_views(vehicles, now)
            with self._lock:
                lines = [EventLine(t, text, level) for t, text, level in self._lines[-40:]]
            flying = sum(1 for d in views if d.phase not in ("idle", "landed", "lost"))
            totals = {"vehicles": str(len(views)), "flying": str(flying)}
            return DashboardFrame(
                title, now - self._t0, views, lines, totals, id_columns=("vehicle", "mode")
            )

        return source


def telemetry_events(link: GcsLink) -> TelemetryEvents:
    """A :class:`TelemetryEvents` listening on ``link`` (which asks the vehicles for what the
    dashboard shows besides what the station reads: the heading)."""
    from gcs.link.telemetry import DASHBOARD_STREAMS_HZ

    events = TelemetryEvents(link)
    link.add_listener(events.on_message)
    link.ask_streams(DASHBOARD_STREAMS_HZ)
    return events
