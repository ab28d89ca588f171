"""The flight log of a run: JSON lines, flushed as written, plus DJI's text log beside it.

``flight.jsonl`` has one object per line with a ``type``:

* ``command`` — one per command a drone finished: ``t_s`` (when it finished), ``drone``,
  ``serial``, ``address``, ``line`` (flight-text line), ``command``, ``attempt`` (sends it
  took), ``reply``, ``kind`` (ok/value/error/timeout/no_reply/cancelled), ``error``,
  ``inferred`` (no reply, the state stream showed the move ran), ``sent_s``, ``replied_s``,
  ``battery_pct`` and ``height_cm`` from the state stream at that moment;
* ``send`` — every datagram put on the wire (``attempt`` > 1 is a retry; ``keepalive``);
* ``state`` — a state sample per drone per simulated second (``battery_pct``, ``height_cm``,
  ``yaw_deg``, ``motor_time_s``);
* ``event`` — what the runner decided or saw (``event``: scan, bind, battery_low, lost,
  failed, landing_all, sync_timeout, interrupted, …, plus fields).

Times ``t_s`` are the shared clock's seconds since the run started (simulated under the SITL);
``wall`` is Unix time. Each line is flushed as written, so a crash loses nothing already done.

The DJI text log (``docs/tello-sdk.md#swarm-script``: ``------ / Drone: n / id: / command: /
response: / start time: / end_time: / duration:``) is written on :meth:`FlightLog.close`, named as
DJI's script names it (``%a-%d-%b-%Y_%H-%M-%S-%Z.txt``, the run's start). Its datetimes are the
run's start plus clock seconds, so under the SITL durations are the drones' own.
"""

from __future__ import annotations

import json
import threading
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any, TextIO

from bridge.tello_protocol import Reply

__all__ = ["FlightLog", "read_log"]


class FlightLog:
    """Thread-safe writer of ``flight.jsonl`` (and the DJI text log on close)."""

    def __init__(self, directory: str | Path, start_s: float) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.start_s = start_s
        self.start_wall = time.time()
        self.path = self.directory / "flight.jsonl"
        self._file: TextIO = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - close()
        self._lock = threading.Lock()
        self._dji: dict[int, list[tuple[str, str | None, float, float]]] = {}
        stamp = time.strftime("%a-%d-%b-%Y_%H-%M-%S-%Z", time.localtime(self.start_wall))
        self.dji_path = self.directory / f"{stamp}.txt"

    def _t(self, clock_s: float) -> float:
        return round(clock_s - self.start_s, 4)

    def write(self, record: dict[str, Any]) -> None:
        record.setdefault("wall", round(time.time(), 3))
        line = json.dumps(record, separators=(",", ":"))
        with self._lock:
            if not self._file.closed:
                self._file.write(line + "\n")
                self._file.flush()

    def command(
        self,
        now_s: float,
        *,
        drone: int,
        serial: str,
        address: tuple[str, int],
        line: int | None,
        reply: Reply,
        battery_pct: float | None,
        height_cm: float | None,
    ) -> None:
        sent = reply.sent_at_s if reply.sent_at_s is not None else now_s
        done = reply.replied_at_s if reply.replied_at_s is not None else now_s
        self.write(
            {
                "type": "command",
                "t_s": self._t(now_s),
                "drone": drone,
                "serial": serial,
                "address": f"{address[0]}:{address[1]}",
                "line": line,
                "command": reply.command,
                "attempt": reply.attempts,
                "reply": reply.text,
                "kind": reply.kind.value,
                "error": reply.error.value if reply.error else None,
                "inferred": reply.inferred,
                "sent_s": self._t(sent),
                "replied_s": self._t(done),
                "battery_pct": battery_pct,
                "height_cm": height_cm,
            }
        )
        answer = reply.text if reply.kind.value in ("ok", "value", "error") else None
        with self._lock:
            self._dji.setdefault(drone, []).append((reply.command, answer, sent, done))

    def send(
        self,
        now_s: float,
        *,
        drone: int,
        text: str,
        attempt: int,
        keepalive: bool,
        frame_index: int | None = None,
    ) -> None:
        row: dict[str, Any] = {
            "type": "send",
            "t_s": self._t(now_s),
            "drone": drone,
            "command": text,
            "attempt": attempt,
            "keepalive": keepalive,
        }
        if frame_index is not None:
            row["frame_index"] = frame_index  # the "Re" index every copy carried
        self.write(row)

    def state(self, now_s: float, *, drone: int, **values: float | None) -> None:
        self.write({"type": "state", "t_s": self._t(now_s), "drone": drone, **values})

    def event(self, now_s: float, event: str, **fields: Any) -> None:
        self.write({"type": "event", "t_s": self._t(now_s), "event": event, **fields})

    def close(self) -> None:
        with self._lock:
            if self._file.closed:
                return
            self._file.close()
            entries = {k: list(v) for k, v in self._dji.items()}
        self.dji_path.write_text(self._dji_text(entries), encoding="utf-8")

    def _dji_text(self, entries: dict[int, list[tuple[str, str | None, float, float]]]) -> str:
        base = datetime.fromtimestamp(self.start_wall, UTC).replace(tzinfo=None)
        out: list[str] = []
        for drone in sorted(entries):
            out.append("------")
            out.append(f"Drone: {drone}")
            for i, (cmd, answer, sent, done) in enumerate(entries[drone]):
                start = base + timedelta(seconds=sent - self.start_s)
                end = base + timedelta(seconds=done - self.start_s)
                out += [
                    f"id: {i}",
                    f"command: {cmd}",
                    f"response: {answer}",
                    f"start time: {start}",
                    f"end_time: {end}",
                    f"duration: {done - sent:.6f}",
                    "",
                ]
        return "\n".join(out) + "\n"

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_log(path: str | Path) -> list[dict[str, Any]]:
    """Every record of a ``flight.jsonl`` (a torn last line from a crash is skipped)."""
    records: list[dict[str, Any]] = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return records
