"""Thresholds for the observer as it runs: Euler steps at the agent rate, neighbours' Y of bounded age
(docs/math.md, "the observer as it runs" and "message age").

Per target robot k everything is N x N: ``M = L + e_k e_k^T``, the one-tick error map
``P = I - k_o dt M`` and the residual kernel ``Psi^s = M P^s``. Arrays are indexed (target k,
observer i, ...) unless said otherwise; times are ticks n (run time n dt).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from zenfdi.agents.thresholds import ExactTerms, grounded_laplacians
from zenfdi.graph import laplacian


def one_tick_maps(laplacian: np.ndarray, k_o: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(M_k, P_k)`` for every target k: (N, N, N) each."""
    grounded = grounded_laplacians(laplacian)
    return grounded, np.eye(laplacian.shape[0])[None] - (k_o * dt) * grounded


def lagged_terms(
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


@dataclass(frozen=True)
class Kernels:
    """The absolute residual kernels ``|Psi^s| = |M_k P_k^s|`` of every target k, exactly.

    P_k is nonnegative, so once ``Psi^s`` is entrywise nonnegative (at s = ``head`` at the latest, by
    Perron-Frobenius: the dominant mode of an irreducible nonnegative P is positive) every later
    ``Psi^s = Psi^head P^(s-head)`` is too: past the head the absolute values change nothing and any
    convolution with the kernel is the linear recursion ``Z <- P Z + b`` read through ``Psi^head``.
    """

    absolute: np.ndarray  # (head, K, N, N): |Psi^s| for s < head
    head_map: np.ndarray  # (K, N, N): Psi^head, nonnegative
    steps: np.ndarray  # (K, N, N): P_k
    gain: np.ndarray  # (K, N, N): G_k = dt sum_{s >= 0} |Psi^s|

    @property
    def head(self) -> int:
        return len(self.absolute)


def residual_kernels(laplacian: np.ndarray, k_o: float, dt: float, max_head: int = 1_000_000) -> Kernels:
    """The kernels of every target, up to the first s at which all of them are nonnegative."""
    grounded, steps = one_tick_maps(laplacian, k_o, dt)
    psi = grounded.copy()
    kept = []
    while (psi < 0.0).any():
        kept.append(np.abs(psi))
        psi = np.matmul(psi, steps)
        if len(kept) > max_head:
            raise ValueError(f"the residual kernels are not nonnegative after {max_head} ticks")
    absolute = np.stack(kept) if kept else np.zeros((0, *grounded.shape))
    # sum_{s >= head} Psi^s = Psi^head (I - P)^{-1} = Psi^head M^{-1} / (k_o dt)
    rest = np.matmul(psi, np.linalg.inv(grounded)) / (k_o * dt)
    gain = dt * (absolute.sum(axis=0) + rest)
    return Kernels(absolute=absolute, head_map=psi, steps=steps, gain=gain)


def lag_gain(kernels: Kernels, adjacency: np.ndarray, k_o: float, dt: float) -> np.ndarray:
    """(K,): spectral radius, per target, of ``dt (k_o^2 G_k + k_o I) A``, the loop gain of one lag."""
    count = adjacency.shape[0]
    loops = dt * (k_o**2 * kernels.gain + k_o * np.eye(count)[None]) @ adjacency[None]
    return np.array([max(abs(np.linalg.eigvals(loop))) for loop in loops])


def largest_admissible_lags(gains: np.ndarray) -> int:
    """The largest D with ``D * gain < 1`` for every target (the small-gain condition)."""
    worst = float(np.max(gains))
    return math.ceil(1.0 / worst) - 1 if worst > 0 else 10**9


def bootstrapped_threshold(
    exact: np.ndarray, kernels: Kernels, adjacency: np.ndarray, k_o: float, dt: float, lags: int
) -> np.ndarray:
    """Thresholds (T, O=N, K) that hold for any lags in 0..``lags`` ticks on every link, by induction
    over ticks (docs/math.md, "bootstrapping"); ``exact`` is the lag-0 bound (T, N observers, K targets).

        mu_i^n = exact_i^n + k_o^2 dt sum_{m<n} sum_j |Psi^{n-1-m}_ij| B_j^m + k_o B_i^n,
        B_j^m  = dt sum_l a_jl sum_{q=m-lags}^{m-1} mu_l^q.

    The convolution is exact: a direct sum over the kernel's head, the recursion of :class:`Kernels`
    after it.
    """
    ticks, count, _ = exact.shape
    if lags == 0:
        return exact.copy()
    head = kernels.head
    mu = np.zeros((ticks, count, count))  # (n, target k, observer i)
    cumulative = np.zeros((ticks + 1, count, count))  # sums of mu over ticks before n
    history = np.zeros((ticks, count, count))  # B^m (m, k, j)
    tail_state = np.zeros((count, count))  # Z^(n-head) = sum_{m <= n-1-head} P^(n-1-head-m) B^m, per target
    exact_kn = np.transpose(exact, (0, 2, 1))  # (n, k, i)
    for n in range(ticks):
        b_now = dt * np.einsum("jl,kl->kj", adjacency, cumulative[n] - cumulative[max(0, n - lags)])
        history[n] = b_now
        used = min(n, head)
        conv = np.einsum("skij,skj->ki", kernels.absolute[:used], history[n - used : n][::-1]) if used else 0.0
        if n - 1 - head >= 0:
            tail_state = np.einsum("kij,kj->ki", kernels.steps, tail_state) + history[n - 1 - head]
            conv = conv + np.einsum("kij,kj->ki", kernels.head_map, tail_state)
        mu[n] = exact_kn[n] + k_o**2 * dt * conv + k_o * b_now
        cumulative[n + 1] = cumulative[n] + mu[n]
    return np.transpose(mu, (0, 2, 1))
