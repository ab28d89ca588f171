"""Fuzz the Tello link alone: the matcher against the SITL's vehicle model, one thread, seeded.

    python -m tests.link_fuzz [--seeds 1000] [--firmware framed|plain|both] [--raw | --flight-text]

One run: a station script (``command``, ``speed``, ``takeoff``, 12 random legs with distinct
texts, ``land``) through a :class:`~bridge.tello_protocol.TelloMatcher` (probing for the "Re"
framing, keep-alives on) to a :class:`~sim.tello.SimTello`, over a simulated Wi-Fi with the
issue's faults drawn from the seed: loss up to 30 % each way, reply delays up to 3 s for up to
half the replies, up to 30 % duplicated replies, state loss and up to three state gaps of up to
5 s. Datagrams, faults (:class:`~sim.faults.FaultLink`, the SITL's own) and the clock are
events in one heap; nothing sleeps, so a run is milliseconds and replays exactly.

On plain firmware the level legs are flown as the bridge flies them there, each with its
height witness (:func:`planner.legs.moves` ``witness_cm``; docs/tello-link.md, "the height
witness"):
``forward 60`` is ``go 60 0 20 S`` at the set speed, the next level leg takes the 20 cm back.
``--raw`` flies the script's own texts instead (what a hand-written flight text sends): the
level moves a state gap hides are then the ones the matcher cannot tell. ``--flight-text`` flies
them as ``skylamp plan`` writes a plain fleet's flight text (:func:`planner.flight_text.
shaped_commands`): each level leg witnessed, the next leg (a climb or descent too) taking the
offset back, the rest flown back before ``land``. Texts may then repeat (``down 20``): a
motion is judged by how many times the record has its text against how many the script has.

The caller is a plain script runner: an ``ok`` moves on; an error reply to a motion is a
*detected* skip and the same command is submitted again (at most three times); a timeout (no
reply and no way to tell) ends the script, as a lost drone ends a runner's lane: what was not
flown then is known not flown. The verdict is the SITL's record: every step's text executed
exactly once (no double,
no skip). A skip the station never noticed (an ``ok`` for a motion that did not run) and a
double are failures; on plain firmware a detected skip that was flown again is not.
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import random
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from bridge.state import parse_state
from bridge.tello_protocol import (
    Completed,
    Framing,
    MatcherConfig,
    ReplyKind,
    Send,
    TelloMatcher,
)
from planner import tello_frame
from planner.flight_text import Leg, shaped_commands
from planner.legs import WITNESS_CM, moves
from planner.tello import CommandKind, parse_command
from sim.faults import FaultLink, FaultPlan
from sim.tello import SendKind, SimTello

LATENCY_S = 0.004
STATION = ("127.0.0.1", 8889)
MAX_RETRIES = 3


@dataclass
class LinkRun:
    seed: int
    firmware: str
    plan: FaultPlan
    executed: Counter[str] = field(default_factory=Counter)
    steps: list[str] = field(default_factory=list)
    replies: dict[str, list[str]] = field(default_factory=dict)
    unconfirmed: set[str] = field(default_factory=set)  # taken as done, flagged: cannot tell
    resent: set[str] = field(default_factory=set)  # found not run and sent again
    lost_at: int | None = None  # the motion (its place in steps) that timed out: stopped there
    last_ok: dict[str, bool] = field(default_factory=dict)  # each step's final reply was ok
    framing: Framing | None = None
    end_s: float = 0.0

    @property
    def doubles(self) -> list[str]:
        want = Counter(self.steps)
        return [s for s in want if self.executed[s] > want[s]]

    @property
    def skipped(self) -> list[str]:
        want = Counter(self.steps)
        return [s for s in want if self.executed[s] < want[s]]

    @property
    def silent_skips(self) -> list[str]:
        """Skipped motions the station took as done with proof: the failures that matter most
        (not those flagged unconfirmed, nor those after the drone was given up as lost)."""
        after = self.steps[self.lost_at :] if self.lost_at is not None else []
        return [
            s
            for s in self.skipped
            if self.last_ok.get(s) and s not in self.unconfirmed and s not in after
        ]

    def line(self) -> str:
        return (
            f"seed {self.seed} {self.firmware}: doubles {self.doubles} skipped {self.skipped} "
            f"framing {self.framing} plan {self.plan}"
        )


def draw_plan(rng: random.Random, seed: int) -> FaultPlan:
    gaps = tuple((rng.uniform(5.0, 80.0), rng.uniform(0.5, 5.0)) for _ in range(rng.randint(0, 3)))
    return FaultPlan(
        seed=seed,
        drop_command=rng.uniform(0.0, 0.3),
        drop_reply=rng.uniform(0.0, 0.3),
        drop_state=rng.uniform(0.0, 0.3),
        delay_reply=rng.uniform(0.0, 0.5),
        delay_s=rng.uniform(0.0, 3.0),
        duplicate_reply=rng.uniform(0.0, 0.3),
        state_gaps=gaps,
    )


def draw_script(rng: random.Random) -> list[str]:
    """Distinct texts, so the record tells each step's executions apart."""
    legs: list[str] = []
    seen: set[str] = set()
    height = 80
    while len(legs) < 12:
        kind = rng.choice(("up", "down", "go", "cw", "ccw", "forward", "back", "left", "right"))
        if kind == "up" and height < 250:
            d = rng.randint(20, 80)
            height += d
            text = f"up {d}"
        elif kind == "down" and height > 120:
            d = rng.randint(20, min(80, height - 60))
            height -= d
            text = f"down {d}"
        elif kind == "go":
            x, y = rng.randint(-150, 150), rng.choice((-1, 1)) * rng.randint(25, 150)
            text = f"go {x} {y} 0 {rng.randint(40, 100)}"
        elif kind in ("cw", "ccw"):
            text = f"{kind} {rng.randint(5, 180)}"
        elif kind in ("forward", "back", "left", "right"):
            text = f"{kind} {rng.randint(20, 150)}"
        else:
            continue
        if text not in seen:
            seen.add(text)
            legs.append(text)
    return ["command", f"speed {rng.randint(50, 100)}", "takeoff", *legs, "land"]


_LEVEL = {"forward": (1, 0), "back": (-1, 0), "left": (0, 1), "right": (0, -1)}


def witnessed(script: list[str]) -> list[str]:
    """The script as the bridge flies it on plain firmware: every level leg a ``go`` with a
    height witness, the next level leg taking its offset back (the bridge plans each leg from
    the measured height). The texts stay distinct (a clash gets 1 cm/s less speed)."""
    speed = next(int(t.split()[1]) for t in script if t.startswith("speed "))
    out: list[str] = []
    offset = 0
    for text in script:
        words = text.split()
        if words[0] in _LEVEL:
            fx, fy = _LEVEL[words[0]]
            x, y, s = fx * int(words[1]), fy * int(words[1]), speed
        elif words[0] == "go" and words[3] == "0":
            x, y, s = int(words[1]), int(words[2]), int(words[4])
        else:
            out.append(text)
            continue
        for mv in moves(x, y, -offset, s, witness_cm=WITNESS_CM):  # two inside the dead band
            bx, by, bz = mv.body_cm
            offset += bz
            text, slower = mv.text, s
            while text in out:
                slower -= 1
                text = f"go {bx} {by} {bz} {slower}"
            out.append(text)
    return out


def as_planned(script: list[str]) -> list[str]:
    """The script as ``skylamp plan`` writes a plain fleet's flight text: its legs (level and
    vertical) through :func:`planner.flight_text.shaped_commands` with the height witness."""
    speed = next(int(t.split()[1]) for t in script if t.startswith("speed "))
    steps: list[Leg | str] = []
    for text in script:
        words = text.split()
        if words[0] in _LEVEL:
            fx, fy = _LEVEL[words[0]]
            steps.append(Leg(fx * int(words[1]), fy * int(words[1])))
        elif words[0] == "go" and words[3] == "0":
            steps.append(Leg(int(words[1]), int(words[2])))
        elif words[0] in ("up", "down"):
            steps.append(Leg(0, 0, int(words[1]) * (1 if words[0] == "up" else -1)))
        else:
            steps.append(text)
    return shaped_commands(steps, speed, witness_cm=WITNESS_CM)


def run_link(
    seed: int,
    firmware: str,
    trace: Callable[[str], None] | None = None,
    *,
    raw: bool = False,
    flight_text: bool = False,
) -> LinkRun:
    """One seeded run; ``trace`` (``--trace``) is told every datagram and outcome; ``raw``:
    plain firmware flies the script's level moves as written, without the height witness;
    ``flight_text``: as ``skylamp plan`` writes them (:func:`as_planned`)."""
    rng = random.Random(f"link-fuzz:{seed}")
    plan = draw_plan(rng, seed)
    script = draw_script(rng)
    if firmware == "plain" and flight_text:
        script = as_planned(script)
    elif firmware == "plain" and not raw:
        script = witnessed(script)
    run = LinkRun(seed, firmware, plan)
    run.steps = [s for s in script if parse_command(s).kind in (CommandKind.MOTION,
                                                                CommandKind.LAND)]  # fmt: skip
    drone = SimTello("0TQFUZZ0000001", now_s=0.0, hardware="RMTT" if firmware == "framed"
                     else "TELLO", state_phase_s=rng.uniform(0.0, 0.1))  # fmt: skip
    link = FaultLink(plan, 0)
    matcher = TelloMatcher(MatcherConfig(probe_framing=True))
    heap: list[tuple[float, int, str, object]] = []
    seq = itertools.count()
    now = 0.0
    tries: Counter[int] = Counter()
    queue = list(range(len(script)))  # places in the script (texts may repeat)
    waiting: int | None = None
    motion_at: dict[int, int] = {}  # a script place -> its place in run.steps
    for i, text in enumerate(script):
        if parse_command(text).kind in (CommandKind.MOTION, CommandKind.LAND):
            motion_at[i] = len(motion_at)

    def push(t: float, kind: str, payload: object) -> None:
        heapq.heappush(heap, (t, next(seq), kind, payload))

    def say(what: str) -> None:
        if trace is not None:
            trace(f"{now:8.3f} {what}")

    def station(outs: list) -> None:
        nonlocal waiting
        for out in outs:
            say(f"station {out}")
            if isinstance(out, Send):
                if out.frame_index is None:
                    push(now + LATENCY_S, "to_drone", out.text)
                else:
                    for k in range(out.copies):
                        push(now + LATENCY_S, "to_drone",
                             tello_frame.frame(out.frame_index, k, out.text))  # fmt: skip
            elif isinstance(out, Completed) and isinstance(out.token, int):
                place = out.token
                text = script[place]
                run.replies.setdefault(text, []).append(out.reply.kind.value)
                run.last_ok[text] = out.reply.ok
                if out.reply.unconfirmed:
                    run.unconfirmed.add(text)
                if out.reply.attempts > 1 or not out.reply.ok:
                    run.resent.add(text)
                cmd = parse_command(text)
                motion = cmd.kind in (CommandKind.MOTION, CommandKind.LAND)
                if motion and out.reply.kind is ReplyKind.TIMEOUT:
                    if run.lost_at is None:
                        run.lost_at = motion_at[place]
                    queue.clear()  # lost: what it did is unknown; never fly it again blindly
                elif motion and not out.reply.ok and tries[place] < MAX_RETRIES:
                    queue.insert(0, place)  # a detected skip: fly it again
                waiting = None
                if text == "takeoff":
                    matcher.keepalive = True

    def drone_out(sends: list) -> None:
        for s in sends:
            if s.kind is SendKind.STATE:
                if link.send_state(now):
                    push(now + LATENCY_S, "state", s.text)
                continue
            delays = link.reply(now).delays_s
            say(f"drone replies {s.text!r} delays {[round(d, 2) for d in delays]}")
            for delay in delays:
                push(now + delay + LATENCY_S, "to_station", s.text)

    horizon = 400.0
    spins, last_now = 0, -1.0
    while now < horizon:
        spins = spins + 1 if now == last_now else 0
        last_now = now
        if spins > 10_000:  # a deadline that stays in the past would spin an I/O loop
            raise RuntimeError(f"seed {seed} {firmware}: no progress at {now:.3f} s")
        if waiting is None and queue:
            waiting = queue.pop(0)
            tries[waiting] += 1
            station(matcher.submit(script[waiting], now, waiting))
            continue
        if waiting is None and not queue and (not drone.flying or run.lost_at is not None):
            break
        candidates = [drone.next_event_s()]
        due = matcher.next_deadline_s()
        if due is not None:
            candidates.append(max(due, now))
        if heap:
            candidates.append(heap[0][0])
        now = max(now, min(candidates))
        if heap and heap[0][0] <= now:
            _, _, kind, payload = heapq.heappop(heap)
            if kind == "to_drone":
                if link.deliver_command(now):
                    say(f"drone gets {payload!r}")
                    drone_out(drone.feed(str(payload), now, STATION))
                else:
                    say(f"lost to drone {payload!r}")
            elif kind == "to_station":
                say(f"reply arrives {payload!r}")
                station(matcher.receive_reply(str(payload).encode(), now))
            else:
                sample = parse_state(str(payload), now)
                say(f"state h {sample.height_cm} yaw {sample.yaw_deg} v {sample.velocity}")
                station(matcher.receive_state(sample))
            continue
        drone_out(drone.tick(now))
        station(matcher.tick(now))
    run.executed = Counter(c.text for c in drone.record.motions())
    run.framing = matcher.framing
    run.end_s = now
    return run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1000)
    ap.add_argument("--seed-start", type=int, default=0)
    ap.add_argument("--firmware", choices=("framed", "plain", "both"), default="both")
    ap.add_argument("--trace", action="store_true", help="print every event of each run")
    shape = ap.add_mutually_exclusive_group()
    raw_help = "plain firmware: level moves as written, no height witness"
    shape.add_argument("--raw", action="store_true", help=raw_help)
    text_help = "plain firmware: the legs as `skylamp plan` writes them"
    shape.add_argument("--flight-text", action="store_true", help=text_help)
    args = ap.parse_args(argv)
    kinds = ("framed", "plain") if args.firmware == "both" else (args.firmware,)
    bad = 0
    for firmware in kinds:
        doubles = skips = silent = detected = flagged = 0
        for seed in range(args.seed_start, args.seed_start + args.seeds):
            r = run_link(seed, firmware, print if args.trace else None, raw=args.raw,
                         flight_text=args.flight_text)  # fmt: skip
            doubles += len(r.doubles)
            skips += len(r.skipped)
            silent += len(r.silent_skips)
            flagged += len(r.unconfirmed)
            detected += sum(1 for s in r.steps if s in r.resent and r.executed[s] == 1)
            if r.doubles or r.skipped:
                bad += 1
                print(r.line())
        print(f"{firmware}: {args.seeds} seeds, {doubles} doubles, {skips} skipped motions "
              f"({silent} the station took as proven done), {detected} motions sent again "
              f"and flown once, {flagged} flagged unconfirmed")  # fmt: skip
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
