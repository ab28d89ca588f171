"""One Tello as a PX4 quadrotor: modes, flight phase, position estimate, failsafes (sans-I/O).

Theory of operation
-------------------
A Tello has no modes, no arming, no GPS and no mission memory; :class:`Vehicle` supplies all
four. It is fed decoded MAVLink messages (:meth:`handle`), the latest Tello state packet
(:meth:`on_state`), the replies to the SDK commands it asked for (:meth:`on_reply`) and the
passing of time (:meth:`tick`); it returns :class:`~bridge.mavlink_dialect.Out` messages and
queues :class:`~bridge.sdk_requests.SdkRequest` strings that the I/O edge (:mod:`bridge.server`)
takes with :meth:`take_sdk` and submits through the Tello transport. It never reads a clock or
touches a socket. Two times are passed in: ``sim_s`` (the shared, possibly accelerated clock:
flight, hover durations, telemetry stamps) and ``link_s`` (the MAVLink peers' wall pace: GCS
heartbeat loss, protocol timeouts), because QGC/MAVSDK/MAVProxy time out in wall seconds.

Flight phase (what the drone physically does) and PX4 mode (what the GCS asked for) are kept
apart. Phase transitions, driven only by SDK replies (events of :data:`bridge.modes.PHASE_TABLE`):

=========== ===================================== ===========
phase       event                                 next phase
=========== ===================================== ===========
LANDED      ``takeoff`` sent                       TAKING_OFF
TAKING_OFF  ``ok`` (or inferred done)              AIRBORNE
TAKING_OFF  "Not joystick" (copy still climbing)   AIRBORNE once the state shows it up
TAKING_OFF  other error / timeout                  LANDED
AIRBORNE    ``land`` sent                          LANDING
LANDING     ``ok``                                 LANDED (then auto-disarm)
any         ``emergency`` (forced disarm)          LANDED
=========== ===================================== ===========

Modes (PX4 custom_mode = main << 16 | sub << 24): Hold (AUTO_LOITER), Mission, RTL, Land,
Takeoff, Position, Altitude, Offboard. Entering a mode replaces the task queue; the SDK
command already in flight always finishes first (a Tello cannot be interrupted safely, and a
move is never re-sent):

=========== ================================================================================
mode        tasks (airborne; on the ground only Takeoff/Mission act, once armed)
=========== ================================================================================
Hold        none: hover, fed by the transport's ``rc 0 0 0 0`` every HOVER_RC_S, with a
            keep-alive ``battery?`` after KEEPALIVE_S in which nothing was sent (a state gap)
Takeoff     ``takeoff``, climb to the requested (or ``MIS_TAKEOFF_ALT``) height, then Hold
Mission     the stored mission from its current item (an implicit takeoff if on the ground);
            at its end Hold
RTL         climb to ``RTL_RETURN_ALT`` if lower (0: stay level), fly home, ``land``, disarm
Land        ``land`` here, disarm
Position,   the joystick's ``MANUAL_CONTROL`` as ``rc`` (:mod:`bridge.manual`); Hold when the
Altitude    sticks stop for ``COM_RC_LOSS_T``
Offboard    velocity setpoints as ``rc``, positions as legs (:mod:`bridge.offboard`); Hold when
            they stop for ``COM_OF_LOSS_T``. Leaving any rc mode: ``rc 0 0 0 0``, then ``stop``
=========== ================================================================================

Missions run item by item (:class:`bridge.mission.MissionStep`): legs become SDK strings via
:mod:`bridge.translate` computed from the estimate *when the leg starts*; a loiter is a hover
timed on the simulated clock with keep-alives (never 15 s of silence); MISSION_ITEM_REACHED and
MISSION_CURRENT go out when an item's last reply arrives. A leg is flown only when its ``ok``
(or the transport's state-proven inference) says so: a refusal ("Not joystick" is re-sent by the
transport once the drone is still, so one that reaches here refused every copy), an error or a
timeout is a STATUSTEXT and the mission holds, the position estimate keeping how far the state
stream's ground speed says the drone went. The transport sends no motion before the drone
has been still longer than the largest reply delay seen (``docs/tello-link.md``), so a leg is
planned from a position no late reply can still move.

Position estimate: :mod:`bridge.estimate` (commanded moves, the state's ground speed while a
move flies, its height and drift-corrected heading). Tasks: :mod:`bridge.tasks`.

Failsafes (:mod:`bridge.failsafes` decides, the vehicle applies): battery at or below
``BAT_RESERVE_PCT`` in flight → RTL (which lands); GCS heartbeat silent for ``COM_DL_LOSS_T``
link seconds after one was seen → per ``NAV_DLL_ACT`` (default hold, then RTL after the same
time again); no Tello state for LINK_LOSS_S → heartbeat ``MAV_STATE_CRITICAL``, health bits
cleared and a STATUSTEXT (another when it comes back).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

from bridge import geofence
from bridge.commands import CommandDesk
from bridge.estimate import DRIFT_M_S, Estimate
from bridge.failsafes import (
    Failsafe,
    FenceAction,
    FenceWatch,
    GcsLossWatch,
    LossAction,
    TelloLinkWatch,
    battery_failsafe,
)
from bridge.link_services import ftp_nak, timesync_reply
from bridge.manual import Rc
from bridge.mavlink_dialect import Out, mavlink, statustext
from bridge.mission import MissionLimits, MissionServer
from bridge.modes import (
    LANDED_STATE,
    RC_MODES,
    Mode,
    Phase,
    PhaseEvent,
    custom_mode,
    next_phase,
)
from bridge.params import ParamTable
from bridge.pilot import Pilot
from bridge.sdk_requests import MOVING, Pending, SdkBook, SdkKind, SdkRequest
from bridge.state import StateGate, TelloState
from bridge.state_checks import (
    AUTO_LANDED_S,
    CONFIRM_AFTER_S,
    COOL_AT_C,
    AutoLandWatch,
    HeatWatch,
    JumpAnswer,
    Takeoff,
    TakeoffConfirm,
)
from bridge.status import health_bits, mission_state, system_status
from bridge.tasks import (
    PAD_SEARCH_M,
    PAD_SEEK_ALT_M,
    PAD_WINDOW_M,
    Arcs,
    Circle,
    Do,
    EnterMode,
    Fly,
    FlyLeg,
    Hover,
    HoverUntil,
    Lamp,
    Reached,
    Recentre,
    SetSpeed,
    Situation,
    Task,
    Turn,
    item_tasks,
    mode_tasks,
)
from bridge.telemetry import Snapshot, Streams, Untimed, build, heartbeat
from bridge.tello_protocol import ErrorKind, Reply, ReplyKind
from bridge.translate import Leg, circle_legs, lamp_command, move_legs, yaw_legs
from planner.geo import Origin, enu_to_geo, geo_to_enu
from planner.mission import ACCEPT_RADIUS_M
from planner.tello import TAKEOFF_DURATION_S, TAKEOFF_HEIGHT_M

__all__ = ["COOL_AT_C", "HOVER_RC_S", "Mode", "Phase", "SdkRequest", "Vehicle", "custom_mode"]

# The tasks that wait for the last motion to settle: a tuple, as `Fly | Recentre` would build a
# union at every isinstance (asked after every tick).
_SETTLING = (Fly, Recentre)

m = mavlink
# A flying Tello lands itself 15 s after the last datagram it received; on the ground it has
# no watchdog, so nothing is sent there to keep it. In the air the keep-alive (`battery?`,
# four framed copies and their answers) goes after this many simulated seconds in which the
# drone was sent nothing and answered nothing: counted from the later of the last answer and
# the last datagram the transport sent it (`fed_s`, the owner's to set), so while the
# transport's hover feed below runs, no keep-alive is needed at all; in a state gap (the feed
# pauses) it still goes 5 s after the feed's last `rc`. Its answer adds nothing the state
# stream's `bat` does not say 10 times a second (docs/tello-link.md#what-needs-a-datagram).
KEEPALIVE_S = 5.0
# ... and between those, the transport feeds a hovering drone with nothing in flight one
# `rc 0 0 0 0` (a single datagram, no reply) after this long without a send, and at once when
# its state comes back after a silence (bridge.tello_protocol, MatcherConfig.hover_rc_s; the
# server asks it to). An outage that begins s seconds after the drone's last datagram is
# ridden out only when shorter than 15 - s: with the `battery?` alone, 10.5-14 s outages
# landed hovering drones on station, away from their pads (three-stations seeds 165, 264,
# 295, 329, 421, 596, 623, 710, 804):
# docs/tello-link.md#the-watchdog-of-a-hovering-drone.
HOVER_RC_S = 1.0
LINK_LOSS_S = 3.0  # simulated seconds without state before the Tello link counts as lost
LINK_LOSS_WALL_S = 1.5  # ... but never less than this much wall time (a loaded CPU)
COMMAND_RETRY_S = 2.0  # re-send `command` (SDK mode) this often while the link is down
STATE_FRESH_S = 1.0
# A mission jump in the air is refused (TEMPORARILY_REJECTED) when the Tello was last heard
# (a state packet, an answer) longer ago than this: the jump would fly nothing until the link
# is back, and a station that trusts it releases the relief onto a drone that never leaves
# (three-stations seeds 165 and 181: a swap 1.25 and 2.25 s into an outage, then a collision;
# docs/station.md#a-swap-onto-a-silent-drone). The state stream is 10 Hz: 10 periods.
JUMP_UNHEARD_S = 1.0
# ... and while the state shows it climbing or sinking this fast (vgz, dm/s) with no motion
# of ours in flight: a hovering Tello holds its height to a few cm/s.
SELF_CLIMB_DM_S = 2
# How often a vehicle reads its state stream when no deadline of its own comes sooner
# (next_deadline_s, docs/bridge.md#when-a-vehicle-ticks): in flight as often as the realtime
# thread's select timeout at the clock's speed (what the lockstep path ticked every vehicle at:
# 0.5 s at 25x), never faster than the 10 Hz stream; on the ground, where only the heat and a
# lost link coming back are read from it, once a second.
SAMPLE_FLIGHT_WALL_S = 0.02
SAMPLE_FLIGHT_MIN_S = 0.1
SAMPLE_GROUND_S = 1.0
AFTER_S = 1e-6  # a deadline lands this far past the boundary its check compares against
TAKEOFF_GIVE_UP_S = 2 * TAKEOFF_DURATION_S + 5  # when TakeoffConfirm gives a takeoff up
# A mission jump in the air (a station's exit or move-in) is answered IN_PROGRESS, then
# ACCEPTED once its first motion is seen under way: a state sample taken after that motion was
# sent showing the drone moving at least this fast (dm/s, any axis), or the motion's own `ok`.
# A station that moves a relief in on the incumbent's ACCEPTED then never flies it into a
# drone whose exit `go` is still queued behind a keep-alive or was lost on the link
# (three-stations seeds 10, 153, 322, 352, 593, 663, 856, 967: the relief moved first, 0.8-
# 1.0 m, SITL collisions; docs/station.md#an-exit-answered-once-it-flies).
JUMP_MOVING_DM_S = 2
JUMP_POLL_S = 0.1  # while a jump waits, the vehicle looks at the state this often (10 Hz)
# A leg is planned from a state sample taken after the last motion ended (its measured height,
# not the commanded one: a Tello misses a climb by up to 6 %, docs/tello-field.md#positioning),
# waiting at most this long for one (the stream is 10 Hz; a lost sample must not stall it).
SETTLE_WAIT_S = 0.35
# A leg whose every send was lost, the state proving it never ran (Reply.not_run), is flown
# again this many times before the mission holds (each time the transport sends it up to 5).
REFLY_LEGS = 3
# A lit leg's height witness goes down (docs/tello-link.md#the-height-witness), never below this.
WITNESS_FLOOR_M = 0.5
# How far past GF_MAX_HOR_DIST / GF_MAX_VER_DIST the estimate may read before it is a breach:
# legs end exactly on the limits they were allowed, and the height comes from the state's
# integer centimetres and the horizontal estimate from its ground speed.
BREACH_MARGIN_M = 0.2
PAD_SAY_M = 0.1  # a pad fix that moves the estimate this far is told in a STATUSTEXT
# Holding a point (a hover, or a mission item re-planned at the point just flown to): a known
# error (the measured height, a pad fix) is corrected only beyond these, since a correction
# inside the SDK's 20 cm dead band is flown out and back (40-60 cm of motion, 2-3 s moving
# rather than holding; under 1 J beyond the hover's power, planner.energy). In a hover at
# most every HOLD_EVERY_S, and only with HOLD_MIN_LEFT_S still to go.
HOLD_XY_M = 0.2
HOLD_Z_M = 0.12
HOLD_PAD_M = 0.05  # with a known pad in view the correction is pad-guided: exact, no dead band
HOLD_EVERY_S = 10.0
HOLD_MIN_LEFT_S = 5.0
# The failsafe parameters' valid values (a parameter outside them holds, as PX4's default
# branch does); sets built once, not at every tick of every vehicle.
_LOSS_ACTIONS = {a.value: a for a in LossAction}
_FENCE_ACTIONS = {a.value: a for a in FenceAction}


def _in_window(up_m: float) -> bool:
    """The pad camera sees a pad from this height (bridge.tasks.PAD_WINDOW_M)."""
    return PAD_WINDOW_M[0] <= up_m <= PAD_WINDOW_M[1]


@dataclass
class Vehicle:
    """One Tello exposed as MAVLink system ``sysid`` (component 1)."""

    sysid: int
    home: Origin
    boot_s: float = 0.0
    clock_speed: float = 1.0
    params: Mapping[str, float] | None = None
    uid: int = 0
    max_wall_hz: float = 20.0
    # Mission pads on the floor whose place is known: (number, lat, lon). A pad seen below
    # fixes the position estimate; a landing on one re-centres over it first.
    pads: tuple[tuple[int, float, float], ...] = ()

    def __post_init__(self) -> None:
        self.table = ParamTable(self.sysid, self.params)
        self.mission = MissionServer(MissionLimits(home=self.home))
        self.streams = Streams(self.clock_speed, self.max_wall_hz)
        self.mode = Mode.HOLD
        self.phase = Phase.LANDED
        self.armed = False
        self.lamp_on = False
        self.mission_started = False
        self.mission_complete = False
        self._jumps: dict[int, int] = {}  # DO_JUMP seq -> jumps made in this run of the mission
        self.speed_override_mps: float | None = None
        self.takeoff_alt_m: float | None = None
        self.commands = CommandDesk()
        self.statustexts: deque[str] = deque(maxlen=500)  # the latest said, for logs and tests
        self.sdk = SdkBook()
        self.estimate = Estimate(
            pads={mid: geo_to_enu(self.home, lat, lon)[:2] for mid, lat, lon in self.pads}
        )
        self._hold_target: tuple[float, float, float] | None = None  # where a hover holds
        self._hold_fixed_s = -math.inf  # the last hold correction
        self.hold_corrections = 0  # corrective moves flown in hovers (priced: docs/bridge.md)
        self._state: TelloState | None = None
        self._raw_state: TelloState | None = None  # as the transport gave it
        self._state_gate = StateGate()
        self._queue: list[Task] = []
        self._reflown = 0  # times the leg in flight was flown again (proven never run)
        # A plain-firmware Tello (no "Re" framing; the bridge sets it from the transport's
        # probe): each level leg gets a height witness (docs/tello-link.md#the-height-witness).
        self.height_witness_cm = 0
        self._witness_up_m = 0.0  # how far above its leg's height the last witness left it
        self._last_sdk_s = self.boot_s
        # When the transport last sent this Tello a datagram (any: a command's copies, the
        # hover feed's `rc`); the owner sets it before each tick (-inf: not told).
        self.fed_s = -math.inf
        self._sdk_mode = False
        self._link_ok = False
        self._link_watch = TelloLinkWatch()
        # Its heartbeat alone (docs/bridge.md#a-vehicle-whose-tello-is-not-heard): its Tello
        # never heard, or silent on the pad, disarmed, once a SYS_STATUS has told the loss.
        self._quiet = True
        self._loss_told = False  # a SYS_STATUS went out since the Tello link was lost
        self._last_command_s = -math.inf
        self._answered_s = -math.inf  # when the Tello last answered a command
        self._gcs_watch = GcsLossWatch()
        self._fence_watch = FenceWatch()
        self._bat_failsafe = False  # taken this flight
        self._auto_land = AutoLandWatch()
        self._takeoff = TakeoffConfirm()
        self._outbox: list[Out] = []
        self._heartbeat_now = False
        self._heartbeat_key: tuple[bool, int, int] | None = None  # what _heartbeat_msg says
        self._heartbeat_msg = Out(heartbeat(False, 0, 0))
        self._untimed = Untimed()  # the streams' messages without a time stamp, reused
        self._heat = HeatWatch()
        self._cool_state: TelloState | None = None  # the last packet the heat watch read cool
        self._pads_on = False  # `mon` sent (PAD_HOME or known pads)
        self.pilot = Pilot()  # flying by rc: sticks and offboard setpoints (bridge.pilot)
        self._link_s = -math.inf  # the latest link time handed in
        self._ticked_s = -math.inf  # the latest tick (next_deadline_s samples from it)
        self._link_limit_s = max(LINK_LOSS_S, LINK_LOSS_WALL_S * self.clock_speed)
        self._command_retry_s = max(COMMAND_RETRY_S, self.clock_speed)
        self._flight_sample_s = max(SAMPLE_FLIGHT_MIN_S, SAMPLE_FLIGHT_WALL_S * self.clock_speed)
        self._fresh_limit_s = STATE_FRESH_S * max(1.0, self.clock_speed / 10)
        self._limits_version: int | None = None  # the table's version _sync_limits last saw landed
        self._jump: JumpAnswer | None = None  # a mission jump not yet answered
        self._sdk("command", SdkKind.COMMAND, main=False)
        self._sync_limits()

    # ------------------------------------------------------------------ queries

    @property
    def main_busy(self) -> bool:
        return self.sdk.main_busy

    @property
    def has_output(self) -> bool:
        """Something to send that waits for a tick (a failsafe's text, a heartbeat now)."""
        return bool(self._outbox) or self._heartbeat_now

    @property
    def wants_state(self) -> bool:
        """Waiting for the next state packet, not for a time: a leg to plan from a sample
        taken after the last motion, or a takeoff the stream is to confirm. The owner ticks
        the vehicle when one arrives (:meth:`is_new_state`); ``next_deadline_s`` still
        bounds the wait."""
        if self._takeoff.since_s is not None:
            return True
        if not self._queue or self.main_busy:
            return False
        return isinstance(self._queue[0], _SETTLING) and self._unsettled(self._ticked_s)

    def is_new_state(self, state: TelloState | None) -> bool:
        """``state`` (the transport's latest) is not the packet this vehicle last took."""
        return state is not None and state is not self._raw_state

    @property
    def sdk_log(self) -> deque[str]:
        """The latest SDK strings asked for (for logs and tests)."""
        return self.sdk.log

    @property
    def command_errors(self) -> list[str]:
        """Command handler exceptions answered FAILED (kept by :class:`CommandDesk`)."""
        return self.commands.errors

    @property
    def link_ok(self) -> bool:
        return self._link_ok

    @property
    def battery_pct(self) -> float | None:
        return None if self._state is None else self._state.battery_pct

    @property
    def position_m(self) -> tuple[float, float, float]:
        """Estimated east, north, up from home (metres)."""
        return self.estimate.position_m(self._state, self.phase is Phase.LANDED)

    @property
    def yaw_deg(self) -> float:
        return self.estimate.yaw_deg

    def _fresh_state(self, now_s: float | None = None) -> TelloState | None:
        st = self._state
        if st is None:
            return None
        if now_s is not None and now_s - st.received_at_s > self._fresh_limit_s:
            return None
        return st

    def _up_m(self) -> float:
        return self.estimate.up_m(self._state, self.phase is Phase.LANDED)

    def armable(self) -> str | None:
        """Why arming is refused now, or None."""
        if not self._link_ok:
            return "no Tello link"
        bat = self.battery_pct
        if bat is not None and bat <= self.table["BAT_RESERVE_PCT"]:
            return f"battery {bat:.0f}% at reserve"
        if self.table["GF_ACTION"] != FenceAction.NONE:
            # As PX4's pre-arm check: taking off outside the fence would breach at once.
            why = self.fence_why(*self.position_m[:2])
            if why is not None:
                return f"outside the geofence ({why})"
        return None

    def speed_mps(self) -> float:
        return self.speed_override_mps or self.table["MPC_XY_CRUISE"]

    # ------------------------------------------------------------------ inputs

    def on_gcs_heartbeat(self, link_s: float) -> None:
        self._failsafe(self._gcs_watch.heartbeat(link_s))

    def on_state(self, state: TelloState | None, sim_s: float) -> None:
        """The transport's latest state packet (the same one again is harmless)."""
        if state is None or state is self._raw_state:
            return
        self._raw_state = state
        state, notes = self._state_gate.feed(state)  # a glitch or a forgery is not obeyed
        for note in notes:
            self._say(m.MAV_SEVERITY_WARNING, note)
        prev = self._state
        self._state = state
        self._sdk_mode = True
        fix = self.estimate.on_sample(state, prev, self.sdk.turning, self.sdk.moving)
        if fix is not None and fix.moved_m >= PAD_SAY_M:
            e, n = fix.at_m
            said = f"Pad m{fix.mid}: position fixed by {fix.moved_m:.2f} m to ({e:.2f}, {n:.2f})"
            self._say(m.MAV_SEVERITY_INFO, said)

    def on_reply(self, token: int, reply: Reply, sim_s: float) -> list[Out]:
        """The transport's answer to :class:`SdkRequest` ``token``."""
        p = self.sdk.answer(token)
        if p is None:
            return []
        self._last_sdk_s = sim_s
        if reply.kind is ReplyKind.CANCELLED:
            return self._drain()
        if reply.kind is not ReplyKind.TIMEOUT and reply.kind is not ReplyKind.NO_REPLY:
            self._answered_s = sim_s  # the drone sent this: the link works
        ok = reply.ok
        jump = self._jump
        if ok and jump is not None and jump.motion_s is not None and p.kind in MOVING:
            jump.flew = True  # answered at the next _run (advance follows every reply)
        if p.kind in (SdkKind.COMMAND, SdkKind.KEEPALIVE):
            if ok:
                self._sdk_mode = True
                if (self.table["PAD_HOME"] or self.pads) and not self._pads_on:
                    self._pads_on = True  # pad detection on: fixes and re-centring
                    self._sdk("mon", SdkKind.COMMAND, main=False)
            elif reply.kind is ReplyKind.ERROR:
                self._tello_error(p.text, reply)
        elif p.kind is SdkKind.RECENTRE:
            if ok:  # over the pad at home: the estimate is home again
                self.estimate.reanchor(p.at_m or (0.0, 0.0), sim_s)  # home without a map
            else:  # no pad in view after all: land where it is, as without a pad
                self._tello_error(p.text, reply)
        elif p.kind is SdkKind.EMERGENCY:
            self._phase_event(PhaseEvent.DOWN)
        elif p.kind is SdkKind.STOP:
            self.estimate.free = False  # hovering: legs move the estimate again
            if not ok:
                self._tello_error(p.text, reply)
        elif p.kind is SdkKind.LAMP:
            if ok:
                self.lamp_on = p.lamp_on
                self.table.set("LAMP_ON", 1.0 if p.lamp_on else 0.0)
            else:
                self._tello_error(p.text, reply)
            if p.ack_to is not None:
                result = m.MAV_RESULT_ACCEPTED if ok else m.MAV_RESULT_FAILED
                sysid, compid, cmd = p.ack_to
                self._emit(m.MAVLink_command_ack_message(cmd, result, 100, 0, sysid, compid))
        elif p.kind is SdkKind.TAKEOFF:
            if ok:
                self._phase_event(PhaseEvent.TAKEOFF_DONE)
                self.estimate.set_height(TAKEOFF_HEIGHT_M, sim_s)
            elif reply.error is ErrorKind.NOT_JOYSTICK:
                # "Busy with a motion": an earlier copy of this takeoff is climbing. It is not
                # on the ground; the state stream says when it is up (_check_takeoff).
                self._tello_error(p.text, reply)
                self._takeoff.start(sim_s)
            else:
                self._tello_error(p.text, reply)
                self._phase_event(PhaseEvent.TAKEOFF_FAILED)
                self._abort()
        elif p.kind is SdkKind.LAND:
            if ok:
                self._phase_event(PhaseEvent.DOWN)
                self.estimate.set_height(0.0, sim_s)
                if self.armed:
                    self.armed = False
                    self._heartbeat_now = True
            else:
                self._tello_error(p.text, reply)
                self._phase_event(PhaseEvent.LAND_FAILED)
                self._abort()
        elif p.kind is SdkKind.LEG and p.leg is not None:
            if ok:
                self._reflown = 0
                self.estimate.leg_done(p.leg, sim_s)
                if reply.unconfirmed:  # plain firmware: docs/tello-link.md, "cannot tell"
                    note = f"Tello: cannot tell whether '{p.text}' ran: counted as flown"
                    self._say(m.MAV_SEVERITY_WARNING, note)
            elif reply.not_run and self._reflown < REFLY_LEGS:
                # Every send lost, and the state proves the drone never moved: fly the same
                # leg again (the estimate has not moved either), not the next one.
                self._reflown += 1
                self.estimate.leg_ended_unconfirmed(self._state, self.phase is Phase.LANDED, sim_s)
                self._say(m.MAV_SEVERITY_WARNING, f"Tello: '{p.text}' never ran: flying it again")
                self._queue.insert(0, FlyLeg(p.leg))
            else:
                # Refused ("Not joystick" even once the drone was still: the transport re-sends
                # it then), failed, or no reply and no state to tell: never counted as flown.
                # Keep what the state stream showed of it, so the next plan starts from there.
                self._reflown = 0
                self._witness_up_m = 0.0  # its witness may not have flown: the measured height
                self.estimate.leg_ended_unconfirmed(self._state, self.phase is Phase.LANDED, sim_s)
                self._tello_error(p.text, reply)
                self._abort()
                if reply.error is ErrorKind.NO_VALID_IMU and self.phase is Phase.AIRBORNE:
                    # No vision positioning (a dark or moving floor): it drifts in attitude
                    # mode and refuses every move, so land now, as PX4 lands on losing its
                    # position estimate (docs/tello-field.md#positioning).
                    self._say(m.MAV_SEVERITY_CRITICAL, "No vision positioning: landing here")
                    self._enter(Mode.LAND)
        return self._drain()

    def handle(self, msg: mavlink.MAVLink_message, sim_s: float, link_s: float) -> list[Out]:
        """One message addressed to this vehicle (or broadcast); returns what to send."""
        kind = msg.get_type()
        outs: list[Out] = []
        self._link_s = link_s
        if kind.startswith("PARAM_"):
            outs, changed, refused = self.table.handle_why(msg)
            if refused:
                self._say(mavlink.MAV_SEVERITY_WARNING, f"param refused: {refused}")
            if changed:
                self._on_param(changed)
        elif kind.startswith("MISSION_"):
            self._sync_limits()
            before = self.mission.version
            outs = self.mission.handle(msg, link_s)
            if self.mission.version != before:  # a new mission: its own speed, from the start
                self.mission_started = self.mission_complete = False
                self._jumps.clear()
                self.speed_override_mps = None
            if kind == "MISSION_SET_CURRENT" and self.mode is Mode.MISSION:
                self._restart_mission()
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            outs = self.commands.handle(self, msg, sim_s, link_s)
        elif kind == "SET_MODE":
            if msg.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self.set_mode(msg.custom_mode)
        elif kind == "PING" and msg.target_system == 0 and msg.target_component == 0:
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            outs = [Out(m.MAVLink_ping_message(msg.time_usec, msg.seq, *src), reply=True)]
        elif kind == "TIMESYNC":
            outs = timesync_reply(msg, sim_s)
        elif kind == "FILE_TRANSFER_PROTOCOL":
            outs = ftp_nak(msg)
        elif kind == "MANUAL_CONTROL":
            self.pilot.on_sticks(msg, link_s)
            self._pilot_rc(sim_s)  # out at once: joystick latency is this path's
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            for text in self.pilot.on_setpoint(msg, link_s):
                self._say_once(text)
            self._pilot_rc(sim_s)
        elif kind in ("SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET"):
            self._say_once(f"Offboard: {kind} not flown (use SET_POSITION_TARGET_LOCAL_NED)")
        elif kind == "SETUP_SIGNING":
            self._say(m.MAV_SEVERITY_WARNING, "SETUP_SIGNING refused: use --signing-key")
        return outs + self._drain()

    def tick(self, sim_s: float, link_s: float) -> list[Out]:
        """Advance failsafes, the task queue and the telemetry streams."""
        self._ticked_s = sim_s
        self._check_link(sim_s)
        if self.phase is Phase.TAKING_OFF:  # (it acts in no other phase)
            self._check_takeoff(sim_s)
        # The watchers below act only in flight (or, the heat, only on the ground); elsewhere
        # all they do is forget, done here without the work (a tick of a vehicle on its pad
        # is most ticks of a run). The phase is read again before each: a check may land it.
        if self.phase is Phase.AIRBORNE:
            self._check_landed_alone(sim_s)
        else:
            self._auto_land.since_s = None
        if self.phase is Phase.LANDED:
            self._check_heat(sim_s)
        else:
            self._heat.cooling = False
        if self.phase is Phase.AIRBORNE:
            self._check_battery()
            self._check_gcs(link_s)
            self._check_fence(sim_s)
        else:
            self._fence_watch.breached = False
        self._link_s = link_s
        if self.mode in RC_MODES:
            self._check_pilot(link_s)
        if self.phase is not Phase.LANDED or self.table.version != self._limits_version:
            self._sync_limits()  # (on the pad, only once a parameter was set)
        outs = self.mission.tick(link_s)
        self._run(sim_s)
        names = self.streams.due(sim_s)
        self._quiet = quiet = self._state is None or (not self._link_ok and self._off_on_pad())
        if quiet and names:
            # Its Tello never heard (off, or not found yet): the heartbeat alone. The streams
            # would carry no reading (no battery, no landed state, no position); they keep
            # their grid and go out from the first tick after the first state packet. So for
            # a Tello gone silent on its pad, disarmed (the crew switched it off, or its
            # Wi-Fi went), once a SYS_STATUS has told the loss: what the streams would say
            # again is the last reading (docs/bridge.md#a-tello-gone-silent-on-its-pad).
            names = ["HEARTBEAT"] if "HEARTBEAT" in names else []
        elif names and not self._link_ok and "SYS_STATUS" in names:
            self._loss_told = True
        if self._heartbeat_now and "HEARTBEAT" not in names:
            names.append("HEARTBEAT")
        self._heartbeat_now = False
        if names:
            outs.extend(self._telemetry(names, sim_s))
        return outs + self._drain()

    def _off_on_pad(self) -> bool:
        """The Tello link lost with the vehicle on its pad, disarmed, and a SYS_STATUS sent
        since (or none streamed): its streams may fall silent, as an unheard one's."""
        if self.phase is not Phase.LANDED or self.armed:
            return False
        return self._loss_told or self.streams.period_s("SYS_STATUS") is None

    def _telemetry(self, names: list[str], sim_s: float) -> list[Out]:
        """The streams due now. A heartbeat alone (every other stream tick: 1 Hz against the
        others' 0.8 Hz) needs three fields, not a snapshot."""
        if names == ["HEARTBEAT"]:
            return [self._heartbeat_out()]
        snap = self.snapshot(sim_s)
        untimed = self._untimed
        return [Out(untimed.build(name, snap, sim_s)) for name in names]

    def _heartbeat_out(self) -> Out:
        """The heartbeat, its message built again only when what it says changed: a vehicle
        sends the same one every second for most of a run, and pymavlink packs a message
        afresh at every send (sequence, ids and CRC), so the bytes are what a new one gives."""
        key = (self.armed, int(self.mode), self._system_status())
        if key != self._heartbeat_key:
            self._heartbeat_key = key
            self._heartbeat_msg = Out(heartbeat(*key))
        return self._heartbeat_msg

    def advance(self, sim_s: float) -> list[Out]:
        """Start the next queued task now (after a reply), without waiting for a tick."""
        self._run(sim_s)
        return self._drain()

    def next_deadline_s(self) -> float | None:
        """The simulated time by which :meth:`tick` must run again (-inf: now), composed of
        every check's own next due time (docs/bridge.md#when-a-vehicle-ticks). Before it a tick
        finds nothing to do; ticking earlier is harmless (the realtime thread does, on its
        timeout). Inputs (a MAVLink message, an SDK reply) are the owner's to tick on.

        Exact deadlines: the streams; a hover's end; a leg's settling wait; the next ``rc``;
        the keep-alive; the Tello link's loss (the last state's age), its boot verdict and
        the ``command`` retry; the GCS-loss and stick/setpoint-loss timers and a mission
        upload's re-request (link seconds, at the clock's speed); an auto-landing or an
        unconfirmed takeoff being timed. What only the state stream can show (the battery,
        the fence, a landing by itself, a takeoff seen hovering, a hover's hold error, the
        heat on the ground, a lost link coming back) is read at the sampling period: in
        flight as often as the realtime thread ticks, on the ground once a second."""
        if self._outbox or self._heartbeat_now:
            return -math.inf
        # Asked after every tick of every vehicle: plain comparisons, no min() of lists.
        ticked = self._ticked_s
        phase = self.phase
        airborne = phase is Phase.AIRBORNE
        sample = SAMPLE_GROUND_S if phase is Phase.LANDED else self._flight_sample_s
        due = ticked + sample
        # (Its Tello never heard: only the heartbeat goes out, so only it is a deadline.)
        t: float | None = self.streams.next_due_s("HEARTBEAT" if self._quiet else None)
        if t is not None and t < due:
            due = t
        idle = self.sdk.idle
        if self._queue and (idle or not self.main_busy) and self._takeoff.since_s is None:
            head = self._queue[0]
            if isinstance(head, HoverUntil):
                t = head.until_s
            elif isinstance(head, _SETTLING):
                t = self.estimate.commanded_at_s + SETTLE_WAIT_S
            else:
                t = None
            if t is not None and t < due:
                due = t
        if airborne:
            if idle:
                last, fed = self._last_sdk_s, self.fed_s
                if (w := (fed if fed > last else last) + KEEPALIVE_S + AFTER_S) < due:
                    due = w
            if self.mode in RC_MODES:
                want = self.pilot.wish(self.mode, self.estimate.yaw_deg)
                if want is not None and (w := self.pilot.throttle.next_due_s(want)) < due:
                    due = w
            since = self._auto_land.since_s
            if since is not None and (w := since + AUTO_LANDED_S + AFTER_S) < due:
                due = w
        since = self._takeoff.since_s
        if since is not None:  # (the state is sampled meanwhile: TAKING_OFF is in flight)
            due = min(due, since + CONFIRM_AFTER_S, since + TAKEOFF_GIVE_UP_S + AFTER_S)
        st = self._state
        if self._link_ok and st is not None:
            if (w := st.received_at_s + self._link_limit_s + AFTER_S) < due:
                due = w
        else:
            if self._link_watch.said_ok is None:
                due = min(due, self.boot_s + self._link_limit_s + AFTER_S)
            if idle:
                due = min(due, self._last_command_s + self._command_retry_s)
        link = self._link_timers_s(airborne)
        if link is not None and (w := link * self.clock_speed + AFTER_S) < due:
            due = w
        jump = self._jump
        if jump is not None and jump.poll_s < due:  # a jump answered once it is seen flying
            due = jump.poll_s
        if due <= ticked:
            # Due at or before the tick just made, so not resolved by a tick at this instant
            # (an rc token with a move in flight: its reply is an input): sample again.
            due = ticked + sample
        return due

    def _link_timers_s(self, airborne: bool) -> float | None:
        """The earliest link-time timer: a GCS-loss stage, a lost stick or setpoint stream,
        a mission upload's re-request (None: none running)."""
        due = self.mission.next_due_s()
        if not airborne and self.mode not in RC_MODES:
            return due  # (on the pad: neither timer below runs)
        gcs = self._gcs_watch
        if airborne and gcs.last_heartbeat_s is not None and gcs.stage < 2:
            timeout = self.table["COM_DL_LOSS_T"]
            t = gcs.last_heartbeat_s + timeout if gcs.stage == 0 else gcs.stage_s + timeout
            due = t if due is None else min(due, t)
        if self.mode in RC_MODES:
            pilot = self.pilot
            if self.mode is Mode.OFFBOARD:
                last, timeout = pilot.setpoint_watch.last_s, self.table["COM_OF_LOSS_T"]
            else:
                last, timeout = pilot.sticks_watch.last_s, self.table["COM_RC_LOSS_T"]
            if last is not None:
                due = last + timeout if due is None else min(due, last + timeout)
        return due

    # ------------------------------------------------------------------ control surface

    def arm(self, force: bool = False) -> int:
        if self.armed:
            return m.MAV_RESULT_ACCEPTED
        why = self.armable()
        if why and not force:
            self._say(m.MAV_SEVERITY_CRITICAL, f"Arming denied: {why}")
            return m.MAV_RESULT_DENIED
        self.armed = True
        self._heartbeat_now = True
        if self.phase is Phase.LANDED:
            if self.mode is Mode.TAKEOFF:
                self._enter(Mode.TAKEOFF)
            elif self.mode is Mode.MISSION:
                self._enter(Mode.MISSION)
        return m.MAV_RESULT_ACCEPTED

    def disarm(self, force: bool = False) -> int:
        if not self.armed:
            return m.MAV_RESULT_ACCEPTED
        if self.phase is not Phase.LANDED:
            if not force:
                self._say(m.MAV_SEVERITY_WARNING, "Disarm refused: in flight (force to kill)")
                return m.MAV_RESULT_DENIED
            self._queue.clear()
            self._sdk("emergency", SdkKind.EMERGENCY, main=False)
            self._say(m.MAV_SEVERITY_EMERGENCY, "Forced disarm in flight: motors stopped")
        self.armed = False
        self._heartbeat_now = True
        return m.MAV_RESULT_ACCEPTED

    def takeoff(self, alt_m: float | None) -> int:
        if alt_m is not None and not 0 < alt_m <= self.table["GF_MAX_VER_DIST"]:
            self._say(m.MAV_SEVERITY_WARNING, f"Takeoff altitude {alt_m:.1f} m refused")
            return m.MAV_RESULT_DENIED
        if self.phase is not Phase.LANDED:
            return m.MAV_RESULT_ACCEPTED  # already up (or going): a retry does nothing twice
        why = self.armable()
        if why is not None:  # it could never climb: say so now, not at arming
            self._say(m.MAV_SEVERITY_CRITICAL, f"Takeoff refused: {why}")
            return m.MAV_RESULT_DENIED
        if not self.armed:
            # QGC sends the takeoff before arming: accepted, the climb waits for the arming.
            self._say(m.MAV_SEVERITY_INFO, "Takeoff: climbs once armed")
        self.takeoff_alt_m = alt_m
        return self.set_mode(Mode.TAKEOFF)

    def set_mode(self, custom: int) -> int:
        try:
            mode = Mode(custom)
        except ValueError:
            main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
            self._say(m.MAV_SEVERITY_WARNING, f"Mode {main}/{sub} not available on a Tello")
            return m.MAV_RESULT_DENIED
        if mode is Mode.READY:
            mode = Mode.HOLD
        why = self._rc_mode_refusal(mode)
        if why is not None:
            self._say(m.MAV_SEVERITY_WARNING, why)
            return m.MAV_RESULT_DENIED
        if mode is Mode.MISSION and not any(not s.home for s in self.mission.steps):
            self._say(m.MAV_SEVERITY_WARNING, "Mission mode refused: no mission")
            return m.MAV_RESULT_DENIED
        self._enter(mode)
        return m.MAV_RESULT_ACCEPTED

    def start_mission(self, first: int | None = None) -> int:
        if first is not None and first > 0:
            ok, outs = self.mission.set_current(first)
            self._outbox.extend(outs)
            if not ok:
                return m.MAV_RESULT_DENIED
        return self.set_mode(Mode.MISSION)

    def set_mission_current(
        self, seq: int, sim_s: float | None = None, ack_to: tuple[int, int, int] | None = None
    ) -> int:
        """Jump the mission to item ``seq``. In the air in Mission mode with ``ack_to`` (a
        station's command), the answer is IN_PROGRESS and the final ACK follows once the
        jump's first motion is seen under way (:data:`JUMP_MOVING_DM_S`)."""
        if seq < 0:
            return m.MAV_RESULT_ACCEPTED
        if sim_s is not None and self.phase is not Phase.LANDED:
            st = self._state
            heard = max(self._answered_s, -math.inf if st is None else st.received_at_s)
            if sim_s - heard > JUMP_UNHEARD_S:
                self._say(m.MAV_SEVERITY_WARNING, "Mission jump refused: Tello not heard")
                return m.MAV_RESULT_TEMPORARILY_REJECTED
            vel = None if st is None else st.velocity
            if vel is not None and abs(vel[2]) >= SELF_CLIMB_DM_S and not self.sdk.moving:
                # Up or down with no motion of ours in flight: the Tello is landing itself
                # (its watchdog, a flat battery), and would fly nothing (seed 264: the link back
                # 1 s after the watchdog fired, the jump accepted, the relief released over it).
                self._say(m.MAV_SEVERITY_WARNING, "Mission jump refused: Tello landing itself")
                return m.MAV_RESULT_TEMPORARILY_REJECTED
        ok, outs = self.mission.set_current(seq)
        self._outbox.extend(outs)
        if not ok:
            return m.MAV_RESULT_DENIED
        self.mission_complete = False
        if self.mode is not Mode.MISSION:
            return m.MAV_RESULT_ACCEPTED
        self._restart_mission()
        if ack_to is None or sim_s is None or self.phase is not Phase.AIRBORNE:
            return m.MAV_RESULT_ACCEPTED
        if self._jump is not None:  # superseded: that jump will not fly
            self._answer_jump(m.MAV_RESULT_FAILED)
        self._jump = JumpAnswer(ack_to, poll_s=sim_s + JUMP_POLL_S)
        return m.MAV_RESULT_IN_PROGRESS

    def change_speed(self, speed_mps: float) -> int:
        if not math.isfinite(speed_mps) or speed_mps == -1:
            return m.MAV_RESULT_ACCEPTED
        if speed_mps <= 0:
            return m.MAV_RESULT_DENIED
        self.speed_override_mps = min(1.0, max(0.1, speed_mps))
        return m.MAV_RESULT_ACCEPTED

    def reposition(
        self, target: tuple[float | None, float | None, float | None], yaw_deg: float | None = None
    ) -> int:
        e, n, u = target
        if e is not None and n is not None and math.hypot(e, n) > self.table["GF_MAX_HOR_DIST"]:
            self._say(m.MAV_SEVERITY_WARNING, "Reposition refused: beyond geofence")
            return m.MAV_RESULT_DENIED
        if u is not None and not 0 < u <= self.table["GF_MAX_VER_DIST"]:
            self._say(m.MAV_SEVERITY_WARNING, "Reposition refused: altitude out of range")
            return m.MAV_RESULT_DENIED
        if self.phase is not Phase.AIRBORNE and self.phase is not Phase.TAKING_OFF:
            return m.MAV_RESULT_DENIED
        why = self.leg_refusal((e, n, u), returning=False)
        if why is not None:
            self._say(m.MAV_SEVERITY_WARNING, f"Reposition refused: {why}")
            return m.MAV_RESULT_DENIED
        self._enter(Mode.HOLD)
        turn: list[Task] = [] if yaw_deg is None else [Turn(yaw_deg % 360.0)]
        self._queue = [Fly((e, n, u)), *turn]
        return m.MAV_RESULT_ACCEPTED

    def turn_to(self, yaw_deg: float) -> int:
        """CONDITION_YAW as a command: turn where it hovers (Hold), as PX4 does in flight."""
        if self.phase is not Phase.AIRBORNE:
            self._say(m.MAV_SEVERITY_WARNING, "Yaw refused: not in the air")
            return m.MAV_RESULT_DENIED
        self._enter(Mode.HOLD)
        self._queue = [Turn(yaw_deg % 360.0)]
        return m.MAV_RESULT_ACCEPTED

    def set_lamp(self, on: bool, ack_to: tuple[int, int, int] | None = None) -> int:
        level = int(self.table["LAMP_LEVEL"])
        self._sdk(lamp_command(on, level), SdkKind.LAMP, main=False, ack_to=ack_to, lamp_on=on)
        return m.MAV_RESULT_IN_PROGRESS

    def message(self, name: str, sim_s: float) -> mavlink.MAVLink_message:
        """Any telemetry message (or AUTOPILOT_VERSION) built now, for REQUEST_MESSAGE."""
        return build(name, self.snapshot(sim_s), sim_s)

    def say(self, severity: int, text: str) -> None:
        self._say(severity, text)

    # ------------------------------------------------------------------ telemetry

    def snapshot(self, sim_s: float) -> Snapshot:
        e, n, u = self.position_m
        lat, lon, _ = enu_to_geo(self.home, e, n, u)
        st = self._fresh_state(sim_s)
        vel = (0.0, 0.0, 0.0)
        pitch = roll = 0.0
        if st is not None:
            v = st.velocity
            if v is not None and self.phase is not Phase.LANDED:
                vel = (v[0] / 10, v[1] / 10, v[2] / 10)
            pitch = float(st.get("pitch") or 0)  # type: ignore[arg-type]
            roll = float(st.get("roll") or 0)  # type: ignore[arg-type]
        yaw = self.estimate.yaw_deg
        if st is not None and st.yaw_deg is not None:
            yaw = st.yaw_deg  # what the drone says it is doing right now
        tof_cm = None if st is None else st.tof_cm
        tof_m = None if tof_cm is None else tof_cm / 100
        bat = self.battery_pct
        reserve = self.table["BAT_RESERVE_PCT"]
        battery_low = bat is not None and bat <= reserve
        healthy = health_bits(
            link_ok=self._link_ok,
            armable=self.armable() is None,
            fence_breached=self._fence_watch.breached,
            battery_low=battery_low,
            baro_reading=st is not None and st.get("baro") is not None,
        )
        status = self._system_status(battery_low)
        mstate = mission_state(
            has_items=bool(self.mission.items),
            complete=self.mission_complete,
            flying_it=self.mode is Mode.MISSION,
            started=self.mission_started,
        )
        return Snapshot(
            sysid=self.sysid, boot_s=self.boot_s, armed=self.armed, custom_mode=int(self.mode),
            system_status=status, landed_state=LANDED_STATE[self.phase],
            east_m=e, north_m=n, up_m=u, vel_enu_mps=vel, yaw_deg=yaw,
            pitch_deg=pitch, roll_deg=roll, battery_pct=bat, reserve_pct=reserve,
            healthy=healthy, home_lat_deg=self.home.lat_deg, home_lon_deg=self.home.lon_deg,
            home_alt_m=self.home.alt_m, lat_deg=lat, lon_deg=lon,
            mission_seq=self.mission.current_seq, mission_total=len(self.mission.items),
            mission_state=mstate, uid=self.uid, h_acc_m=self.estimate.h_acc_m(sim_s),
            tof_m=tof_m,
        )  # fmt: skip

    def _system_status(self, battery_low: bool | None = None) -> int:
        if battery_low is None:
            bat = self.battery_pct
            battery_low = bat is not None and bat <= self.table["BAT_RESERVE_PCT"]
        return system_status(
            link_ok=self._link_ok, battery_low=battery_low, landed=self.phase is Phase.LANDED
        )

    # ------------------------------------------------------------------ internals

    def _emit(self, msg: mavlink.MAVLink_message) -> None:
        self._outbox.append(Out(msg))

    def _drain(self) -> list[Out]:
        outs, self._outbox = self._outbox, []
        return outs

    def _say(self, severity: int, text: str) -> None:
        self.statustexts.append(text)
        self._outbox.append(statustext(severity, text))

    def _tello_error(self, text: str, reply: Reply) -> None:
        if reply.kind is ReplyKind.TIMEOUT:
            self._say(m.MAV_SEVERITY_ERROR, f"Tello: no reply to '{text}'")
        else:
            self._say(m.MAV_SEVERITY_ERROR, f"Tello: {reply.text} ('{text}')")

    def _sdk(
        self,
        text: str,
        kind: SdkKind,
        *,
        main: bool = True,
        leg: Leg | None = None,
        ack_to: tuple[int, int, int] | None = None,
        lamp_on: bool = False,
        at_m: tuple[float, float] | None = None,
    ) -> None:
        self.sdk.ask(
            Pending(kind, text, leg=leg, ack_to=ack_to, lamp_on=lamp_on, main=main, at_m=at_m)
        )

    def take_sdk(self) -> list[SdkRequest]:
        """The SDK strings asked for since the last take, for the transport."""
        return self.sdk.take()

    def _phase_event(self, event: PhaseEvent) -> None:
        """Move the flight phase by :data:`bridge.modes.PHASE_TABLE`."""
        phase = next_phase(self.phase, event)
        if phase is not self.phase:
            self.phase = phase
            self._heartbeat_now = True
            if phase is Phase.LANDED:
                self._bat_failsafe = False

    def _abort(self) -> None:
        """A command failed: stop what was planned and hover (or stay down)."""
        self._queue.clear()
        if self.mode in (Mode.MISSION, Mode.TAKEOFF, Mode.RTL):
            self.mode = Mode.HOLD
            self._heartbeat_now = True

    def _on_param(self, name: str) -> None:
        if name == "LAMP_ON":
            self.set_lamp(self.table["LAMP_ON"] >= 0.5)
        self._sync_limits()

    def _sync_limits(self) -> None:
        landed = self.phase is Phase.LANDED
        version = self.table.version
        if landed and version == self._limits_version:
            # On the pad every limit derives from the table alone (no upload refused, no
            # position): as set at the last landed sync while no value has been set since.
            return
        self._limits_version = version if landed else None
        lim = self.mission.limits
        lim.fence_radius_m = self.table["GF_MAX_HOR_DIST"]
        lim.fence_height_m = self.table["GF_MAX_VER_DIST"]
        lim.skip_home_item = self.table["MIS_SKIP_HOME"] >= 0.5
        flying_mission = self.mode is Mode.MISSION and self.phase is not Phase.LANDED
        lim.refuse_upload = "Mission upload refused: mission flying" if flying_mission else None
        if self.phase is Phase.LANDED:
            lim.flying_at_m = None  # (no estimate to work out: most ticks are on the pad)
        else:
            e, n, _ = self.position_m
            lim.flying_at_m = (e, n)
        lim.rally_first = self.table["RTL_TYPE"] == 3

    def _situation(self) -> Situation:
        return Situation(
            landed=self.phase is Phase.LANDED,
            airborne=self.phase is Phase.AIRBORNE,
            armed=self.armed,
            up_m=self._up_m() - self._witness_up_m,  # the height flown, not its witness's
            takeoff_alt_m=self.table["MIS_TAKEOFF_ALT"],
            return_alt_m=self.table["RTL_RETURN_ALT"],
            fence_height_m=self.table["GF_MAX_VER_DIST"],
            pad_home=bool(self.table["PAD_HOME"]),
            return_m=self._return_point(),
            pads=tuple((mid, e, n) for mid, (e, n) in self.estimate.pads.items()),
        )

    def _return_point(self) -> tuple[float, float]:
        """Where a return lands (PX4's ``RTL_TYPE``): 0, home or the nearest rally point,
        whichever is nearer; 3, the nearest rally point if there is one, else home."""
        e, n, _ = self.position_m
        rally = self.mission.rally
        spots = rally if rally and self.table["RTL_TYPE"] == 3 else ((0.0, 0.0), *rally)
        return geofence.nearest((e, n), spots) or (0.0, 0.0)

    def fence_why(self, east_m: float, north_m: float, up_m: float | None = None) -> str | None:
        """How a point is outside the geofence (distance limits and uploaded zones), or None."""
        lim = self.mission.limits
        dist = math.hypot(east_m, north_m)
        if dist > lim.fence_radius_m + BREACH_MARGIN_M:
            return f"{dist:.1f} m from home, limit {lim.fence_radius_m:g} m"
        if up_m is not None and up_m > lim.fence_height_m + BREACH_MARGIN_M:
            return f"{up_m:.1f} m up, limit {lim.fence_height_m:g} m"
        return self.mission.fence.why_outside((east_m, north_m))

    def leg_refusal(
        self, target: tuple[float | None, float | None, float | None], *, returning: bool
    ) -> str | None:
        """Why a horizontal leg from here to ``target`` may not be flown, or None. A leg out
        of a breach is only asked to end inside; a return or a landing (``returning``) flies
        regardless, as PX4's."""
        te, tn = target[0], target[1]
        if te is None or tn is None or returning:
            return None
        e, n, _ = self.position_m
        lim = self.mission.limits
        if math.hypot(te, tn) > lim.fence_radius_m:
            return f"{math.hypot(te, tn):.1f} m from home, limit {lim.fence_radius_m:g} m"
        fence = self.mission.fence
        if fence.why_outside((e, n)) is not None:
            return fence.why_outside((te, tn))
        return fence.why_leg((e, n), (te, tn))

    def _enter(self, mode: Mode) -> None:
        """Switch mode and plan its tasks (the SDK command in flight finishes first)."""
        if mode is not self.mode:
            self._heartbeat_now = True
            if mode is Mode.OFFBOARD:
                self.pilot.entered_offboard()
        self.mode = mode
        if mode is Mode.MISSION and (
            self.mission_complete or self.mission.current_seq >= len(self.mission.items)
        ):
            self.mission.current_seq = self.mission.first_flown_seq()
            self.mission_complete = False
            self._jumps.clear()
        self._queue = mode_tasks(mode, self._situation(), self.takeoff_alt_m)
        if mode is Mode.MISSION and self._queue:
            self.mission_started = True

    def _restart_mission(self) -> None:
        self._queue = [Do.NEXT_ITEM] if (self.armed or self.phase is not Phase.LANDED) else []

    def _item_tasks(self) -> list[Task]:
        """The tasks of the current mission item, or the end of the mission."""
        steps = self.mission.steps
        seq = self.mission.current_seq
        if seq >= len(steps):
            self.mission_complete = True
            self._say(m.MAV_SEVERITY_INFO, "Mission complete")
            # Hold, in the air or on the ground: arming again must not re-fly the mission.
            self.mode = Mode.HOLD
            self._heartbeat_now = True
            return []
        step = steps[seq]
        if step.jump_to is not None:
            made = self._jumps.get(seq, 0)
            if made < step.repeat and step.jump_to < len(steps):
                self._jumps[seq] = made + 1
                self.mission.current_seq = step.jump_to
            else:
                self.mission.current_seq = seq + 1
            self._emit(self.mission.current_message(m.MISSION_STATE_ACTIVE))
            return [Do.NEXT_ITEM]
        return item_tasks(step, self._situation())

    def _run(self, sim_s: float) -> None:
        """Start queued tasks while nothing occupies the drone."""
        if self.pilot.live or self.mode in RC_MODES:  # (else the pilot wishes nothing)
            self._pilot_rc(sim_s)
        # (The queue first: empty at most ticks, it spares asking the SDK book.)
        while self._queue and not self.sdk.main_busy and not self._takeoff.waiting:
            task = self._queue[0]
            if isinstance(task, Hover):
                self._queue[0] = HoverUntil(sim_s + task.duration_s)
                continue
            if isinstance(task, HoverUntil):
                if sim_s < task.until_s and self._hold_off(sim_s, task.until_s):
                    self._hold_fixed_s = sim_s
                    self.hold_corrections += 1
                    assert self._hold_target is not None
                    if not self._pad_hold(self._hold_target):
                        self._queue.insert(0, Fly(self._hold_target))
                    continue
                if sim_s < task.until_s:
                    break
                self._queue.pop(0)
                continue
            if task is Do.STAY:
                break
            if isinstance(task, _SETTLING) and self._unsettled(sim_s):
                break  # next_deadline_s wakes the vehicle when the wait is over
            self._queue.pop(0)
            self._start(task, sim_s)
            if self._jump is not None and self.sdk.moving:
                self._jump.motion_s = sim_s  # the jump's first motion (or its re-send) is off
        if self._jump is not None:
            self._check_jump(sim_s)
        if (
            self.sdk.idle
            and self.phase is Phase.AIRBORNE
            and sim_s - max(self._last_sdk_s, self.fed_s) >= KEEPALIVE_S
        ):
            self._sdk("battery?", SdkKind.KEEPALIVE)
            self._last_sdk_s = sim_s

    def _start(self, task: Task, sim_s: float) -> None:
        """Do one task that takes no time of its own (or queue what it becomes)."""
        match task:
            case Do.TAKE_OFF if self.phase is Phase.LANDED:
                self._phase_event(PhaseEvent.TAKEOFF_SENT)
                self._sdk("takeoff", SdkKind.TAKEOFF)
                self.estimate.start_flight(self._last_sdk_s)
                self._witness_up_m = 0.0
                self._hold_target = None
            case Recentre(want, look, lowered) if self.phase is Phase.AIRBORNE:
                self._recentre(want, look, lowered)
            case Do.LAND if self.phase is Phase.AIRBORNE:
                self._phase_event(PhaseEvent.LAND_SENT)
                self._sdk("land", SdkKind.LAND)
            case Fly(target):
                why = self.leg_refusal(target, returning=self.mode in (Mode.RTL, Mode.LAND))
                if why is not None:  # e.g. a fence uploaded after the mission, or a drift
                    self._say(m.MAV_SEVERITY_CRITICAL, f"Geofence: leg refused, {why}; holding")
                    self._enter(Mode.HOLD)  # stops what was planned; a heartbeat says so
                    return
                self._queue[0:0] = [FlyLeg(leg) for leg in self._legs_to(target)]
            case Circle(centre, orbit, up):
                e, n, _ = self.position_m
                at = centre or (e, n)
                entry = orbit.entry(at, (e, n))
                ring = [entry, *orbit.ring(at, entry)]
                fence = self.mission.fence
                why = next(
                    (w for a, b in zip(ring, ring[1:], strict=False) if (w := fence.why_leg(a, b))),
                    None,
                )
                if why is not None:
                    self._say(m.MAV_SEVERITY_CRITICAL, f"Geofence: circle refused, {why}; holding")
                    self._enter(Mode.HOLD)  # stops what was planned; a heartbeat says so
                    return
                self._queue[0:0] = [Fly((*entry, up)), Arcs(at, orbit)]
            case Arcs(centre, orbit):
                e, n, _ = self.position_m
                legs = circle_legs((e, n), centre, orbit.turns, orbit.clockwise,
                                   self.estimate.yaw_deg, self.speed_mps())  # fmt: skip
                self._queue[0:0] = [FlyLeg(leg) for leg in legs]
            case Turn(yaw_deg):
                self._queue[0:0] = [FlyLeg(leg) for leg in yaw_legs(self.estimate.yaw_deg, yaw_deg)]
            case FlyLeg(leg):
                self.estimate.leg_started(leg, self._state, self.phase is Phase.LANDED, sim_s)
                self._sdk(leg.text, SdkKind.LEG, leg=leg)
            case Lamp(on):
                self.set_lamp(on)
            case SetSpeed(speed_mps):
                self.speed_override_mps = min(1.0, max(0.1, speed_mps))
            case Reached(seq):
                self._emit(m.MAVLink_mission_item_reached_message(seq))
                self.mission.current_seq = seq + 1
                self._emit(self.mission.current_message(m.MISSION_STATE_ACTIVE))
            case Do.NEXT_ITEM:
                self._queue[0:0] = self._item_tasks()
            case EnterMode(mode) if self.mode is not mode:
                self.mode = mode
                self._heartbeat_now = True

    def _check_jump(self, sim_s: float) -> None:
        """Answer the waiting mission jump once its first motion is under way (or it has
        none to fly), FAILED once the mission is left (a refused leg holds, a failsafe)."""
        jump = self._jump
        assert jump is not None
        st = self._state
        seen = (
            jump.motion_s is not None
            and self.sdk.moving
            and st is not None
            and st.received_at_s > jump.motion_s
            and st.velocity is not None
            and max(abs(c) for c in st.velocity) >= JUMP_MOVING_DM_S
        )
        head = self._queue[0] if self._queue else None
        if jump.flew or seen:
            self._answer_jump(m.MAV_RESULT_ACCEPTED)
        elif self.mode is not Mode.MISSION or self.phase is not Phase.AIRBORNE:
            self._answer_jump(m.MAV_RESULT_FAILED)
        elif (
            jump.motion_s is None
            and not self.main_busy
            and (head is None or head is Do.STAY or isinstance(head, HoverUntil))
        ):
            self._answer_jump(m.MAV_RESULT_ACCEPTED)  # nothing to fly before it holds
        else:
            jump.poll_s = sim_s + JUMP_POLL_S

    def _answer_jump(self, result: int) -> None:
        jump = self._jump
        assert jump is not None
        self._jump = None
        sysid, compid, cmd = jump.ack_to
        self._emit(m.MAVLink_command_ack_message(cmd, result, 100, 0, sysid, compid))

    def _recentre(self, want: int | None, look: int, lowered: bool) -> None:
        """Over a mission pad: ``go 0 0 h speed mN`` to the one asked for (``want``; None: the
        one seen) if it is in view; else fly over it (another known pad's fix moved the
        estimate) or to the next search point around it, and look again; else land here."""
        st = self._state
        seen = None if st is None else st.pad_id
        seen = seen if seen is not None and seen > 0 else None
        pad = None if want is None else self.estimate.pads.get(want)
        if seen is not None and want in (None, seen):
            h_cm = round(self.position_m[2] * 100)
            speed = max(10, round(self.speed_mps() * 100))
            at = self.estimate.pads.get(seen, (0.0, 0.0))
            self._sdk(f"go 0 0 {h_cm} {speed} m{seen}", SdkKind.RECENTRE, at_m=at)
        elif pad is not None and not lowered and not _in_window(self.position_m[2]):
            # The descent's own error left it where the camera sees no pad (1.21 m after a
            # 4.4 m descent): back into the window, then look again from here.
            self._queue[0:0] = [Fly((None, None, PAD_SEEK_ALT_M)), Recentre(want, look, True)]
        elif pad is not None and look < len(PAD_SEARCH_M) and self.estimate.fixes:
            # (No fix all flight, not even over its own pad after the takeoff: the pads are
            # not where the map says, or not seen at all; searching would find nothing.)
            # The asked pad fixed the estimate since the last motion (seen at the edge of the
            # camera's footprint, gone in the newest sample): fly over it, do not search on.
            fix = self.estimate.last_fix
            fixed = fix is not None and fix.mid == want and fix.at_s >= self.estimate.commanded_at_s
            if seen is None and not fixed and look == 0:
                self._say(m.MAV_SEVERITY_INFO, f"Pad m{want} not in view: searching")
            off = (0.0, 0.0) if seen is not None or fixed else PAD_SEARCH_M[look]
            self._queue[0:0] = [Fly((pad[0] + off[0], pad[1] + off[1], None)),
                                Recentre(want, look + 1, lowered)]  # fmt: skip
        else:
            which = "pad" if want is None else f"pad m{want}"
            if pad is not None and look:  # searched in vain: back where the pad should be
                self._queue[0:0] = [Fly((*pad, None))]
                self._say(m.MAV_SEVERITY_WARNING, f"No {which} found: landing where it should be")
            else:
                self._say(m.MAV_SEVERITY_WARNING, f"No {which} in view: landing here")

    def _unsettled(self, sim_s: float) -> bool:
        """No state sample since the last motion ended, and not yet waited SETTLE_WAIT_S."""
        st, done_s = self._state, self.estimate.commanded_at_s
        if st is None or st.received_at_s >= done_s or self.phase is not Phase.AIRBORNE:
            return False
        return sim_s - done_s < SETTLE_WAIT_S - 1e-9  # the deadline itself is settled

    def _legs_to(self, target: tuple[float | None, float | None, float | None]) -> list[Leg]:
        e, n, u = self.position_m
        te = e if target[0] is None else target[0]
        tn = n if target[1] is None else target[1]
        # "At this height": the one flown before the last witness lifted it, or they add up.
        tu = u - self._witness_up_m if target[2] is None else target[2]
        de, dn, du = te - e, tn - n, tu - u
        held, self._hold_target = self._hold_target, (te, tn, tu)
        # The point just flown to, planned again: only a known error beyond the hold
        # thresholds is worth a correction (docs/bridge.md#position-in-the-field).
        again = held is not None and math.dist(held, (te, tn, tu)) < 0.01
        if again and math.hypot(de, dn) < HOLD_XY_M and abs(du) < HOLD_Z_M:
            return []
        # A lit point held again: the lamp's height is what lights the users, so a witness
        # ends there (restore); anywhere else its offset is left for a later leg to take.
        lit_hold = again and self.lamp_on
        if math.hypot(de, dn) < ACCEPT_RADIUS_M:
            de = dn = 0.0  # a height correction flies up/down, not a `go` out and back
            if not lit_hold and self._witness_up_m and abs(du + self._witness_up_m) < 0.01:
                # Only the witness's way back: the next level leg takes it as its own
                # witness, a landing or a climb absorbs it.
                du = 0.0
        witness = self.height_witness_cm
        if self.lamp_on and tu - witness / 100 >= WITNESS_FLOOR_M:
            # Lit (moving onto a station or off it): 20 cm lower lights the users below it
            # more, not less, until the restore (20 cm higher dimmed them past a hand-over's
            # tolerance: three-station plain fuzz, swap darkness 2.1-2.4 s).
            witness = -witness
        elif tu + witness / 100 > self.mission.limits.fence_height_m:
            witness = -witness  # under the ceiling, not past it
        legs = move_legs((de, dn, du), self.estimate.yaw_deg, self.speed_mps(),
                         witness_cm=witness, restore=lit_hold)  # fmt: skip
        if legs:
            self._witness_up_m = sum(leg.delta_m[2] for leg in legs) - round(du * 100) / 100
        return legs

    def _hold_off(self, sim_s: float, until_s: float) -> bool:
        """A hover whose known error (measured height, a pad fix) is beyond the hold
        thresholds, with time left to correct it; never in attitude mode (moves are refused
        there, docs/tello-field.md#positioning) nor by rc."""
        target = self._hold_target
        if (
            target is None
            or self.phase is not Phase.AIRBORNE
            or self.estimate.free
            or self.estimate.drift_rate_m_s > DRIFT_M_S
            or until_s - sim_s < HOLD_MIN_LEFT_S
            or sim_s - self._hold_fixed_s < HOLD_EVERY_S
            or self._unsettled(sim_s)
        ):
            return False
        e, n, u = self.position_m
        xy_m, z_m = (
            (HOLD_PAD_M, HOLD_PAD_M) if self._pad_below() is not None else (HOLD_XY_M, HOLD_Z_M)
        )
        return math.hypot(target[0] - e, target[1] - n) >= xy_m or abs(target[2] - u) >= z_m

    def _pad_below(self) -> int | None:
        """The known mission pad the newest state sample sees, or None."""
        st = self._state
        mid = None if st is None else st.pad_id
        return mid if mid is not None and mid in self.estimate.pads else None

    def _pad_hold(self, target: tuple[float, float, float]) -> bool:
        """Back onto ``target`` by the pad in view: ``go x y h speed mN`` in the pad's frame
        (x east, y north in this SITL), flown by the camera, so the correction itself adds no
        error and no dead band. False if no known pad is in view."""
        mid = self._pad_below()
        if mid is None:
            return False
        px, py = self.estimate.pads[mid]
        gx, gy = round((target[0] - px) * 100), round((target[1] - py) * 100)
        speed = max(10, round(self.speed_mps() * 100))
        at = (px + gx / 100, py + gy / 100)
        self._sdk(
            f"go {gx} {gy} {round(target[2] * 100)} {speed} m{mid}", SdkKind.RECENTRE, at_m=at
        )
        return True

    def _check_link(self, sim_s: float) -> None:
        st = self._state
        limit = self._link_limit_s
        # (Written as the sums next_deadline_s() wakes the vehicle at, so a tick at that
        # deadline sees the boundary passed.)
        ok = self._sdk_mode and st is not None and sim_s <= st.received_at_s + limit
        self._link_ok = ok
        if ok and self._link_watch.said_ok is True:
            return  # up and said so (most ticks): the watch says nothing, no retry is due
        if ok:
            self._loss_told = False
        first = self._link_watch.said_ok is None
        grounded = self.phase is Phase.LANDED and not self.armed
        said = self._link_watch.update(ok, overdue=sim_s > self.boot_s + limit, grounded=grounded)
        if said is not None and not first:
            self._heartbeat_now = True
        self._failsafe(said)
        retry = self._command_retry_s
        if not ok and self.sdk.idle and sim_s >= self._last_command_s + retry:
            self._last_command_s = sim_s
            self._sdk("command", SdkKind.COMMAND, main=False)

    def _check_takeoff(self, sim_s: float) -> None:
        """A takeoff answered "Not joystick": up once the state shows it hovering, down if
        it never leaves the ground (:class:`~bridge.state_checks.TakeoffConfirm`)."""
        if not self._takeoff.waiting or self.phase is not Phase.TAKING_OFF or self.main_busy:
            return
        st = self._fresh_state(sim_s)
        h = None if st is None else st.height_cm
        vel = None if st is None else st.velocity
        said = self._takeoff.update(sim_s, h, None if vel is None else vel[2])
        if said is Takeoff.UP and h is not None:
            self._phase_event(PhaseEvent.TAKEOFF_DONE)
            self.estimate.set_height(h / 100)
            self._say(m.MAV_SEVERITY_INFO, "Takeoff confirmed by the state stream")
        elif said is Takeoff.FAILED:
            self._phase_event(PhaseEvent.TAKEOFF_FAILED)
            self._abort()

    def _check_landed_alone(self, sim_s: float) -> None:
        """A Tello lands by itself (15 s of silence, a flat battery): the state shows h = 0."""
        st = self._fresh_state(sim_s)
        watching = st is not None and self.phase is Phase.AIRBORNE and not self.sdk.main_busy
        if self._auto_land.update(sim_s, watching, None if st is None else st.height_cm):
            self._queue.clear()
            self._phase_event(PhaseEvent.DOWN)
            self.estimate.set_height(0.0)
            self.armed = False
            self.mode = Mode.HOLD
            self._say(m.MAV_SEVERITY_CRITICAL, "Tello landed by itself")

    def _check_heat(self, sim_s: float) -> None:
        """``motoron`` on the ground when the Tello runs hot (:mod:`bridge.state_checks`)."""
        if self._heat.cooling:  # (sent once this stay: the watch waits for a takeoff)
            return
        st = self._fresh_state(sim_s)
        if st is not None and st is self._cool_state:
            return  # this packet read cool already: on the ground the watch says nothing again
        free = st is not None and not self.sdk.main_busy
        reading = None if st is None else st.get("temph")
        temph = self._heat.update(self.phase is Phase.LANDED, free, reading)
        if st is not None and not self._heat.hot(reading):
            self._cool_state = st
        if temph is not None:
            self._sdk("motoron", SdkKind.COMMAND, main=False)
            self._say(m.MAV_SEVERITY_INFO, f"Tello at {temph:.0f} C on the ground: motoron")

    def _check_battery(self) -> None:
        airborne = self.phase is Phase.AIRBORNE
        reserve = self.table["BAT_RESERVE_PCT"]
        said = battery_failsafe(self.battery_pct, reserve, airborne, self._bat_failsafe, self.mode)
        if said is not None:
            self._bat_failsafe = True
        self._failsafe(said)

    def _check_gcs(self, link_s: float) -> None:
        value = int(self.table["NAV_DLL_ACT"])
        # The table keeps it in 0..3; anything else would hold, as PX4's default branch does.
        action = _LOSS_ACTIONS.get(value, LossAction.HOLD)
        timeout = self.table["COM_DL_LOSS_T"]
        airborne = self.phase is Phase.AIRBORNE
        self._failsafe(self._gcs_watch.update(link_s, action, timeout, airborne, self.mode))

    def _check_fence(self, sim_s: float) -> None:
        if self._unsettled(sim_s):
            # Just after a motion the height is the commanded one until the first sample
            # taken after it (at most SETTLE_WAIT_S): a breach is judged on the measured
            # position, not on a climb's dead reckoning (lux-escape-route: an `up` whose
            # reply was lost counted to 8.2 m with the drone at 7.8 m, under an 8 m fence).
            return
        value = int(self.table["GF_ACTION"])
        action = _FENCE_ACTIONS.get(value, FenceAction.HOLD)
        airborne = self.phase is Phase.AIRBORNE
        why = self.fence_why(*self.position_m) if airborne else None
        self._failsafe(self._fence_watch.update(why, action, airborne, self.mode))

    # ------------------------------------------------------------------ rc flight

    def _rc_mode_refusal(self, mode: Mode) -> str | None:
        """Why Position/Altitude/Offboard cannot be entered now (PX4's entry conditions)."""
        return self.pilot.entry_refusal(
            mode,
            armed=self.armed,
            link_s=self._link_s,
            rc_loss_s=self.table["COM_RC_LOSS_T"],
            of_loss_s=self.table["COM_OF_LOSS_T"],
        )

    def _say_once(self, text: str) -> None:
        if self.pilot.first_time(text):
            self._say(m.MAV_SEVERITY_WARNING, text)

    def _check_pilot(self, link_s: float) -> None:
        """Stick or setpoint stream lost → Hold; an offboard position → legs."""
        rc_loss_s, of_loss_s = self.table["COM_RC_LOSS_T"], self.table["COM_OF_LOSS_T"]
        lost = self.pilot.lost(self.mode, link_s, rc_loss_s, of_loss_s)
        if lost is not None:
            self._failsafe(Failsafe(m.MAV_SEVERITY_CRITICAL, lost, Mode.HOLD))
        elif self.mode is Mode.OFFBOARD:
            self._offboard_position()

    def _offboard_position(self) -> None:
        """Plan legs to a position setpoint when it names a new place (a stream repeats it)."""
        if self.phase is not Phase.AIRBORNE:
            return
        target = self.pilot.position_target(self.position_m, self.estimate.yaw_deg)
        sp = self.pilot.setpoint
        if target is None or sp is None:
            return
        why = "at or below the ground" if target[2] <= 0 else None
        # The geofence as for missions: the point (with its height) and the leg to it.
        why = why or self.fence_why(*target) or self.leg_refusal(target, returning=False)
        if why is not None:
            self._say_once(f"Offboard position refused: {why}")
            return
        self.pilot.planned = (sp, target)
        turn: list[Task] = [] if sp.yaw_deg is None else [Turn(sp.yaw_deg % 360.0)]
        self._queue = [Fly(target), *turn]

    def _pilot_rc(self, sim_s: float) -> None:
        """Send the wished rc when due; leaving rc flight, rc 0 0 0 0 at once and ``stop``
        (answered and re-sent if lost, it makes sure the drone hovers before anything next)."""
        pilot = self.pilot
        want = pilot.wish(self.mode, self.estimate.yaw_deg)
        if want is None:
            if pilot.live:
                pilot.live = False
                pilot.throttle.reset()
                self._sdk(Rc().text, SdkKind.RC, main=False)
                self._sdk("stop", SdkKind.STOP)
            return
        if self.phase is not Phase.AIRBORNE or self.sdk.moving:
            return  # on the ground rc does nothing; a move in flight finishes first
        out = pilot.throttle.due(want, sim_s)
        if out is not None:
            pilot.live = True
            self.estimate.free = True
            self._sdk(out.text, SdkKind.RC, main=False)

    def _failsafe(self, said: Failsafe | None) -> None:
        if said is None:
            return
        self._say(said.severity, said.text)
        if said.mode is not None:
            self._enter(said.mode)
