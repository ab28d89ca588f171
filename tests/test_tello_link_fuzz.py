"""Seeded link fuzz (``tests/link_fuzz.py``): the matcher against the SITL vehicle model under
the issue's faults, judged from the SITL's record. The full 1,000-seed run is
``python -m tests.link_fuzz``; this keeps a fixed batch in the suite."""

from __future__ import annotations

import pytest

from bridge import tello_protocol
from tests.link_fuzz import run_link

pytestmark = pytest.mark.core

SEEDS = range(40)


def test_framed_drones_fly_every_motion_exactly_once() -> None:
    runs = [run_link(seed, "framed") for seed in SEEDS]
    assert all(r.framing is tello_protocol.Framing.FRAMED for r in runs)
    assert [r.line() for r in runs if r.doubles or r.skipped] == []


def test_plain_firmware_never_flies_a_motion_twice_nor_claims_a_skipped_one_proven() -> None:
    runs = [run_link(seed, "plain") for seed in SEEDS]
    assert all(r.framing is tello_protocol.Framing.PLAIN for r in runs)
    assert [r.line() for r in runs if r.doubles or r.silent_skips] == []
    # Motions found not run (a lost command) were sent again and flew once.
    assert any(s in r.resent and r.executed[s] == 1 for r in runs for s in r.steps)


# Seeds of the 1,000-seed run where the round-2 matcher skipped a motion it did not flag:
# 185, 761 (`land` taken as done: a stale mid-turn baseline's heading change counted as the
# landing), 855 (`up 46` likewise), 502 (`land`: a descent hidden in a state gap); 80, 314
# (every send lost, the state proving it: given up as a timeout); 350 (verifying in a state
# gap: given up as a silent drone). Each now flies every motion exactly once.
REGRESSION_SEEDS = (80, 185, 314, 350, 502, 761, 855)


def test_plain_firmware_seeds_that_once_skipped_now_fly_every_motion_once() -> None:
    runs = [run_link(seed, "plain") for seed in REGRESSION_SEEDS]
    assert [r.line() for r in runs if r.doubles or r.skipped] == []


def test_the_fuzz_catches_a_matcher_that_re_sends_a_move_blindly(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def blind(self: tello_protocol.TelloMatcher, f: object, now_s: float) -> list:
        late = now_s - f.sent_s > 3.0  # type: ignore[attr-defined]
        f.early_s = now_s + 0.25  # type: ignore[attr-defined]
        return self._resend(f, now_s) if late else []  # type: ignore[arg-type]

    monkeypatch.setattr(tello_protocol.TelloMatcher, "_early_check", blind)
    runs = [run_link(seed, "plain") for seed in SEEDS]
    assert any(r.doubles for r in runs)
