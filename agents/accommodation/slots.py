"""The formation re-spaced for the robots that remain (docs/accommodation.md, "slots").

Rule: for every formation stage, the remaining robots keep the stage's shape (a line keeps its
spacing and direction, a circle its radius, explicit offsets lose the excluded robots' and are
re-centred), laid out for the smaller team; robot i moves from its old slot to a new one by the
assignment that minimises the sum of the Euclidean distances from old slots to new ones. Straight
paths of a minimum-sum assignment never cross: if a->A and b->B crossed at P, then by the triangle
inequality |aB| + |bA| < |aP| + |PB| + |bP| + |PA| = |aA| + |bB|, so swapping would cost less. Ties are
broken by robot order (``linear_sum_assignment`` is deterministic), so every agent computes the same.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from zenfdi.agents.tasks import TaskReference, formation_offsets
from zenfdi.scenario import OffsetFormation, Task


def stage_layout(task: Task, stage: int, count: int, members: np.ndarray, offsets: np.ndarray | None) -> np.ndarray:
    """The stage's slots for the ``members.sum()`` robots that remain, about a zero centroid (M, 2) m.
    ``offsets`` (N, 2): the full team's explicit offsets of an ``offsets`` stage, else None."""
    spec = task.formation[stage]
    if isinstance(spec, OffsetFormation) and offsets is not None:
        kept = offsets[members]
    else:
        kept = formation_offsets(task, int(members.sum()), spec.t)
    return kept - kept.mean(axis=0)


def assign(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Index into ``new`` (M, 2) for each old slot (M, 2): the minimum sum of Euclidean distances."""
    cost = np.linalg.norm(old[:, None, :] - new[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(len(old), dtype=np.intp)
    out[rows] = cols
    return out


def reassign(task: Task, stage_positions: np.ndarray, members: np.ndarray) -> np.ndarray:
    """(S, N, 2) m: every stage's slots for ``members`` (N,) bool, each robot's slot chosen by :func:`assign`
    from its slot in ``stage_positions`` (S, N, 2) (the team before the switch); excluded rows are 0."""
    count = stage_positions.shape[1]
    out = np.zeros_like(stage_positions)
    for stage in range(stage_positions.shape[0]):
        spec = task.formation[stage]
        offsets = np.asarray(spec.offsets, float) if isinstance(spec, OffsetFormation) else None
        new = stage_layout(task, stage, count, members, offsets)
        old = stage_positions[stage, members]
        out[stage, members] = new[assign(old, new)]
    return out


@dataclass(frozen=True)
class SlotReference:
    """A :class:`TaskReference` whose formation slots may differ by observer (each agent switches when
    it decides): ``positions_at`` gives (B, N, 2) m, which the control law (14) broadcasts as it does (N, 2)."""

    base: TaskReference
    stage_positions: np.ndarray  # (B, S, N, 2) m

    @classmethod
    def of(cls, base: TaskReference, observers: int) -> SlotReference:
        return cls(base=base, stage_positions=np.repeat(base.stage_positions[None], observers, axis=0))

    def with_row(self, row: int, stage_positions: np.ndarray) -> SlotReference:
        positions = self.stage_positions.copy()
        positions[row] = stage_positions
        return SlotReference(base=self.base, stage_positions=positions)

    def positions_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        centroid, rate = self.base.centroid(t)
        return self.stage_positions[:, self.base.stage(t)] + centroid, rate
