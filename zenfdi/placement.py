"""Where the robots start: drawn from the scenario seed, or given explicitly."""

from __future__ import annotations

import math

import numpy as np

from zenfdi.scenario import PLANAR, ExplicitPositions, Robots, UniformBox
from zenfdi.seeding import Stream, generator


def initial_positions(robots: Robots, seed: int) -> np.ndarray:
    """(N, 2) m: true initial positions of the controlled points."""
    placement = robots.placement
    if isinstance(placement, ExplicitPositions):
        return np.asarray(placement.positions, dtype=float)
    rng = generator(seed, Stream.PLACEMENT)
    low = np.asarray(placement.center) - np.asarray(placement.size) / 2
    return low + rng.random((robots.count, PLANAR)) * np.asarray(placement.size)


def placement_diameter(robots: Robots) -> float:
    """m: the largest distance two initial positions can have (the box's diagonal for a uniform box)."""
    placement = robots.placement
    if isinstance(placement, UniformBox):
        return math.hypot(*placement.size)
    points = np.asarray(placement.positions)
    return float(np.max(np.linalg.norm(points[:, None] - points[None], axis=-1)))
