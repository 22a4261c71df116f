"""Bounded noise: uniform in the disc of radius nu_bar (measurements) or eta_bar (model uncertainty)."""

from __future__ import annotations

import numpy as np

NOISE_BLOCK = 512  # draws of (N, 2) noise made at once


def bounded_noise(rng: np.random.Generator, bound: float, count: int) -> np.ndarray:
    """(count, 2): uniform in the disc of radius ``bound`` (docs/math.md, "noise")."""
    if bound == 0.0:
        return np.zeros((count, 2))
    radius = bound * np.sqrt(rng.random(count))
    angle = rng.random(count) * (2 * np.pi)
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])


class NoiseSource:
    """Bounded noise drawn in blocks from one generator: the same sequence as drawing one (N, 2) at a
    time per block, with far fewer numpy calls per step."""

    def __init__(self, rng: np.random.Generator, bound: float, count: int) -> None:
        self.rng, self.bound, self.count = rng, bound, count
        self._block = np.zeros((0, count, 2))
        self._next = 0

    def draw(self) -> np.ndarray:
        """(N, 2): the next draw."""
        return self.draw_many(1)[0]

    def draw_many(self, steps: int) -> np.ndarray:
        """(steps, N, 2): the next ``steps`` draws, as ``steps`` calls of :meth:`draw` would give them
        (a new block is drawn from the generator at the moment the previous one runs out)."""
        parts = []
        while steps:
            if self._next == len(self._block):
                draws = bounded_noise(self.rng, self.bound, NOISE_BLOCK * self.count)
                self._block = draws.reshape(NOISE_BLOCK, self.count, 2)
                self._next = 0
            taken = min(steps, len(self._block) - self._next)
            parts.append(self._block[self._next : self._next + taken])
            self._next += taken
            steps -= taken
        return parts[0] if len(parts) == 1 else np.concatenate(parts)
