"""What every part of the schema shares: frozen models that reject unknown keys, planar vectors."""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict

PLANAR = 2  # n: state dimension of a robot (planar position)


VECTOR_LIMIT = 1.0e6  # m, m/s or m/s^2: beyond it a vector is a typo, not a robot team


def _planar(value: tuple[float, ...]) -> tuple[float, ...]:
    if len(value) != PLANAR:
        raise ValueError(f"expected a 2-vector [x, y] but found {len(value)} numbers")
    if not all(math.isfinite(v) and abs(v) <= VECTOR_LIMIT for v in value):
        raise ValueError(f"expected finite numbers of magnitude at most {VECTOR_LIMIT:g} but found {list(value)}")
    return value


Vector = Annotated[tuple[float, ...], AfterValidator(_planar)]
"""A planar vector [x, y] of finite numbers (m, m/s or m/s^2 by field)."""


class Strict(BaseModel):
    """Frozen; an unknown key is an error rather than silently ignored; every number finite."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


# Limits of what can run, with why (quoted in the error a scenario beyond them gets).
MAX_ROBOTS = 200  # the emulator is measured up to 200 agents on 2 cores; the lockstep table grows as N^2
MAX_DURATION = 7 * 86_400.0  # s: a week
MAX_AGENT_RATE = 1_000.0  # Hz: a Python agent cannot keep a faster fixed rate
MAX_PLANT_RATE = 10_000.0  # Hz
MAX_DELAY = 60.0  # s: a message older than a minute is a lost message
MAX_LENGTH = 1.0e4  # m, m/s: sizes, distances and speeds of a robot team
MAX_TICKS = 50_000_000  # duration x agent rate: the tick counter and the tables it sizes
