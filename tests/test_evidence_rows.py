"""Shortcuts of a seed's evidence against the long way round (docs/simulation.md#cost): the
stream's trace CSV for a pose that did not change writes what one format per sample writes,
and the verdict's lit intervals a run at a time are the per-sample intervals merged."""

from __future__ import annotations

import random

import pytest

from gcs.sitl.sitl_evidence import _TRACE_ROW, _trace_rows
from sim.record import TraceSample

pytestmark = pytest.mark.core


def _long_way(rows: list[TraceSample]) -> str:
    return "".join(_TRACE_ROW % tuple(r) for r in rows)


def test_a_still_pose_and_every_kind_of_change_write_what_one_format_per_row_writes() -> None:
    rng = random.Random(7)
    zero, neg_zero, x = 0.0, -0.0, 1.23449999
    rows: list[TraceSample] = []
    t = 273001.78
    for k in range(400):
        t += 0.1 + rng.random() * 0.02
        kind = k % 8
        if kind < 3 and rows:  # on the pad: the very same pose objects, battery draining
            p = rows[-1]
            rows.append(p._replace(time_s=t, battery_pct=p.battery_pct - 1e-4))
        elif kind == 3:  # equal but not the same objects, and 0.0 against -0.0
            rows.append(TraceSample(t, neg_zero, zero, float("-0"), -0.0, 45.0, False, False))
            rows.append(TraceSample(t + 0.05, zero, neg_zero, 0.0, 0.0, 45.0, False, False))
        elif kind == 4:  # flying: a new pose each sample
            rows.append(TraceSample(t, rng.uniform(-9, 9), rng.uniform(-9, 9),
                                    rng.uniform(0, 3), rng.uniform(-180, 180),
                                    rng.uniform(0, 100), True, rng.random() < 0.5))  # fmt: skip
        else:  # one coordinate moves, the others keep their objects
            p = rows[-1] if rows else TraceSample(t, x, x, x, x, 50.0, True, True)
            rows.append(p._replace(time_s=t, height_m=p.height_m + 0.0005))
    assert _trace_rows(rows) == _long_way(rows)
    for cut in (0, 1, 57, 200):  # the stream formats what is new at each flush
        assert _trace_rows(rows[:cut]) + _trace_rows(rows[cut:]) == _long_way(rows)
    assert "-0.000" in _long_way(rows)  # the signed zero really is in there


def test_the_verdicts_lit_runs_are_the_per_sample_intervals_merged() -> None:
    import numpy as np

    from gcs.sitl.verdict import _lit_runs, _lit_to_intervals

    rng = random.Random(3)
    for _ in range(300):
        n = rng.randint(1, 60)
        times, t = [], rng.uniform(-5.0, 5.0)
        for _k in range(n):  # 10 Hz with jitter and the odd hole longer than a period
            t += rng.choice((0.1, 0.1, 0.1 + rng.random() * 0.01, 0.5, 3.0))
            times.append(t)
        lit = sorted(rng.sample(range(n), rng.randint(0, n)))
        period = rng.choice((0.1, 0.15, 1.0))
        want = _lit_to_intervals(times, lit, period)
        assert _lit_runs(np.array(times), np.array(lit, dtype=np.intp), period) == want


def test_record_and_reply_lines_are_what_json_dumps_writes() -> None:
    import json
    from enum import StrEnum

    from gcs.sitl.sitl_evidence import _record_line, _reply_line
    from sim.record import CommandRecord, ReplyRecord

    class Kind(StrEnum):
        MOTION = "motion"

    texts = ["command", "Re\x01\x02 go 100 0 0 50", 'say "ok"\\', "héllo ✓", "", "\n\t"]
    rng = random.Random(11)
    for k in range(300):
        t = rng.choice((273001.78123456, 0.0, -0.0, 5, 1e-7, 12.0005, float("nan")))
        rec = CommandRecord(k, t, rng.choice(texts), None, rng.choice(("motion", Kind.MOTION)),
                            delivered=rng.random() < 0.8, executed=rng.random() < 0.5,
                            reply=rng.choice((None, "ok", "error Motor stop")))  # fmt: skip
        want = json.dumps({"index": rec.index, "time_s": round(rec.time_s, 3), "text": rec.text,
                           "kind": rec.kind, "delivered": rec.delivered,
                           "executed": rec.executed, "reply": rec.reply}) + "\n"  # fmt: skip
        assert _record_line(rec) == want
        rep = ReplyRecord(t, "ok", ("127.0.0.1", 8889), rng.choice((None, k)), rng.random() < 0.3)
        want = json.dumps({"time_s": round(rep.time_s, 3), "command_index": rep.command_index,
                           "dropped": rep.dropped}) + "\n"  # fmt: skip
        assert _reply_line(rep) == want
