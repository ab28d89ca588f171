"""The error a user can cause.

Every package raises a subclass of :class:`SkylampError` for bad input (a scenario field, a
flight-text line, a MAVLink URL, an unreachable drone). The CLI prints ``str(error)`` on one
line and exits with code 2; it never shows a traceback for one. The message names the field
or line and the offending value.

It lives in ``planner`` because ``planner`` imports nothing of skylamp's: every other package
may depend on it without creating a cycle.
"""

from __future__ import annotations


class SkylampError(Exception):
    """Bad input or an unmet precondition, explained in one line."""

    exit_code: int = 2
