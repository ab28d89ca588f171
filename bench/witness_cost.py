"""What the plain-firmware height witness costs in flight (docs/tello-link.md#the-height-witness).

    python bench/witness_cost.py [--seeds 20] [--scene tests/fuzz/one-station.json]

Flies the scene on plain firmware, fault-free (profile ``none``; the seed varies the SITL),
twice per seed: with the witness (as the bridge flies plain drones) and without it (the
witness set to 0 in the bridge and in the verdict's budget). Reported per run, from the
SITL's truth (the verdict's ``executed_motion`` of every drone, summed) and the commands the
transport was asked to send: vertical and horizontal metres flown, motions sent, the run's
simulated length, and how far under its motion budget the witnessed run stays (the verdict's
"no move twice" must accept it). One run of each; the figures and the baseline print together.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import bridge.server  # noqa: E402
import gcs.sitl.verdict  # noqa: E402
import planner.legs  # noqa: E402
from bridge.tello_protocol import TelloMatcher  # noqa: E402
from gcs.fuzz.engine import load_scene, run_seed, with_firmware  # noqa: E402
from gcs.sitl.verdict import MOTION_TOLERANCE, MotionTolerance, MotionTotals  # noqa: E402
from planner.tello import CommandKind, SdkSyntaxError, parse_command  # noqa: E402


def _fly(scene: Any, seed: int, witness_cm: int) -> dict[str, float]:
    bridge.server.WITNESS_CM = witness_cm  # what the bridge gives plain drones
    planner.legs.WITNESS_CM = witness_cm  # what the verdict's budget prices
    done: list[tuple[MotionTotals, MotionTotals]] = []
    motions = 0
    judge = gcs.sitl.verdict.motion_excess
    submit = TelloMatcher.submit

    def counted(self: TelloMatcher, text: str, now_s: float, token: object = None) -> list[Any]:
        nonlocal motions
        with contextlib.suppress(SdkSyntaxError):  # the matcher answers a bad text itself
            motions += parse_command(text).kind is CommandKind.MOTION
        return submit(self, text, now_s, token)

    def excess(
        executed: MotionTotals, needed: MotionTotals, tolerance: MotionTolerance = MOTION_TOLERANCE
    ) -> list[str]:
        done.append((executed, needed))
        return judge(executed, needed, tolerance)

    gcs.sitl.verdict.motion_excess = excess
    TelloMatcher.submit = counted  # type: ignore[method-assign]
    try:
        r = run_seed(scene, seed, "none")
    finally:
        gcs.sitl.verdict.motion_excess = judge
        TelloMatcher.submit = submit  # type: ignore[method-assign]
    return {
        "passed": float(r.passed),
        "sim_s": r.sim_s,
        "motions": float(motions),
        "vertical_m": sum(d.vertical_m for d, _ in done),
        "horizontal_m": sum(d.horizontal_m for d, _ in done),
        "vertical_room_m": min(
            (n.vertical_m - d.vertical_m for d, n in done if n.vertical_m), default=0.0
        ),  # fmt: skip
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--scene", default="tests/fuzz/one-station.json")
    args = ap.parse_args(argv)
    scene = with_firmware(load_scene(Path(args.scene)), "plain")
    keep = planner.legs.WITNESS_CM
    runs = {w: [_fly(scene, seed, w) for seed in range(args.seeds)] for w in (keep, 0)}
    print(f"{args.scene}, plain firmware, profile none, {args.seeds} seeds, per run (mean):")
    for key in ("passed", "sim_s", "motions", "vertical_m", "horizontal_m", "vertical_room_m"):
        on = statistics.fmean(r[key] for r in runs[keep])
        off = statistics.fmean(r[key] for r in runs[0])
        print(f"  {key:16s} witness {on:8.2f}   none (baseline) {off:8.2f}   +{on - off:.2f}")
    least = min(r["vertical_room_m"] for r in runs[keep])
    print(f"  least vertical room under the motion budget, witnessed: {least:.2f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
