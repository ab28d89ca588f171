"""One simulated Tello EDU / RoboMaster TT: the vehicle model and the SDK as the drone speaks it.

Sans-I/O. :class:`SimTello` is fed ``(datagram text, now_s, peer)`` and ticked with ``now_s``;
each call returns the datagrams to send (:class:`Send`: a reply to a peer, or a state packet to
the state address). It never reads a clock, sleeps or touches a socket; :mod:`sim.server` does.
:meth:`SimTello.next_event_s` says when it next needs a tick (a move ending, the next 10 Hz
state packet), so an I/O loop can sleep exactly that long; the watchdog, the battery limits and
a pending reboot fall between ticks and are integrated at their exact instants regardless.

Theory of operation
-------------------
The model is a sequence of *segments* of constant speed and power: a move (straight line at
the set speed, or a ``curve``'s arc, then a settle in hover), takeoff, landing, hover, or
``rc`` flight (constant body-frame velocity and yaw rate, integrated in closed form).
:meth:`_advance` walks from the last time it was advanced to ``now_s`` boundary by boundary —
the end of a move, the 15 s watchdog, the instant the battery crosses the critical level, a
pending reboot — and integrates energy and motor time exactly over each piece. So the final
state depends only on what was received when, never on how often the model was ticked: a run
at ``--speed 20`` matches one at real time up to the jitter of datagram arrival times (a
``curve``'s power is taken at each piece's start, so it alone is exact only to the tick).

Phases (``model.phase``): ``landed`` → ``taking_off`` → ``hovering`` ⇄ ``moving`` →
``landing`` / ``auto_landing`` → ``landed``. What each command does in each phase:

=================  =========================================================================
before `command`   everything except ``command`` is ignored: no reply, no effect (recorded as
                   ``ignored``); the state stream starts only after ``command``.
`command`          ``ok`` at any time; the state stream goes to (sender's IP, state port).
reads, `EXT`       answered at once in every phase (the TT's ESP32 answers ``EXT`` itself).
motion             landed → ``error Motor stop`` (``takeoff``: ``error`` below the critical
                   battery); hovering → runs, replies ``ok`` when it ends; while another motion,
                   takeoff or landing runs → ``error Not joystick``; while landing by itself →
                   ``error Auto Land``; the k-th motion with the IMU fault → ``error No valid
                   imu``; ``go … mN``/``curve … mN``/``jump`` (no pads here) → ``error No valid
                   marker``; ``flip`` below 50 % battery → ``error``.
`land`             hovering → lands, ``ok`` at touch-down; during a move → the move answers
                   ``error Auto Land`` and the drone lands; while already landing → another
                   ``ok`` at touch-down; landed → ``error Motor stop``.
`stop`             ``ok``; stops a move where it is (the move never answers) and zeroes ``rc``.
`rc a b c d`       no reply; while hovering sets the body velocities until the next ``rc``,
                   ``stop`` or motion (a = right, b = forward, c = up, d = yaw cw; ±100 =
                   ±1 m/s, ±1 m/s, ±90 °/s). Ignored while a motion runs.
`emergency`        no reply; motors stop, the drone drops to the ground at once.
`ap`/`wifi`        ``OK,drone will reboot in 3s`` (landed; ``error`` in flight), then reboots:
                   SDK mode off, state stream off, motor time 0, lamp off; after
                   ``ap SSID PASS`` it is a client of SSID (``joined_ssid``, ``ssid?``), after
                   ``wifi SSID PASS`` its own access point is named SSID.
`reboot`           no reply, reboots at once (falls if flying).
`throwfly`         as ``takeoff`` (the SITL's throw always succeeds).
`motoron/off`      ``ok`` on the ground, ``error`` in flight (motor time does not run).
other set cmds     ``ok`` for a valid argument (``streamon``, ``mon``, ``setfps high``, …),
                   ``error`` for an invalid choice; ``port`` moves the state stream.
`Re…` framing      where the firmware speaks it (``speaks_re``; by default an ``RMTT``, not a
                   plain ``TELLO``): the payload runs once per index however many copies
                   arrive; a copy of an index still running is absorbed, a copy of an
                   answered one gets the same answer again; every reply carries the header
                   of the copy it answers; a new index runs again (``docs/tello-link.md``).
                   Firmware that does not speak it answers ``unknown command: …``.
=================  =========================================================================

Timing (simulated seconds): takeoff 6 s to 0.8 m; land ``max(4, 2 + h/0.5)`` s; a move
``distance/speed`` then a 0.5 s settle (speed = ``speed x``, default 100 cm/s; ``go``/``curve``
use their own speed; ``curve`` flies the circle through start, p1 and p2 at its speed);
rotation at 90 °/s then the settle; ``flip`` 1.5 s in place. Auto-land 15 s after the later of
the last datagram received and the end of the last motion, only while flying. Every datagram
counts, reads included (SDK 3.0 exempts only the TT open-source controller's own internal
``battery?`` polling, which never reaches the Wi-Fi side). The drone lands itself when the
battery reaches ``critical_pct`` (``planner.tello.AUTO_LAND_BATTERY_PCT``, 10 %) and refuses
``takeoff`` below it.

Energy: :class:`planner.energy.EnergyModel` ``flight_power_w(horizontal speed, climb, lamp)``
times the drone's ``power_factor``, drawn from ``capacity_j``; on the ground, powered, it draws
the avionics power (+ lamp). The swarm gives each drone a seeded spread of both, so measured
battery differs from the planner's forecast.

State-string conventions (what the transport may rely on)
----------------------------------------------------------
``yaw``: degrees clockwise from north (= the power-on heading), -180..180, rounded.
``pitch``/``roll``: 0. ``vgx``/``vgy``/``vgz``: velocity in **dm/s** (rounded) in the
**world frame**: vgx east, vgy north, vgz up (the real drone documents neither unit nor frame).
``h``: height above the base in cm. ``tof``: distance to the ground in cm, 10 on the ground
(what a landed Tello reports). ``bat``: battery %, rounded. ``time``: motor time in whole
seconds, counted while the motors run (taking off, flying, landing), reset by a reboot.
``baro``: metres, a per-drone base plus height. ``templ``/``temph``: °C, rising slowly with
motor time. ``agx/agy/agz``: 0, 0, -1000 (0.001 g, at rest).

Read replies: ``speed?`` → ``100.0``; ``battery?`` → ``87``; ``time?`` → ``12s``;
``height?`` → ``8dm``; ``tof?`` → ``801mm``; ``temp?`` → ``52~55C``; ``attitude?`` →
``pitch:0;roll:0;yaw:90;``; ``baro?`` → ``50.80``; ``acceleration?`` →
``agx:0.00;agy:0.00;agz:-1000.00;``; ``wifi?`` → ``90``; ``sdk?`` → ``30`` (``20`` for a
``TELLO``); ``sn?`` → the 14-char serial; ``hardware?`` → ``RMTT`` or ``TELLO``.
TT expansion: ``EXT led r g b`` / ``EXT led br t r g b`` / ``EXT led bl t r1 g1 b1 r2 g2 b2``
→ ``led ok`` (lamp on unless all zero); ``EXT mled …`` → ``matrix ok``; ``EXT tof?`` →
``tof N`` (mm); malformed → ``unknow command: led`` / ``unknow command: mled`` (DJI's spelling).
A ``TELLO`` (no expansion board) answers ``EXT …`` with ``unknown command: …``.
"""

from __future__ import annotations

import enum
import math
import random
import traceback
from collections.abc import MutableSequence
from dataclasses import dataclass
from typing import NamedTuple

from planner.energy import TELLO_TT, EnergyModel
from planner.tello import (
    AUTO_LAND_BATTERY_PCT,
    AUTO_LAND_SILENCE_S,
    DEFAULT_SPEED_CM_S,
    MOVE_SETTLE_S,
    STATE_PORT,
    STATE_RATE_HZ,
    TAKEOFF_DURATION_S,
    TAKEOFF_HEIGHT_M,
    CommandKind,
    SdkCommand,
    SdkSyntaxError,
    body_to_world_m,
    land_duration_s,
    parse_command,
)
from planner.tello_frame import HEADER_LEN, unframe
from sim.field import FieldConfig, FieldScene, PadFix, pad_fix
from sim.record import CommandRecord, Pose, SimRecord, TraceSample
from sim.state import StateValues, format_state

__all__ = ["CRITICAL_BATTERY_PCT", "Phase", "Send", "SendKind", "SimTello"]

Peer = tuple[str, int]

CRITICAL_BATTERY_PCT = AUTO_LAND_BATTERY_PCT  # lands itself here, refuses takeoff below
FLIP_MIN_BATTERY_PCT = 50.0
ROTATE_RATE_DEG_S = 90.0
FLIP_DURATION_S = 1.5
MIN_HEIGHT_M = 0.2  # `down` stops here rather than hitting the floor
RC_FULL_SPEED_MPS = 1.0
RC_FULL_CLIMB_MPS = 1.0
RC_FULL_YAW_DEG_S = 90.0
REBOOT_DELAY_S = 3.0
STATE_PERIOD_S = 1.0 / STATE_RATE_HZ
FRAME_MEMORY = 64  # framed indices a drone remembers (unsourced: enough for any re-send)
AP_REPLY = "OK,drone will reboot in 3s"
_EPS = 1e-9  # the smallest tolerance between instants; see _tol
_MAX_BOUNDARIES_PER_ADVANCE = 1000  # a few per call in practice; a backstop, not a limit
# How far before the last boundary found a still drone searches again (_advance_at_rest).
_REST_MARGIN_S = 1e-3


def _tol(t: float) -> float:
    """How close two instants near ``t`` must be to count as one: a few float steps at the
    clock's magnitude (1.9e-9 s at 1e7 s), never less than a nanosecond. A fixed tolerance
    would be below one float step on a clock that has run for days."""
    tol = 8.0 * math.ulp(t)
    return tol if tol > _EPS else _EPS  # max(_EPS, tol) without the call (per advance)


def _crossing_s(t0: float, used_j: float, threshold_j: float, power_w: float) -> float:
    """When the energy used reaches ``threshold_j`` drawing ``power_w`` from ``t0``."""
    if used_j >= threshold_j:
        return t0
    if power_w <= 0.0:
        return math.inf
    return t0 + (threshold_j - used_j) / power_w


class _Boundary(enum.Enum):
    """What can happen between two ticks, at an instant the model computes."""

    ARRIVE = "arrive"  # a move reaches its target and settles (velocity changes)
    SEGMENT_END = "segment_end"  # a move, takeoff or landing ends and answers
    WATCHDOG = "watchdog"  # 15 s without a datagram while hovering
    CRITICAL = "critical"  # the battery reaches the auto-land level
    EMPTY = "empty"  # the battery reaches 0
    REBOOT = "reboot"  # a pending `ap`/`wifi` reboot
    ATTI_LAND = "atti_land"  # 3 s without VPS above 6 m (field realism)
    OVERHEAT = "overheat"  # powered on the ground too long without `motoron` (field realism)


def landing_now(phase: Phase) -> bool:
    return phase in (Phase.LANDING, Phase.AUTO_LANDING)


class Phase(enum.Enum):
    LANDED = "landed"
    TAKING_OFF = "taking_off"
    HOVERING = "hovering"
    MOVING = "moving"
    LANDING = "landing"
    AUTO_LANDING = "auto_landing"


class SendKind(enum.Enum):
    REPLY = "reply"
    STATE = "state"


class Send(NamedTuple):  # a NamedTuple: one is built per state packet, so it must be cheap
    """A datagram to put on the wire: ``text`` to ``to``, produced at ``time_s``."""

    kind: SendKind
    text: str
    to: Peer
    time_s: float
    command_index: int | None = None


_STATE = SendKind.STATE
_new_tuple = tuple.__new__


@dataclass
class _Segment:
    """A motion from p0 (at t0) to p1 (reached at t_arrive), answered at t_end."""

    name: str
    t0: float
    t_arrive: float
    t_end: float
    p0: tuple[float, float, float, float]  # x, y, h, unwrapped yaw
    p1: tuple[float, float, float, float]
    then: Phase
    replies: list[tuple[int | None, Peer | None, str]]  # (record index, peer, reply) at the end
    record_index: int | None
    arc: _Arc | None = None  # a `curve` follows this circle instead of the straight line

    # Both run at every tick of a moving drone: written out per axis (no generator, no
    # min/max calls), with the same arithmetic in the same order.
    def pose_at(self, t: float) -> tuple[float, float, float, float]:
        span = self.t_arrive - self.t0
        if span <= 0:
            f = 1.0
        else:
            f = (t - self.t0) / span  # clamped to 0..1 as min(1.0, max(0.0, f)) would
            if not f > 0.0:
                f = 0.0
            elif not f < 1.0:
                f = 1.0
        p0, p1 = self.p0, self.p1
        if self.arc is not None and f < 1.0:
            x, y, h = self.arc.point(f)
            return (x, y, max(MIN_HEIGHT_M, h), p0[3])
        return (
            p0[0] + (p1[0] - p0[0]) * f,
            p0[1] + (p1[1] - p0[1]) * f,
            p0[2] + (p1[2] - p0[2]) * f,
            p0[3] + (p1[3] - p0[3]) * f,
        )

    def velocity_at(self, t: float) -> tuple[float, float, float, float]:
        span = self.t_arrive - self.t0
        tol = 8.0 * math.ulp(self.t_arrive)  # _tol(self.t_arrive), without the calls
        if span <= 0 or t >= self.t_arrive - (tol if tol > _EPS else _EPS):
            return (0.0, 0.0, 0.0, 0.0)
        if self.arc is not None:
            return (*self.arc.velocity((t - self.t0) / span, span), 0.0)
        p0, p1 = self.p0, self.p1
        return (
            (p1[0] - p0[0]) / span,
            (p1[1] - p0[1]) / span,
            (p1[2] - p0[2]) / span,
            (p1[3] - p0[3]) / span,
        )


@dataclass(frozen=True)
class _Arc:
    """The circle a ``curve`` flies: through the start, p1 and p2 (world x, y, h metres)."""

    center: tuple[float, float, float]
    u: tuple[float, float, float]  # unit vector, centre → start
    v: tuple[float, float, float]  # unit vector in the plane, along the direction of travel
    radius_m: float
    angle_rad: float  # start → p2, passing p1

    @property
    def length_m(self) -> float:
        return self.radius_m * self.angle_rad

    def point(self, f: float) -> tuple[float, float, float]:
        phi = f * self.angle_rad
        c, s = math.cos(phi) * self.radius_m, math.sin(phi) * self.radius_m
        return tuple(o + c * a + s * b for o, a, b in zip(self.center, self.u, self.v, strict=True))  # type: ignore[return-value]

    def velocity(self, f: float, span_s: float) -> tuple[float, float, float]:
        phi = f * self.angle_rad
        k = self.radius_m * self.angle_rad / span_s
        c, s = math.cos(phi) * k, math.sin(phi) * k
        return tuple(-s * a + c * b for a, b in zip(self.u, self.v, strict=True))  # type: ignore[return-value]


_STILL = (0.0, 0.0, 0.0)  # east, north, up m/s of a drone that does not move
_NO_PAD = (-1, 0, 0, 0)  # the state's mid/x/y/z with no pad in view (legacy EDU)


def _wrap_deg(yaw: float) -> float:
    """-180 < yaw <= 180."""
    w = math.fmod(yaw, 360.0)
    if w > 180.0:
        w -= 360.0
    elif w <= -180.0:
        w += 360.0
    return w


class SimTello:
    """The vehicle and its SDK; public attributes are the live model (see the module doc)."""

    def __init__(
        self,
        serial: str,
        *,
        now_s: float,
        battery_pct: float = 100.0,
        capacity_j: float | None = None,
        power_factor: float = 1.0,
        energy: EnergyModel = TELLO_TT,
        hardware: str = "RMTT",
        state_port: int = STATE_PORT,
        x_m: float = 0.0,
        y_m: float = 0.0,
        yaw_deg: float = 0.0,
        critical_pct: float = CRITICAL_BATTERY_PCT,
        imu_error_on_motion: int | None = None,
        crash_at_s: float | None = None,
        wifi_snr: int = 90,
        baro_base_m: float = 50.0,
        state_phase_s: float = 0.0,
        record: SimRecord | None = None,
        trace: MutableSequence[TraceSample] | None = None,
        speaks_re: bool | None = None,
        field: FieldConfig | None = None,
        scene: FieldScene | None = None,
    ) -> None:
        if hardware not in ("RMTT", "TELLO"):
            raise ValueError(f"hardware must be 'RMTT' or 'TELLO', got {hardware!r}")
        self.serial = serial
        self.hardware = hardware
        # DJI documents the framing for the EDU; the TT firmware is its successor. A plain
        # Tello (this model's TELLO) does not speak it.
        self.speaks_re = hardware == "RMTT" if speaks_re is None else speaks_re
        # Framed index key -> the record index that ran it (its reply is on the record).
        self._frames: dict[tuple[int, int], int] = {}
        self.energy = energy
        self.capacity_j = energy.battery_j if capacity_j is None else capacity_j
        self.power_factor = power_factor
        self.critical_pct = critical_pct
        self.imu_error_on_motion = imu_error_on_motion
        self.crash_at_s = crash_at_s
        self.wifi_snr = wifi_snr
        self.baro_base_m = baro_base_m
        self.record = record if record is not None else SimRecord()
        self.trace: MutableSequence[TraceSample] = trace if trace is not None else []
        self.default_state_port = state_port
        # Live model.
        self.crashed: tuple[float, str] | None = None  # when and why it was hit
        self.x_m = x_m
        self.y_m = y_m
        self.height_m = 0.0
        self._yaw = yaw_deg  # unwrapped
        self.start_battery_pct = battery_pct
        self.energy_used_j = 0.0
        self.motor_time_s = 0.0
        self.phase = Phase.LANDED
        self.sdk_mode = False
        self.speed_cm_s = float(DEFAULT_SPEED_CM_S)
        self.lamp_rgb: tuple[int, int, int] = (0, 0, 0)
        self.velocity_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)  # east, north, up
        self.state_to: Peer | None = None
        self.state_port = state_port
        self.motions_seen = 0
        self.auto_land_reason: str | None = None  # "watchdog" / "battery" once it landed itself
        self.auto_land_s: float | None = None  # when it began to
        self.start_s = now_s
        self._t = now_s
        self._seg: _Segment | None = None
        self._rc: tuple[float, float, float, float] | None = None  # right, fwd, up m/s; yaw °/s
        self._last_activity_s = now_s
        self._reboot_at: float | None = None
        # Each drone's 10 Hz grid has its own phase, as real drones do; it also spreads a
        # swarm's state packets over the period instead of sending them all in one burst.
        self._state_t0 = now_s + state_phase_s % STATE_PERIOD_S
        self._state_k = 0
        self._next_state_s = self._state_t0
        self._pending: list[Send] = []
        self._state_memo = ""  # the last state string
        self._state_key: tuple[object, ...] | None = None  # what _state_memo was built from
        # Wi-Fi: out of the box its own access point; after `ap SSID PASS` a client of SSID.
        self.own_ssid = f"{hardware}-{serial[-6:]}"
        self.joined_ssid: str | None = None
        self._wifi_after_reboot: tuple[str, str] | None = None
        self.fault: str | None = None  # why the model stopped (see fail()); None while healthy
        self.fault_s: float | None = None
        # Field realism (sim/field.py): None flies exactly. Its draws come from the drone's own
        # generator in command order, so a run is reproduced by its seed and its commands.
        self.field = field if field is not None else (scene.config if scene else None)
        self._scene = scene if scene is not None or field is None else FieldScene(field)
        if self._scene is not None:
            self._scene.register(self)
        self._rng = random.Random(f"field:{self.field.seed if self.field else 0}:{serial}")
        self.powered = True  # False once it shut itself down (overheated)
        self.temp_c = self.field.ambient_c if self.field else 40.0
        self.motor_on = False  # `motoron`: props idling on the ground, cooling it
        # A SITL drone is switched on by its first `command` (a real one heats from power-on;
        # its user switches it on just before connecting): idle heat counts from then.
        self.switched_on = False
        self.pads_on = False  # `mon` / `moff`
        self.pad_direction = 0  # `mdirection`: 0 down, 1 forward, 2 both
        self.vps_ok = True
        self._drift: tuple[float, float] = (0.0, 0.0)  # east, north m/s while hovering
        self._atti_high_since: float | None = None  # ATTI above the auto-land height since
        # The still power (W) and the drone's state it holds for (_advance_at_rest), and the
        # instant before which no boundary can fall while that state, the energy and the time
        # are the ones the rest path itself left (_rest_used_j, _rest_t).
        self._rest_key: tuple[object, ...] | None = None
        self._rest_power_w = 0.0
        self._rest_clear_s = -math.inf
        self._rest_used_j = math.nan
        self._rest_t = math.nan
        # The last wrapped yaw and the unwrapped value (the same float object) it is of.
        self._yaw_in: float | None = None
        self._yaw_out = 0.0
        # True after a tick that left the drone at rest (the still path, a sample, no move):
        # the next tick may be :meth:`rest_tick`'s. Whatever moves the drone off that rest
        # (a datagram, a crash, a downwash, a fault) clears it first; a boundary is found by
        # the still path's own checks (_rest_clear_s, _rest_t, _rest_used_j).
        self._rest_ok = False
        self._rest_flags = (False, False)  # (flying, lit) of that rest, for the trace
        # The last (east, north, up, energy model) _power_w priced in flight, and its power.
        self._flight_key: tuple[float, float, float, EnergyModel] | None = None
        self._flight_w = 0.0

    # ----------------------------------------------------------------- model views
    @property
    def yaw_deg(self) -> float:
        return _wrap_deg(self._yaw)

    @property
    def battery_pct(self) -> float:
        return max(0.0, self.start_battery_pct - 100.0 * self.energy_used_j / self.capacity_j)

    @property
    def flying(self) -> bool:
        return self.phase is not Phase.LANDED

    @property
    def lamp_on(self) -> bool:
        return any(self.lamp_rgb)

    @property
    def pose(self) -> Pose:
        return Pose(self.x_m, self.y_m, self.height_m, self.yaw_deg)

    @property
    def scene(self) -> FieldScene | None:
        """The site this drone shares with its swarm (field realism), or None."""
        return self._scene

    @property
    def now_s(self) -> float:
        """The simulated time the model was last advanced to."""
        return self._t

    # ----------------------------------------------------------------- I/O-loop interface
    def next_event_s(self) -> float:
        """The next simulated time at which :meth:`tick` has something to do (``inf`` once
        the drone has faulted)."""
        if self.fault is not None:
            return math.inf
        t = self._next_state_s
        if self._seg is not None:
            t = min(t, self._seg.t_end)
        return t

    @property
    def next_state_s(self) -> float:
        """When the next 10 Hz state packet (and trace sample) is due (``inf``: faulted)."""
        return math.inf if self.fault is not None else self._next_state_s

    def next_end_s(self) -> float:
        """When the running motion ends and answers (``inf`` if none runs)."""
        if self.fault is not None or self._seg is None:
            return math.inf
        return self._seg.t_end

    def tick(self, now_s: float, state_early_s: float = 0.0) -> list[Send]:
        """Advance to ``now_s``; return replies now due and, on the 10 Hz grid, a state packet.

        ``state_early_s`` lets an I/O loop send a state packet that is due that little later
        now, with the pose of now, so it can serve several drones in one wake-up; replies are
        never early. Never raises: an error inside the model faults this drone (:meth:`fail`).
        """
        if self.fault is not None:
            return []
        try:
            # The body of a tick written out here, with _advance's test for a still drone
            # (this runs at 10 Hz for every drone of every run).
            if self.crash_at_s is not None:
                self._check_crash(now_s)
            self._rest_ok = False
            rested = (
                self._seg is None
                and self.field is None
                and self._reboot_at is None
                and (self._rc is None or self.phase is not Phase.HOVERING)
                and self._advance_at_rest(now_s)
            )
            if not rested:
                self._advance_pieces(now_s)
            tol = 8.0 * math.ulp(now_s)
            if now_s >= self._next_state_s - state_early_s - (tol if tol > _EPS else _EPS):
                self._sample(now_s)
                if rested and self.velocity_mps is _STILL:
                    self._rest_ok = True
                    self._rest_flags = (self.phase is not Phase.LANDED, any(self.lamp_rgb))
                self._step_state_grid(now_s, state_early_s)
            out, self._pending = self._pending, []
            return out
        except Exception as exc:  # one drone's model error must not reach the swarm's loop
            self.fail(exc, now_s)
            return []

    def rest_tick(self, now_s: float, state_early_s: float = 0.0) -> str | None:
        """:meth:`tick` for a drone still at the rest the last tick left it in, with its
        state packet due: the same arithmetic, trace sample, string and grid step, without
        the checks whose answers cannot have changed since (no datagram, crash, downwash or
        fault cleared ``_rest_ok``) and without a list of sends. Returns the state string
        sent to :attr:`state_to` (``""``: none, not in SDK mode), or None, having changed
        nothing: take :meth:`tick` (a boundary is near, the packet is not due, ...)."""
        t0, used = self._t, self.energy_used_j
        if not (
            self._rest_ok
            and now_s < self._rest_clear_s
            and t0 == self._rest_t
            and used == self._rest_used_j
            and self._yaw is self._yaw_in
            and self.fault is None
            and self.crash_at_s is None
        ):
            return None
        tol = 8.0 * math.ulp(now_s)
        if now_s < self._next_state_s - state_early_s - (tol if tol > _EPS else _EPS):
            return None
        # (flying, lit) as the rest's tick saw them: nothing that moves the phase or the lamp
        # leaves _rest_ok set.
        flying, lit = self._rest_flags
        # _advance_at_rest's path for a tick before the boundary it found
        if now_s > t0:
            dt = now_s - t0
            used += self._rest_power_w * dt
            self.energy_used_j = used
            if flying:
                self.motor_time_s += dt
            self._t = t0 = now_s  # (velocity_mps is already _STILL)
        self._rest_t, self._rest_used_j = t0, used
        # _sample's
        bat = self.start_battery_pct - 100.0 * used / self.capacity_j
        if not bat > 0.0:
            bat = 0.0
        yaw = self._yaw_out
        self.trace.append(
            _new_tuple(TraceSample, (now_s, self.x_m, self.y_m, self.height_m, yaw, bat, flying,
                                     lit))
        )  # fmt: skip
        text = ""
        if self.sdk_mode and self.state_to is not None:
            key = self._state_key
            # At rest only the battery and the motor time of the string's key can move.
            if key is None or round(bat) != key[4] or int(self.motor_time_s) != key[5]:
                self._state_string(yaw, bat, flying)
            text = self._state_memo
        self._step_state_grid(now_s, state_early_s)
        return text

    def _step_state_grid(self, now_s: float, state_early_s: float) -> None:
        """The next state packet after the one sent at ``now_s``."""
        # Stay on the grid t0 + k/10 (integer k: no drift); after a stall send one packet,
        # not a burst; a slot served early counts as served. The next slot is always after
        # now, however the division rounds on a large clock: a next packet due at the same
        # instant would never be scheduled again and the stream would stop.
        t0 = self._state_t0
        k = math.floor((now_s + state_early_s - t0) / STATE_PERIOD_S + 1e-6) + 1
        if k < self._state_k:
            k = self._state_k
        t = t0 + k * STATE_PERIOD_S
        while t <= now_s:
            k += 1
            t = t0 + k * STATE_PERIOD_S
        self._state_k = k
        self._next_state_s = t

    def feed(self, text: str, now_s: float, peer: Peer | None = None) -> list[Send]:
        """One datagram received at ``now_s`` from ``peer``; return what to send right away.

        Never raises (see :meth:`tick`); a faulted drone records the datagram as ``faulted``
        and answers nothing."""
        self._rest_ok = False
        if self.fault is not None:
            self._record_unheard(text, now_s, peer, "faulted")
            return []
        try:
            if not self.powered:
                self._advance(now_s)
                self._record_unheard(text, now_s, peer, "off")
                return []
            return self._feed(text, now_s, peer)
        except Exception as exc:
            self.fail(exc, now_s)
            return []

    def crash(self, now_s: float, why: str) -> None:
        """Another drone hit this one (:mod:`sim.bodies`): the motors stop and it falls."""
        self._rest_ok = False
        self._advance(now_s)
        if self.phase is Phase.LANDED:
            return
        self.crashed = (now_s, why)
        self._motors_stop(now_s)

    def sink(self, dz_m: float) -> bool:
        """Another drone's downwash pushes this hovering one down by ``dz_m`` (a drone on a
        move follows its move; its height is the move's). True where it sank."""
        if self.phase is not Phase.HOVERING or self._seg is not None:
            return False
        self._rest_ok = False
        self.height_m = max(MIN_HEIGHT_M, self.height_m - dz_m)
        return True

    def fail(self, cause: BaseException | str, now_s: float) -> None:
        """Fault this drone: it goes silent as a crashed Tello does (no reply, no state, no
        trace) and its record says why and when. Idempotent; the first cause is kept."""
        self._rest_ok = False
        if self.fault is not None:
            return
        if isinstance(cause, BaseException):
            where = traceback.extract_tb(cause.__traceback__)[-1:] if cause.__traceback__ else []
            at = f" at {where[0].filename.rsplit('/', 1)[-1]}:{where[0].lineno}" if where else ""
            cause = f"{type(cause).__name__}: {cause}{at}"
        self.fault = cause
        self.fault_s = now_s
        self.record.fault = cause
        self.record.fault_s = now_s
        self._pending = []

    def _record_unheard(self, text: str, now_s: float, peer: Peer | None, kind: str) -> None:
        self.record.commands.append(
            CommandRecord(
                index=len(self.record.commands),
                time_s=now_s,
                text=text.strip().strip("\x00").strip(),
                peer=peer,
                kind=kind,
                delivered=False,
            )
        )

    def _check_crash(self, now_s: float) -> None:
        if self.crash_at_s is not None and now_s >= self.crash_at_s:
            raise RuntimeError(f"injected model fault (crash_at_s={self.crash_at_s:g})")

    def _feed(self, text: str, now_s: float, peer: Peer | None) -> list[Send]:
        self._check_crash(now_s)
        self._advance(now_s)
        framed = unframe(text) if self.speaks_re else None
        body = framed.payload if framed is not None else text
        raw = body.strip().strip("\x00").strip()
        rec = CommandRecord(
            index=len(self.record.commands),
            time_s=now_s,
            text=raw,
            peer=peer,
            kind="ignored",
            pose_before=self.pose,
        )
        if framed is not None:
            rec.frame = text[:HEADER_LEN]
            rec.frame_key = framed.key
        self.record.commands.append(rec)
        if framed is not None and self.sdk_mode and framed.key in self._frames:
            self._repeat(rec, self.record.commands[self._frames[framed.key]], peer, now_s)
            out, self._pending = self._pending, []
            return out
        if not self.sdk_mode:
            if raw.lower() == "command":
                self.sdk_mode = True
                self.switched_on = True
                self._next_state_s = min(self._next_state_s, now_s)
                rec.kind = CommandKind.ENTER.value
                self._enter(peer)
                self._reply(rec, peer, "ok", now_s)
            out, self._pending = self._pending, []
            return out
        self._last_activity_s = now_s
        if framed is not None:
            self._frames[framed.key] = rec.index
            while len(self._frames) > FRAME_MEMORY:
                del self._frames[next(iter(self._frames))]
        try:
            cmd = parse_command(raw)
        except SdkSyntaxError as exc:
            rec.kind = "invalid"
            self._reply(rec, peer, exc.reply, now_s)
        else:
            rec.kind = cmd.kind.value
            self._dispatch(cmd, rec, peer, now_s)
        out, self._pending = self._pending, []
        return out

    # ----------------------------------------------------------------- dispatch
    def _repeat(
        self, rec: CommandRecord, first: CommandRecord, peer: Peer | None, t: float
    ) -> None:
        """Another copy of a framed index already seen: never run again. Answered with the
        first copy's reply if it has one; absorbed while that command still runs (its reply
        goes out when it ends)."""
        self._last_activity_s = t
        rec.kind = "copy"
        rec.copy_of = first.index
        if first.reply is not None:
            self._reply(rec, peer, first.reply, t)

    def _reply(self, rec: CommandRecord | None, peer: Peer | None, text: str, t: float) -> None:
        if rec is not None:
            rec.reply = text
            rec.reply_s = t
        if peer is not None:
            index = rec.index if rec is not None else None
            wire = text if rec is None or rec.frame is None else rec.frame + text
            self._pending.append(Send(SendKind.REPLY, wire, peer, t, index))

    def _enter(self, peer: Peer | None) -> None:
        if peer is not None:
            self.state_to = (peer[0], self.state_port)

    def _dispatch(self, cmd: SdkCommand, rec: CommandRecord, peer: Peer | None, t: float) -> None:
        kind = cmd.kind
        if kind is CommandKind.ENTER:
            self._enter(peer)
            self._reply(rec, peer, "ok", t)
        elif kind is CommandKind.READ:
            self._reply(rec, peer, self._read(cmd.word), t)
        elif kind is CommandKind.EXT:
            self._reply(rec, peer, self._ext(cmd), t)
        elif kind is CommandKind.NO_REPLY:
            self._no_reply(cmd, t)
        elif kind is CommandKind.STOP:
            self._stop(rec, peer, t)
        elif kind is CommandKind.LAND:
            self._land(rec, peer, t)
        elif kind is CommandKind.MOTION:
            self._motion(cmd, rec, peer, t)
        else:
            self._reply(rec, peer, self._set(cmd, t), t)

    def _read(self, word: str) -> str:
        v = self._state_values()
        if word == "speed?":
            return f"{self.speed_cm_s:.1f}"
        if word == "battery?":
            return str(v.bat)
        if word == "time?":
            return f"{v.time}s"
        if word == "wifi?":
            return str(self.wifi_snr)
        if word == "sdk?":
            return "30" if self.hardware == "RMTT" else "20"
        if word == "sn?":
            return self.serial
        if word == "hardware?":
            return self.hardware
        if word == "height?":
            return f"{round(self.height_m * 10)}dm"
        if word == "temp?":
            return f"{v.templ}~{v.temph}C"
        if word == "attitude?":
            return f"pitch:{v.pitch};roll:{v.roll};yaw:{v.yaw};"
        if word == "baro?":
            return f"{v.baro:.2f}"
        if word == "acceleration?":
            return f"agx:{v.agx:.2f};agy:{v.agy:.2f};agz:{v.agz:.2f};"
        if word == "tof?":
            return f"{v.tof * 10}mm"
        if word == "ssid?":
            return self.joined_ssid or self.own_ssid
        if word == "wifiversion?":
            return "1.0.0.18"
        return "ok"  # ap?: not in station mode as far as the open-source controller knows

    def _ext(self, cmd: SdkCommand) -> str:
        if self.hardware != "RMTT":
            return f"unknown command: {cmd.text}"
        args = [str(a) for a in cmd.args]
        sub = args[0].lower()
        if sub == "led":
            rgb = _led_colour(args[1:])
            if rgb is None:
                return "unknow command: led"
            self.lamp_rgb = rgb
            return "led ok"
        if sub == "mled":
            return "matrix ok" if len(args) >= 2 else "unknow command: mled"
        if sub == "tof?":
            return f"tof {round(self.height_m * 1000) if self.flying else 8192}"
        if sub == "version?":
            return "esp32v1.0.0.23"
        return f"unknow command: {args[0]}"

    def _set(self, cmd: SdkCommand, t: float) -> str:
        word = cmd.word
        if word == "speed":
            self.speed_cm_s = float(cmd.args[0])
            return "ok"
        if word in ("ap", "wifi"):
            if self.flying:
                return "error"
            self._reboot_at = t + REBOOT_DELAY_S
            # `ap SSID PASS`: after the reboot it is a client of SSID (station mode);
            # `wifi SSID PASS`: its own access point takes that name.
            self._wifi_after_reboot = (word, str(cmd.args[0]))
            return AP_REPLY
        if word == "port":
            self.state_port = int(cmd.args[0])
            if self.state_to is not None:
                self.state_to = (self.state_to[0], self.state_port)
            return "ok"
        if word in ("motoron", "motoroff"):
            if self.flying:
                return "error"
            self.motor_on = word == "motoron"
            return "ok"
        if word in ("mon", "moff"):
            self.pads_on = word == "mon"
            return "ok"
        if word == "mdirection":
            reply = _choice(cmd.args[0], ("0", "1", "2"))
            if reply == "ok":
                self.pad_direction = int(str(cmd.args[0]))
            return reply
        if word == "setfps":
            return _choice(cmd.args[0], ("high", "middle", "low"))
        if word == "setresolution":
            return _choice(cmd.args[0], ("high", "low"))
        if word == "setbitrate":
            return _choice(cmd.args[0], ("0", "1", "2", "3", "4", "5"))
        if word == "downvision":
            return _choice(cmd.args[0], ("0", "1"))
        return "ok"  # streamon/off, keepalive, multiwifi, wifisetchannel

    def _no_reply(self, cmd: SdkCommand, t: float) -> None:
        if cmd.word == "rc":
            if self.phase is Phase.HOVERING:
                a, b, c, d = (float(v) / 100.0 for v in cmd.args)
                rc = (a * RC_FULL_SPEED_MPS, b * RC_FULL_SPEED_MPS, c * RC_FULL_CLIMB_MPS,
                      d * RC_FULL_YAW_DEG_S)  # fmt: skip
                self._rc = None if not any(rc) else rc
        elif cmd.word == "emergency":
            self._motors_stop(t)
        elif cmd.word == "reboot":
            self._reboot(t)

    def _stop(self, rec: CommandRecord, peer: Peer | None, t: float) -> None:
        if self.phase is Phase.AUTO_LANDING:
            self._reply(rec, peer, "error Auto Land", t)
            return
        if self.phase is Phase.MOVING and self._seg is not None:
            self._end_segment(t, completed=False, answer=None)
            self.phase = Phase.HOVERING
        self._rc = None
        self._reply(rec, peer, "ok", t)

    def _land(self, rec: CommandRecord, peer: Peer | None, t: float) -> None:
        phase = self.phase
        if phase is Phase.LANDED:
            self._reply(rec, peer, "error Motor stop", t)
        elif phase is Phase.AUTO_LANDING:
            self._reply(rec, peer, "error Auto Land", t)
        elif phase is Phase.TAKING_OFF:
            self._reply(rec, peer, "error Not joystick", t)
        elif phase is Phase.LANDING and self._seg is not None:
            self._seg.replies.append((rec.index, peer, "ok"))
        else:
            if phase is Phase.MOVING:
                self._end_segment(t, completed=False, answer="error Auto Land")
            rec.executed = True
            self._start_landing(t, Phase.LANDING, rec, peer)

    def _motion(self, cmd: SdkCommand, rec: CommandRecord, peer: Peer | None, t: float) -> None:
        phase = self.phase
        if phase is Phase.AUTO_LANDING:
            self._reply(rec, peer, "error Auto Land", t)
            return
        if phase in (Phase.MOVING, Phase.TAKING_OFF, Phase.LANDING):
            self._reply(rec, peer, "error Not joystick", t)
            return
        word = cmd.word
        is_takeoff = word in ("takeoff", "throwfly")
        if phase is Phase.LANDED and not is_takeoff:
            self._reply(rec, peer, "error Motor stop", t)
            return
        if is_takeoff and phase is not Phase.LANDED:
            self._reply(rec, peer, "error", t)
            return
        if is_takeoff and self.battery_pct < self.critical_pct:
            self._reply(rec, peer, "error", t)
            return
        fld = self.field
        if is_takeoff and fld is not None and fld.heat and self.temp_c >= fld.high_temp_c:
            self._reply(rec, peer, "error, high temp", t)
            return
        pad_go = word == "go" and isinstance(cmd.args[-1], str)
        fix = self._pad_seen(str(cmd.args[-1])) if pad_go and fld is not None else None
        needs_pad = word == "jump" or (word in ("go", "curve") and isinstance(cmd.args[-1], str))
        if needs_pad and fix is None:  # no pad here (or jump/curve: not modelled over a pad)
            self._reply(rec, peer, "error No valid marker", t)
            return
        if fld is not None and not is_takeoff and not self.vps_ok and fix is None:
            self._reply(rec, peer, "error No valid imu", t)  # attitude mode: no moves
            return
        if word == "flip" and self.battery_pct < FLIP_MIN_BATTERY_PCT:
            self._reply(rec, peer, "error", t)
            return
        self.motions_seen += 1
        if self.imu_error_on_motion == self.motions_seen:
            self._reply(rec, peer, "error No valid imu", t)
            return
        target = self._pad_target(cmd, fix) if fix is not None else self._target(cmd)
        if target is not None and fld is not None and fix is None and not is_takeoff:
            target = self._with_error(target, fld)
        if target is None:  # curve radius outside 0.5..10 m
            self._reply(rec, peer, "error", t)
            return
        arc: _Arc | None = None
        p1, second, third = target
        if isinstance(second, _Arc):  # a curve: timed by its arc length at its own speed
            arc = second
            travel_s, settle_s = arc.length_m / float(third), MOVE_SETTLE_S
        else:
            travel_s, settle_s = second, third
        self._rc = None
        p0 = (self.x_m, self.y_m, self.height_m, self._yaw)
        rec.executed = True
        self._seg = _Segment(
            name=word,
            t0=t,
            t_arrive=t + float(travel_s),
            t_end=t + float(travel_s) + settle_s,
            p0=p0,
            p1=p1,
            then=Phase.HOVERING,
            replies=[(rec.index, peer, "ok")],
            record_index=rec.index,
            arc=arc,
        )
        self.phase = Phase.TAKING_OFF if is_takeoff else Phase.MOVING
        if is_takeoff:
            self.auto_land_reason = None
            self.motor_on = False

    # ----------------------------------------------------------------- field realism
    def _pad_seen(self, mid: str) -> PadFix | None:
        """The pad a ``go … mN`` may use: seen below now, and the one asked for (``m-1`` any,
        ``m-2`` the nearest; the detection is the nearest either way)."""
        fld = self.field
        if fld is None or not self.pads_on or self.pad_direction == 1 or not self.flying:
            return None
        fix = pad_fix(fld.pads, self.x_m, self.y_m, self.height_m, self.yaw_deg)
        if fix is None:
            return None
        if mid in ("m-1", "m-2") or mid == f"m{fix.mid}":
            return fix
        return None

    def _pad_target(
        self, cmd: SdkCommand, fix: PadFix
    ) -> tuple[tuple[float, float, float, float], float, float]:
        """``go x y z speed mid``: to (x, y, z) cm in the pad's frame, guided by the pad (no
        dead-reckoning error: the camera sees where it is going)."""
        pad = next(p for p in (self.field.pads if self.field else ()) if p.mid == fix.mid)
        gx, gy, gz, gs = (float(v) / 100.0 for v in cmd.args[:4])
        x1, y1, h1 = pad.x_m + gx, pad.y_m + gy, max(MIN_HEIGHT_M, gz)
        dist = math.sqrt((x1 - self.x_m) ** 2 + (y1 - self.y_m) ** 2 + (h1 - self.height_m) ** 2)
        return (x1, y1, h1, self._yaw), dist / gs, MOVE_SETTLE_S

    def _with_error(
        self,
        target: tuple[tuple[float, float, float, float], float | _Arc, float],
        fld: FieldConfig,
    ) -> tuple[tuple[float, float, float, float], float | _Arc, float]:
        """The motion as a real Tello flies it: the distance off by up to ±move_error_frac and
        the direction (or a turn's end heading) off by up to ±heading_error_deg. Timing is the
        commanded one: the drone believes it flew what it was told."""
        (x1, y1, h1, yaw1), travel, settle = target
        x0, y0, h0, yaw0 = self.x_m, self.y_m, self.height_m, self._yaw
        scale = 1.0 + self._rng.uniform(-fld.move_error_frac, fld.move_error_frac)
        turn = math.radians(self._rng.uniform(-fld.heading_error_deg, fld.heading_error_deg))
        if isinstance(travel, _Arc):
            return target  # a curve flies its arc (its end error is not modelled)
        de, dn = x1 - x0, y1 - y0
        c, s = math.cos(turn), math.sin(turn)
        de, dn = (de * c - dn * s) * scale, (de * s + dn * c) * scale
        h_new = max(MIN_HEIGHT_M, h0 + (h1 - h0) * scale)
        yaw_new = yaw1 + math.degrees(turn) if yaw1 != yaw0 else yaw1
        return (x0 + de, y0 + dn, h_new, yaw_new), travel, settle

    def _vps_valid(self) -> bool:
        fld = self.field
        if fld is None:
            return True
        h = self.height_m
        if not fld.vps_min_h_m <= h <= fld.vps_max_for(self.hardware):
            return False
        scene = self._scene
        if scene is None or scene.floor_lux_now is None:
            return True  # the scene does not say: a lit floor
        return fld.vps_min_lux <= scene.floor_lux(self.x_m, self.y_m) <= fld.vps_max_lux

    def _update_vps(self, t: float) -> None:
        """Re-judge the VPS at the end of an advance (the light of other drones and the site's
        changes between ticks, so this is exact to the tick): a change starts a new drift."""
        fld = self.field
        if fld is None or not self.flying:
            self.vps_ok = True
            self._atti_high_since = None
            return
        ok = self._vps_valid() or self.phase is Phase.TAKING_OFF and self.height_m < fld.vps_min_h_m
        if ok != self.vps_ok:
            self.vps_ok = ok
            self._draw_drift()
        high = not ok and self.height_m > fld.atti_land_above_m
        if not high:
            self._atti_high_since = None
        elif self._atti_high_since is None:
            self._atti_high_since = t

    def _draw_drift(self) -> None:
        """A new constant drift for the hover that starts now (direction uniform)."""
        fld = self.field
        if fld is None:
            return
        speed = fld.hover_drift_cm_min / 6000.0 if self.vps_ok else fld.atti_drift_cm_s / 100.0
        a = self._rng.uniform(0.0, 2.0 * math.pi)
        self._drift = (speed * math.sin(a), speed * math.cos(a))

    def _target(
        self, cmd: SdkCommand
    ) -> tuple[tuple[float, float, float, float], float | _Arc, float] | None:
        """Where a motion ends (x, y, h, unwrapped yaw), its travel time and settle time; for a
        ``curve``, its end, its circle and its speed (None: radius out of range)."""
        x, y, h, yaw = self.x_m, self.y_m, self.height_m, self._yaw
        word = cmd.word
        speed_mps = self.speed_cm_s / 100.0
        if word in ("takeoff", "throwfly"):
            return (x, y, TAKEOFF_HEIGHT_M, yaw), TAKEOFF_DURATION_S, 0.0
        if word in ("cw", "ccw"):
            deg = float(cmd.args[0])
            yaw1 = yaw + (deg if word == "cw" else -deg)
            return (x, y, h, yaw1), deg / ROTATE_RATE_DEG_S, MOVE_SETTLE_S
        if word == "flip":
            return (x, y, h, yaw), FLIP_DURATION_S, 0.0
        if word in ("up", "down"):
            d = float(cmd.args[0]) / 100.0
            h1 = h + d if word == "up" else max(MIN_HEIGHT_M, h - d)
            return (x, y, h1, yaw), abs(h1 - h) / speed_mps, MOVE_SETTLE_S
        if word in ("forward", "back", "left", "right"):
            d = float(cmd.args[0]) / 100.0
            fwd = {"forward": d, "back": -d}.get(word, 0.0)
            left = {"left": d, "right": -d}.get(word, 0.0)
            de, dn = body_to_world_m(fwd, left, self.yaw_deg)
            return (x + de, y + dn, h, yaw), d / speed_mps, MOVE_SETTLE_S
        if word == "go":
            gx, gy, gz, gs = (float(v) / 100.0 for v in cmd.args[:4])
            de, dn = body_to_world_m(gx, gy, self.yaw_deg)
            h1 = max(MIN_HEIGHT_M, h + gz)
            dist = math.sqrt(de * de + dn * dn + (h1 - h) ** 2)
            return (x + de, y + dn, h1, yaw), dist / gs, MOVE_SETTLE_S
        if word == "curve":
            c = [float(v) / 100.0 for v in cmd.args[:7]]
            e1, n1 = body_to_world_m(c[0], c[1], self.yaw_deg)
            e2, n2 = body_to_world_m(c[3], c[4], self.yaw_deg)
            arc = _circle_through((x, y, h), (x + e1, y + n1, h + c[2]), (x + e2, y + n2, h + c[5]))
            if arc is None:
                return None
            return (x + e2, y + n2, max(MIN_HEIGHT_M, h + c[5]), yaw), arc, c[6]
        raise AssertionError(f"unhandled motion {word!r}")  # parse_command's motions are all above

    # ----------------------------------------------------------------- phase changes
    def _start_landing(
        self, t: float, phase: Phase, rec: CommandRecord | None, peer: Peer | None
    ) -> None:
        h = self.height_m
        duration = land_duration_s(h)
        replies: list[tuple[int | None, Peer | None, str]] = []
        if rec is not None:
            replies.append((rec.index, peer, "ok"))
        self._rc = None
        self._seg = _Segment(
            name="land" if phase is Phase.LANDING else "auto_land",
            t0=t,
            t_arrive=t + duration,
            t_end=t + duration,
            p0=(self.x_m, self.y_m, h, self._yaw),
            p1=(self.x_m, self.y_m, 0.0, self._yaw),
            then=Phase.LANDED,
            replies=replies,
            record_index=rec.index if rec is not None else None,
        )
        self.phase = phase

    def _end_segment(self, t: float, *, completed: bool, answer: str | None) -> None:
        """Finish the running segment at ``t``: answer its commands, enter its next phase."""
        seg = self._seg
        assert seg is not None
        self._seg = None
        if seg.record_index is not None:
            rec = self.record.commands[seg.record_index]
            rec.completed = completed
            rec.pose_after = self.pose
            rec.battery_after_pct = self.battery_pct
            rec.motor_time_after_s = self.motor_time_s
        for index, peer, text in seg.replies:
            reply = text if completed else answer
            if reply is None:
                continue
            answered = self.record.commands[index] if index is not None else None
            self._reply(answered, peer, reply, t)
        self.velocity_mps = (0.0, 0.0, 0.0)
        if completed:
            self.phase = seg.then
            if seg.then is Phase.LANDED:
                self.height_m = 0.0
            else:
                self._last_activity_s = max(self._last_activity_s, t)
                self._draw_drift()

    def _motors_stop(self, t: float) -> None:
        if self._seg is not None:
            self._end_segment(t, completed=False, answer=None)
        self._rc = None
        self.height_m = 0.0
        self.velocity_mps = (0.0, 0.0, 0.0)
        self.phase = Phase.LANDED

    def _reboot(self, t: float) -> None:
        if self._wifi_after_reboot is not None:
            word, ssid = self._wifi_after_reboot
            self._wifi_after_reboot = None
            if word == "ap":
                self.joined_ssid = ssid
            else:
                self.own_ssid, self.joined_ssid = ssid, None
        self._motors_stop(t)
        self._reboot_at = None
        self.sdk_mode = False
        self.state_to = None
        self.state_port = self.default_state_port
        self.motor_time_s = 0.0
        self.speed_cm_s = float(DEFAULT_SPEED_CM_S)
        self.lamp_rgb = (0, 0, 0)

    def _auto_land(self, t: float, reason: str) -> None:
        if self.phase in (Phase.LANDED, Phase.LANDING, Phase.AUTO_LANDING):
            return
        if self._seg is not None:  # a move or takeoff cut short answers the cause
            self._end_segment(t, completed=False, answer="error Auto Land")
        self.auto_land_reason = reason
        self.auto_land_s = t
        self._start_landing(t, Phase.AUTO_LANDING, None, None)

    # ----------------------------------------------------------------- integration
    def _power_w(self, ve: float, vn: float, vu: float) -> float:
        if not self.powered:
            return 0.0
        lamp = self.energy.lamp_w if any(self.lamp_rgb) else 0.0
        if self.phase is Phase.LANDED:
            spin = self.field.motoron_w if self.field is not None and self.motor_on else 0.0
            return (self.energy.avionics_w + spin) * self.power_factor + lamp
        # A move's piece has one velocity, so a moving drone asks this with the same one at
        # tick after tick: the model's flight power (a pure function of the velocity and
        # the model) worked out once per velocity; the factor and the lamp as before.
        key = (ve, vn, vu, self.energy)
        if key != self._flight_key:
            self._flight_key = key
            self._flight_w = self.energy.flight_power_w(math.hypot(ve, vn), vu, False)
        return self._flight_w * self.power_factor + lamp

    def _velocity(self, t: float) -> tuple[float, float, float, float]:
        """World velocity (east, north, up m/s; yaw °/s) holding on the piece starting at t."""
        if self._seg is not None:
            return self._seg.velocity_at(t)
        if self._rc is not None and self.phase is Phase.HOVERING:
            right, fwd, up, yaw_rate = self._rc
            de, dn = body_to_world_m(fwd, -right, _wrap_deg(self._yaw))
            return (de, dn, up, yaw_rate)
        return (0.0, 0.0, 0.0, 0.0)

    def _advance(self, now_s: float) -> None:
        """Integrate from the last advance to ``now_s``, boundary by boundary.

        Each pass integrates one piece of constant velocity and power up to the earliest
        boundary (or ``now_s``) and then *fires* that boundary, which always removes it: a move
        ends, the drone starts landing, the battery is set to exactly the level crossed, a
        reboot happens. A boundary closer than a few float steps of the clock (``_tol``) is
        fired at the current time rather than resolved, so the loop advances at any clock
        value (a crossing 1e-12 s ahead of t = 1e6 s cannot be represented). It never raises.
        """
        if (
            self._seg is None
            and self.field is None
            and self._reboot_at is None
            and (self._rc is None or self.phase is not Phase.HOVERING)
            and self._advance_at_rest(now_s)
        ):
            return
        self._advance_pieces(now_s)

    def _advance_pieces(self, now_s: float) -> None:
        """:meth:`_advance`'s general loop: piece by piece, firing each boundary reached."""
        for _ in range(_MAX_BOUNDARIES_PER_ADVANCE):
            t0 = self._t
            ve, vn, vu, vyaw = self._velocity(t0)
            power = self._power_w(ve, vn, vu)
            kind, t_ev = self._next_boundary(t0, power)
            t1 = t_ev if t_ev < now_s else now_s  # min(now_s, t_ev) without the call
            if t1 > t0:
                self._integrate(t0, t1, power, (ve, vn, vu))
            t = self._t
            tol = 8.0 * math.ulp(t)  # _tol(t), written out
            if kind is None or t_ev > t + (tol if tol > _EPS else _EPS):
                if self.field is not None:
                    self._update_vps(self._t)  # what it sees now holds from now on
                return
            self._fire(kind, self._t)
        # Unreachable by construction (every firing removes its boundary); should a model
        # change break that, integrate the rest in one piece rather than stop the drone.
        if now_s > self._t:
            ve, vn, vu, _ = self._velocity(self._t)
            self._integrate(self._t, now_s, self._power_w(ve, vn, vu), (ve, vn, vu))

    def _advance_at_rest(self, now_s: float) -> bool:
        """:meth:`_advance` for a drone that does not move (on the ground, or hovering with
        no move, stick or drift: most ticks of a run), when no boundary falls before ``now_s``:
        the same arithmetic as one pass of the general loop, with the still power worked out
        once per state of the drone. False (nothing changed): a boundary is due, so the
        general loop must run.

        While the drone's state (the key), its energy and its time are what this path left
        them, the next boundary is where it was last found (a still drone's boundaries are a
        watchdog instant or a battery crossing at constant power), so a tick well before it
        skips the search; near it (within _REST_MARGIN_S, far above the float error of the
        energy's running sum) the search runs as before, so every decision is the same.
        """
        t0 = self._t
        phase = self.phase
        key = (phase, self.lamp_rgb, self.powered, self.motor_on, self.power_factor,
               self._last_activity_s, self.critical_pct, self.start_battery_pct,
               self.capacity_j)  # fmt: skip
        if key != self._rest_key:
            self._rest_key, self._rest_power_w = key, self._power_w(0.0, 0.0, 0.0)
            self._rest_clear_s = -math.inf
        power = self._rest_power_w
        if (
            now_s < self._rest_clear_s
            and t0 == self._rest_t
            and (self.energy_used_j == self._rest_used_j)
        ):
            t1 = now_s
        else:
            kind, t_ev = self._next_boundary(t0, power)
            t1 = now_s if now_s <= t_ev else t_ev
            end = t1 if t1 > t0 else t0
            if kind is not None and t_ev <= end + max(_EPS, 8.0 * math.ulp(end)):
                return False
            self._rest_clear_s = t_ev - _REST_MARGIN_S - 1e-9 * abs(t_ev) if kind else math.inf
        if t1 > t0:  # _integrate(t0, t1, power, _STILL) for a still drone without field realism
            dt = t1 - t0
            self.energy_used_j += power * dt
            if phase is not Phase.LANDED:
                self.motor_time_s += dt
            self.velocity_mps = _STILL
            self._t = t1
        self._rest_t, self._rest_used_j = self._t, self.energy_used_j
        return True

    def _next_boundary(self, t0: float, power_w: float) -> tuple[_Boundary | None, float]:
        """The earliest boundary at or after ``t0`` (a past-due one counts as at ``t0``)."""
        # Candidates in a fixed order; the first earliest wins (each compared as found with
        # the best so far, which is kept clamped to t0). Written out, without a list or a
        # helper: this runs at every advance of every drone.
        best_kind: _Boundary | None = None
        best_t = math.inf
        seg = self._seg
        if seg is not None:  # (_tol and max written out: max(a, b) is b only if b > a)
            tol = 8.0 * math.ulp(t0)
            t_arrive, t_end = seg.t_arrive, seg.t_end
            if t0 + (tol if tol > _EPS else _EPS) < t_arrive < t_end:
                best_kind, best_t = _Boundary.ARRIVE, t0 if t0 > t_arrive else t_arrive
            if t_end < best_t:
                best_kind, best_t = _Boundary.SEGMENT_END, t0 if t0 > t_end else t_end
        phase = self.phase
        if phase is Phase.HOVERING:
            t = self._last_activity_s + AUTO_LAND_SILENCE_S
            if t < best_t:
                best_kind, best_t = _Boundary.WATCHDOG, max(t, t0)
        if self._reboot_at is not None and self._reboot_at < best_t:
            best_kind, best_t = _Boundary.REBOOT, max(self._reboot_at, t0)
        fld = self.field
        flying = phase is not Phase.LANDED
        landing = phase is Phase.LANDING or phase is Phase.AUTO_LANDING
        if fld is not None:
            if self._atti_high_since is not None and flying and not landing:
                t = self._atti_high_since + fld.atti_land_after_s
                if t < best_t:
                    best_kind, best_t = _Boundary.ATTI_LAND, max(t, t0)
            if self._heating():
                t = t0 + (fld.shutdown_c - self.temp_c) / fld.heat_c_s
                if t < best_t:
                    best_kind, best_t = _Boundary.OVERHEAT, max(t, t0)
        # Battery levels are crossed in joules (no percentage round trip), and firing one sets
        # the energy to exactly its threshold, so the same crossing is never found twice.
        used = self.energy_used_j
        start, capacity = self.start_battery_pct, self.capacity_j  # (_energy_at_pct's)
        if flying and not landing:
            critical_j = (start - self.critical_pct) / 100.0 * capacity
            t = _crossing_s(t0, used, critical_j, power_w)
            if t < best_t:
                best_kind, best_t = _Boundary.CRITICAL, max(t, t0)
        empty_j = (start - 0.0) / 100.0 * capacity
        if used < empty_j:
            t = _crossing_s(t0, used, empty_j, power_w)
            if t < best_t:
                best_kind, best_t = _Boundary.EMPTY, max(t, t0)
        elif flying and t0 < best_t:
            best_kind, best_t = _Boundary.EMPTY, t0
        return best_kind, best_t

    def _energy_at_pct(self, pct: float) -> float:
        """The energy used (J) at which the battery reads ``pct``."""
        return (self.start_battery_pct - pct) / 100.0 * self.capacity_j

    def _integrate(
        self, t0: float, t1: float, power_w: float, velocity: tuple[float, float, float]
    ) -> None:
        dt = t1 - t0
        self.energy_used_j += power_w * dt
        if self.phase is not Phase.LANDED:
            self.motor_time_s += dt
        seg = self._seg
        if seg is not None:
            self.x_m, self.y_m, self.height_m, self._yaw = seg.pose_at(t1)
        elif self._rc is not None and self.phase is Phase.HOVERING:
            self._integrate_rc(dt)
        elif self.field is not None and self.phase is Phase.HOVERING:
            self.x_m += self._drift[0] * dt  # hover drift (VPS) or attitude-mode drift
            self.y_m += self._drift[1] * dt
            velocity = (self._drift[0], self._drift[1], 0.0)
        fld = self.field
        if fld is not None and fld.heat and self.powered:
            if self._heating():
                self.temp_c = min(fld.shutdown_c, self.temp_c + fld.heat_c_s * dt)
            elif self.flying or self.motor_on:
                self.temp_c = max(fld.ambient_c, self.temp_c - fld.cool_c_s * dt)
        self.velocity_mps = velocity
        self._t = t1

    def _fire(self, kind: _Boundary, t: float) -> None:
        """Act on a boundary reached at ``t``; afterwards it is no longer pending."""
        if kind is _Boundary.ARRIVE:
            return  # only the velocity changes; the next piece starts here
        if kind is _Boundary.SEGMENT_END:
            self._end_segment(t, completed=True, answer=None)
        elif kind is _Boundary.WATCHDOG:
            self._auto_land(t, "watchdog")
        elif kind is _Boundary.CRITICAL:
            self.energy_used_j = max(self.energy_used_j, self._energy_at_pct(self.critical_pct))
            self._auto_land(t, "battery")
        elif kind is _Boundary.EMPTY:
            self.energy_used_j = max(self.energy_used_j, self._energy_at_pct(0.0))
            if self.flying:
                self._motors_stop(t)
        elif kind is _Boundary.REBOOT:
            self._reboot(t)
        elif kind is _Boundary.ATTI_LAND:
            self._atti_high_since = None
            self._auto_land(t, "vps")
        elif kind is _Boundary.OVERHEAT:
            self._shut_down(t)

    def _heating(self) -> bool:
        """Powered on the ground, props still: it heats towards its shutdown."""
        fld = self.field
        return bool(
            fld is not None and fld.heat and self.powered and self.switched_on
            and self.phase is Phase.LANDED and not self.motor_on
        )  # fmt: skip

    def _shut_down(self, t: float) -> None:
        """Overheated on the ground: it switches itself off (silent until powered again)."""
        if self.field is not None:
            self.temp_c = self.field.shutdown_c
        self._reboot(t)
        self.powered = False
        self.auto_land_reason = "overheat"
        self.auto_land_s = t

    def _integrate_rc(self, dt: float) -> None:
        assert self._rc is not None
        right, fwd, up, yaw_rate = self._rc
        psi0 = math.radians(self._yaw)
        w = math.radians(yaw_rate)
        if abs(w) < 1e-12:
            de, dn = body_to_world_m(fwd * dt, -right * dt, self._yaw)
        else:
            psi1 = psi0 + w * dt
            # ∫ body→world(fwd, left=-right) over a heading turning at w, in closed form.
            s = (math.cos(psi0) - math.cos(psi1)) / w  # ∫ sin ψ
            c = (math.sin(psi1) - math.sin(psi0)) / w  # ∫ cos ψ
            left = -right
            de = fwd * s - left * c
            dn = fwd * c + left * s
        self.x_m += de
        self.y_m += dn
        self.height_m = max(MIN_HEIGHT_M, self.height_m + up * dt)
        self._yaw += yaw_rate * dt

    # ----------------------------------------------------------------- state
    def _state_values(
        self, yaw_deg: float | None = None, battery_pct: float | None = None
    ) -> StateValues:
        """The state's numbers now (``yaw_deg``/``battery_pct``: the model's, if the caller
        has just read them)."""
        ve, vn, vu = self.velocity_mps
        h_cm = round(self.height_m * 100)
        fld = self.field
        templ = self._templ_c(fld)
        mid, pad_x, pad_y, pad_z = _NO_PAD if fld is None else self._pad_state()
        if yaw_deg is None:
            yaw_deg = self.yaw_deg
        if battery_pct is None:
            battery_pct = self.battery_pct
        # Every field, in StateValues' order, through tuple.__new__ (a NamedTuple's own
        # __new__ is a Python call, made at every packet of a moving drone).
        return _new_tuple(StateValues, (
            0, 0, round(yaw_deg),  # pitch, roll, yaw
            round(ve * 10), round(vn * 10), round(vu * 10),  # vgx, vgy, vgz
            templ, templ + 3, h_cm if h_cm > 10 else 10, h_cm,  # templ, temph, tof, h
            round(battery_pct), self.baro_base_m + self.height_m, int(self.motor_time_s),
            0.0, 0.0, -1000.0,  # agx, agy, agz
            mid, pad_x, pad_y, pad_z,
        ))  # fmt: skip

    def _pad_state(self) -> tuple[int, int, int, int]:
        """``mid``/``x``/``y``/``z`` of the state: a pad's fix, or the SDK's sentinels. Without
        field realism the legacy EDU string (``-1``, 0, 0, 0); with it SDK 3.0's for a TT
        (``-2``/``-200`` detection off, ``-1``/``-100`` on and no pad) and SDK 2.0's for a
        plain Tello (``-1``, 0, 0, 0)."""
        if self.field is None:
            return _NO_PAD
        sdk3 = self.hardware == "RMTT"
        if not self.pads_on:
            return (-2, -200, -200, -200) if sdk3 else (-1, 0, 0, 0)
        fix = None
        if self.flying and self.pad_direction != 1:
            fix = pad_fix(self.field.pads, self.x_m, self.y_m, self.height_m, self.yaw_deg)
        if fix is None:
            return (-1, -100, -100, -100) if sdk3 else (-1, 0, 0, 0)
        return (fix.mid, fix.x_cm, fix.y_cm, fix.z_cm)

    def state_text(self) -> str:
        """The state packet for the model as it is now."""
        return format_state(self._state_values())

    def _sample(self, t: float) -> None:
        # The views read once (this runs at 10 Hz for every drone of every run); the yaw is
        # wrapped again only when the model's yaw is another float than last time.
        raw_yaw = self._yaw
        if raw_yaw is self._yaw_in:
            yaw = self._yaw_out
        else:
            yaw = self._yaw_out = _wrap_deg(raw_yaw)
            self._yaw_in = raw_yaw
        bat = self.start_battery_pct - 100.0 * self.energy_used_j / self.capacity_j
        if not bat > 0.0:  # max(0.0, bat), as battery_pct
            bat = 0.0
        flying, lit = self.phase is not Phase.LANDED, any(self.lamp_rgb)
        # tuple.__new__ directly: a NamedTuple's own __new__ is a Python call (twice a tick).
        self.trace.append(
            _new_tuple(TraceSample, (t, self.x_m, self.y_m, self.height_m, yaw, bat, flying, lit))
        )
        if self.sdk_mode and self.state_to is not None:
            self._state_string(yaw, bat, flying)
            self._pending.append(
                _new_tuple(Send, (_STATE, self._state_memo, self.state_to, t, None))
            )

    def _state_string(self, yaw: float, bat: float, flying: bool) -> None:
        """Bring ``_state_memo`` up to the state as it is now (yaw and battery as sampled)."""
        # A drone at rest sends the same string 10 times a second: format it once. The
        # string is a function of this key (with field realism also of the heat and of
        # what decides a pad fix), so an equal key is the same string without building it.
        key: tuple[object, ...] = (yaw, self.velocity_mps, self.height_m, self.baro_base_m,
                                   round(bat), int(self.motor_time_s))  # fmt: skip
        if self.field is not None:
            key += (int(self.temp_c), self.x_m, self.y_m, self.pads_on, self.pad_direction,
                    flying)  # fmt: skip
        if key != self._state_key:
            text = self._format_state(yaw, bat)
            if text != self._state_memo:  # (an equal string: the same object, as before)
                self._state_memo = text
            self._state_key = key

    def _templ_c(self, fld: FieldConfig | None) -> int:
        """The state's ``templ``: the heat model's temperature where the field models heat,
        else the plain SITL's warm-up with motor time (one rule for both state builders)."""
        if fld is not None and fld.heat:
            return int(self.temp_c) - 3
        return 40 + min(45, int(self.motor_time_s / 20))

    def _format_state(self, yaw: float, bat: float) -> str:
        """``format_state(self._state_values(yaw, bat))`` in one expression: the same
        numbers and the same layout, without the tuple between them (made at every packet
        of a drone climbing or turning)."""
        ve, vn, vu = self.velocity_mps
        h = self.height_m
        h_cm = round(h * 100)
        fld = self.field
        templ = self._templ_c(fld)
        mid, pad_x, pad_y, pad_z = _NO_PAD if fld is None else self._pad_state()
        return (
            f"mid:{mid};x:{pad_x};y:{pad_y};z:{pad_z};mpry:0,0,0;"
            f"pitch:0;roll:0;yaw:{round(yaw)};"
            f"vgx:{round(ve * 10)};vgy:{round(vn * 10)};vgz:{round(vu * 10)};"
            f"templ:{templ};temph:{templ + 3};tof:{h_cm if h_cm > 10 else 10};h:{h_cm};"
            f"bat:{round(bat)};baro:{self.baro_base_m + h:.2f};time:{int(self.motor_time_s)};"
            "agx:0.00;agy:0.00;agz:-1000.00;\r\n"
        )


def _choice(value: object, allowed: tuple[str, ...]) -> str:
    return "ok" if str(value) in allowed else "error"


def _led_colour(args: list[str]) -> tuple[int, int, int] | None:
    """The colour an ``EXT led`` form shows (blink: its first colour), or None if malformed."""
    try:
        if len(args) == 3:
            rgb = [int(a) for a in args]
        elif len(args) == 5 and args[0] == "br":
            if not 0.1 <= float(args[1]) <= 2.5:
                return None
            rgb = [int(a) for a in args[2:]]
        elif len(args) == 8 and args[0] == "bl":
            if not 0.1 <= float(args[1]) <= 10.0:
                return None
            rgb = [int(a) for a in args[2:5]]
            if not all(0 <= int(a) <= 255 for a in args[5:]):
                return None
        else:
            return None
    except ValueError:
        return None
    if not all(0 <= v <= 255 for v in rgb):
        return None
    return (rgb[0], rgb[1], rgb[2])


def _circle_through(
    o: tuple[float, float, float], a: tuple[float, float, float], b: tuple[float, float, float]
) -> _Arc | None:
    """The arc from ``o`` through ``a`` to ``b``; None if collinear or the radius is outside
    the SDK's 0.5..10 m."""
    pa = [a[i] - o[i] for i in range(3)]
    pb = [b[i] - o[i] for i in range(3)]
    n = _cross(pa, pb)
    n2 = _dot(n, n)
    if n2 < 1e-12:
        return None
    # Circumcentre relative to o: (|a|² (b × n) + |b|² (n × a)) / (2 |n|²), n = a × b.
    t1 = _cross(pb, n)
    t2 = _cross(n, pa)
    la, lb = _dot(pa, pa), _dot(pb, pb)
    rel = [(la * t1[i] + lb * t2[i]) / (2.0 * n2) for i in range(3)]
    radius = math.sqrt(_dot(rel, rel))
    if not 0.5 <= radius <= 10.0:
        return None
    u = [-r / radius for r in rel]  # centre → o
    nn = [v / math.sqrt(n2) for v in n]
    v = _cross(nn, u)  # in the plane, 90° on from u about n (towards a, then b)
    centre = tuple(o[i] + rel[i] for i in range(3))

    def angle(p: list[float]) -> float:
        d = [p[i] - rel[i] for i in range(3)]
        return math.atan2(_dot(d, v), _dot(d, u)) % (2.0 * math.pi)

    ang_a, ang_b = angle(pa), angle(pb)
    if ang_a > ang_b:  # travel the other way round so that a comes before b
        v = [-c for c in v]
        ang_b = 2.0 * math.pi - ang_b
    return _Arc(centre, tuple(u), tuple(v), radius, ang_b)  # type: ignore[arg-type]


def _cross(p: list[float], q: list[float]) -> list[float]:
    return [p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0]]


def _dot(p: list[float], q: list[float]) -> float:
    return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]
