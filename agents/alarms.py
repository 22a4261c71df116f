"""Alarm decision (30) with a hold time on clearing.

Robot i flags robot k as soon as ``||Gamma_k r_i|| > mu_ik``: raising is never delayed, so the
guarantee of the rigorous thresholds (no alarm without a fault) is untouched. An alarm clears only
after the residual has stayed at or below the threshold for ``clear_hold`` s, so a residual that
chatters around the threshold gives one alarm, not many.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_NONE = np.zeros(0, dtype=np.intp)


@dataclass(frozen=True)
class AlarmState:
    active: np.ndarray  # (N,) bool, alarm of this observer on each robot
    quiet_for: np.ndarray  # (N,) s the residual has been at or below the threshold while active


def initial_alarm_state(count: int) -> AlarmState:
    return AlarmState(active=np.zeros(count, bool), quiet_for=np.zeros(count))


def decide_alarms(
    state: AlarmState, residuals: np.ndarray, thresholds: np.ndarray, dt: float, clear_hold: float
) -> tuple[AlarmState, np.ndarray, np.ndarray]:
    """Returns the new state and the 0-based robots whose alarm was raised and cleared at this tick."""
    over = residuals > thresholds
    if not over.any() and not state.active.any():  # the common case: nothing to decide
        return state, _NONE, _NONE
    quiet_for = np.where(state.active & ~over, state.quiet_for + dt, 0.0)
    cleared = state.active & ~over & (quiet_for >= clear_hold - 1e-12)
    raised = over & ~state.active
    active = (state.active | raised) & ~cleared
    return (
        AlarmState(active=active, quiet_for=np.where(active, quiet_for, 0.0)),
        np.flatnonzero(raised),
        np.flatnonzero(cleared),
    )
