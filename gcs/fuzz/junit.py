"""JUnit XML for a fuzz batch: one ``<testcase>`` per scene and seed, a ``<failure>`` naming
the invariant broken and the command that replays it."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

from gcs.fuzz.engine import SeedResult, replay_command

__all__ = ["write_junit"]


def write_junit(results: Sequence[SeedResult], path: Path, profile: str) -> Path:
    root = ET.Element(
        "testsuite",
        name=f"skylamp-fuzz-{profile}",
        tests=str(len(results)),
        failures=str(sum(1 for r in results if not r.passed)),
        errors="0",
        time=f"{sum(r.wall_s for r in results):.3f}",
    )
    for r in results:
        scene = Path(r.scene).stem
        tc = ET.SubElement(root, "testcase", classname=f"fuzz.{profile}.{scene}",
                           name=f"seed {r.seed}", time=f"{r.wall_s:.3f}")  # fmt: skip
        if r.passed:
            continue
        first = r.violations[0]
        fail = ET.SubElement(tc, "failure", message=first.line()[:500], type=first.invariant)
        lines = [v.line() for v in r.violations]
        lines += [f"faults: {r.schedule.describe()}",
                  f"replay: {replay_command(r.scene, r.seed, profile, r.kept)}"]  # fmt: skip
        small = r.shrunk
        if small is not None and small.kept is not None:
            again = replay_command(r.scene, r.seed, profile, small.kept)
            lines += [f"shrunk to: {small.schedule.describe()}", f"replay shrunk: {again}"]
        fail.text = "\n".join(lines)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path
