"""A block of loopback addresses a test owns (handed out by the fixtures in ``conftest.py``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LoopbackBlock:
    """A /24 of loopback addresses that belongs to one test (or one module)."""

    prefix: str  # "127.A.B"

    def ip(self, host: int) -> str:
        """The address ``127.A.B.host``; ``host`` in 1..254."""
        if not 1 <= host <= 254:
            raise ValueError(f"host must be in 1..254, got {host}")
        return f"{self.prefix}.{host}"

    @property
    def station(self) -> str:
        """Where a station under test binds: ``.1`` of the block."""
        return self.ip(1)

    def __contains__(self, address: object) -> bool:
        return isinstance(address, str) and address.startswith(self.prefix + ".")
