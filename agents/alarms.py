"""Alarm decision (30) with a hold time on clearing.

Robot i flags robot k as soon as ``||Gamma_k r_i|| > mu_ik``: raising is never delayed, so the
guarantee of the rigorous thresholds (no alarm without a fault) is untouched. An alarm clears only
after the residual has stayed at or below the threshold for ``clear_hold`` s, so a residual that
chatters around the threshold gives one alarm, not many.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AlarmState:
    """Arrays (..., N): any leading batch axes (observers, margins), the robot k last."""

    active: np.ndarray  # bool, alarm of the observer on each robot
    quiet_for: np.ndarray  # s the residual has been at or below the threshold while active


def initial_alarm_state(shape: int | tuple[int, ...]) -> AlarmState:
    """No alarm up: ``shape`` is N, or (batch..., N)."""
    return AlarmState(active=np.zeros(shape, bool), quiet_for=np.zeros(shape))


def decide_alarms(
    state: AlarmState, residuals: np.ndarray, thresholds: np.ndarray, dt: float, clear_hold: float
) -> tuple[AlarmState, np.ndarray, np.ndarray]:
    """Returns the new state and the masks (..., N) of the alarms raised and cleared at this tick; the
    very ``state`` given when no residual is over its threshold and no alarm is active."""
    over = residuals > thresholds
    if not np.count_nonzero(over) and not np.count_nonzero(state.active):  # the common case (over all False)
        return state, over, over
    quiet_for = np.where(state.active & ~over, state.quiet_for + dt, 0.0)
    cleared = state.active & ~over & (quiet_for >= clear_hold - 1e-12)
    raised = over & ~state.active
    active = (state.active | raised) & ~cleared
    return AlarmState(active=active, quiet_for=np.where(active, quiet_for, 0.0)), raised, cleared
