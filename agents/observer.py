"""The local observer of robot i (paper eqs. 7-10 and residual 20; docs/math.md).

Robot i holds two (N, 2) arrays: ``Y`` its estimate of ``y = x - int u`` and ``U`` the integral of
its estimated collective input ``u_hat``; ``x_hat = Y + U``. Only ``Y`` is ever exchanged.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObserverState:
    y: np.ndarray  # (N, 2) m, estimate Y_i of y
    u_integral: np.ndarray  # (N, 2) m, U_i = int u_hat_i dt


def initial_observer_state(own_measurement: np.ndarray, count: int) -> ObserverState:
    """Sec. IV: robot i assumes every robot stands where it measures itself: ``Y_i(0) = 1_N (x) x_{i,m}(0)``."""
    return ObserverState(y=np.tile(own_measurement, (count, 1)), u_integral=np.zeros((count, own_measurement.size)))


def estimate(state: ObserverState) -> np.ndarray:
    """Collective state estimate ``x_hat_i = Y_i + U_i`` (N, 2) m."""
    return state.y + state.u_integral


def residual(
    state: ObserverState, index: int, own_measurement: np.ndarray, neighbour_y: Iterable[np.ndarray]
) -> np.ndarray:
    """Residual vector (20): ``r_i = sum_j (Y_j - Y_i) + Pi_i (y_m - Y_i)``, (N, 2) m, of the observer
    of robot ``index`` (0-based).

    The own block of ``y_m`` is local: ``x_{i,m} - Gamma_i U_i``. A neighbour not heard from yet is
    left out of the sum.
    """
    r = np.zeros_like(state.y)
    heard = 0
    for y_j in neighbour_y:
        r += y_j
        heard += 1
    r -= heard * state.y
    r[index] += own_measurement - state.u_integral[index] - state.y[index]
    return r


def residual_norms(r: np.ndarray) -> np.ndarray:
    """``||Gamma_k r_i||`` for every robot k: (N,) m."""
    return np.sqrt(np.einsum("kd,kd->k", r, r))


def observer_step(state: ObserverState, r: np.ndarray, u_hat: np.ndarray, k_o: float, dt: float) -> ObserverState:
    """One explicit-Euler step of ``Y_dot = k_o r_i`` (7) and ``U_dot = u_hat_i`` over dt s."""
    return ObserverState(y=state.y + (k_o * dt) * r, u_integral=state.u_integral + dt * u_hat)


def hold_input(state: ObserverState, u_hat: np.ndarray, dt: float) -> ObserverState:
    """Ticks were missed for ``dt`` s: the commands were held all along, so ``U`` integrates them; ``Y``
    is left as it was (one Euler step over a long gap would be unstable once k_o dt lambda > 2, and
    skipping corrections only delays convergence)."""
    return ObserverState(y=state.y, u_integral=state.u_integral + dt * u_hat)
