"""A swap whose relief's move-in loses every framed copy, on the lockstep stack: the copies go
again once the state shows the relief still, not a whole duration later
(docs/tello-link.md#a-framed-motion-that-never-started)."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs.fuzz.engine import load_scene, run_seed

pytestmark = pytest.mark.core

THREE_STATIONS = Path(__file__).parent.parent / "gcs" / "fuzz" / "scenes" / "three-stations.json"


def test_three_stations_seed_877_a_lost_move_in_goes_again_before_the_users_go_dark() -> None:
    """28 % command loss alone (`--faults 0`): at S3's first swap drone3's exit flew and all
    four copies of drone4's move-in `go` were lost; re-sent 4.3 s later, b1 and b2 were dark
    3.3-3.4 s (tolerance 2 s). Re-sent 0.56 s later, they stay lit."""
    r = run_seed(load_scene(THREE_STATIONS), 877, "default", kept=[0])
    assert r.passed, [v.line() for v in r.violations]
