"""FaultLink's windows and reordering, sans-I/O (the SITL server consults it per datagram)."""

from __future__ import annotations

import pytest

from planner.errors import SkylampError
from sim.faults import FaultLink, FaultPlan

pytestmark = pytest.mark.core


def test_link_lost_and_restored() -> None:
    link = FaultLink(FaultPlan(link_loss_at_s=10.0, link_restore_at_s=14.0), 0)
    assert [link.link_up(t) for t in (9.9, 10.0, 13.9, 14.0, 100.0)] == [
        True, False, False, True, True,
    ]  # fmt: skip
    assert not link.deliver_command(12.0)
    assert link.reply(12.0).dropped
    assert link.deliver_command(15.0)


def test_link_lost_for_good_and_never_up() -> None:
    gone = FaultLink(FaultPlan(link_loss_at_s=10.0), 0)
    assert gone.link_up(9.0) and not gone.link_up(1e6)
    silent = FaultLink(FaultPlan(link_loss_at_s=0.0), 0)
    assert not silent.link_up(0.0) and not silent.send_state(0.0)


def test_state_gap_stalls_state_only() -> None:
    link = FaultLink(FaultPlan(state_gaps=((5.0, 3.0),)), 0)
    assert [link.send_state(t) for t in (4.9, 5.0, 7.9, 8.0)] == [True, False, False, True]
    assert link.deliver_command(6.0) and not link.reply(6.0).dropped


def test_reorder_holds_some_replies_and_keeps_the_other_draws() -> None:
    base = FaultPlan(seed=3, drop_reply=0.2, delay_reply=0.3, delay_s=1.0)
    plain, reordered = (
        FaultLink(base, 1),
        FaultLink(base.with_(reorder_reply=0.5, reorder_s=2.0), 1),
    )
    a = [plain.reply(float(t)) for t in range(200)]
    b = [reordered.reply(float(t)) for t in range(200)]
    assert [x.dropped for x in a] == [y.dropped for y in b]  # same losses, draw for draw
    held = [y.delays_s[0] - x.delays_s[0] for x, y in zip(a, b, strict=True) if not x.dropped]
    assert all(0.0 <= h <= 2.0 for h in held)
    assert 0.3 < sum(h > 0 for h in held) / len(held) < 0.7


@pytest.mark.parametrize(
    "fields",
    [{"link_restore_at_s": 5.0}, {"link_loss_at_s": 5.0, "link_restore_at_s": 5.0},
     {"state_gaps": ((1.0, -1.0),)}, {"reorder_reply": 1.5}, {"reorder_s": -1.0}],
)  # fmt: skip
def test_bad_windows_are_refused(fields: dict[str, object]) -> None:
    with pytest.raises(SkylampError):
        FaultPlan(**fields)  # type: ignore[arg-type]
