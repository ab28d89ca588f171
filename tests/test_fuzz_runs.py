"""skylamp fuzz flying the deterministic SITL: a fault the station must survive, a drone that
never answers, identical replays, and a deliberately broken matcher that fuzz must catch."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

import bridge.transport
from bridge.tello_protocol import MatcherState, Output, TelloMatcher
from gcs.fuzz.engine import BatchOptions, load_scene, run_batch, run_schedule, run_seed
from gcs.fuzz.schedule import Fault, FaultKind, FaultSchedule
from planner.tello import CommandKind
from tests.procs import reaped, stop

pytestmark = pytest.mark.core

SCENE = Path(__file__).parent / "fuzz" / "one-station.json"


@pytest.fixture(scope="module")
def scene() -> Any:
    return load_scene(SCENE)


def test_a_drone_that_never_answers_is_left_out_and_the_run_goes_on(scene: Any) -> None:
    # Drone 1 is the plan's first choice; it never answers, so a spare must light the users.
    schedule = FaultSchedule(3, "t", (Fault(FaultKind.SILENT_DRONE, 1),))
    r = run_schedule(scene, schedule)
    assert r.passed, [v.line() for v in r.violations]
    assert r.sim_s > 40  # the users' 40 s of light were flown (and judged lit) by another drone


def test_the_same_seed_replays_the_same_outcome(scene: Any) -> None:
    a = [run_seed(scene, s, "harsh") for s in (4, 5)]
    b = [run_seed(scene, s, "harsh") for s in (4, 5)]
    assert [(r.violations, r.sim_s) for r in a] == [(r.violations, r.sim_s) for r in b]


class BlindResendMatcher(TelloMatcher):
    """The bug fuzz exists to catch (test-only): a motion whose reply does not come is sent
    again at its timeout (plainly, as the matcher's re-send does), with no look at the state
    stream, so a move whose ``ok`` was lost flies twice."""

    def _blind(self) -> Any:
        f = self._inflight
        if f is None or self.state is not MatcherState.AWAITING:
            return None
        if f.cmd.kind is not CommandKind.MOTION or getattr(f, "refused_s", None) is not None:
            return None
        return f if f.attempt < self.config.max_attempts else None

    def tick(self, now_s: float) -> list[Output]:
        f = self._blind()
        if f is None:
            return super().tick(now_s)
        return self._resend(f, now_s) if now_s >= f.deadline_s else []

    def next_deadline_s(self) -> float | None:
        f = self._blind()
        return super().next_deadline_s() if f is None else float(f.deadline_s)


def test_fuzz_catches_a_matcher_that_resends_moves_blindly(
    scene: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    caught: list[Any] = []

    def stop_at_first(r: Any) -> None:
        if not r.passed:
            caught.append(r)
            raise _Caught

    monkeypatch.setattr(bridge.transport, "TelloMatcher", BlindResendMatcher)
    with pytest.raises(_Caught):
        run_batch([scene], BatchOptions(seeds=200, profile="wifi", shrink=0,
                                        on_result=stop_at_first))  # fmt: skip
    (r,) = caught
    assert "no move twice" in {v.invariant for v in r.violations}, r.violations
    monkeypatch.undo()
    # The same seed with the real matcher holds: what fuzz caught was the blind re-send.
    again = run_seed(scene, r.seed, "wifi")
    assert again.passed, [v.line() for v in again.violations]


class _Caught(Exception):
    pass


# Invariants no seed may break, and light/landing failures today's bridge still has on a few
# seeds (docs/fuzz.md#findings; at 09:45, seed 174: the lamp on 2.5 s late under 22 % command
# loss and 2 s reply delays, `--faults 0,2`). Tighten the budget to 0 when they are fixed.
_NEVER = ("no move twice", "battery reserve", "run completed", "silent drone never launched")
_OPEN_BUDGET = 4  # of 200 seeds, for "users lit" and "landed at base" together


# The batch is minutes of CPU on two processes; the suite-wide 300 s guard is for a hung
# socket, and a loaded machine (the other xdist worker, other jobs) stretches it past that.
@pytest.mark.timeout(900)
def test_ci_batch_200_seeds_of_a_bad_wifi_link_hold(scene: Any) -> None:
    """CI's fixed fuzz batch on the deterministic path: 200 seeds of the wifi profile (loss up
    to 30 % each way, replies up to 3 s late, duplicated and reordered, state gaps up to 5 s).
    No move flown twice, no drone under its floor, no crash in any seed; users lit and every
    drone home in all but the open findings' budget."""
    results = run_batch([scene], BatchOptions(seeds=200, profile="wifi", jobs=2, shrink=0))
    assert len(results) == 200

    def line(r: Any) -> str:
        return (f"seed {r.seed}: {r.violations[0].line()} — replay: skylamp fuzz {SCENE} "
                f"--profile wifi --seed-start {r.seed} --seeds 1")  # fmt: skip

    never = [line(r) for r in results if any(v.invariant in _NEVER for v in r.violations)]
    assert not never, "\n".join(never)
    failed = [line(r) for r in results if not r.passed]
    assert len(failed) <= _OPEN_BUDGET, "\n".join(failed)


def test_ctrl_c_stops_a_batch_keeping_what_ran(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    log = tmp_path / "seeds.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "fuzz", str(SCENE), "--seeds", "500", "--json",
         str(log), "--shrink", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    with reaped(proc):
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if log.exists() and len(log.read_text().splitlines()) >= 2:
                break
            time.sleep(0.1)  # polling for the log, bounded by the deadline
        assert proc.poll() is None, proc.communicate()
        out, err = stop(proc, signal.SIGINT)
    assert proc.returncode == 130, err
    assert "stopped (SIGINT received)" in out and "Traceback" not in err
    done = log.read_text().splitlines()
    assert 2 <= len(done) < 500


def test_fuzz_flies_plain_firmware_when_asked(scene: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """`--firmware plain`: the SITL drones refuse the "Re" framing, so each drone's probe
    finds it plain and every command flies plain; edu drones are found framed."""
    from bridge.tello_protocol import Framing
    from gcs.fuzz.engine import with_firmware

    found: list[Framing] = []
    probed = TelloMatcher._probed

    def record(self: TelloMatcher, framing: Framing, now_s: float) -> list[Output]:
        found.append(framing)
        return probed(self, framing, now_s)

    monkeypatch.setattr(TelloMatcher, "_probed", record)
    schedule = FaultSchedule(0, "t", ())
    for firmware, expected in (("plain", Framing.PLAIN), ("edu", Framing.FRAMED)):
        found.clear()
        r = run_schedule(with_firmware(scene, firmware), schedule)
        assert r.passed, [v.line() for v in r.violations]
        assert found and set(found) == {expected}, (firmware, found)


def test_a_batch_that_owns_the_collector_judges_alike_and_gives_it_back(scene: Any) -> None:
    """``own_gc`` (the CLI's batch): the shared heap is frozen while the batch runs, each seed's
    garbage is collected when it ends, and the outcome is what a plain run gives."""
    import gc

    frozen0, enabled0 = gc.get_freeze_count(), gc.isenabled()
    seen: list[tuple[int, bool, int]] = []

    def on_result(r: Any) -> None:
        seen.append((gc.get_freeze_count(), gc.isenabled(), gc.collect()))

    owned = run_batch([scene], BatchOptions(seeds=2, profile="harsh", shrink=0, own_gc=True,
                                            on_result=on_result))  # fmt: skip
    assert (gc.get_freeze_count(), gc.isenabled()) == (frozen0, enabled0)
    # Frozen during the batch; nothing left in cycles once a seed is over.
    assert all(f > frozen0 and on and left < 100 for f, on, left in seen), seen
    plain = [run_seed(scene, s, "harsh") for s in (0, 1)]
    assert [(r.violations, r.sim_s) for r in owned] == [(r.violations, r.sim_s) for r in plain]
