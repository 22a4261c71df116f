"""The local observer of robot i (paper eqs. 7-10 and residual 20; docs/math.md), over a batch of observers.

Every array has a leading batch axis B: an agent process steps a batch of one (its own observer), the
lockstep runner every observer of the team at once, with the same functions. Observer b holds two
(N, 2) arrays: ``Y`` its estimate of ``y = x - int u`` and ``U`` the integral of its estimated
collective input ``u_hat``; ``x_hat = Y + U``. Only ``Y`` is ever exchanged. Its own measurement
enters as ``own_y = x_{i,m} - int u_i`` (2,) m, the robot's measured y: the measured position minus
the integral of the command its actuators held.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObserverState:
    """The observer of (7)-(10) for a batch of B observers: Y_i and the integral U_i."""

    y: np.ndarray  # (B, N, 2) m, estimate Y_i of y of each observer
    u_integral: np.ndarray  # (B, N, 2) m, U_i = int u_hat_i dt


def initial_observer_state(own_y: np.ndarray, count: int) -> ObserverState:
    """Sec. IV: robot i assumes every robot stands where it measures itself: ``Y_i(0) = 1_N (x) x_{i,m}(0)``
    (at t = 0 no input has acted yet, so the measured y is the measured position). ``own_y`` (B, 2) m."""
    y = np.repeat(own_y[:, None, :], count, axis=1)
    return ObserverState(y=y, u_integral=np.zeros_like(y))


def estimate(state: ObserverState) -> np.ndarray:
    """Collective state estimate ``x_hat_i = Y_i + U_i`` (B, N, 2) m."""
    return state.y + state.u_integral


def neighbour_sum(heard: Iterable[np.ndarray], count: int) -> tuple[np.ndarray, int]:
    """``sum_j Y_j`` (N, 2) m over the Y_j an observer heard, added in the order given, and how many."""
    total = np.zeros((count, 2))
    used = 0
    for y_j in heard:
        total += y_j
        used += 1
    return total, used


def residual(
    state: ObserverState, own_block: np.ndarray, own_y: np.ndarray, neighbours: np.ndarray, heard: np.ndarray
) -> np.ndarray:
    """Residual vector (20): ``r_i = sum_j (Y_j - Y_i) + Pi_i (y_m - Y_i)``, (B, N, 2) m.

    ``own_block`` (B, N, 1) is Pi_i (1 on each observer's own robot), ``own_y`` (B, 2) m the own block
    of y_m, ``neighbours`` (B, N, 2) m the sum of the Y_j heard (:func:`neighbour_sum`) and ``heard``
    (B,) how many.
    """
    return (neighbours - heard[:, None, None] * state.y) + own_block * (own_y[:, None, :] - state.y)


def residual_norms(r: np.ndarray) -> np.ndarray:
    """``||Gamma_k r_i||`` for every robot k: (B, N) m."""
    return np.sqrt(np.einsum("...kd,...kd->...k", r, r))


def observer_step(state: ObserverState, r: np.ndarray, u_hat: np.ndarray, k_o: float, dt: float) -> ObserverState:
    """One explicit-Euler step of ``Y_dot = k_o r_i`` (7) and ``U_dot = u_hat_i`` over dt s."""
    return ObserverState(y=state.y + (k_o * dt) * r, u_integral=state.u_integral + dt * u_hat)
