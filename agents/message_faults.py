"""Message faults (``frozen_y``, ``biased_y``, ``silent``) as a pure transform of the Y an agent publishes."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from zenfdi.scenario import BiasedYFault, FrozenYFault, MessageFault, SilentFault


def published_y(
    y: np.ndarray, faults: Sequence[MessageFault], t: float, held: dict[int, np.ndarray]
) -> tuple[np.ndarray | None, dict[int, np.ndarray]]:
    """Y_i (N, 2) m as the message faults active at run time ``t`` make it, or None when silent.

    ``held`` maps a ``frozen_y`` fault's index in ``faults`` to the Y frozen at its start; the new map
    is returned (an ended fault forgets its frozen Y, so a later window freezes anew).
    """
    held = dict(held)
    for index, fault in enumerate(faults):
        if not fault.active(t):
            held.pop(index, None)
            continue
        if isinstance(fault, SilentFault):
            return None, held
        if isinstance(fault, FrozenYFault):
            y = held.setdefault(index, y.copy())
        elif isinstance(fault, BiasedYFault):
            y = y.copy()
            y[fault.block - 1] += np.asarray(fault.vector)
    return y, held
