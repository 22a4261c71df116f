"""The local observer of robot i (paper eqs. 7-10 and residual 20; docs/math.md).

Robot i holds two (N, 2) arrays: ``Y`` its estimate of ``y = x - int u`` and ``U`` the integral of
its estimated collective input ``u_hat``; ``x_hat = Y + U``. Only ``Y`` is ever exchanged. Its own
measurement enters as ``own_y = x_{i,m} - int u_i`` (2,) m, the robot's measured y: the measured
position minus the integral of the command its actuators held.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObserverState:
    y: np.ndarray  # (N, 2) m, estimate Y_i of y
    u_integral: np.ndarray  # (N, 2) m, U_i = int u_hat_i dt


def initial_observer_state(own_y: np.ndarray, count: int) -> ObserverState:
    """Sec. IV: robot i assumes every robot stands where it measures itself: ``Y_i(0) = 1_N (x) x_{i,m}(0)``
    (at t = 0 no input has acted yet, so the measured y is the measured position)."""
    return ObserverState(y=np.tile(own_y, (count, 1)), u_integral=np.zeros((count, own_y.size)))


def estimate(state: ObserverState) -> np.ndarray:
    """Collective state estimate ``x_hat_i = Y_i + U_i`` (N, 2) m."""
    return state.y + state.u_integral


def residual(state: ObserverState, index: int, own_y: np.ndarray, neighbour_y: Iterable[np.ndarray]) -> np.ndarray:
    """Residual vector (20): ``r_i = sum_j (Y_j - Y_i) + Pi_i (y_m - Y_i)``, (N, 2) m, of the observer
    of robot ``index`` (0-based); ``own_y`` (2,) m is the own block of y_m."""
    r = np.zeros_like(state.y)
    heard = 0
    for y_j in neighbour_y:
        r += y_j
        heard += 1
    r -= heard * state.y
    r[index] += own_y - state.y[index]
    return r


def residual_norms(r: np.ndarray) -> np.ndarray:
    """``||Gamma_k r_i||`` for every robot k: (N,) m."""
    return np.sqrt(np.einsum("kd,kd->k", r, r))


def observer_step(state: ObserverState, r: np.ndarray, u_hat: np.ndarray, k_o: float, dt: float) -> ObserverState:
    """One explicit-Euler step of ``Y_dot = k_o r_i`` (7) and ``U_dot = u_hat_i`` over dt s."""
    return ObserverState(y=state.y + (k_o * dt) * r, u_integral=state.u_integral + dt * u_hat)
