"""A base for families of small records: each subclass is a frozen dataclass.

A closed family of plain records (a vehicle's tasks, the dispatcher's events) would otherwise
repeat ``@dataclass(frozen=True)`` over every one-field class. Subclassing :class:`Frozen`
makes the subclass a frozen dataclass at its creation; ``dataclass_transform`` tells type
checkers so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, dataclass_transform

__all__ = ["Frozen"]


@dataclass_transform(frozen_default=True)
class Frozen:
    """Subclasses declare fields only; each becomes a frozen dataclass."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        dataclass(frozen=True)(cls)
