"""Operation counting for the footprint: the scalar firmware counts what it executes into an OpCounter."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class OpCounter:
    """Counts the primitive operations one control cycle performs (for ``rover firmware info``)."""

    counts: dict[str, int] = field(default_factory=dict)

    def add(self, kind: str, n: int = 1) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + n
