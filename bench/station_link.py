"""The station's MAVLink link on the lockstep path, its quick receive path against the long way
(docs/simulation.md#cost, round 7).

    python bench/station_link.py [--seeds 1,4,7] [--rounds 2] [--scene three-stations]

Flies the seeds in this process after a warm seed 0, with the garbage collector as
``skylamp fuzz`` runs it, in rounds: each round once the long way (every frame through
``GcsEndpointConn.recv_msg`` and ``GcsLink._handle``, as before round 7) and once the quick
way (``recv_all`` and ``GcsLink._receive``, the default). Prints the CPU seconds a seed
(``time.process_time``) of the whole seed and of ``GcsLink.step`` (every frame the station
reads, its cache, ``.tlog`` and what it sends back), and the frames the station read, for
both: the baseline and the figures from one run, the same records either way
(``tests/test_gcs_receive_paths.py``).
"""

from __future__ import annotations

import argparse
import collections
import gc
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gcs.commands.fuzz import _resolve  # noqa: E402
from gcs.fuzz import engine  # noqa: E402
from gcs.link.mavlink_gcs import GcsLink  # noqa: E402
from gcs.sitl.lockstep import GcsEndpointConn  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,4,7", help="comma-separated seeds (default 1,4,7)")
    ap.add_argument("--rounds", type=int, default=2, help="long way, quick way, this many times")
    ap.add_argument("--scene", default="three-stations", help="bundled name or scene file")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    scene = _resolve(args.scene)
    acc: dict[str, float] = collections.defaultdict(float)
    step = GcsLink.step

    def timed_step(self: GcsLink, now_s: float) -> None:
        t0 = time.process_time()
        step(self, now_s)
        acc["step"] += time.process_time() - t0
        acc["received"] = self.messages_received

    GcsLink.step = timed_step  # type: ignore[method-assign]
    recv_all: Any = GcsEndpointConn.recv_all
    n = len(seeds)
    print(f"{scene.name}, seeds {args.seeds}: CPU s a seed (batch GC)")
    print("  way    whole seed  GcsLink.step  frames read")
    with tempfile.TemporaryDirectory(prefix="bench-station-link-") as tmp:
        engine.run_seed(scene, 0, "default", runs_dir=tmp)  # imports, first-call caches
        gc.collect()
        gc.freeze()
        for _ in range(args.rounds):
            for way in ("long", "quick"):
                if way == "long":
                    del GcsEndpointConn.recv_all  # GcsLink.step reads frame by frame
                else:
                    GcsEndpointConn.recv_all = recv_all  # type: ignore[method-assign]
                acc.clear()
                frames = 0
                t0 = time.process_time()
                for seed in seeds:
                    gc.disable()
                    engine.run_seed(scene, seed, "default", runs_dir=tmp)
                    gc.collect()
                    gc.enable()
                    frames += int(acc["received"])
                total = time.process_time() - t0
                print(f"  {way:5s}  {total / n:10.3f}  {acc['step'] / n:12.3f}  {frames / n:11.0f}")
        gc.unfreeze()
    GcsEndpointConn.recv_all = recv_all  # type: ignore[method-assign]
    GcsLink.step = step  # type: ignore[method-assign]


if __name__ == "__main__":
    main()
