"""Thresholds for the observer as it runs: Euler steps at the agent rate, neighbours' Y of bounded age
(docs/math.md, "the observer as it runs" and "message age").

Per target robot k everything is N x N: ``M = L + e_k e_k^T``, the one-tick error map
``P = I - k_o dt M`` and the residual kernel ``Psi^s = M P^s``. Arrays are indexed (target k,
observer i, ...) unless said otherwise; times are ticks n (run time n dt).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from zenfdi.agents.thresholds import ExactTerms, grounded_laplacians

DECAYED = 1e-13  # relative size below which a kernel row counts as decayed (its tail is then bounded)


def one_tick_maps(laplacian: np.ndarray, k_o: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(M_k, P_k)`` for every target k: (N, N, N) each."""
    grounded = grounded_laplacians(laplacian)
    return grounded, np.eye(laplacian.shape[0])[None] - (k_o * dt) * grounded


def norm_bound(matrix: np.ndarray) -> float:
    """An upper bound on the spectral norm: ``sqrt(||X||_1 ||X||_inf)`` (cheap, no decomposition)."""
    absolute = np.abs(matrix)
    return math.sqrt(float(absolute.sum(axis=0).max()) * float(absolute.sum(axis=1).max()))


@dataclass(frozen=True)
class PowerBounds:
    """For a P whose powers decay: ``||v P^r|| <= peak ||v||`` for every r, and
    ``sum_{r >= 0} ||v P^r|| <= total ||v||`` (2-norms, every row vector v)."""

    peak: float
    total: float


def power_bounds(step: np.ndarray) -> PowerBounds:
    """From the powers up to Q with ``||P^Q|| <= 1/2``: every later power is a product of P^Q's and one
    earlier power (submultiplicativity), so the sum is a geometric series."""
    power = np.eye(step.shape[0])
    partial, peak = 0.0, 0.0
    for _ in range(10_000_000):
        norm = norm_bound(power)
        if norm <= 0.5 and partial > 0.0:
            return PowerBounds(peak=peak, total=partial / (1.0 - norm))
        partial += norm
        peak = max(peak, norm)
        power = power @ step
    raise ValueError("the one-tick map's powers do not decay: is the graph strongly connected and k_o dt small?")


def discrete_exact_terms(
    laplacian: np.ndarray, k_o: float, dt: float, ticks: int, observers: Sequence[int]
) -> ExactTerms:
    """The three functions of n in the instant-communication bound of the Euler observer:

    initial ``||(M P^n)_i||``, eta ``dt sum_{s<n} |(M P^s 1)_i|``, nu ``dt sum_{s<n} |(M P^s)_ik|``,
    each (T, O, N) for ``observers`` (0-based). Sums are exact (no quadrature); once a row has decayed
    below ``DECAYED`` of its start, the rest of each sum is bounded with :func:`power_sum_bound` and
    added, so the limits are upper bounds.
    """
    observers = list(observers)
    grounded, steps = one_tick_maps(laplacian, k_o, dt)
    count = laplacian.shape[0]
    targets = np.arange(count)
    rho = grounded[:, observers, :].copy()  # (K, O, N): row i of M_k P_k^n
    initial = np.empty((ticks, len(observers), count))
    eta = np.zeros_like(initial)
    nu = np.zeros_like(initial)
    eta_acc = np.zeros((count, len(observers)))
    nu_acc = np.zeros_like(eta_acc)
    scale = float(np.linalg.norm(rho)) or 1.0
    for n in range(ticks):
        norms = np.linalg.norm(rho, axis=2)  # (K, O)
        initial[n], eta[n], nu[n] = norms.T, eta_acc.T, nu_acc.T
        if float(np.linalg.norm(rho)) < DECAYED * scale:
            bounds = [power_bounds(steps[k]) for k in range(count)]
            peaks = np.array([b.peak for b in bounds])[:, None]
            tails = dt * norms * np.array([b.total for b in bounds])[:, None]
            initial[n + 1 :] = (norms * peaks).T[None]
            eta[n + 1 :] = (eta_acc + math.sqrt(count) * tails).T[None]
            nu[n + 1 :] = (nu_acc + tails).T[None]
            break
        eta_acc += dt * np.abs(rho.sum(axis=2))
        nu_acc += dt * np.abs(rho[targets, :, targets])
        rho = np.matmul(rho, steps)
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
