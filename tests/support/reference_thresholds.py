"""The thresholds' terms as first implemented: every tick, every observer, no tail (the fine-grid
reference that the truncated precompute of ``agents/thresholds/discrete.py`` must never be below).

Kept in the tests only: it steps Gamma = Phi e_k by columns (all observers at once, scipy.sparse),
where the shipped code steps each observer's rows ``e_o^T Phi_k`` and reads Gamma off them.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np
from scipy import sparse

from zenfdi.agents.thresholds.continuous import ExactTerms
from zenfdi.graph import laplacian


def fine_lagged_terms(
    adjacency: np.ndarray, k_o: float, dt: float, lags: int, ticks: int, observers: Sequence[int]
) -> ExactTerms:
    """The three functions of n in the exact bound of the observer whose every neighbour value is
    exactly ``lags`` ticks older than the synchronous one (0: the lockstep runner's synchronous update;
    docs/math.md, "fixed-lag reception"), each (T, O, K) for the 0-based ``observers``.

    With a constant lag the residuals on block k follow a positive delayed recursion,
    ``rho^{n+1} = alpha o rho^n + k_o dt A rho^{n-lags} + e_k (dt w^n + nu^{n+1} - nu^n)``, whose
    fundamental matrix Phi >= 0 gives every term exactly: the response to e_k, ``Gamma = Phi e_k``, for
    the noises and the rows of ``Phi(n) M_k`` for the initial error. In the form of
    :func:`thresholds.exact_threshold`: initial ``||(Phi(n) M_k)_i||``, eta ``dt sum_{s<n} Gamma_i(s)``,
    nu ``sum_{1<=s<=n} |Gamma_i(s) - Gamma_i(s-1)| / k_o`` (the s = 0 term is its delta_ik nu_bar).
    """
    observers = list(observers)
    count = adjacency.shape[0]
    arcs = sparse.csr_matrix(adjacency)
    lap = sparse.csr_matrix(laplacian(adjacency))
    degree = adjacency.sum(axis=1)
    alpha = 1.0 - k_o * dt * (degree[:, None] + np.eye(count))  # (N, K): alpha_i for target k
    if (alpha < 0).any():
        raise ValueError(f"k_o dt = {k_o * dt:g} is too large for this graph: an Euler step overshoots")
    gain = k_o * dt
    # noise terms: Gamma (N, K), column k the response of every observer to e_k
    gamma_history = deque([np.zeros((count, count))] * lags, maxlen=max(lags, 1))
    gamma, previous = np.eye(count), np.zeros((count, count))
    eta = np.zeros((ticks, len(observers), count))
    nu = np.zeros_like(eta)
    eta_sum, nu_sum = np.zeros((count, count)), np.zeros((count, count))
    # initial term: rows r_{o,k}(n) = e_o^T Phi_k(n), (O, K, N), and the alpha of each target as (K, N)
    rows = np.zeros((len(observers), count, count))
    rows[np.arange(len(observers)), :, observers] = 1.0
    alpha_rows = alpha.T
    row_history = deque([np.zeros_like(rows)] * lags, maxlen=max(lags, 1))
    initial = np.zeros_like(eta)
    targets = np.arange(count)
    for n in range(ticks):
        if n >= 1:
            nu_sum += np.abs(gamma - previous)
        eta[n], nu[n] = eta_sum[observers], nu_sum[observers] / k_o
        with_m = rows.reshape(-1, count) @ lap  # r L, then + r_k e_k^T for M_k = L + e_k e_k^T
        with_m = np.asarray(with_m).reshape(rows.shape)
        with_m[:, targets, targets] += rows[:, targets, targets]
        initial[n] = np.linalg.norm(with_m, axis=2)
        eta_sum += dt * gamma
        late_gamma = gamma_history[0] if lags else gamma
        late_rows = row_history[0] if lags else rows
        previous, gamma_next = gamma, alpha * gamma + gain * (arcs @ late_gamma)
        rows_next = alpha_rows[None] * rows + gain * np.asarray(late_rows.reshape(-1, count) @ arcs).reshape(rows.shape)
        if lags:
            gamma_history.append(gamma)
            row_history.append(rows)
        gamma, rows = gamma_next, rows_next
    return ExactTerms(initial=initial, eta_integral=eta, nu_integral=nu)
