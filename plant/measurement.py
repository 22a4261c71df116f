"""What the plant reports of each robot: its position plus bounded noise (4), and measurement faults."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from zenfdi.scenario import FrozenPoseFault, MeasurementFault, PoseBiasFault


def measure(
    points: np.ndarray, noise: np.ndarray, faults: Sequence[MeasurementFault], t: float, held: dict[int, np.ndarray]
) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Measured positions ``x_{i,m} = x_i + nu_i`` (N, 2) m at run time ``t``, as the measurement faults
    active then make them.

    ``held`` maps a ``frozen_pose`` fault's index in ``faults`` to the measurement frozen at its start;
    the new map is returned.
    """
    measured = points + noise
    held = dict(held)
    for index, fault in enumerate(faults):
        row = fault.robot - 1
        if not fault.active(t):
            held.pop(index, None)
        elif isinstance(fault, PoseBiasFault):
            measured[row] += np.asarray(fault.vector)
        elif isinstance(fault, FrozenPoseFault):
            measured[row] = held.setdefault(index, measured[row].copy())
    return measured, held
