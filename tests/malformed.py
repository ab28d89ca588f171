"""Generators of malformed scenarios and flight texts, and the judge of what skylamp did.

Used by ``tests/test_malformed_inputs.py`` (a bounded, derandomized batch in CI) and as a
script for the issue-sized batch with counts (``python -m tests.malformed --count 1000``):
every input must end in one of two ways — accepted (and, for a scenario, planned) or refused
with a :class:`~planner.errors.SkylampError` — never a traceback, never a hang.
"""

from __future__ import annotations

import argparse
import json
import signal
import tempfile
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from planner.errors import SkylampError

VALID_SCENE: dict[str, Any] = {
    "name": "malformed",
    "base": {"x": 0.0, "y": 0.0},
    "fleet": {"size": 3, "recharge_s": 60, "battery_pct": 90},
    "model": {"half_angle_deg": 30, "reserve_pct": 10, "speed_mps": 1.0},
    "users": [
        {"id": "a", "x": 2.0, "y": 1.0, "level": 1, "duration_s": 60},
        {"id": "b", "x": -3.0, "y": 2.0, "level": 3, "duration_s": 90},
    ],
}
VALID_FLIGHT = (
    "scan 2\ncorrect_ip\n1=AAA\n2=BBB\nbattery_check 20\n*>takeoff\n1>up 50\nsync 3\n*>land\n"
)

# Values a careless or hostile file holds.
NASTY_VALUES: list[Any] = [
    None, True, False, 0, -1, 1, 2, 3, 4, 10**400, -(10**400), 1e300, -1e300, 1e-300, 1e9,
    1e308, 0.5, -0.0, "", " ", "x", "\x00", "1", "NaN", "a" * 300, "é✈", [], {}, [1, 2],
    {"x": 1}, [[[[]]]],
]  # fmt: skip
NUMBER_TEXTS = ["1e999", "-1e999", "nan", "NaN", "Infinity", "-Infinity", "1" * 5000, "1.2.3"]


def _paths(obj: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, (*prefix, i))
    return out


def _set(obj: Any, path: tuple[Any, ...], value: Any) -> Any:
    if not path:
        return value
    head, *rest = path
    copy = dict(obj) if isinstance(obj, dict) else list(obj)
    copy[head] = _set(copy[head], tuple(rest), value)
    return copy


def _delete(obj: Any, path: tuple[Any, ...]) -> Any:
    if len(path) == 1:
        copy = dict(obj) if isinstance(obj, dict) else list(obj)
        del copy[path[0]]
        return copy
    head, *rest = path
    copy = dict(obj) if isinstance(obj, dict) else list(obj)
    copy[head] = _delete(copy[head], tuple(rest))
    return copy


PATHS = _paths(VALID_SCENE)[1:]


@st.composite
def scenario_texts(draw: st.DrawFn) -> bytes:
    """A scenario file's bytes: the valid scene with mutations, or something else entirely."""
    kind = draw(st.sampled_from(["mutate", "mutate", "mutate", "json", "bytes", "nest", "text"]))
    if kind == "bytes":
        return draw(st.binary(max_size=400))
    if kind == "nest":
        depth = draw(st.integers(10, 100_000))
        return ("[" * depth + "]" * depth).encode()
    if kind == "json":
        tree = draw(
            st.recursive(
                st.sampled_from(NASTY_VALUES[:20]) | st.text(max_size=20),
                lambda c: (
                    st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4)
                ),  # fmt: skip
                max_leaves=20,
            )
        )
        return json.dumps(tree).encode()
    scene: Any = VALID_SCENE
    for _ in range(draw(st.integers(1, 4))):
        paths = _paths(scene)[1:]
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(["set", "set", "delete", "add"]))
        if op == "set":
            scene = _set(scene, path, draw(st.sampled_from(NASTY_VALUES)))
        elif op == "delete":
            scene = _delete(scene, path)
        elif isinstance(scene, dict):
            scene = {**scene, draw(st.sampled_from(["extra", "users_csv", "site"])): 1}
    text = json.dumps(scene, allow_nan=True)
    if kind == "text" or draw(st.booleans()):
        # Raw number spellings JSON writers never produce, spliced in where a number was.
        spelling = draw(st.sampled_from(NUMBER_TEXTS))
        text = text.replace("60", spelling, 1)
    encoding = draw(st.sampled_from(["utf-8", "utf-8", "utf-16", "latin-1"]))
    return text.encode(encoding, errors="replace")


@st.composite
def flight_texts(draw: st.DrawFn) -> bytes:
    """A flight text's bytes: DJI's grammar with lines broken, swapped and made hostile."""
    lines = VALID_FLIGHT.splitlines()
    nasty = [
        "1>²takeoff", "²>takeoff", "1.2.3", "scan 1000000", "scan -1", "delay 1e9", "sync nan",
        "battery_check 101", "1=", "=AAA", "3=CCC", "1>go 1e9 0 0 100", "1>forward -5", "*>",
        ">", "// UAV 1 -> S1 on station 1.2.3-4 s at 1 m", "Re takeoff", "1>Re ", "\x00",
        "1>" + "x" * 5000, "// " + "UAV 1 -> S " * 400, "scan 2 3", "correct_ip now",
    ]  # fmt: skip
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["insert", "replace", "delete", "swap"]))
        i = draw(st.integers(0, max(0, len(lines) - 1)))
        if op == "insert":
            lines.insert(i, draw(st.sampled_from(nasty) | st.text(max_size=30)))
        elif op == "replace" and lines:
            lines[i] = draw(st.sampled_from(nasty) | st.text(max_size=30))
        elif op == "delete" and lines:
            del lines[i]
        elif lines:
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
    data = "\n".join(lines).encode("utf-8", errors="surrogatepass")
    if draw(st.integers(0, 9)) == 0:
        data = draw(st.binary(max_size=200)) + data
    return data


def judge_scenario(data: bytes, folder: Path) -> str:
    """ "accepted", "refused" — or raises what skylamp should have caught."""
    from planner.build import build_plan
    from planner.scenario import load_scenario

    path = folder / "scene.json"
    path.write_bytes(data)
    try:
        scenario = load_scenario(path)
        build_plan(scenario, solver="exact")
    except SkylampError as exc:
        text = str(exc)
        assert text and "\n" not in text, f"error is not one line: {text!r}"
        return "refused"
    return "accepted"


def judge_flight(data: bytes, folder: Path) -> str:
    from gcs.tello.flight_text import load_flight_text

    path = folder / "flight.txt"
    path.write_bytes(data)
    try:
        load_flight_text(path)
    except SkylampError as exc:
        text = str(exc)
        assert text and "\n" not in text, f"error is not one line: {text!r}"
        return "refused"
    return "accepted"


class Hang(Exception):
    pass


def _alarm(signum: int, frame: Any) -> None:
    raise Hang


def count(kind: str, n: int, seconds_each: float = 10.0) -> Counter[str]:
    """Run ``n`` generated inputs of ``kind``; count accepted, refused, traceback, hang."""
    strategy, judge = (
        (scenario_texts(), judge_scenario) if kind == "scenario" else (flight_texts(), judge_flight)
    )
    tally: Counter[str] = Counter()
    examples: dict[str, bytes] = {}
    old = signal.signal(signal.SIGALRM, _alarm)

    @settings(max_examples=n, deadline=None, database=None,
              suppress_health_check=list(HealthCheck), phases=[Phase.generate])  # fmt: skip
    @given(strategy)
    def run(data: bytes) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            signal.setitimer(signal.ITIMER_REAL, seconds_each)
            try:
                outcome = judge(data, Path(tmp))
            except Hang:
                outcome = "hang"
            except Exception as exc:  # noqa: BLE001 - what we are counting
                outcome = "traceback"
                examples.setdefault(f"{type(exc).__name__}: {exc}"[:120], data[:200])
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            tally[outcome] += 1

    try:
        run()
    finally:
        signal.signal(signal.SIGALRM, old)
    for what, data in examples.items():
        print(f"  traceback {what} <- {data!r}")
    return tally


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else "")
    parser.add_argument("--count", type=int, default=1000)
    args = parser.parse_args()
    judges: dict[str, Callable[[bytes, Path], str]] = {
        "scenario": judge_scenario,
        "flight": judge_flight,
    }
    for kind in judges:
        tally = count(kind, args.count)
        parts = [f"{k} {tally.get(k, 0)}" for k in ("refused", "accepted", "traceback", "hang")]
        print(f"{kind}: {sum(tally.values())} inputs: " + ", ".join(parts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
