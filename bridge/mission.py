"""The vehicle side of the MAVLink mission protocol, sans-I/O, plus what a mission item means.

Theory of operation
-------------------
A Tello has no mission memory, so the bridge keeps one mission per vehicle and runs it
(:mod:`bridge.vehicle`). :class:`MissionServer` speaks the protocol of
``docs/mavlink-vehicle.md#missions`` with any GCS: it is fed decoded pymavlink messages with a
*link time* (seconds at the peers' pace: the wall clock, not the SITL's accelerated one,
because GCS timeouts are wall timeouts) and returns :class:`~bridge.mavlink_dialect.Out`
messages. It never touches a socket or a clock.

Upload (GCS → vehicle) is a small state machine, one transaction at a time:

=========== ============================================ ======================================
state       event                                        action → next state
=========== ============================================ ======================================
IDLE        MISSION_COUNT(type=MISSION, n>0), allowed    REQUEST_INT(0) → RECEIVING
IDLE        MISSION_COUNT(n=0)                           clear; ACK ACCEPTED → IDLE
IDLE        MISSION_COUNT(FENCE/RALLY, n>0)              REQUEST_INT(0) → RECEIVING (that type)
IDLE        MISSION_COUNT(ALL, n>0)                      ACK UNSUPPORTED → IDLE
IDLE        MISSION_COUNT while refused (mission flying) ACK DENIED + STATUSTEXT → IDLE
RECEIVING   ITEM(seq = expected), valid, not last        store; REQUEST_INT(seq+1)
RECEIVING   ITEM(seq = expected), valid, last            whole-set checks (legs in the fence,
                                                         fence holds home): commit atomically;
                                                         ACK ACCEPTED → IDLE, else ACK error
RECEIVING   ITEM(seq = expected), invalid                ACK error + STATUSTEXT; old kept → IDLE
RECEIVING   ITEM(seq > expected) (out of order)          re-request expected
RECEIVING   ITEM(seq < expected) (a duplicate)           ignored
RECEIVING   no item for RETRY_S                          re-request expected (MAX_RETRIES times)
RECEIVING   retries exhausted                            ACK OPERATION_CANCELLED → IDLE
RECEIVING   MISSION_COUNT from the same GCS              restart with the new count
RECEIVING   MISSION_COUNT from another GCS               ACK DENIED to it (busy)
RECEIVING   MISSION_ACK from the GCS                     abandon → IDLE (old mission kept)
any         MISSION_CLEAR_ALL (its type, or ALL)         abandon, clear; ACK ACCEPTED → IDLE
IDLE        last ITEM again (our ACK was lost)           ACK ACCEPTED again
=========== ============================================ ======================================

Each mission type (MISSION, FENCE, RALLY) has its own store; FENCE and RALLY items are read by
:mod:`bridge.geofence`, and may be uploaded while a mission flies (PX4 allows it).

Download is stateless on the vehicle side (the GCS drives and retries): MISSION_REQUEST_LIST
→ MISSION_COUNT of that type's store, then any MISSION_REQUEST_INT or legacy
MISSION_REQUEST(seq) in any order → MISSION_ITEM_INT(seq), a seq past the end →
ACK INVALID_SEQUENCE. Items are returned exactly as uploaded (frame, params, current flag), so
``wp list`` reads back what ``wp load`` sent. MISSION_CLEAR_ALL → ACK ACCEPTED (DENIED while the
mission flies); MISSION_SET_CURRENT → :meth:`set_current` and a MISSION_CURRENT for all links.
Every reply echoes ``mission_type``.

Items: seq 0 is the first real item (PX4). A leading NAV_WAYPOINT in frame GLOBAL (0), as
MAVProxy's ``wp load`` sends the home line of a QGC WPL file, is kept (so it downloads back)
but marked ``home`` and not flown, when ``MIS_SKIP_HOME`` is 1. Supported: NAV_TAKEOFF,
NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH, NAV_LAND,
DO_CHANGE_SPEED, DO_SET_RELAY (relay 0 = lamp), ILLUMINATOR_ON_OFF, NAV_DELAY and
CONDITION_DELAY (a hover in place), CONDITION_YAW (absolute), DO_CHANGE_ALTITUDE,
NAV_LOITER_TURNS (``curve`` arcs, :class:`Orbit`); payload
items (:data:`SKIPPED`: camera, gimbal, ROI, servo, DO_LAND_START) are kept and skipped with a
warning STATUSTEXT; anything else is refused with MAV_MISSION_UNSUPPORTED and a STATUSTEXT
naming it. Global frames 0/5 (AMSL) and
3/6/10/11 (relative) become local metres (east, north, up) from home via :mod:`planner.geo`;
x = y = 0 means "here"; a point beyond the geofence (``GF_MAX_HOR_DIST`` from home,
``GF_MAX_VER_DIST`` up) is refused with MAV_MISSION_DENIED, and so is a mission one of whose
legs (:func:`mission_legs`, from home, through each DO_JUMP once) leaves the uploaded fence:
``item N: leg from item M leaves inclusion polygon (items 0..3)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from bridge import geofence
from bridge.geofence import Fence, FenceError
from bridge.mavlink_dialect import Out, mavlink, statustext
from bridge.mission_wire import item_from_message, item_int_message
from bridge.translate import CURVE_MID_MIN_M, CURVE_RADIUS_M, arc_plan
from planner.geo import Origin, geo_to_enu
from planner.mission import MissionItem, wire_scale

__all__ = ["MissionLimits", "MissionServer", "MissionStep", "compile_item", "mission_legs"]

RETRY_S = 0.5  # link seconds between re-requests of a missing item (spec: 250 ms)
MAX_RETRIES = 5
MAX_ITEMS = 1000
ACK_MEMORY_S = 5.0  # how long a lost final ACK is re-sent for a repeated last item
MIN_ALT_M = 0.2  # a Tello cannot hover lower; 0 m would read as "it landed"

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY = mavlink.MAV_MISSION_TYPE_RALLY
ALL = mavlink.MAV_MISSION_TYPE_ALL

C = mavlink  # short alias for the MAV_CMD_* constants below
SUPPORTED = {
    C.MAV_CMD_NAV_TAKEOFF,
    C.MAV_CMD_NAV_WAYPOINT,
    C.MAV_CMD_NAV_LOITER_TIME,
    C.MAV_CMD_NAV_LOITER_UNLIM,
    C.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    C.MAV_CMD_NAV_LAND,
    C.MAV_CMD_DO_CHANGE_SPEED,
    C.MAV_CMD_DO_SET_RELAY,
    C.MAV_CMD_ILLUMINATOR_ON_OFF,
    C.MAV_CMD_NAV_DELAY,
    C.MAV_CMD_CONDITION_DELAY,
    C.MAV_CMD_CONDITION_YAW,
    C.MAV_CMD_DO_CHANGE_ALTITUDE,
    C.MAV_CMD_DO_JUMP,
    C.MAV_CMD_NAV_LOITER_TURNS,
}
MAX_TURNS = 20.0
RING_SIDES = 24  # the polygon round a LOITER_TURNS circle that the fence checks use
# Payload items a Tello cannot act on (no camera trigger, gimbal, servo outputs) and markers
# that change nothing here: accepted so a QGC or MAVSDK plan flies, skipped with a warning.
SKIPPED = {
    C.MAV_CMD_DO_SET_ROI,
    C.MAV_CMD_DO_SET_ROI_LOCATION,
    C.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET,
    C.MAV_CMD_DO_SET_ROI_NONE,
    C.MAV_CMD_DO_DIGICAM_CONTROL,
    C.MAV_CMD_DO_DIGICAM_CONFIGURE,
    C.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
    C.MAV_CMD_DO_TRIGGER_CONTROL,
    C.MAV_CMD_IMAGE_START_CAPTURE,
    C.MAV_CMD_IMAGE_STOP_CAPTURE,
    C.MAV_CMD_VIDEO_START_CAPTURE,
    C.MAV_CMD_VIDEO_STOP_CAPTURE,
    C.MAV_CMD_SET_CAMERA_MODE,
    C.MAV_CMD_SET_CAMERA_ZOOM,
    C.MAV_CMD_SET_CAMERA_FOCUS,
    C.MAV_CMD_DO_MOUNT_CONTROL,
    C.MAV_CMD_DO_MOUNT_CONFIGURE,
    C.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
    C.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
    C.MAV_CMD_DO_SET_SERVO,
    C.MAV_CMD_DO_LAND_START,
}
POSITIONAL = {
    C.MAV_CMD_NAV_TAKEOFF,
    C.MAV_CMD_NAV_WAYPOINT,
    C.MAV_CMD_NAV_LOITER_TIME,
    C.MAV_CMD_NAV_LOITER_UNLIM,
    C.MAV_CMD_NAV_LAND,
    C.MAV_CMD_NAV_LOITER_TURNS,
}
AMSL_FRAMES = {C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_INT}
RELATIVE_FRAMES = {
    C.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    C.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry else f"command {command}"


INT32_MAX = 2**31 - 1


class ItemError(Exception):
    def __init__(self, result: int, text: str) -> None:
        super().__init__(text)
        self.result = result


def _item_from(msg: mavlink.MAVLink_message) -> MissionItem:
    """The stored item of an uploaded MISSION_ITEM_INT or legacy MISSION_ITEM."""
    if msg.get_type() == "MISSION_ITEM":  # legacy float item: degrees, not degE7
        scale = wire_scale(msg.frame)
        for value, name, result in ((msg.x, "x", C.MAV_MISSION_INVALID_PARAM5_X),
                                    (msg.y, "y", C.MAV_MISSION_INVALID_PARAM6_Y)):  # fmt: skip
            # NaN or inf cannot become degE7 (round() raised inside the bridge).
            if not (math.isfinite(value) and abs(value * scale) <= INT32_MAX):
                raise ItemError(result, f"item {msg.seq}: {name} = {value:g}")
    return item_from_message(msg)


Point = tuple[float, float]


@dataclass(frozen=True)
class MissionStep:
    """What one stored item asks the vehicle to do, in local metres from home.

    ``target_m`` entries are ``None`` where the item keeps the current value (x = y = 0, or a
    NaN altitude). ``home`` marks a tolerated home item 0 that is not flown.
    """

    seq: int
    command: int
    target_m: tuple[float | None, float | None, float | None] = (None, None, None)
    hold_s: float = 0.0
    yaw_deg: float | None = None
    speed_mps: float | None = None
    lamp_on: bool | None = None
    home: bool = False
    skipped: bool = False  # accepted but not acted on (a payload item, :data:`SKIPPED`)
    jump_to: int | None = None  # DO_JUMP: the item to go on from, ``repeat`` times
    repeat: int = 0
    orbit: Orbit | None = None  # LOITER_TURNS: the circle (its centre is ``target_m``)


@dataclass(frozen=True)
class Orbit:
    """A LOITER_TURNS circle: radius, turns and direction (seen from above)."""

    radius_m: float
    turns: float
    clockwise: bool

    def entry(self, centre: Point, start: Point) -> Point:
        """Where a drone coming from ``start`` joins the circle: its nearest point (north of
        the centre when it starts there)."""
        d = math.dist(start, centre)
        ue, un = ((start[0] - centre[0]) / d, (start[1] - centre[1]) / d) if d > 1e-6 else (0, 1)
        return centre[0] + self.radius_m * ue, centre[1] + self.radius_m * un

    def ring(self, centre: Point, entry: Point) -> list[Point]:
        """A polygon round the circle, from ``entry`` back to it: its vertices lie outside
        the circle (circumscribed), so legs inside a fence keep the whole circle inside."""
        r = self.radius_m / math.cos(math.pi / RING_SIDES)
        a0 = math.atan2(entry[1] - centre[1], entry[0] - centre[0])
        sign = -1.0 if self.clockwise else 1.0
        return [
            (centre[0] + r * math.cos(a0 + sign * (k + 0.5) * 2 * math.pi / RING_SIDES),
             centre[1] + r * math.sin(a0 + sign * (k + 0.5) * 2 * math.pi / RING_SIDES))
            for k in range(RING_SIDES)
        ] + [entry]  # fmt: skip


@dataclass
class MissionLimits:
    """What the vehicle currently allows; the vehicle keeps it up to date from its params."""

    home: Origin
    fence_radius_m: float = 30.0
    fence_height_m: float = 8.0
    skip_home_item: bool = True
    refuse_upload: str | None = None  # a reason while a mission flies, else None
    # Where the vehicle is (metres east, north of home) while it flies, else None: a fence
    # uploaded in flight must contain it.
    flying_at_m: tuple[float, float] | None = None
    rally_first: bool = False  # RTL_TYPE 3: a return goes to a rally point when there is one


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def compile_item(item: MissionItem, limits: MissionLimits) -> MissionStep:
    """Check one item and turn it into a :class:`MissionStep`; raise ItemError if refused."""
    seq, cmd = item.seq, item.command
    if cmd in SKIPPED:
        return MissionStep(seq, cmd, skipped=True)
    if cmd not in SUPPORTED:
        raise ItemError(C.MAV_MISSION_UNSUPPORTED, f"item {seq}: {command_name(cmd)} unsupported")
    if (
        limits.skip_home_item
        and seq == 0
        and cmd == C.MAV_CMD_NAV_WAYPOINT
        and item.frame == C.MAV_FRAME_GLOBAL
    ):
        return MissionStep(seq, cmd, home=True)
    if cmd == C.MAV_CMD_DO_CHANGE_SPEED:
        speed = _finite(item.param2)
        if speed is not None and speed <= 0 and speed != -1:
            raise ItemError(C.MAV_MISSION_INVALID_PARAM2, f"item {seq}: speed {speed:g} m/s")
        return MissionStep(seq, cmd, speed_mps=speed if speed and speed > 0 else None)
    if cmd == C.MAV_CMD_DO_SET_RELAY:
        if item.param1 != 0:
            raise ItemError(C.MAV_MISSION_INVALID_PARAM1, f"item {seq}: relay {item.param1:g}")
        return MissionStep(seq, cmd, lamp_on=item.param2 >= 0.5)
    if cmd == C.MAV_CMD_ILLUMINATOR_ON_OFF:
        return MissionStep(seq, cmd, lamp_on=item.param1 >= 0.5)
    if cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return MissionStep(seq, cmd)
    if cmd in (C.MAV_CMD_NAV_DELAY, C.MAV_CMD_CONDITION_DELAY):
        # A hover where the drone is, lamp as it was (MAVSDK writes loiter_time_s this way).
        # NAV_DELAY's -1 means "until a time of day": no clock on board to wait for.
        delay = _finite(item.param1)
        if delay is None or delay < 0:
            raise ItemError(
                C.MAV_MISSION_INVALID_PARAM1,
                f"item {seq}: {command_name(cmd)} needs seconds (time of day unsupported)",
            )
        return MissionStep(seq, cmd, hold_s=delay)
    if cmd == C.MAV_CMD_DO_JUMP:
        to, times = _finite(item.param1), _finite(item.param2)
        if to is None or to < 0 or to != int(to) or to == seq:
            raise ItemError(
                C.MAV_MISSION_INVALID_PARAM1, f"item {seq}: DO_JUMP target {item.param1:g}"
            )
        if times is None or times < 0 or times != int(times):  # -1 (for ever) too: no end
            raise ItemError(
                C.MAV_MISSION_INVALID_PARAM2, f"item {seq}: DO_JUMP repeat {item.param2:g}"
            )
        return MissionStep(seq, cmd, jump_to=int(to), repeat=int(times))
    if cmd == C.MAV_CMD_CONDITION_YAW:
        angle = _finite(item.param1)
        if angle is None:
            raise ItemError(C.MAV_MISSION_INVALID_PARAM1, f"item {seq}: CONDITION_YAW angle")
        if _finite(item.param4) not in (None, 0.0):  # relative: heading unknown at upload
            raise ItemError(
                C.MAV_MISSION_INVALID_PARAM4, f"item {seq}: CONDITION_YAW relative unsupported"
            )
        return MissionStep(seq, cmd, yaw_deg=angle % 360.0)
    if cmd == C.MAV_CMD_DO_CHANGE_ALTITUDE:
        alt = _finite(item.param1)
        if alt is None:
            raise ItemError(
                C.MAV_MISSION_INVALID_PARAM1, f"item {seq}: DO_CHANGE_ALTITUDE altitude"
            )
        frame = int(item.param2)
        if frame in AMSL_FRAMES:
            alt -= limits.home.alt_m
        elif frame not in RELATIVE_FRAMES:
            raise ItemError(C.MAV_MISSION_INVALID_PARAM2, f"item {seq}: altitude frame {frame}")
        if not MIN_ALT_M <= alt <= limits.fence_height_m:
            raise ItemError(
                C.MAV_MISSION_DENIED,
                f"item {seq}: {alt:.1f} m outside {MIN_ALT_M}..{limits.fence_height_m:g} m",
            )
        return MissionStep(seq, cmd, (None, None, alt))
    orbit = None
    if cmd == C.MAV_CMD_NAV_LOITER_TURNS:
        orbit = _orbit(item, limits)
    # Positional items.
    here_ok = cmd in (C.MAV_CMD_NAV_LAND, C.MAV_CMD_NAV_TAKEOFF) and item.wire_xy == (0, 0)
    if item.frame not in AMSL_FRAMES | RELATIVE_FRAMES and not (
        here_ok and item.frame == C.MAV_FRAME_MISSION  # "land here" / "take off here"
    ):
        raise ItemError(C.MAV_MISSION_UNSUPPORTED_FRAME, f"item {seq}: frame {item.frame}")
    east = north = None
    if item.wire_xy != (0, 0) and cmd != C.MAV_CMD_NAV_TAKEOFF:
        east, north, _ = geo_to_enu(limits.home, item.x_lat, item.y_lon, None)
    up = _finite(item.z_alt)
    if up is not None and item.frame in AMSL_FRAMES:
        up -= limits.home.alt_m
    if cmd == C.MAV_CMD_NAV_LAND:
        up = None  # lands where it is told, whatever altitude the item carries
    elif up is not None and up < MIN_ALT_M and cmd != C.MAV_CMD_NAV_TAKEOFF:
        raise ItemError(
            C.MAV_MISSION_INVALID_PARAM7, f"item {seq}: {up:.2f} m, under {MIN_ALT_M} m"
        )
    if east is not None and north is not None:
        distance = math.hypot(east, north)
        if distance > limits.fence_radius_m:
            raise ItemError(
                C.MAV_MISSION_DENIED,
                f"item {seq}: {distance:.0f} m out, fence {limits.fence_radius_m:g} m",
            )
    if up is not None and up > limits.fence_height_m:
        raise ItemError(
            C.MAV_MISSION_DENIED, f"item {seq}: {up:.1f} m up, fence {limits.fence_height_m:g} m"
        )
    hold = 0.0
    if cmd in (C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_NAV_LOITER_TIME):
        hold = _finite(item.param1) or 0.0
        if hold < 0:
            raise ItemError(C.MAV_MISSION_INVALID_PARAM1, f"item {seq}: hold {hold:g} s")
    yaw = _finite(item.param4) if cmd in (C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_NAV_TAKEOFF) else None
    if orbit is not None and east is not None and north is not None:
        reach = math.hypot(east, north) + orbit.radius_m
        if reach > limits.fence_radius_m:
            raise ItemError(
                C.MAV_MISSION_DENIED,
                f"item {seq}: circle reaches {reach:.0f} m out, fence {limits.fence_radius_m:g} m",
            )
    return MissionStep(seq, cmd, (east, north, up), hold_s=hold, yaw_deg=yaw, orbit=orbit)


def _orbit(item: MissionItem, limits: MissionLimits) -> Orbit:
    """LOITER_TURNS: param1 turns, param3 radius (m; positive clockwise, MAVLink's common
    set), flown as ``curve`` arcs, so the radius must be one the SDK's ``curve`` accepts."""
    seq = item.seq
    turns, radius = _finite(item.param1), _finite(item.param3)
    if turns is None or not 0 < turns <= MAX_TURNS:
        raise ItemError(C.MAV_MISSION_INVALID_PARAM1, f"item {seq}: {item.param1:g} turns")
    lo, hi = CURVE_RADIUS_M
    if radius is None or not lo <= abs(radius) <= hi:
        raise ItemError(
            C.MAV_MISSION_INVALID_PARAM3,
            f"item {seq}: radius {item.param3:g} m, a curve needs {lo:g}..{hi:g} m",
        )
    _, step = arc_plan(abs(radius), turns)
    if 2 * abs(radius) * math.sin(step / 4) < CURVE_MID_MIN_M:
        raise ItemError(C.MAV_MISSION_INVALID_PARAM1, f"item {seq}: {turns:g} turns too short")
    return Orbit(abs(radius), turns, radius > 0)


def mission_legs(
    steps: tuple[MissionStep, ...] | list[MissionStep],
    rally: tuple[Point, ...] = (),
    rally_first: bool = False,
) -> list[tuple[int, str, Point, Point]]:
    """The horizontal legs a mission flies, in order, from home: ``(seq of the item flown
    to, where the leg starts in words, start, end)`` in metres east, north.

    Each DO_JUMP is followed once (a repeat flies the same legs again). A return goes to
    home or the nearest rally point, whichever is nearer (``rally_first``: the nearest rally
    point if any, RTL_TYPE 3); its own leg is not listed, since a return flies whatever the
    fence (as PX4's does).
    """
    legs: list[tuple[int, str, Point, Point]] = []
    index = {step.seq: i for i, step in enumerate(steps)}
    pos, origin = (0.0, 0.0), "home"
    jumped: set[int] = set()
    i = 0
    for _ in range(2 * len(steps) + 2):  # each jump at most once: bounded
        if i >= len(steps):
            break
        step = steps[i]
        i += 1
        if step.jump_to is not None:
            if step.repeat > 0 and step.seq not in jumped and step.jump_to in index:
                jumped.add(step.seq)
                i = index[step.jump_to]
            continue
        if step.command == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            spots = rally if rally and rally_first else ((0.0, 0.0), *rally)
            pos, origin = geofence.nearest(pos, spots) or pos, "the return"
            continue
        east, north, _ = step.target_m
        if step.orbit is not None:  # to the circle, then round it
            centre = pos if east is None or north is None else (east, north)
            entry = step.orbit.entry(centre, pos)
            for target in (entry, *step.orbit.ring(centre, entry)):
                legs.append((step.seq, origin, pos, target))
                pos, origin = target, f"item {step.seq}"
            continue
        if step.home or step.skipped or east is None or north is None:
            continue
        legs.append((step.seq, origin, pos, (east, north)))
        pos, origin = (east, north), f"item {step.seq}"
    return legs


def why_mission_leaves(
    steps: tuple[MissionStep, ...], fence: Fence, rally: tuple[Point, ...], rally_first: bool
) -> str | None:
    """``item N: leg from ... leaves ...`` for the first leg outside ``fence``, or None."""
    for seq, origin, a, b in mission_legs(steps, rally, rally_first):
        why = fence.why_leg(a, b)
        if why is not None:
            return f"item {seq}: leg from {origin} {why}"
    return None


@dataclass
class _Upload:
    partner: tuple[int, int]
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    steps: list[MissionStep] = field(default_factory=list)
    last_s: float = 0.0
    retries: int = 0

    @property
    def expected(self) -> int:
        return len(self.items)


class MissionServer:
    """One vehicle's stored mission, fence and rally points, and the protocol that loads and
    reads them."""

    def __init__(self, limits: MissionLimits) -> None:
        self.limits = limits
        self.items: tuple[MissionItem, ...] = ()
        self.steps: tuple[MissionStep, ...] = ()
        self.fence_items: tuple[MissionItem, ...] = ()
        self.rally_items: tuple[MissionItem, ...] = ()
        self.fence = Fence()
        self.rally: tuple[Point, ...] = ()  # metres east, north of home
        self.current_seq = 0
        self.version = 0  # bumped on every accepted change of the mission (upload or clear)
        self._upload: _Upload | None = None
        # partner, mission type, last seq, time: a lost final ACK is sent again
        self._done: tuple[tuple[int, int], int, int, float] | None = None

    # -- queries -------------------------------------------------------------------------

    @property
    def receiving(self) -> bool:
        return self._upload is not None

    def first_flown_seq(self) -> int:
        for step in self.steps:
            if not step.home:
                return step.seq
        return 0

    def stored(self, mtype: int) -> tuple[MissionItem, ...]:
        if mtype == FENCE:
            return self.fence_items
        if mtype == RALLY:
            return self.rally_items
        return self.items if mtype == MISSION else ()

    # -- protocol --------------------------------------------------------------------------

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> list[Out]:
        """Answer one mission-protocol message received at link time ``now_s``."""
        kind = msg.get_type()
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", MISSION)
        if kind == "MISSION_COUNT":
            return self._on_count(partner, mtype, msg.count, now_s)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            try:
                item = _item_from(msg)
            except ItemError as err:
                up = self._upload
                if up is not None and up.partner == partner and up.mission_type == mtype:
                    self._upload = None  # the old mission stays
                return [self._ack(partner, err.result, mtype),
                        statustext(C.MAV_SEVERITY_ERROR, f"Mission rejected: {err}")]  # fmt: skip
            return self._on_item(partner, item, now_s)
        if kind == "MISSION_REQUEST_LIST":
            count = len(self.stored(mtype))
            return [Out(mavlink.MAVLink_mission_count_message(*partner, count, mtype), True)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._on_request(partner, mtype, msg.seq)
        if kind == "MISSION_CLEAR_ALL":
            return self._on_clear(partner, mtype)
        if kind == "MISSION_SET_CURRENT":
            return self.set_current(msg.seq)[1]
        if kind == "MISSION_ACK":
            up = self._upload
            if up is not None and up.partner == partner and up.mission_type == mtype:
                self._upload = None  # the GCS gave up: keep the old mission
        return []

    def next_due_s(self) -> float | None:
        """When :meth:`tick` next has work (link seconds): an upload's re-request."""
        up = self._upload
        return None if up is None else up.last_s + RETRY_S

    def tick(self, now_s: float) -> list[Out]:
        """Re-request a missing item, or give up after the retries."""
        up = self._upload
        if up is None or now_s - up.last_s < RETRY_S:
            return []
        if up.retries >= MAX_RETRIES:
            self._upload = None
            return [
                self._ack(up.partner, C.MAV_MISSION_OPERATION_CANCELLED, up.mission_type),
                statustext(C.MAV_SEVERITY_WARNING, "Mission upload timed out"),
            ]
        up.retries += 1
        up.last_s = now_s
        return [self._request(up)]

    def set_current(self, seq: int) -> tuple[bool, list[Out]]:
        """Make ``seq`` the current item; broadcast MISSION_CURRENT, or say why not."""
        if not (0 <= seq < len(self.items) or seq == 0):
            text = f"Mission set current {seq}: only {len(self.items)} items"
            return False, [statustext(C.MAV_SEVERITY_WARNING, text)]
        self.current_seq = seq
        return True, [Out(self.current_message())]

    def current_message(self, state: int = 0) -> mavlink.MAVLink_mission_current_message:
        return mavlink.MAVLink_mission_current_message(self.current_seq, len(self.items), state)

    # -- internals -------------------------------------------------------------------------

    @staticmethod
    def _ack(partner: tuple[int, int], result: int, mtype: int) -> Out:
        return Out(mavlink.MAVLink_mission_ack_message(*partner, result, mtype), reply=True)

    @staticmethod
    def _request(up: _Upload) -> Out:
        msg = mavlink.MAVLink_mission_request_int_message(*up.partner, up.expected, up.mission_type)
        return Out(msg, reply=True)

    def _on_count(self, partner: tuple[int, int], mtype: int, count: int, now: float) -> list[Out]:
        up = self._upload
        if up is not None and up.partner != partner:
            return [self._ack(partner, C.MAV_MISSION_DENIED, mtype)]
        self._upload = None
        if mtype not in (MISSION, FENCE, RALLY):  # ALL is for clearing only
            return [self._ack(partner, C.MAV_MISSION_UNSUPPORTED, mtype)]
        if mtype == MISSION and self.limits.refuse_upload:
            return [
                self._ack(partner, C.MAV_MISSION_DENIED, mtype),
                statustext(C.MAV_SEVERITY_WARNING, self.limits.refuse_upload),
            ]
        if count == 0:
            self._replace(mtype, (), ())
            return [self._ack(partner, C.MAV_MISSION_ACCEPTED, mtype)]
        if count > MAX_ITEMS:
            return [self._ack(partner, C.MAV_MISSION_NO_SPACE, mtype)]
        self._upload = _Upload(partner, mtype, count, last_s=now)
        return [self._request(self._upload)]

    def _compile(self, item: MissionItem) -> MissionStep | None:
        """Check one item of its type (raises ItemError); a mission item's step."""
        try:
            if item.mission_type == FENCE:
                geofence.check_fence_item(item)
                return None
            if item.mission_type == RALLY:
                geofence.check_rally_item(item)
                return None
        except FenceError as err:
            raise ItemError(err.result, str(err)) from None
        return compile_item(item, self.limits)

    def _why_not_commit(self, up: _Upload) -> tuple[int, str] | None:
        """The whole-set checks of a complete upload: (result, reason), or None."""
        home: Point = (0.0, 0.0)
        fence, rally = self.fence, self.rally
        try:
            if up.mission_type == FENCE:
                fence = geofence.compile_fence(up.items, self.limits.home)
            elif up.mission_type == RALLY:
                rally = geofence.compile_rally(up.items, self.limits.home)
        except FenceError as err:
            return err.result, str(err)
        if up.mission_type == FENCE:
            why = fence.why_outside(home)
            if why is not None:
                return C.MAV_MISSION_DENIED, f"fence does not hold home ({why})"
            here = self.limits.flying_at_m
            why = None if here is None else fence.why_outside(here)
            if why is not None:
                return C.MAV_MISSION_DENIED, f"fence does not hold the vehicle ({why})"
        if up.mission_type == RALLY:
            for item, point in zip(up.items, rally, strict=True):
                why = fence.why_outside(point)
                if why is None and math.hypot(*point) > self.limits.fence_radius_m:
                    why = f"{math.hypot(*point):.0f} m out, fence {self.limits.fence_radius_m:g} m"
                if why is not None:
                    return C.MAV_MISSION_DENIED, f"item {item.seq}: rally point {why}"
        if up.mission_type == MISSION:
            why = why_mission_leaves(tuple(up.steps), fence, rally, self.limits.rally_first)
            if why is not None:
                return C.MAV_MISSION_DENIED, why
        return None

    def _on_item(self, partner: tuple[int, int], item: MissionItem, now: float) -> list[Out]:
        up = self._upload
        if up is None or up.partner != partner or up.mission_type != item.mission_type:
            done = self._done
            if (
                done
                and done[:3] == (partner, item.mission_type, item.seq)
                and now - done[3] < ACK_MEMORY_S
            ):
                return [self._ack(partner, C.MAV_MISSION_ACCEPTED, item.mission_type)]
            return []
        if item.seq < up.expected:
            return []  # a duplicate of an item we already have (our re-request crossed it)
        if item.seq > up.expected:
            up.last_s = now
            return [self._request(up)]
        try:
            step = self._compile(item)
        except ItemError as err:
            self._upload = None
            return [
                self._ack(partner, err.result, up.mission_type),
                statustext(C.MAV_SEVERITY_ERROR, f"{_KIND[up.mission_type]} rejected: {err}"),
            ]
        skip_note: list[Out] = []
        if step is not None and step.skipped:
            skip_note.append(statustext(
                C.MAV_SEVERITY_WARNING, f"item {item.seq}: {command_name(item.command)} skipped"
                " (no camera, gimbal or servo on a Tello)"
            ))  # fmt: skip
        up.items.append(item)
        if step is not None:
            up.steps.append(step)
        up.last_s = now
        up.retries = 0
        if up.expected < up.count:
            return [*skip_note, self._request(up)]
        self._upload = None
        refused = self._why_not_commit(up)
        if refused is not None:
            result, why = refused
            return [
                *skip_note,
                self._ack(partner, result, up.mission_type),
                statustext(C.MAV_SEVERITY_ERROR, f"{_KIND[up.mission_type]} rejected: {why}"),
            ]
        notes = self._replace(up.mission_type, tuple(up.items), tuple(up.steps))
        self._done = (partner, up.mission_type, item.seq, now)
        return [
            *skip_note,
            *notes,
            self._ack(partner, C.MAV_MISSION_ACCEPTED, up.mission_type),
            Out(self.current_message()),
        ]

    def _replace(
        self, mtype: int, items: tuple[MissionItem, ...], steps: tuple[MissionStep, ...]
    ) -> list[Out]:
        """Store a type's new items; say if the stored mission no longer fits the fence."""
        home = self.limits.home
        if mtype == FENCE:
            self.fence_items, self.fence = items, geofence.compile_fence(items, home)
        elif mtype == RALLY:
            self.rally_items, self.rally = items, geofence.compile_rally(items, home)
        else:
            self.items, self.steps = items, steps
            self.current_seq = self.first_flown_seq()
            self.version += 1
            return []
        why = why_mission_leaves(self.steps, self.fence, self.rally, self.limits.rally_first)
        if why is None:
            return []
        text = f"Stored mission now refused by the fence: {why}"
        return [statustext(C.MAV_SEVERITY_WARNING, text)]

    def _on_request(self, partner: tuple[int, int], mtype: int, seq: int) -> list[Out]:
        items = self.stored(mtype)
        if not 0 <= seq < len(items):
            return [self._ack(partner, C.MAV_MISSION_INVALID_SEQUENCE, mtype)]
        return [Out(item_int_message(items[seq], *partner), reply=True)]

    def _on_clear(self, partner: tuple[int, int], mtype: int) -> list[Out]:
        if mtype in (MISSION, ALL) and self.limits.refuse_upload:
            return [
                self._ack(partner, C.MAV_MISSION_DENIED, mtype),
                statustext(C.MAV_SEVERITY_WARNING, self.limits.refuse_upload),
            ]
        up = self._upload
        if up is not None and mtype in (up.mission_type, ALL):
            self._upload = None
        for kind in (MISSION, FENCE, RALLY):
            if mtype in (kind, ALL):
                self._replace(kind, (), ())
        return [self._ack(partner, C.MAV_MISSION_ACCEPTED, mtype), Out(self.current_message())]


_KIND = {MISSION: "Mission", FENCE: "Fence", RALLY: "Rally"}
