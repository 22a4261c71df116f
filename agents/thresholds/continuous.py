"""Adaptive thresholds mu_ik(t) on ||Gamma_k r_i|| (paper eqs. 32-35; derivations in docs/math.md).

Everything reduces to N x N matrices: ``L_bar_k = (L + e_k e_k^T) (x) I_2`` and the norm of a row
``a (x) I_2`` is ``||a||``. Functions of t are computed once, on the agent tick grid t = m dt, by
stepping ``rho_k(t) = e_i^T M_k exp(-k_o M_k t)`` with the exact one-step exponential (stable also
when M_k is nearly defective, unlike an eigen-decomposition).

Tables are (T, O, N): tick, observer row (``observers[o]`` is the 0-based robot), target robot k.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from zenfdi.scenario import PLANAR


def initial_error_bound(count: int, diameter: float, measurement_noise: float) -> float:
    """``y_bar_0 >= ||y~^k(0)||`` (m) when every robot starts within ``diameter`` m of every other:
    ``sqrt((N-1)(D + nu)^2 + nu^2)`` (docs/math.md, "The initial error bound")."""
    return math.sqrt((count - 1) * (diameter + measurement_noise) ** 2 + measurement_noise**2)


@dataclass(frozen=True)
class ThresholdTable:
    """Precomputed thresholds mu_ik(t) of some observers on the agent tick grid, in one mode."""

    mode: str
    values: np.ndarray  # (T, O, N) m, mu_ik at t = m dt; the last row holds for every later tick
    observers: tuple[int, ...]  # 0-based robot of each observer row

    def row(self, observer: int) -> np.ndarray:
        """(T, N) m: the thresholds one observer uses."""
        return self.values[:, self.observers.index(observer), :]


def grounded_laplacians(laplacian: np.ndarray) -> np.ndarray:
    """``M_k = L + e_k e_k^T`` for every k: (N, N, N), the N x N reduction of ``L_bar_k``."""
    count = laplacian.shape[0]
    stack = np.repeat(laplacian[None], count, axis=0).astype(float)
    stack[np.arange(count), np.arange(count), np.arange(count)] += 1.0
    return stack


def lyapunov_decay(grounded: np.ndarray, k_o: float) -> tuple[float, float]:
    """Remark 3.2: ``(kappa, lambda)`` with ``||exp(-k_o L_bar_k t)|| <= kappa exp(-lambda t)``.

    H solves ``k_o (L_bar^T H + H L_bar) = 2 I``; kappa = sqrt(lmax/lmin), lambda = 1/lmax. For a
    symmetric ``L_bar`` (an undirected graph) H is ``L_bar^-1 / k_o``, so with mu the eigenvalues of
    ``L_bar``: kappa = sqrt(mu_max/mu_min) and lambda = k_o mu_min, from one symmetric eigenvalue problem
    instead of a Schur decomposition (8 ms against 195 ms a target on a ring of 200).
    """
    if np.array_equal(grounded, grounded.T):
        mu = np.linalg.eigvalsh(grounded)  # ascending
        return math.sqrt(mu[-1] / mu[0]), k_o * float(mu[0])
    return lyapunov_solution_decay(grounded, k_o)


def lyapunov_solution_decay(grounded: np.ndarray, k_o: float) -> tuple[float, float]:
    """:func:`lyapunov_decay` by solving the Lyapunov equation, for any ``L_bar`` (directed graphs)."""
    from scipy.linalg import solve_continuous_lyapunov  # only this mode needs scipy: imported when used

    h = solve_continuous_lyapunov(grounded.T, (2.0 / k_o) * np.eye(grounded.shape[0]))
    eigenvalues = np.linalg.eigvalsh((h + h.T) / 2)
    return math.sqrt(eigenvalues[-1] / eigenvalues[0]), 1.0 / eigenvalues[-1]


def lyapunov_decays(laplacian: np.ndarray, k_o: float) -> np.ndarray:
    """:func:`lyapunov_decay` of every ``L_bar_k``: (N, 2), kappa and lambda (1/s) of target k at row k.
    One N x N problem per target, O(N^4) in all; the same for every observer."""
    grounded = grounded_laplacians(laplacian)
    return np.array([lyapunov_decay(grounded[k], k_o) for k in range(laplacian.shape[0])])


def paper_threshold(
    laplacian: np.ndarray,
    k_o: float,
    measurement_noise: float,
    model_uncertainty: float,
    initial_error_bound: float,
    times: np.ndarray,
    observers: Sequence[int],
    decay: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. (35): ``(sqrt(n) d_i + delta_ik) [kappa y0 e^{-lt} + kappa (k_o nu + sqrt(N) eta)(1 - e^{-lt}) / l]
    + delta_ik nu``, with ``decay`` the (N, 2) of :func:`lyapunov_decays` (computed here if None).

    Returns (T, O, N) m for ``times`` (T,) s.
    """
    count = laplacian.shape[0]
    decay = lyapunov_decays(laplacian, k_o) if decay is None else decay
    kappa, lam = decay[:, 0], decay[:, 1]
    e = np.exp(-np.outer(times, lam))  # (T, N)
    lumped_noise = k_o * measurement_noise + math.sqrt(count) * model_uncertainty
    bracket = kappa * initial_error_bound * e + kappa * lumped_noise * (1 - e) / lam  # (T, N)
    observers = list(observers)
    degree = np.diag(laplacian)[observers]  # (O,)
    delta = np.eye(count)[observers]  # (O, N)
    gain = math.sqrt(PLANAR) * degree[:, None] + delta  # (O, N)
    return gain[None] * bracket[:, None, :] + measurement_noise * delta[None]


@dataclass(frozen=True)
class ExactTerms:
    """The three functions of t in the exact bound, per (tick, observer row, target)."""

    initial: np.ndarray  # (T, O, N): ||Gamma_i L_bar_k exp(-k_o L_bar_k t)||
    eta_integral: np.ndarray  # (T, O, N) s: int_0^t |rho_k(s) . 1| ds
    nu_integral: np.ndarray  # (T, O, N) s: int_0^t |rho_k(s)_k| ds


def exact_terms(
    laplacian: np.ndarray, k_o: float, dt: float, ticks: int, observers: Sequence[int], substeps: int | None = None
) -> ExactTerms:
    """Step ``rho_k`` over ``ticks`` agent periods of ``dt`` s; trapezoidal quadrature on ``substeps`` per period.

    ``substeps`` defaults to what resolves the fastest mode of ``k_o M_k`` (>= 10 points per time constant).
    """
    from scipy.linalg import expm  # only the continuous-time bound needs scipy: imported when used

    count = laplacian.shape[0]
    observers = list(observers)
    grounded = grounded_laplacians(laplacian)
    if substeps is None:
        fastest = k_o * float(np.max(np.abs(np.linalg.eigvals(grounded[0]))) + 1.0)
        substeps = max(1, math.ceil(dt * fastest * 10))
    h = dt / substeps
    step = np.stack([expm(-k_o * h * grounded[k]) for k in range(count)])  # (N, N, N)
    rho = grounded[:, observers, :].copy()  # (K=N, O, N): rho_k rows for every observer
    targets = np.arange(count)

    def integrands(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eta = np.abs(r.sum(axis=2))  # (K, O)
        nu = np.abs(r[targets, :, targets])  # (K, O): column k of rho_k
        return eta, nu

    initial = np.empty((ticks, len(observers), count))
    eta_integral = np.zeros_like(initial)
    nu_integral = np.zeros_like(initial)
    eta_acc = np.zeros((count, len(observers)))
    nu_acc = np.zeros_like(eta_acc)
    eta_prev, nu_prev = integrands(rho)
    scale = float(np.linalg.norm(rho)) or 1.0
    for m in range(ticks):
        initial[m] = np.linalg.norm(rho, axis=2).T
        eta_integral[m] = eta_acc.T
        nu_integral[m] = nu_acc.T
        if float(np.linalg.norm(rho)) < 1e-13 * scale:  # decayed: integrals have converged
            initial[m + 1 :] = 0.0
            eta_integral[m + 1 :] = eta_acc.T
            nu_integral[m + 1 :] = nu_acc.T
            break
        for _ in range(substeps):
            rho = np.matmul(rho, step)
            eta_next, nu_next = integrands(rho)
            eta_acc += 0.5 * h * (eta_prev + eta_next)
            nu_acc += 0.5 * h * (nu_prev + nu_next)
            eta_prev, nu_prev = eta_next, nu_next
    return ExactTerms(initial=initial, eta_integral=eta_integral, nu_integral=nu_integral)


def exact_threshold(
    terms: ExactTerms,
    observers: Sequence[int],
    k_o: float,
    measurement_noise: float,
    model_uncertainty: float,
    initial_error_bound: float,
) -> np.ndarray:
    """The tightest rigorous bound under instant communication (docs/math.md):
    ``delta_ik nu + ||Gamma_i L_bar_k e^{-k_o L_bar_k t}|| y0 + eta int |..(1_N (x) I)| + k_o nu int |..Gamma_k^T|``.
    """
    count = terms.initial.shape[2]
    delta = np.eye(count)[list(observers)]
    return (
        measurement_noise * delta[None]
        + initial_error_bound * terms.initial
        + model_uncertainty * terms.eta_integral
        + k_o * measurement_noise * terms.nu_integral
    )


def calibrated_threshold(
    terms: ExactTerms, observers: Sequence[int], steady: np.ndarray, initial_error_bound: float
) -> np.ndarray:
    """Empirical bound: ``steady[i, k]`` (largest fault-free residual x margin, (N, N) m) plus the rigorous
    initial-condition term."""
    return steady[list(observers)][None] + initial_error_bound * terms.initial
