"""A vehicle ticked only at its own deadlines (``Vehicle.next_deadline_s``), as the lockstep
bridge ticks it, does and says what a densely ticked one does, on time (sans-I/O, no sockets).

The drivers feed a 10 Hz state stream before every tick and answer every SDK request ``ok``
at once; an answer is an input, so the vehicle is ticked again at that instant (as
``Bridge.step`` does), and so is the next state packet while the vehicle waits for one
(``Vehicle.wants_state``). One drive ticks every ``DENSE_S``, the other only when the vehicle
asks; both must say the same texts and send the same SDK strings in the same order, the
deadline-driven one meeting a timer no later than the dense one, and what only the state
stream shows within one sample of it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from bridge.mavlink_dialect import Out
from bridge.mavlink_dialect import mavlink as m
from bridge.state import TelloState, parse_state
from bridge.telemetry import DEFAULT_RATES_HZ
from bridge.tello_protocol import Reply, ReplyKind
from bridge.vehicle import AFTER_S, SAMPLE_FLIGHT_MIN_S, Mode, Phase, Vehicle
from planner.scenario import Origin
from tests.bridge_helpers import from_gcs

pytestmark = pytest.mark.core

HOME = Origin(39.9929, 116.3964, 45.0)
OK = Reply(ReplyKind.OK, "ok")
DENSE_S = 0.02  # the realtime thread's select timeout at speed 1
STREAM_S = 0.1  # the Tello's state stream


Inputs = dict[float, Callable[[Vehicle], object]]


class Drive:
    """One vehicle, a state stream ``shape(t) -> (h_cm, bat)`` and a log of what it did."""

    def __init__(self, v: Vehicle, shape: Callable[[float], tuple[int, int]]) -> None:
        self.v, self.shape = v, shape
        self.t = 0.0
        self.texts: list[tuple[float, str]] = []
        self.sdk: list[tuple[float, str]] = []
        self.sent: list[tuple[float, str]] = []
        self.ticks = 0
        self._packets: dict[int, TelloState] = {}
        self._said = 0

    def _state(self, t: float) -> TelloState | None:
        k = math.floor(t / STREAM_S + 1e-9)
        if k < 0 or self.shape(k * STREAM_S)[0] < 0:  # h < 0: the stream is silent
            return None
        if k not in self._packets:
            h, bat = self.shape(k * STREAM_S)
            self._packets[k] = parse_state(
                f"pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:{0};h:{h};bat:{bat};", k * STREAM_S
            )
        return self._packets[k]

    def tick(self, t: float) -> None:
        v = self.v
        self.t = t
        latest = None
        for back in range(40):  # the newest packet the stream has sent by t
            latest = self._state(t - back * STREAM_S)
            if latest is not None:
                break
        v.on_state(latest, t)
        self._out(v.tick(t, t))
        self.ticks += 1
        while reqs := v.take_sdk():  # every answer is an input: tick again at this instant
            for req in reqs:
                self.sdk.append((t, req.text))
                self._out(v.on_reply(req.token, OK, t) + v.advance(t))
            self._out(v.tick(t, t))

    def _out(self, outs: list[Out]) -> None:
        self.sent += [(self.t, out.msg.get_type()) for out in outs]
        texts = list(self.v.statustexts)
        self.texts += [(self.t, text) for text in texts[self._said :]]
        self._said = len(texts)

    def run_dense(self, until_s: float, inputs: Inputs) -> None:
        """Tick every DENSE_S, feeding each input at the first tick at or after its time."""
        pending = sorted(inputs)
        for k in range(round(until_s / DENSE_S) + 1):
            t = k * DENSE_S
            while pending and pending[0] <= t + 1e-9:
                self.t = t
                inputs[pending.pop(0)](self.v)
            self.tick(t)

    def run_deadlines(self, until_s: float, inputs: Inputs, start_s: float = 0.0) -> None:
        """Tick at ``start_s``, then at the vehicle's deadlines, at each input's instant
        (after feeding it) and, while it waits for one, at the next state packet."""
        pending = sorted(t for t in inputs if t > start_s)
        t = start_s
        self.tick(t)
        while True:
            due = self.v.next_deadline_s()
            assert due is not None
            nxt = max(t, due)
            if self.v.wants_state:  # the next packet is an input (as Bridge.step has it)
                packet = (math.floor(t / STREAM_S + 1e-9) + 1) * STREAM_S
                if self._state(packet) is not None:
                    nxt = min(nxt, packet)
            if pending and pending[0] <= nxt:
                nxt = self.t = pending.pop(0)
                inputs[nxt](self.v)
            if nxt > until_s:
                return
            assert nxt > t or due == -math.inf, "a deadline that does not move on"
            t = nxt
            self.tick(t)


def quiet(v: Vehicle) -> Vehicle:
    """Only the heartbeat streams (at speed 1 the defaults run up to 10 Hz, which would tick
    the vehicle more often than any of its checks)."""
    for name in DEFAULT_RATES_HZ:
        if name != "HEARTBEAT":
            assert v.streams.set_interval(getattr(m, f"MAVLINK_MSG_ID_{name}"), -1)
    return v


def _texts(d: Drive) -> list[str]:
    return [text for _, text in d.texts]


def _when(d: Drive, text: str) -> float:
    return next(t for t, said in d.texts if said == text)


def _flight(params: dict[str, float]) -> tuple[Vehicle, Inputs]:
    """A vehicle at speed 1 that is armed and told to take off at 0.5 s, a GCS heartbeat at
    1.03 s (off every grid) and then none."""
    v = quiet(Vehicle(1, HOME, clock_speed=1.0, params=params))

    def launch(v: Vehicle) -> None:
        assert v.arm() == m.MAV_RESULT_ACCEPTED
        assert v.takeoff(None) == m.MAV_RESULT_ACCEPTED

    return v, {0.5: launch, 1.03: lambda v: v.on_gcs_heartbeat(1.03)}


def _climbing(t: float) -> tuple[int, int]:
    """On the pad, then climbing at 1 m/s from 1 s to 1.2 m; the battery falling 2.5 % a
    second from 100 %, at the 10 % reserve from 36 s (smooth: the state gate believes it)."""
    return round(min(120.0, max(0.0, (t - 1.0) * 100))), max(5, round(100 - 2.5 * t))


@pytest.mark.parametrize(
    "params",
    [
        {"COM_DL_LOSS_T": 4.0, "NAV_DLL_ACT": 2.0},  # GCS loss: hold at 5.03 s, return 9.03
        {"COM_DL_LOSS_T": 60.0},  # the battery failsafe at 36 s, sampled from the stream
    ],
)
def test_ticked_at_its_deadlines_a_vehicle_does_what_a_densely_ticked_one_does(
    params: dict[str, float],
) -> None:
    v1, inputs = _flight(params)
    dense = Drive(v1, _climbing)
    dense.run_dense(40.0, inputs)
    v2, inputs = _flight(params)
    lean = Drive(v2, _climbing)
    lean.run_deadlines(40.0, inputs)
    assert _texts(lean) == _texts(dense) and _texts(dense)
    assert [s for _, s in lean.sdk] == [s for _, s in dense.sdk]
    for (t_lean, text), (t_dense, _) in zip(lean.texts, dense.texts, strict=True):
        # A timer is met exactly; what the state shows, within one sample (0.1 s at speed 1).
        assert t_lean <= t_dense + SAMPLE_FLIGHT_MIN_S + 1e-6, text
    assert v1.mode is v2.mode and v1.phase is v2.phase
    # ...with far fewer ticks: in flight the state is read every 0.1 s at speed 1, the
    # streams and timers tick at their own times (a count, not a speed).
    assert lean.ticks < dense.ticks / 2


def test_each_timer_wakes_the_vehicle_at_its_own_time() -> None:
    """The timers a landed vehicle runs come at their time, not at the next sample."""
    # A mission upload's re-request: 0.5 link s after the count, inside the 1 s ground sample.
    v = quiet(Vehicle(1, HOME, clock_speed=1.0))
    d = Drive(v, lambda t: (0, 90))
    count = from_gcs(m.MAVLink_mission_count_message(1, 1, 2, 0))
    d.run_deadlines(1.5, {0.2: lambda v: d._out(v.handle(count, 0.2, 0.2))})
    asked = [t for t, kind in d.sent if kind == "MISSION_REQUEST_INT"]
    assert asked[:2] == [0.2, pytest.approx(0.7, abs=2 * AFTER_S)]
    # The Tello link's loss: 3 s after the last state packet (2.05 s), not at a later sample.
    v = quiet(Vehicle(1, HOME, clock_speed=1.0))
    d = Drive(v, lambda t: (0 if t < 2.05 else -1, 90))
    d.run_deadlines(8.0, {})
    assert abs(_when(d, "Tello link lost") - (2.0 + 3.0)) <= 2 * AFTER_S
    assert v.phase is Phase.LANDED and v.mode is Mode.HOLD


def test_a_leg_after_a_motion_leaves_on_the_first_sample_taken_after_it() -> None:
    """After a motion's reply the next leg waits for a state sample taken after it (its
    measured height): the vehicle says it waits for a packet, and leaves on it, not at the
    SETTLE_WAIT_S bound (at 25x, where the flight sample is 0.5 s: the packet decides)."""
    v = quiet(Vehicle(1, HOME, clock_speed=25.0))
    d = Drive(v, _climbing)
    d.run_deadlines(12.0, {0.55: lambda v: (v.arm(), v.takeoff(2.0))})
    sent = [(t, text) for t, text in d.sdk if text not in ("command", "battery?")]
    (t_off, _), (t_up, up) = sent[:2]
    assert up.startswith("up ") and v.phase is Phase.AIRBORNE
    # Answered at once (the drive's replies), so the climb waits for the next 10 Hz packet.
    assert t_off < t_up <= t_off + STREAM_S + 1e-9


def test_a_height_breach_is_judged_on_the_sample_after_a_motion_not_on_dead_reckoning() -> None:
    """Ticked at a reply's instant, the vehicle has only the commanded height until the next
    sample: a climb counted long (an `up` whose reply was lost) must not breach the 8 m fence
    while the state shows 7.8 m (regress lux-escape-route)."""
    v = quiet(Vehicle(1, HOME, clock_speed=25.0))
    d = Drive(v, lambda t: (min(780, round(max(0.0, t - 1.0) * 100)), 90))
    d.run_deadlines(10.0, {0.55: lambda v: (v.arm(), v.takeoff(2.0))})
    assert v.phase is Phase.AIRBORNE and v.mode is Mode.HOLD
    t = 10.05  # a motion answered now, counted to 8.3 m; the newest packet (10.0) shows 7.8
    v.estimate.set_height(8.3, t)
    d.tick(t)
    assert not any("Geofence" in text for _, text in d.texts)
    d.tick(10.1)  # the packet taken after it: 7.8 m, inside
    assert not any("Geofence" in text for _, text in d.texts) and v.mode is Mode.HOLD


def test_a_vehicle_whose_tello_is_not_heard_sends_its_heartbeat_alone_until_it_is() -> None:
    """A Tello off (a relief before the crew switches it on): the vehicle announces itself by
    its heartbeat, and is ticked at it and at its `command` retries only; from the first state
    packet on its streams carry what the Tello reports, with no wait for their next period."""
    v = Vehicle(1, HOME, clock_speed=25.0)
    d = Drive(v, lambda t: (0 if t >= 30.0 else -1, 90))
    d.run_deadlines(29.9, {})
    assert {kind for _, kind in d.sent} == {"HEARTBEAT"}
    beats = sum(kind == "HEARTBEAT" for _, kind in d.sent)
    assert beats == 30 and d.ticks <= beats + 2  # (+ the `command` retries every 25 s)
    assert [t for t, text in d.sdk if text == "command"] == [0.0, 0.0, 25.0]  # boot, retries
    d.run_deadlines(31.1, {}, start_s=30.0)
    first = {kind: t for t, kind in reversed(d.sent)}
    for name in ("SYS_STATUS", "BATTERY_STATUS", "EXTENDED_SYS_STATE"):
        assert first[name] == 30.0, name
    assert v.link_ok and v.battery_pct == 90
