"""Argument types for the command line: each refuses a bad value in one line naming it.

argparse turns the :class:`argparse.ArgumentTypeError` raised here into
``skylamp CMD: error: argument --speed: must be > 0, got 0`` and exit 2, before anything
starts. The bounds are the product's limits (docs/design.md#limits).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = [
    "MAX_SPEED",
    "count",
    "fraction",
    "link_url",
    "non_negative_seconds",
    "pad",
    "port",
    "positive_seconds",
    "speed",
]

MAX_SPEED = 10_000.0  # simulated seconds per wall second; beyond this no clock keeps up


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def speed(text: str) -> float:
    """A clock speed: simulated seconds per wall second, > 0 and ≤ MAX_SPEED."""
    value = _float(text)
    if not 0.0 < value <= MAX_SPEED:
        raise argparse.ArgumentTypeError(f"must be > 0 and ≤ {MAX_SPEED:g}, got {text}")
    return value


def positive_seconds(text: str) -> float:
    """A duration in seconds, > 0 and at most a day."""
    value = _float(text)
    if not 0.0 < value <= 86_400.0:
        raise argparse.ArgumentTypeError(f"must be > 0 and ≤ 86400 s, got {text}")
    return value


def non_negative_seconds(text: str) -> float:
    """A duration in seconds, 0 to a day."""
    value = _float(text)
    if not 0.0 <= value <= 86_400.0:
        raise argparse.ArgumentTypeError(f"must be ≥ 0 and ≤ 86400 s, got {text}")
    return value


def fraction(text: str) -> float:
    """A probability, 0 to 1."""
    value = _float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be between 0 and 1, got {text}")
    return value


def count(lo: int = 1, hi: int = 1_000) -> Callable[[str], int]:
    """A whole number in ``lo..hi`` (drones, seeds, jobs)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be {lo}..{hi}, got {text}")
        return value

    parse.__name__ = "count"  # argparse names the type in its messages
    return parse


def port(text: str) -> int:
    """A UDP/TCP port, 0 (the OS picks) to 65535."""
    return count(0, 65_535)(text)


def link_url(text: str) -> str:
    """A MAVLink URL of a form pymavlink opens (checked, not opened)."""
    from bridge.link_url import LinkUrlError, check_link_url

    try:
        check_link_url(text)
    except LinkUrlError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def pad(text: str) -> tuple[int, float, float]:
    """A mission pad ``MID,X,Y``: pad id 1..8 (``m3`` or ``3``) at finite metres x, y."""
    try:
        mid, x, y = text.split(",")
        value = (int(mid.lstrip("m")), float(x), float(y))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not MID,X,Y: {text!r}") from None
    if not 1 <= value[0] <= 8 or not all(math.isfinite(v) for v in value[1:]):
        raise argparse.ArgumentTypeError(f"pad id 1..8 and finite metres, got {text!r}")
    return value
