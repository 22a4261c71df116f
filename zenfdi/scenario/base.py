"""What every part of the schema shares: frozen models that reject unknown keys, planar vectors."""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict

PLANAR = 2  # n: state dimension of a robot (planar position)


def _planar(value: tuple[float, ...]) -> tuple[float, ...]:
    if len(value) != PLANAR:
        raise ValueError(f"expected a 2-vector [x, y] but found {len(value)} numbers")
    if not all(math.isfinite(v) for v in value):
        raise ValueError(f"expected finite numbers but found {list(value)}")
    return value


Vector = Annotated[tuple[float, ...], AfterValidator(_planar)]
"""A planar vector [x, y] of finite numbers (m, m/s or m/s^2 by field)."""


class Strict(BaseModel):
    """Frozen, and an unknown key is an error rather than silently ignored."""

    model_config = ConfigDict(extra="forbid", frozen=True)
