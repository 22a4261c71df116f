"""Small counters and percentile summaries shared by the process shells and the recorder."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def percentiles(values: list[float] | np.ndarray, scale: float = 1.0) -> dict[str, float | int | None]:
    """``{"count", "p50", "p99", "max"}`` of ``values`` times ``scale`` (None when empty)."""
    array = np.asarray(values, dtype=float)
    if array.size == 0:
        return {"count": 0, "p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(array, [50, 99]) * scale
    return {"count": int(array.size), "p50": float(p50), "p99": float(p99), "max": float(array.max() * scale)}


@dataclass
class DropCounter:
    """Messages dropped because they did not decode, by key kind, with the last reason seen."""

    counts: Counter = field(default_factory=Counter)
    last_reason: dict[str, str] = field(default_factory=dict)

    def drop(self, kind: str, reason: str) -> None:
        self.counts[kind] += 1
        self.last_reason[kind] = reason

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_dict(self) -> dict[str, Any]:
        return {"total": self.total, "by_kind": dict(self.counts), "last_reason": dict(self.last_reason)}
